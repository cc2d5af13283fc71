"""Cost of one Newton iteration with and without the second gradient, on the real scenes.

Two scenes of demos/, each built by forming itself (``forming.solver.Process``: the
material, contact, boundary conditions, second gradient and solver the scene names),
in variants side by side in one run:

- bias extension (demos/bias-extension.toml, plane, Q2, h = 2.5 mm): ``without`` (the
  demo) and ``with`` (``second_gradient.alpha = 0.5``);
- hemisphere (demos/hemisphere-glass.toml, shell, Q2, h = 4 mm, three tools with
  friction, force-controlled holder): ``membrane`` (``material.bending = 0``: nothing
  of the second gradient, no interior facets), ``bending`` (the demo: the fabric's
  bending, a C0-IP energy itself) and ``with`` (``[second_gradient] alpha = 0.5``, beta
  = alpha, plus the bending);
- interlock (demos/hemisphere-interlock.toml, solid, Q2 hexahedra, h = 10 mm, three
  tools, force-controlled holder): ``without`` (``second_gradient.alpha = 0``) and
  ``with`` (the demo, alpha = beta = 1 N).

One Newton iteration = residual assembly + Jacobian assembly + MUMPS LU factorisation
(numeric; the symbolic one is reused by SNES while the pattern is unchanged) and solve,
what forming's SNES does per iteration (the bt line search's residual is the next
iteration's). Each is the best of ``--repeat`` at one state: for the bias extension the
converged first increment of the ``with`` variant, for the hemisphere a smooth dome
pressed 10 mm into the blank (the costs do not depend on the values; MUMPS null-pivot
detection is on, for the membrane). ``compile`` is the form compilation of the whole
scene (FFCx + C compiler) in a fresh JIT cache, as ``summary.json`` reports it.

    python benchmarks/second_gradient_cost.py [--repeat N] [--quick] [--only bias|hemisphere|interlock]
                                                [--mesh-size H] [--warm]

prints the table (and writes it to --out as second_gradient_cost.md). The goal of
issue 6 is a ratio with/without of at most 3 per iteration.

Measured on 2026-12-13, 1 rank, a shared 2-core machine under load (times in ms):

| case | variant | dofs | nnz | compile (s) | residual | Jacobian | LU + solve | iteration | ratio |
|---|---|---|---|---|---|---|---|---|---|
| bias | without | 6642 | 206724 | 2.2 | 1.6 | 6.8 | 18.5 | 26.8 | 1.00 |
| bias | with | 6642 | 602820 | 22.4 | 9.0 | 70.7 | 85.5 | 165.2 | 6.17 |
| hemisphere | membrane | 19683 | 927369 | 10.3 | 26.5 | 235.9 | 112.6 | 375.0 | 1.00 |
| hemisphere | bending | 19683 | 2730105 | 44.0 | 51.1 | 620.8 | 690.7 | 1362.6 | 3.63 |
| hemisphere | with | 19683 | 2730105 | 75.3 | 58.9 | 681.3 | 706.5 | 1446.7 | 3.86 |

Later the same day, after the affine-cell domain (forming.blank.AffineCellMesh: UFL
drops grad J from grad grad u on the structured blanks' rectangles and boxes, exact
there), ``--only bias`` and ``--only interlock --warm --repeat 2``, each one run:

| case | variant | dofs | nnz | compile (s) | residual | Jacobian | LU + solve | iteration | ratio |
|---|---|---|---|---|---|---|---|---|---|
| bias | without | 6642 | 206724 | 1.5 | 1.6 | 7.1 | 12.7 | 21.3 | 1.00 |
| bias | with | 6642 | 602820 | 14.0 | 8.7 | 69.8 | 70.0 | 148.5 | 6.98 |
| interlock | without | 6615 | 1003833 | 13.3 | 49.5 | 280.5 | 165.2 | 495.2 | 1.00 |
| interlock | with | 6615 | 3260817 | 218.9 | 505.0 | 2763.9 | 725.9 | 3994.8 | 8.07 |

After the solid's facets across the thickness were left out (forming.second_gradient.
facets_across_the_thickness; benchmarks/second_gradient_facets.py), ``--only interlock
--warm --repeat 3`` on a quiet machine:

| case | variant | dofs | nnz | compile (s) | residual | Jacobian | LU + solve | iteration | ratio |
|---|---|---|---|---|---|---|---|---|---|
| interlock | without | 6615 | 1003833 | 0.1 | 25.7 | 144.5 | 91.0 | 261.2 | 1.00 |
| interlock | with | 6615 | 2788425 | 0.1 | 308.3 | 1680.7 | 384.1 | 2373.0 | 9.09 |

Both variants run ~1.8x faster than in the loaded run above, the first-gradient one more
(its kernels are memory-light): the quiet ratio is higher although ``with`` lost 15 % of
its nonzeros. Ratios are only comparable within one run.

The interlock's ``with`` before the affine domain, in a run of its own just before:
residual 1208.7, Jacobian 4978.1, LU 1114.6 ms, 15.1x (its ``without``: 483.8 ms).
On the plane quadrilaterals of the bias extension the gain is small (the 2D grad J terms
are few); compiling with -O3 -march=native (a dolfinx_jit_options.json) made the
interlock's kernels ~1.6x faster but its compile 493 s, and the ratio 9.6x (the
first-gradient kernels gain more).

Not yet the goal, and not reachable by the kernels alone: the interior-facet terms couple
the dofs of both cells of every facet, so the Jacobian has 2.9x the nonzeros of the
first-gradient one and its LU factorisation costs 4.6x (bias) to 6.3x (hemisphere) with
every MUMPS ordering tried (AMD, AMF, SCOTCH, PORD, METIS, QAMD; LU and LDL^T). Even
the *linear* C0-IP energy 1/2 a |grad grad u|^2 (benchmarks/second_gradient_kernels.py,
"floor") assembles at 6-7x the first-gradient Jacobian of the bias blank: an
interior-facet element matrix has 4x the entries of a cell matrix, two facets a cell,
and FFCx accumulates it term by term (one 9x9 block update per pair of test and trial
derivatives). The nonlinear W_II of forming.second_gradient (closed forms, explicit
degrees 2(p-1) on facets) is ~2.4x that floor; writing it with the gradient of
C12 = f1 . f2 instead of i12 = C12/(lambda1 lambda2) (no division, no sqrt) takes ~30 %
off its assembly and halves its C code, but changes the energy wherever the yarns
stretch or (solids) the thickness is compacted, and still leaves the ratio above 5. On the hemisphere, where contact
dominates the first-gradient assembly, the assembly ratio is 2.8x and the LU is the
excess; adding the in-plane alpha to the fabric's bending costs 6 %.
Tried and dropped: a Krylov solve of the exact Jacobian preconditioned by the LU of its
restriction to the first-gradient pattern (GMRES, BiCGStab: no convergence in 200
iterations on the bias extension).
Reproduce: ``python benchmarks/second_gradient_cost.py`` (about 5 minutes, most of it
compiling the hemisphere's forms).

The way out, for plane blanks: ``second_gradient.method = "micromorphic"``
(forming.micromorphic; the study behind it: benchmarks/second_gradient_micromorphic.py),
a field theta for i12 with cell integrals only, so that the matrix keeps the
first-gradient pattern with one more dof per node. The whole benchmark with it,
``--warm --repeat 3``, 2026-12-13, one run on a shared machine (one other job running);
the last column is the ratio to the demo scene as it is without ``[second_gradient]``
(for the glass hemisphere: with its fabric's bending, whose interior facets it has):

| case | variant | dofs | nnz | residual | Jacobian | LU + solve | iteration | ratio | assembly ratio | LU ratio | LU / iteration without | ratio to the scene without [second_gradient] |
|---|---|---|---|---|---|---|---|---|---|---|---|---|
| bias | without | 6642 | 206724 | 1.6 | 7.0 | 13.3 | 22.0 | 1.00 | 1.00 | 1.00 | 0.61 | 1.00 |
| bias | with | 6642 | 602820 | 8.7 | 69.8 | 75.3 | 153.8 | 6.99 | 9.06 | 5.65 | 3.42 | 6.99 |
| bias | micromorphic | 9963 | 465129 | 3.0 | 14.1 | 40.4 | 57.5 | 2.61 | 1.97 | 3.03 | 1.84 | 2.61 |
| hemisphere | membrane | 19683 | 927369 | 23.8 | 198.8 | 111.8 | 334.4 | 1.00 | 1.00 | 1.00 | 0.33 | 0.31 |
| hemisphere | bending | 19683 | 2730105 | 41.5 | 493.7 | 554.9 | 1090.1 | 3.26 | 2.40 | 4.96 | 1.66 | 1.00 |
| hemisphere | with | 19683 | 2730105 | 47.3 | 534.2 | 556.5 | 1138.0 | 3.40 | 2.61 | 4.98 | 1.66 | 1.04 |
| interlock | without | 6615 | 1003833 | 25.9 | 146.9 | 91.8 | 264.5 | 1.00 | 1.00 | 1.00 | 0.35 | 1.00 |
| interlock | with | 6615 | 2788425 | 314.8 | 1732.4 | 406.0 | 2453.2 | 9.27 | 11.85 | 4.42 | 1.53 | 9.27 |

Compile times (fresh forms): hemisphere ``with`` 59.8 s, interlock ``with`` 149.7 s, the
micromorphic bias 0.1 s here (cached; its forms are cell integrals of the size of the
first-gradient ones; in a fresh cache, ``--only bias``: 2.3 s, against 1.7 s without the
second gradient and 16.1 s for the interior penalty). On a quiet machine just after,
``--only bias --warm --repeat 10``, one run each:

| mesh | dofs without / micromorphic | interior penalty | micromorphic |
|---|---|---|---|
| 2.5 mm (the demo's) | 6642 / 9963 | 6.72x | 2.45x |
| 1.25 mm (``--mesh-size 1.25``) | 26082 / 39123 | 6.89x | 2.26x |

(the prototype's runs: 2.1-2.6x). Ratios move by ~10 % between runs under load, with
the first-gradient LU: a run with a busy machine measured 3.67x and 1.34x, its
``without`` twice as slow as in every other run. The micromorphic
field is for plane blanks: the interlock (solid, interior penalty) stays at 9.3x, and a
field for solids (i13, i23 and the faces across the thickness, with the force-controlled
holder's bordered system over [u, theta]) is the next step.
"""

from __future__ import annotations

import os
import tempfile

if "--warm" not in os.sys.argv:                        # fresh JIT cache: real compile times
    os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="sg-cost-jit-")

import dolfinx_solver  # noqa: F401,E402  (before dolfinx and petsc4py)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from mpi4py import MPI  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import forming  # noqa: E402
from forming.solver import Process  # noqa: E402
from newton_cost import best_times  # noqa: E402

ALPHA = 0.5
CASES = {
    # K_el/K_sh = 1e4, the demo's yarns when this was measured (now 1e6)
    "bias": ("bias-extension.toml", {"output.images": False, "output.probes": [], "material.K_el": 1.0e3},
             {"without": {}, "with": {"second_gradient.alpha": ALPHA},
              "micromorphic": {"second_gradient.alpha": ALPHA, "second_gradient.method": "micromorphic"}}),
    "hemisphere": ("hemisphere-glass.toml", {"output.images": False, "output.probes": []},
                   {"membrane": {"material.bending": 0.0}, "bending": {},
                    "with": {"second_gradient.alpha": ALPHA}}),
    "interlock": ("hemisphere-interlock.toml", {"output.images": False, "output.probes": []},
                  {"without": {"second_gradient.alpha": 0.0}, "with": {"second_gradient.alpha": 1.0}}),
}


def build(name, base, over):
    scene = forming.Scene.load(ROOT / "demos" / name, overrides={**base, **over})
    proc = Process(scene, out=tempfile.mkdtemp(prefix="sg-cost-"), quiet=True)
    return proc


def dome(proc, depth=10.0, radius=100.0, draw=0.02):
    """u of a blank pressed into a dome (shell) : u_z = -depth (1 - r^2/R^2)^2, r < R, and a
    small radial draw-in."""
    u = proc.problem.u

    def f(x):
        r2 = x[0] ** 2 + x[1] ** 2
        w = np.where(r2 < radius ** 2, (1.0 - r2 / radius ** 2) ** 2, 0.0)
        return np.vstack([-draw * x[0] * w, -draw * x[1] * w, -depth * w])
    u.interpolate(f)


def copy_state(src, dst):
    a, b = src.problem.V, dst.problem.V
    if a.tabulate_dof_coordinates().shape == b.tabulate_dof_coordinates().shape and np.allclose(
            a.tabulate_dof_coordinates(), b.tabulate_dof_coordinates()):
        dst.problem.u.x.array[:] = src.problem.u.x.array
    else:
        from dolfinx import fem
        dst.problem.u.interpolate_nonmatching(src.problem.u, np.arange(
            dst.problem.V.mesh.topology.index_map(dst.problem.V.mesh.topology.dim).size_local, dtype=np.int32),
            fem.create_interpolation_data(b, a, np.arange(
                b.mesh.topology.index_map(b.mesh.topology.dim).size_local, dtype=np.int32)))
    dst.problem.u.x.scatter_forward()


def match_theta(proc):
    """theta = i12 of the current u, for a micromorphic second gradient (a state near its
    solution, as after an increment)."""
    from dolfinx import fem

    from forming.invariants import Invariants

    for t in proc.problem.terms:
        if hasattr(t, "theta"):
            i12 = Invariants.of(proc.problem.kin, proc.problem.u).i12
            t.theta.interpolate(fem.Expression(i12, t.space.element.interpolation_points))


def iteration_cost(proc, repeat):
    """Best times (s) of residual, Jacobian, LU numeric + solve at the current state, with
    forming's own NonlinearSolver callbacks."""
    s = proc.solver
    x = s.x.duplicate()
    s.system.load(x)
    best = best_times(lambda: s._residual(s.snes, x, s.b), lambda: s._jacobian(s.snes, x, s.A, s.A),
                      s.A, s.b, x, repeat, proc.comm, "sgcost_")
    best["dofs"] = sum(f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.index_map_bs
                       for f, _ in proc.problem.unknowns)
    x.destroy()
    return best


def run_case(case, repeat, quick, mesh_size=None):
    name, base, variants = CASES[case]
    base = dict(base)
    if quick:
        base["blank.mesh_size"] = 5.0 if case == "bias" else 8.0
    if mesh_size:
        base["blank.mesh_size"] = mesh_size
    procs, compile_s = {}, {}
    for v, over in variants.items():
        t0 = time.perf_counter()
        procs[v] = build(name, base, over)
        compile_s[v] = procs[v].timer.seconds["compile"]
        if MPI.COMM_WORLD.rank == 0:
            print(f"  {case} {v}: built in {time.perf_counter() - t0:.1f} s (compile {compile_s[v]:.1f} s)",
                  flush=True)
    ref = procs["with"]
    if case == "bias":
        ref.run(stop_after=1)                          # the converged first increment
    else:
        ref.problem.set_time(0.1, 0.1)
        dome(ref)
    tau = _tau(ref) if case == "bias" else (0.1, 0.1)
    for v, p in procs.items():
        if p is not ref:
            p.problem.set_time(*tau)
            copy_state(ref, p)
            match_theta(p)
    rows = {v: dict(iteration_cost(p, repeat), compile=compile_s[v]) for v, p in procs.items()}
    for p in procs.values():
        p.solver.destroy()
    return rows


def _tau(proc):
    dtau = 1.0 / proc.scene["process"]["steps"]
    return dtau, dtau


def table(results):
    head = (f"| case | variant | dofs | nnz | compile (s) | residual (ms) | Jacobian (ms) | LU + solve (ms) | "
            f"iteration (ms) | ratio | assembly ratio | LU ratio | LU / iteration without | "
            f"ratio to the scene without [second_gradient] |")
    lines = [head, "|" + "---|" * 14]
    for case, rows in results.items():
        base = rows["without"] if "without" in rows else rows["membrane"]
        scene = rows["without"] if "without" in rows else rows["bending"]    # the demo as it is
        for v, r in rows.items():
            asm = (r["residual"] + r["jacobian"]) / (base["residual"] + base["jacobian"])
            lines.append(f"| {case} | {v} | {r['dofs']} | {int(r['nnz'])} | {r['compile']:.1f} | "
                         f"{1e3 * r['residual']:.1f} | {1e3 * r['jacobian']:.1f} | {1e3 * r['lu']:.1f} | "
                         f"{1e3 * r['iteration']:.1f} | {r['iteration'] / base['iteration']:.2f} | {asm:.2f} | "
                         f"{r['lu'] / base['lu']:.2f} | {r['lu'] / base['iteration']:.2f} | "
                         f"{r['iteration'] / scene['iteration']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="coarser meshes (5 and 8 mm)")
    ap.add_argument("--only", choices=list(CASES), default=None)
    ap.add_argument("--mesh-size", type=float, default=None, help="the blank's mesh size (mm), instead of the demo's")
    ap.add_argument("--warm", action="store_true", help="keep the JIT cache (compile times then are cache hits)")
    ap.add_argument("--out", default="results/benchmarks/second-gradient-cost")
    args = ap.parse_args(argv)
    results = {}
    for case in ([args.only] if args.only else list(CASES)):
        results[case] = run_case(case, args.repeat, args.quick, args.mesh_size)
    if MPI.COMM_WORLD.rank == 0:
        text = (f"{MPI.COMM_WORLD.size} rank(s); ratio = iteration / iteration without (bias) or of the "
                f"membrane (hemisphere)\n\n" + table(results) + "\n")
        print("\n" + text)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "second_gradient_cost.md").write_text(text)
    return results


if __name__ == "__main__":
    main()
