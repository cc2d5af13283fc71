"""How the time of a Newton iteration grows with the mesh (issue 14), in one run.

    python benchmarks/scaling.py [--sizes 8,5.6,4,2.8,2] [--increments 4] [--ranks-at 2]
                                 [--set KEY=VALUE ...] [--out DIR] [--report FILE]

The glass hemisphere (demos/hemisphere-glass.toml) on each blank mesh size, its first
``--increments`` increments only (the full run's increments: the punch's motion and the
steps scaled alike, as ``benchmarks/speed.py --quick``), one after another on 1 rank, then
the ``--ranks-at`` mesh again on 2 ranks. Per run, from summary.json: the dofs, the Newton
iterations, and the time of an iteration, assembly + linear solve (the compile, the output
and the predictor left out: they are not per iteration). The exponent b of t = a dofs^b is
fitted by least squares in log-log over all sizes, and from the coarsest and finest alone
(the issue asks for at most 1.15 from 8 to 2 mm), and the 2-rank speed-up is the ratio of
the two runs' iteration times and of their wall times. Writes ``--report`` (default
benchmarks/reports/scaling.md) with the command, the machine's load and every figure.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import ROOT, load_average, machine, quick_sets, run  # noqa: E402

SCENE = ROOT / "demos" / "hemisphere-glass.toml"


def per_iteration(fig):
    t, n = fig.get("time_s", {}), fig.get("newton_iterations") or 0
    if not n:
        return None
    return {"assembly": t.get("assembly", 0.0) / n, "linear": t.get("linear_solve", 0.0) / n,
            "iteration": (t.get("assembly", 0.0) + t.get("linear_solve", 0.0)) / n}


def fit(points):
    """Least-squares b of log t = log a + b log dofs."""
    xs, ys = [math.log(d) for d, _ in points], [math.log(t) for _, t in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else math.nan


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="8,5.6,4,2.8,2", help="blank mesh sizes, mm (coarse to fine)")
    ap.add_argument("--increments", type=int, default=4, help="increments of each run (default 4)")
    ap.add_argument("--ranks-at", type=float, default=2.0, help="the mesh size also run on 2 ranks (0: none)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to every run")
    ap.add_argument("--out", default=None, help="where the runs go (default: a temporary folder)")
    ap.add_argument("--report", default=str(ROOT / "benchmarks" / "reports" / "scaling.md"))
    ap.add_argument("--timeout", type=float, default=3600.0)
    args = ap.parse_args(argv)
    sizes = [float(s) for s in args.sizes.split(",")]
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="forming-scaling-"))
    base = quick_sets(SCENE, args.increments) + ["output.images=false"] + args.set
    runs = [(h, 1) for h in sizes] + ([(args.ranks_at, 2)] if args.ranks_at else [])
    load0, results = load_average(), []
    for h, ranks in runs:
        res = run(f"h={h:g} on {ranks}", ROOT, SCENE, ranks, out / f"h{h:g}-n{ranks}",
                  base + [f"blank.mesh_size={h:g}"], args.timeout)
        fig = res if isinstance(res, dict) else res[0]
        fig.update({"mesh_size": h, "per_iteration_s": per_iteration(fig)})
        results.append(fig)
    serial = [f for f in results if f["ranks"] == 1 and f.get("per_iteration_s")]
    pts = [(f["dofs"], f["per_iteration_s"]["iteration"]) for f in serial]
    b_all = fit(pts) if len(pts) > 1 else math.nan
    b_ends = fit([pts[0], pts[-1]]) if len(pts) > 1 else math.nan
    lines = ["# Time per Newton iteration against the mesh (issue 14)", "",
             "```", "python benchmarks/scaling.py " + shlex.join(argv if argv is not None else sys.argv[1:]), "```", "",
             f"Machine: {machine()}; load average before {load0}, after {load_average()}. "
             f"Each run: demos/hemisphere-glass.toml, its first {args.increments} increments "
             f"(`{' '.join(base)}`), one after another.", "",
             "| mesh mm | ranks | dofs | Newton its | assembly s/it | linear solve s/it | iteration s | wall s | exit |",
             "|---|---|---|---|---|---|---|---|---|"]
    for f in results:
        p = f.get("per_iteration_s") or {}
        lines.append(f"| {f['mesh_size']:g} | {f['ranks']} | {f.get('dofs')} | {f.get('newton_iterations')} | "
                     + " | ".join(f"{p[k]:.3f}" if k in p else "-" for k in ("assembly", "linear", "iteration"))
                     + f" | {f.get('wall_s', float('nan')):.1f} | {f.get('exit')} |")
    lines += ["", f"Fitted exponent of the iteration time in the dofs (1 rank): **{b_all:.3f}** by least squares "
              f"over {len(pts)} sizes, **{b_ends:.3f}** from the coarsest and finest alone (the issue: at most 1.15)."]
    if len(serial) > 1:
        for part in ("assembly", "linear"):
            b = fit([(f["dofs"], f["per_iteration_s"][part]) for f in serial])
            lines.append(f"- {part}: exponent {b:.3f}")
    par = [f for f in results if f["ranks"] == 2 and f.get("per_iteration_s")]
    ref = [f for f in serial if f["mesh_size"] == args.ranks_at]
    if par and ref:
        s_it = ref[0]["per_iteration_s"]["iteration"] / par[0]["per_iteration_s"]["iteration"]
        s_wall = ref[0]["wall_s"] / par[0]["wall_s"]
        lines.append(f"\n2 ranks against 1 at {args.ranks_at:g} mm: **{s_it:.2f}x** per iteration, "
                     f"{s_wall:.2f}x in wall time (the issue: at least 1.7x).")
    Path(args.report).write_text("\n".join(lines) + "\n")
    (Path(args.report).with_suffix(".json")).write_text(json.dumps(results, indent=1, default=str))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
