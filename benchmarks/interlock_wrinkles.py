"""Wrinkles of the thick-interlock hemisphere (demos/hemisphere-interlock.toml) against the
mesh and the second gradient: alpha = 0 and alpha > 0, each on two meshes.

The issue's expectation: with alpha = 0 (first gradient) the wrinkles change with the
mesh; with alpha > 0 the wrinkle amplitude (history column wrinkle_amplitude_mm: the
short-wave out-of-plane waviness around the punch axis, measured at fixed material
points, forming.results.WrinkleGauge) changes by less than 5% between the meshes.

    python benchmarks/interlock_wrinkles.py [--meshes 10 5] [--alphas 0 1] [--out DIR]
                                            [--set KEY=VALUE ...] [--report-only]

Writes DIR/report.md (default results/bench-interlock-wrinkles): per run the final
stroke, the exit code, the wrinkle amplitude at the end and at its largest, the largest
shear, Newton iterations per step and the wall time; per alpha the relative change of
the amplitude between consecutive meshes; and DIR/wrinkles.png, the runs' wrinkle maps
(each run's wrinkles.png) side by side, alpha by row and mesh by column.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "hemisphere-interlock.toml"


def history(path):
    sys.path.insert(0, str(ROOT))
    from forming.results import read_history

    return read_history(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="+", type=float, default=[10.0, 5.0])
    ap.add_argument("--alphas", nargs="+", type=float, default=[0.0, 1.0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench-interlock-wrinkles"))
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    res = {}
    for a in args.alphas:
        for h in args.meshes:
            d = out / f"alpha{a:g}-h{h:g}"
            if not args.report_only:
                cmd = [sys.executable, "-m", "forming", "run", str(SCENE), "--out", str(d), "--quiet",
                       "--set", f"second_gradient.alpha={a}", "--set", f"blank.mesh_size={h}",
                       "--set", "output.images=true"]
                for s in args.set:
                    cmd += ["--set", s]
                subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, OMP_NUM_THREADS="1"))
            if not (d / "summary.json").exists():
                continue
            s = json.loads((d / "summary.json").read_text())
            rows = history(d / "history.csv")
            res[(a, h)] = (s, rows)
    lines = ["| alpha N | mesh mm | exit | stroke mm | wrinkle at the end mm | largest wrinkle mm | max shear deg | "
             "Newton its/step | wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (a, h), (s, rows) in sorted(res.items()):
        w = [r["wrinkle_amplitude_mm"] for r in rows]
        lines.append(f"| {a:g} | {h:g} | {0 if s['converged'] else 3} | {rows[-1]['stroke_mm']:.2f} | {w[-1]:.4f} | "
                     f"{max(w):.4f} | {rows[-1]['max_shear_deg']:.2f} | "
                     f"{s['newton_iterations'] / max(s['steps'], 1):.1f} | {s['time_s']['total']:.0f} |")
    lines.append("")
    for a in args.alphas:
        runs = sorted(((h, res[(a, h)]) for h in args.meshes if (a, h) in res and res[(a, h)][0]["converged"]),
                      key=lambda r: -r[0])
        for (h1, (_, r1)), (h2, (_, r2)) in zip(runs, runs[1:]):
            w1, w2 = r1[-1]["wrinkle_amplitude_mm"], r2[-1]["wrinkle_amplitude_mm"]
            lines.append(f"alpha = {a:g}: the final wrinkle amplitude changes by {abs(w2 - w1) / max(abs(w1), 1e-300):.1%} "
                         f"from h = {h1:g} to h = {h2:g} mm")
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    montage(out, args.alphas, args.meshes)
    (out / "report.md").write_text(text)
    print(text)


def montage(out, alphas, meshes):
    """The runs' wrinkles.png in one picture: alpha by row, mesh by column."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    pics = {(a, h): out / f"alpha{a:g}-h{h:g}" / "wrinkles.png" for a in alphas for h in meshes}
    if not any(p.exists() for p in pics.values()):
        return
    fig, axs = plt.subplots(len(alphas), len(meshes), figsize=(4 * len(meshes), 3.6 * len(alphas)), squeeze=False)
    for i, a in enumerate(alphas):
        for j, h in enumerate(meshes):
            ax = axs[i][j]
            ax.axis("off")
            if pics[(a, h)].exists():
                ax.imshow(mpimg.imread(pics[(a, h)]))
            ax.set_title(f"alpha = {a:g} N, h = {h:g} mm", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "wrinkles.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
