"""One Jacobian and one residual assembly per term of a scene, and of the solver's whole
form, at the scene's first increment (the state after ``set_time(dtau, dtau)``, u = 0).

    python benchmarks/term_profile.py SCENE.toml [--only contact] [--repeat 3] [KEY=VALUE ...]

Each form is compiled first, then assembled ``--repeat`` times into its matrix / vector
(created once: a Newton iteration's cost, without the sparsity pattern's);
the best wall time and the best CPU time of this process are printed (the CPU time is the
steadier of the two on a shared machine). ``--only NAME`` keeps the terms whose name
contains NAME. It reaches into the solver's internals (``Process``, ``problem.terms``,
``solver.F``, an :class:`forming.solver.assembly.EffectForms`): adapt it as they change.
"""

from __future__ import annotations

import argparse
import time

import forming  # noqa: I001  (first: it loads the MPI libraries dolfinx needs)
import dolfinx.fem.petsc as fp
import ufl
from dolfinx import fem
from forming.solver import Process


def best_of(fn, n):
    wall, cpu = float("inf"), float("inf")
    for _ in range(n):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def assembler_J(form):
    """Assembly into the form's matrix, created once, as a Newton iteration does."""
    A = fp.create_matrix(form)

    def run():
        A.zeroEntries()
        fp.assemble_matrix(A, form)
        A.assemble()
    return run


def assembler_R(form):
    b = fp.create_vector(form.function_spaces[0])

    def run():
        with b.localForm() as bl:
            bl.set(0.0)
        fp.assemble_vector(b, form)
    return run


def effects_J(solver):
    """The solver's Jacobian as a Newton iteration assembles it (every effect, the held ones anew)."""
    from forming.solver.assembly import EffectTimes

    A, times = solver.A, EffectTimes()

    def run():
        solver.F.assemble_matrix(A, solver.bcs, times, refresh=True)
    return run


def effects_R(solver):
    from forming.solver.assembly import EffectTimes

    b, times = fp.create_vector(solver.problem.V), EffectTimes()

    def run():
        with b.localForm() as bl:
            bl.set(0.0)
        solver.F.assemble_vector(b, times)
    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("sets", nargs="*", help="KEY=VALUE overrides, as forming run --set")
    ap.add_argument("--only", default=None, help="profile only the terms whose name contains this")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--floor", action="store_true",
                    help="also a mass matrix at the contact quadrature: any Jacobian's cost over every cell")
    ap.add_argument("--no-whole", action="store_true", help="skip the solver's whole form")
    a = ap.parse_args(argv)

    scene = forming.Scene.load(a.scene, overrides=a.sets)
    t0 = time.perf_counter()
    proc = Process(scene, out="results/term-profile", quiet=True)
    p = proc.problem
    ndofs = p.V.dofmap.index_map.size_global * p.V.dofmap.index_map_bs
    print(f"setup {time.perf_counter() - t0:.1f} s, dofs {ndofs}")
    dtau = 1.0 / scene["process"]["steps"]
    p.set_time(dtau, dtau)
    v, du = ufl.TestFunction(p.V), ufl.TrialFunction(p.V)
    rows = []
    for t in p.terms:
        if a.only and a.only not in t.name:
            continue
        E, R = t.energy(), t.residual(v)
        F = None if E is None else ufl.derivative(E, p.u, v)
        if R is not None:
            F = R if F is None else F + R
        if F is None:
            continue
        c0 = time.perf_counter()
        Jf, Ff = fem.form(ufl.derivative(F, p.u, du)), fem.form(F)
        compile_s = time.perf_counter() - c0
        (jw, jc), (rw, rc) = best_of(assembler_J(Jf), a.repeat), best_of(assembler_R(Ff), a.repeat)
        rows.append((t.name, type(t).__name__, jw, jc, rw, rc, compile_s))
    if a.floor:
        # what any Jacobian over every cell costs: a mass matrix at the contact quadrature
        from forming.contact import contact_quadrature_degree

        q = contact_quadrature_degree(scene["blank"]["degree"])
        M = fem.form(ufl.inner(du, v) * ufl.dx(domain=p.V.mesh, metadata={"quadrature_degree": q}))
        Mr = fem.form(ufl.inner(p.u, v) * ufl.dx(domain=p.V.mesh, metadata={"quadrature_degree": q}))
        (jw, jc), (rw, rc) = best_of(assembler_J(M), a.repeat), best_of(assembler_R(Mr), a.repeat)
        rows.append(("mass (floor)", "every cell", jw, jc, rw, rc, 0.0))
    print(f"{'term':18s} {'class':22s} {'J wall':>9s} {'J cpu':>9s} {'R wall':>9s} {'R cpu':>9s} {'compile':>8s}")
    for name, cls, jw, jc, rw, rc, cs in rows:
        times = " ".join(f"{x * 1e3:7.1f}ms" for x in (jw, jc, rw, rc))
        print(f"{name:18s} {cls:22s} {times} {cs:7.1f}s")
    if not a.no_whole:
        s = proc.solver
        if s.blocked:         # one monolithic block form
            whole_J, whole_R = assembler_J(s.J), assembler_R(s.F[0])
        else:                 # one form per effect (forming.solver.assembly.EffectForms), every effect anew
            whole_J, whole_R = effects_J(s), effects_R(s)
        (jw, jc), (rw, rc) = best_of(whole_J, a.repeat), best_of(whole_R, a.repeat)
        print(f"{'whole form':18s} {'':22s} {jw * 1e3:7.1f}ms {jc * 1e3:7.1f}ms {rw * 1e3:7.1f}ms {rc * 1e3:7.1f}ms")


if __name__ == "__main__":
    main()
