"""One Newton iteration timed in parts: residual assembly, Jacobian assembly, MUMPS LU
(numeric factorisation) and solve; shared by the second-gradient cost benchmarks.

Import it after ``forming`` (or ``dolfinx_solver``): it imports petsc4py.
"""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc


def best_times(residual, jacobian, A, b, x, repeat, comm, prefix):
    """Best of ``repeat`` times (s) of ``residual()``, ``jacobian()`` (callables assembling
    into b and A at x) and a MUMPS LU solve of A dx = b, after one warm-up round that
    includes the symbolic factorisation (``lu_first``); with the nonzeros of A. MUMPS
    null-pivot detection is on (a membrane off contact is singular)."""
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    opts = PETSc.Options()
    opts[f"{prefix}mat_mumps_icntl_24"] = 1
    opts[f"{prefix}mat_mumps_icntl_14"] = 200
    ksp.setFromOptions()
    dx = x.duplicate()
    best = {"residual": np.inf, "jacobian": np.inf, "lu": np.inf}
    for r in range(repeat + 1):
        t0 = time.perf_counter()
        residual()
        t1 = time.perf_counter()
        jacobian()
        t2 = time.perf_counter()
        ksp.solve(b, dx)
        t3 = time.perf_counter()
        if r == 0:
            best["lu_first"] = t3 - t2
            continue
        for key, v in zip(("residual", "jacobian", "lu"), (t1 - t0, t2 - t1, t3 - t2)):
            best[key] = min(best[key], v)
    best["iteration"] = best["residual"] + best["jacobian"] + best["lu"]
    best["nnz"] = int(A.getInfo()["nz_used"])
    ksp.destroy()
    dx.destroy()
    return best
