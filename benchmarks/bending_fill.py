"""What the shell bending's interior-facet coupling costs the LU (issue 14).

    python benchmarks/bending_fill.py [SCENE] [--increments N] [--set KEY=VALUE ...]

Runs the scene's first N increments (default 3, the glass hemisphere at 4 mm by default,
``benchmarks/speed.py``'s quick set), then at that state assembles the displacement's
Jacobian twice, with the Dirichlet rows of the run:

- whole: every effect, the bending's C0 interior-penalty facet terms included (the
  sparsity the solver factorises),
- cells only: every effect but the bending (``second_gradient``), so the sparsity of the
  cell integrals alone,

and factorises each with MUMPS (METIS ordering, its default here): factor entries
(INFOG(3)), flops (RINFOG(1)), seconds of a numerical factorisation (best of 3) and of a
solve. Then it asks whether the cheap factors can stand in for the whole ones: GMRES
(restart 100, unpreconditioned residual 1e-8, at most 300 iterations) on the whole
Jacobian, preconditioned by the LU of (a) the whole Jacobian, (b) the cells-only one, (c)
the cells-only one plus the bending's diagonal.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import forming  # noqa: E402  (first: it loads the wheel's MPI and PETSc)
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from dolfinx.fem import petsc as fpetsc  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from forming.solver.assembly import effect_residuals  # noqa: E402
from forming.solver.process import Process  # noqa: E402
from speed import quick_sets  # noqa: E402

BENDING = "second_gradient"


def lu(A, P=None, krylov=False):
    ksp = PETSc.KSP().create(A.comm)
    ksp.setOperators(A, P if P is not None else A)
    if krylov:
        ksp.setType("gmres")
        ksp.setGMRESRestart(100)
        ksp.setTolerances(rtol=1e-8, max_it=300)
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    else:
        ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    return ksp


def factor_figures(A):
    ksp = lu(A)
    ksp.setUp()
    best = float("inf")
    for _ in range(3):
        A.assemble()                 # a new state of the same matrix: numerical factorisation only
        ksp.setOperators(A)
        t = time.perf_counter()
        ksp.setUp()
        best = min(best, time.perf_counter() - t)
    b = A.createVecLeft()
    b.set(1.0)
    x = b.duplicate()
    t = time.perf_counter()
    ksp.solve(b, x)
    solve = time.perf_counter() - t
    F = ksp.getPC().getFactorMatrix()
    return {"rows": A.getSize()[0], "nonzeros_per_row": A.getInfo()["nz_used"] / A.getSize()[0],
            "factor_entries": F.getMumpsInfog(3), "flops": F.getMumpsRinfog(1),
            "factorisation_s": best, "solve_s": solve}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=str(ROOT / "demos" / "hemisphere-glass.toml"))
    ap.add_argument("--increments", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    scene = forming.Scene.load(a.scene, overrides=["output.images=false", *quick_sets(a.scene, a.increments), *a.set])
    proc = Process(scene, out=str(ROOT / "results" / "bending-fill"), quiet=True)
    proc.run()
    u, bcs = proc.problem.u, proc.solver.bcs
    effects = effect_residuals(proc.problem)
    if BENDING not in [name for name, _, _ in effects]:
        ap.error(f"{a.scene}: no bending (second_gradient) term to leave out")

    def jacobian(names, diag=1.0):
        R = sum(r for name, r, _ in effects if name in names)
        A = fpetsc.assemble_matrix(fem.form(ufl.derivative(R, u)), bcs=bcs, diag=diag)
        A.assemble()
        return A

    every = [name for name, _, _ in effects]
    A = jacobian(every)
    C = jacobian([n for n in every if n != BENDING])
    B = jacobian([BENDING], diag=0.0)
    print(f"{a.scene} after {a.increments} increments, {A.getSize()[0]} rows")
    print("| sparsity | nonzeros / row | factor entries | factor flops | factorisation s | solve s |")
    print("|---|---|---|---|---|---|")
    for name, M in (("whole (bending's facets)", A), ("cells only", C)):
        f = factor_figures(M)
        print(f"| {name} | {f['nonzeros_per_row']:.0f} | {f['factor_entries']:,} | {f['flops']:.3g} | "
              f"{f['factorisation_s']:.3f} | {f['solve_s']:.3f} |")
    CD = C.copy()
    CD.setDiagonal(B.getDiagonal(), addv=PETSc.InsertMode.ADD_VALUES)
    b = A.createVecLeft()
    b.setRandom()
    x = b.duplicate()
    print("\n| GMRES on the whole Jacobian, preconditioner | iterations | reason | s |")
    print("|---|---|---|---|")
    for name, P in (("LU of the whole", A), ("LU of cells only", C), ("LU of cells only + bending's diagonal", CD)):
        ksp = lu(A, P, krylov=True)
        t = time.perf_counter()
        ksp.solve(b, x)
        print(f"| {name} | {ksp.getIterationNumber()} | {ksp.getConvergedReason()} | {time.perf_counter() - t:.2f} |")


if __name__ == "__main__":
    main()
