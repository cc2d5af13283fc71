"""A scene on 1 and 2 ranks, in one run (default: the glass hemisphere,
demos/hemisphere-glass.toml; ``--scene`` another, e.g. demos/hemisphere-interlock.toml).

Runs the scene serially and under ``mpiexec -n 2`` one after the other (same machine,
same moment: compare the ratios, not the absolute times of different days), then
prints, per rank count: the wall time, the steps, cutbacks and Newton iterations per
step, and the shares of the time in assembly, linear solves, form compilation and the
rest (Python: predictor, measurements, output, set-up), from each run's summary.json;
and the largest difference between the two histories, relative to each column's scale
(the issue asks for 1e-6).

    python benchmarks/ranks.py [--scene TOML] [--set KEY=VALUE ...] [--out DIR] [--report-only]

e.g. ``--set blank.mesh_size=8`` for a quick look. Writes DIR/report.md (default
results/bench-ranks-NAME, NAME the scene file's stem).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "hemisphere-glass.toml"


def run(scene, ranks, out, sets):
    cmd = [sys.executable, "-m", "forming", "run", str(scene), "--out", str(out), "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    if ranks > 1:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(ranks)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode not in (0, 3):
        sys.exit(f"{' '.join(cmd)} exited {proc.returncode}\n{proc.stderr[-3000:]}")
    return proc.returncode, json.loads((out / "summary.json").read_text())


def history(path):
    sys.path.insert(0, str(ROOT))
    from forming.results import read_history

    return read_history(path)


#: round-off by nature (the final residual, which SNES test it met first, an asymmetry
#: that is 0 in exact arithmetic): not compared between partitions
ROUND_OFF = ("wall_s", "residual_norm", "residual_tolerance", "converged_reason", "diagonal_asymmetry_deg")


def largest_difference(a, b, skip=ROUND_OFF):
    worst, where = 0.0, None
    if len(a) != len(b):
        return float("inf"), f"{len(a)} vs {len(b)} rows"
    for col in a[0]:
        if col in skip:
            continue
        x = [float(r[col]) for r in a]
        y = [float(r[col]) for r in b]
        scale = max(max(map(abs, x)), max(map(abs, y)), 1e-300)
        d = max(abs(p - q) for p, q in zip(x, y)) / scale
        if d > worst:
            worst, where = d, col
    return worst, where


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(SCENE))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default=None)
    ap.add_argument("--report-only", action="store_true", help="tabulate the runs already in --out")
    args = ap.parse_args()
    scene = Path(args.scene).resolve()
    out = Path(args.out or ROOT / "results" / f"bench-ranks-{scene.stem}")
    rows = []
    for ranks in (1, 2):
        if args.report_only:
            s = json.loads((out / f"ranks{ranks}" / "summary.json").read_text())
            code = 0 if s["converged"] else 3
        else:
            code, s = run(scene, ranks, out / f"ranks{ranks}", args.set)
        t = s["time_s"]
        total = t["total"]
        python = total - t.get("assembly", 0) - t.get("linear_solve", 0) - t.get("compile", 0)
        rows.append((ranks, code, s, t, total, python))
    lines = [f"# {scene.name} {' '.join(args.set)}", "",
             "| ranks | exit | stroke mm | wall s | steps | cutbacks | Newton its/step | assembly | linear | compile | Python |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for ranks, code, s, t, total, python in rows:
        steps = max(s["steps"], 1)
        lines.append(f"| {ranks} | {code} | {s['final'].get('stroke_mm', 0):.2f} | {total:.1f} | {s['steps']} | "
                     f"{s['cutbacks']} | {s['newton_iterations'] / steps:.2f} | "
                     f"{t.get('assembly', 0) / total:.0%} | {t.get('linear_solve', 0) / total:.0%} | "
                     f"{t.get('compile', 0) / total:.0%} | {python / total:.0%} |")
    h1, h2 = history(out / "ranks1" / "history.csv"), history(out / "ranks2" / "history.csv")
    d, col = largest_difference(h1, h2)
    asym = max(max(float(r.get("diagonal_asymmetry_deg", 0.0)) for r in h) for h in (h1, h2))
    lines += ["", f"2 ranks against 1: largest difference {d:.2e} of the column's scale (in {col}; "
                  f"round-off columns {', '.join(ROUND_OFF[1:])} not compared); "
                  f"speed-up {rows[0][4] / rows[1][4]:.2f}; largest diagonal asymmetry {asym:.2e} deg"]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
