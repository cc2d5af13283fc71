"""Whole-run speed of the current tree against a base commit, side by side (issue 14).

    python benchmarks/speed.py [--base REV] [--only SCENE ...] [--quick] [--set KEY=VALUE ...]
                               [--out DIR] [--report FILE] [--timeout S] [--keep]

Scenes (``--only`` picks some, repeatable or comma-separated):

- ``glass-1``: demos/hemisphere-glass.toml (4 mm) on 1 rank,
- ``glass-2``: the same on 2 ranks,
- ``interlock``: demos/hemisphere-interlock.toml on 1 rank,
- ``plate``: benchmarks/clamped-plate.toml (issue 14's clamped plate) on 1 rank.

The base (default ``ab81262``, the commit before the speed work) is checked out with
``git worktree add --detach`` into a temporary folder and run with PYTHONPATH and the
working directory pointing at it; the current tree is this checkout as it is (uncommitted
changes included). Each side runs its own copy of the scene file (the current one when the
base has none). Per scene the two runs follow each other, in alternating order (base first
for the first scene, current first for the next, ...), so that the machine's load drifts
over both alike. ``--quick`` runs the first 3 increments of each scene (the first moving
tool's motion and ``process.steps`` scaled alike, so the increments are the full run's):
a smoke test, not a measurement.

From each run's summary.json and history.csv: the wall time (the run's own total and the
process's wall clock), increments, cutbacks, Newton iterations per increment, the time
shares, the tools' forces at the end, the largest shear at 61.5 mm of stroke (the glass:
linear in the history between the steps around it) and the per-effect costs when the
summary has them. Writes ``--report`` (default benchmarks/reports/speed.md, or
speed-quick.md with ``--quick``) with the command, the machine, every figure and the
ratios base/current (times) and current/base − 1 (answers), and the raw figures next to
it as JSON.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_BASE = "ab81262"
QUICK_STEPS = 3

#: name -> (scene file relative to a tree, ranks, stroke where the largest shear is read)
SCENES = {
    "glass-1": ("demos/hemisphere-glass.toml", 1, 61.5),
    "glass-2": ("demos/hemisphere-glass.toml", 2, 61.5),
    "interlock": ("demos/hemisphere-interlock.toml", 1, None),
    "plate": ("benchmarks/clamped-plate.toml", 1, None),
}


def git(*args, cwd=ROOT):
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def machine():
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "model": model, "system": platform.platform(),
            "python": platform.python_version()}


def load_average():
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:
        return None


def quick_sets(scene_file, increments=QUICK_STEPS):
    """--set options for the first ``increments`` increments of the scene's full run."""
    raw = tomllib.loads(Path(scene_file).read_text())
    steps = int(raw.get("process", {}).get("steps", 10))
    k = min(increments, steps)
    sets = [f"process.steps={k}"]
    for tool in raw.get("tools", []):
        motion = tool.get("motion")
        if motion and any(float(c) != 0.0 for c in motion):
            short = [float(c) * k / steps for c in motion]
            sets.append(f"tools.{tool['name']}.motion=[{','.join(repr(c) for c in short)}]")
            break
    return sets


def interpolate(history, column, stroke):
    """The history's column at the given stroke, linear between the rows around it."""
    rows = [(float(r["stroke_mm"]), float(r[column])) for r in history if r.get(column) not in (None, "")]
    for (s0, v0), (s1, v1) in zip(rows, rows[1:]):
        if s0 <= stroke <= s1 and s1 > s0:
            return v0 + (v1 - v0) * (stroke - s0) / (s1 - s0)
    return None


def run(name, tree, scene_file, ranks, out, sets, timeout):
    """One run of a scene in a tree; returns its figures."""
    cmd = [sys.executable, "-m", "forming", "run", str(scene_file), "--out", str(out), "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    if ranks > 1:
        mpiexec = Path(sys.executable).parent / "mpiexec"
        cmd = [str(mpiexec) if mpiexec.exists() else "mpiexec", "-n", str(ranks)] + cmd
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1",
               VTK_DEFAULT_OPENGL_WINDOW=os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow"))
    if out.exists():
        shutil.rmtree(out)
    load0 = load_average()
    print(f"  {name}: {shlex.join(cmd)}  (in {tree})", flush=True)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
        code, err = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired:
        code, err = "timeout", f"killed after {timeout} s"
    wall = time.perf_counter() - t0
    fig = {"exit": code, "process_wall_s": wall, "load_before": load0, "load_after": load_average(),
           "scene_file": str(scene_file), "ranks": ranks}
    summary_path, history_path = out / "summary.json", out / "history.csv"
    if not summary_path.exists():
        fig["error"] = err[-2000:]
        print(f"    exit {code}, no summary.json:\n{err[-2000:]}", flush=True)
        return fig
    s = json.loads(summary_path.read_text())
    history = list(csv.DictReader(history_path.open())) if history_path.exists() else []
    t = s.get("time_s", {})
    total = t.get("total") or wall
    steps = s.get("steps") or 0
    fig.update({
        "wall_s": total, "dofs": s.get("dofs_total", s.get("dofs")), "increments": steps,
        "cutbacks": s.get("cutbacks"), "newton_iterations": s.get("newton_iterations"),
        "its_per_increment": (s.get("newton_iterations") or 0) / steps if steps else None,
        "converged": s.get("converged"), "stroke_mm": (s.get("final") or {}).get("stroke_mm"),
        "time_s": t, "shares": {k: v / total for k, v in t.items() if k != "total" and total},
        "forces_N": {k: v for k, v in (s.get("final") or {}).items() if k.endswith("_force_N")},
        "failure": s.get("failure"),
    })
    costs = {k: v for k, v in s.items() if "cost" in k and isinstance(v, dict)}
    if costs:
        fig["effect_costs"] = costs
    print(f"    exit {code}, {total:.1f} s, {steps} increments, "
          f"{fig['its_per_increment'] or 0:.2f} its/increment", flush=True)
    return fig, history


def figures(name, tree, scene_file, ranks, out, sets, timeout, shear_at):
    res = run(name, tree, scene_file, ranks, out, sets, timeout)
    if isinstance(res, dict):
        return res
    fig, history = res
    if shear_at is not None and history:
        fig[f"max_shear_deg_at_{shear_at}mm"] = interpolate(history, "max_shear_deg", shear_at)
    return fig


# --- the report ------------------------------------------------------------------------------

def fmt(x, digits=4):
    if x is None:
        return "—"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.1f}"
    return str(x)


def ratio(a, b):
    return a / b if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b else None


def delta(new, old):
    r = ratio(new, old)
    return None if r is None else r - 1.0


def rows_for(base, cur):
    """(label, base, current, comparison) rows of one scene."""
    rows = []

    def add(label, key, how, digits=4):
        b, c = base.get(key), cur.get(key)
        comp = ""
        if how == "speed-up":
            r = ratio(b, c)
            comp = "" if r is None else f"{r:.2f}x faster" if r >= 1 else f"{1 / r:.2f}x slower"
        elif how == "ratio":
            r = ratio(c, b)
            comp = "" if r is None else f"× {r:.3f}"
        elif how == "delta":
            d = delta(c, b)
            comp = "" if d is None else f"{100 * d:+.3f} %"
        rows.append((label, fmt(b, digits), fmt(c, digits), comp))

    add("exit code", "exit", "")
    add("converged", "converged", "")
    add("stroke reached, mm", "stroke_mm", "delta")
    add("dofs", "dofs", "")
    add("wall (run's total), s", "wall_s", "speed-up")
    add("wall (process), s", "process_wall_s", "speed-up")
    add("increments", "increments", "ratio")
    add("cutbacks", "cutbacks", "")
    add("Newton iterations", "newton_iterations", "ratio")
    add("Newton iterations / increment", "its_per_increment", "ratio")
    for key in sorted(set(base.get("time_s", {})) | set(cur.get("time_s", {}))):
        if key == "total":
            continue
        b, c = base.get("time_s", {}).get(key), cur.get("time_s", {}).get(key)
        bs, cs = base.get("shares", {}).get(key), cur.get("shares", {}).get(key)
        r = ratio(b, c)
        rows.append((f"time: {key}, s (share)",
                     "—" if b is None else f"{b:.1f} ({100 * bs:.0f} %)",
                     "—" if c is None else f"{c:.1f} ({100 * cs:.0f} %)",
                     "" if r is None else f"base/current {r:.2f}"))
    for key in sorted(set(base.get("forces_N", {})) | set(cur.get("forces_N", {}))):
        b, c = base.get("forces_N", {}).get(key), cur.get("forces_N", {}).get(key)
        d = delta(c, b)
        rows.append((f"{key} at the end", fmt(b, 6), fmt(c, 6), "" if d is None else f"{100 * d:+.3f} %"))
    for key in sorted(k for k in set(base) | set(cur) if k.startswith("max_shear_deg_at_")):
        b, c = base.get(key), cur.get(key)
        diff = c - b if isinstance(b, float) and isinstance(c, float) else None
        rows.append((key.replace("_", " "), fmt(b, 5), fmt(c, 5), "" if diff is None else f"{diff:+.3f} deg"))
    for label, fig in (("base", base), ("current", cur)):
        if fig.get("effect_costs"):
            rows.append((f"per-effect costs ({label})", "", "", json.dumps(fig["effect_costs"])))
        if fig.get("error"):
            rows.append((f"error ({label})", "", "", fig["error"].splitlines()[-1][:200]))
    for label, fig in (("base", base), ("current", cur)):
        rows.append((f"load average before → after ({label})", "", "",
                     f"{fig.get('load_before')} → {fig.get('load_after')}"))
    return rows


def write_report(path, meta, results):
    lines = [f"# Speed: the current tree against {meta['base']}", "",
             f"Command: `{meta['command']}`", "",
             f"Started {meta['started']} UTC, finished {meta['finished']} UTC.", "",
             f"Machine: {meta['machine']['cpus']} CPUs, {meta['machine']['model']}; {meta['machine']['system']}, "
             f"Python {meta['machine']['python']}; load average (1, 5, 15 min) {meta['load_start']} at the start, "
             f"{meta['load_end']} at the end.", "",
             f"Base: `{meta['base']}` = {meta['base_commit']} (git worktree). Current: {meta['current_commit']}"
             f"{' with uncommitted changes' if meta['dirty'] else ''}.", ""]
    if meta["sets"]:
        lines += [f"Both sides ran with `{' '.join('--set ' + s for s in meta['sets'])}`.", ""]
    if meta["quick"]:
        lines += [f"**Quick run** (`--quick`): the first {QUICK_STEPS} increments of each scene only, a smoke "
                  "test, not a measurement.", ""]
    lines += ["| scene | ranks | base wall s | current wall s | speed-up | its/increment base → current | "
              "first tool force, current/base − 1 |", "|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        b, c = r["base"], r["current"]
        sp = ratio(b.get("wall_s"), c.get("wall_s"))
        fb, fc = b.get("forces_N", {}), c.get("forces_N", {})
        key = next(iter(fc or fb), None)
        d = delta(fc.get(key), fb.get(key)) if key else None
        lines.append(f"| {name} | {c.get('ranks', b.get('ranks'))} | {fmt(b.get('wall_s'))} | {fmt(c.get('wall_s'))} | "
                     f"{'—' if sp is None else f'{sp:.2f}'} | {fmt(b.get('its_per_increment'), 3)} → "
                     f"{fmt(c.get('its_per_increment'), 3)} | "
                     f"{'—' if d is None else f'{key}: {100 * d:+.3f} %'} |")
    lines.append("")
    for name, r in results.items():
        lines += [f"## {name}", "", f"Scene: base `{r['base'].get('scene_file')}`, current "
                  f"`{r['current'].get('scene_file')}`; order: {r['order']}.", "",
                  "| figure | base | current | comparison |", "|---|---|---|---|"]
        lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows_for(r["base"], r["current"])]
        lines.append("")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    path.with_suffix(".json").write_text(json.dumps({"meta": meta, "results": results}, indent=1, default=str))


# --- main ----------------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=DEFAULT_BASE, help=f"the commit to compare with (default {DEFAULT_BASE})")
    ap.add_argument("--only", action="append", default=[], metavar="SCENE",
                    help=f"run only these scenes ({', '.join(SCENES)}); repeatable or comma-separated")
    ap.add_argument("--quick", action="store_true", help=f"the first {QUICK_STEPS} increments only (smoke run)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to both sides")
    ap.add_argument("--out", default=None, help="where the runs go (default: a temporary folder, removed)")
    ap.add_argument("--report", default=None, help="the report (default benchmarks/reports/speed.md)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per run (default 3600)")
    ap.add_argument("--keep", action="store_true", help="keep the runs and the base worktree")
    a = ap.parse_args(argv)

    names = [n for item in a.only for n in item.split(",") if n] or list(SCENES)
    bad = [n for n in names if n not in SCENES]
    if bad:
        ap.error(f"--only {','.join(bad)}: unknown scene; choose from {', '.join(SCENES)}")
    report = Path(a.report) if a.report else ROOT / "benchmarks" / "reports" / (
        "speed-quick.md" if a.quick else "speed.md")
    try:
        base_commit = git("rev-parse", "--verify", f"{a.base}^{{commit}}")
    except subprocess.CalledProcessError:
        ap.error(f"--base {a.base}: not a commit of this repository")

    scratch = Path(tempfile.mkdtemp(prefix="forming-speed-"))
    out = Path(a.out).resolve() if a.out else scratch / "runs"
    base_tree = scratch / "base"
    git("worktree", "add", "--detach", str(base_tree), base_commit)
    meta = {"command": shlex.join([Path(sys.executable).name, *sys.argv]),
            "started": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
            "machine": machine(), "load_start": load_average(), "base": a.base, "base_commit": base_commit,
            "current_commit": git("rev-parse", "HEAD"),
            "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
            "quick": a.quick, "sets": a.set}
    results = {}
    try:
        for i, name in enumerate(names):
            rel, ranks, shear_at = SCENES[name]
            files = {"current": ROOT / rel, "base": base_tree / rel if (base_tree / rel).exists() else ROOT / rel}
            trees = {"current": ROOT, "base": base_tree}
            order = ["base", "current"] if i % 2 == 0 else ["current", "base"]
            print(f"{name} ({ranks} rank{'s' if ranks > 1 else ''}): {' then '.join(order)}", flush=True)
            r = {"order": " then ".join(order)}
            for side in order:
                sets = (quick_sets(files[side]) if a.quick else []) + a.set
                r[side] = figures(name, trees[side], files[side], ranks, out / f"{name}-{side}", sets,
                                  a.timeout, shear_at)
            results[name] = r
            meta["finished"] = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
            meta["load_end"] = load_average()
            write_report(report, meta, results)       # after every scene: a partial report survives
    finally:
        if not a.keep:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_tree)], cwd=ROOT,
                           capture_output=True)
            shutil.rmtree(scratch, ignore_errors=True)
    print(f"wrote {report}")


if __name__ == "__main__":
    main()
