"""The Newton residual and Jacobian: one form per effect, each timed; the Dirichlet
conditions lifted only when that is not zero.

Per effect (:class:`EffectForms`): the displacement's residual is assembled as the sum of
one form per term of the problem (the material, the second gradient or the shell's
bending, each tool's contact, each tool's friction apart from its contact, the
stabilisation), one after the other into the same vector, and its Jacobian likewise into
the same matrix, each timed (:class:`EffectTimes`): the same integrals as one whole form,
so the same work, and the run measures what each effect costs. The Dirichlet rows and
columns, the matrix's ghost exchange and the lifting are timed apart
(``dirichlet_and_ghosts``).

Lifting:

DOLFINx's ``assemble_residual`` (the SNES callback of ``dolfinx.fem.petsc``) lifts the
residual at every call: b <- b + J (g - x) on the columns of the Dirichlet dofs, then sets
b = x - g on their rows. The lifting assembles the element Jacobians of every cell that
holds a Dirichlet dof (on a clamped plate, half the residual's cost). In Newton the
correction's Dirichlet rows are x - g, so once an iterate satisfies the conditions
(every iterate after the first of an increment, when the full step was taken) g - x is
exactly zero on every Dirichlet dof and the lifting adds exactly nothing:
:func:`assemble_residual` checks that (|g - x|_inf over all ranks equals 0.0, not "is
small") and skips it, and otherwise lifts as DOLFINx does.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from contextlib import contextmanager

import ufl
from dolfinx import cpp as _cpp
from dolfinx import fem
from dolfinx.fem import petsc as fpetsc
from mpi4py import MPI
from petsc4py import PETSc

#: the effect name of the Dirichlet conditions, the lifting and the ghost exchange
BCS = "dirichlet_and_ghosts"


class EffectTimes:
    """Seconds of assembly per effect over a run, and the Newton iterations they served."""

    def __init__(self):
        self.seconds = {}
        self.iterations = 0

    @contextmanager
    def __call__(self, effect):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[effect] = self.seconds.get(effect, 0.0) + time.perf_counter() - t0

    def total(self):
        return sum(self.seconds.values())

    def per_iteration_ms(self, comm, friction_shares=None):
        """{effect: ms per Newton iteration} (the slowest rank's), largest first; a
        contact's time split into its own and ``friction.<tool>``'s by ``friction_shares``
        ({contact effect: the friction's share}, :meth:`EffectForms.friction_shares`)."""
        n = max(self.iterations, 1)
        out = {k: comm.allreduce(v, op=MPI.MAX) * 1e3 / n for k, v in self.seconds.items()}
        for name, share in (friction_shares or {}).items():
            if name in out:
                out["friction." + name.split(".", 1)[1]] = share * out[name]
                out[name] *= 1.0 - share
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def effect_residuals(problem):
    """[(effect, residual form, (normal, friction) or None)] of the displacement: each
    term's dPi_t/du plus its non-potential work (their sum is
    :meth:`forming.problem.Problem.residual`); for a contact with friction also its normal
    and its friction parts apart."""
    u, v = problem.u, ufl.TestFunction(problem.V)
    out = []
    for t in problem.terms:
        e, r = t.energy(), t.residual(v)
        F = ufl.derivative(e, u, v) if e is not None else None
        split = (F, r) if r is not None and F is not None and hasattr(t, "tool") else None
        if r is not None:
            F = r if F is None else F + r
        if F is not None:
            out.append((t.name, F, split))
    return out


class EffectForms:
    """The displacement's residual and Jacobian as one compiled form per effect.

    A contact's friction is assembled with its contact (one kernel: apart, the gap, the
    normal and the slip would be evaluated twice, measured +23-30 % of the assembly on the
    hemispheres); its share of the contact's time is measured once, at setup, by
    assembling the contact's normal and friction Jacobians apart (:meth:`friction_shares`).
    """

    def __init__(self, problem):
        u, V = problem.u, problem.V
        du = ufl.TrialFunction(V)
        parts = effect_residuals(problem)
        self.names = [n for n, _, _ in parts]
        self.F = [fem.form(F) for _, F, _ in parts]
        self.J = [fem.form(ufl.derivative(F, u, du)) for _, F, _ in parts]
        self.V = V
        #: {contact effect: (its normal Jacobian, its friction Jacobian)}
        self._split = {n: tuple(fem.form(ufl.derivative(f, u, du)) for f in sp)
                       for n, _, sp in parts if sp is not None}
        self.shares = {}
        #: effects whose Jacobian is assembled only when :meth:`assemble_matrix` is told to
        #: refresh (:meth:`hold`), into a matrix of A's structure added to A otherwise
        self.held = ()
        self._H = None
        #: (effect, update) of the terms that refresh data from the current state before
        #: each assembly (a tool mesh's closest points): timed as the term's own effect
        self.updates = [(t.name, t.update) for t in problem.terms if callable(getattr(t, "update", None))]

    def hold(self, effects):
        """Hold the Jacobians of ``effects`` (names) between refreshes."""
        self.held = tuple(n for n in self.names if n in effects)

    def update(self, times):
        for name, update in self.updates:
            with times(name):
                update()

    def friction_shares(self, A):
        """{contact effect: the friction's share of its assembly time}, from one assembly
        of each part apart into a copy of A's structure (best of two)."""
        if not self._split:
            return self.shares
        scratch = A.duplicate()
        for name, forms in self._split.items():
            t = []
            for a in forms:
                best = float("inf")
                for _ in range(2):
                    t0 = time.perf_counter()
                    _cpp.fem.petsc.assemble_matrix(scratch, a._cpp_object, fem.pack_constants(a),
                                                   fem.pack_coefficients(a), [])
                    best = min(best, time.perf_counter() - t0)
                t.append(best)
            self.shares[name] = t[1] / (t[0] + t[1])
        scratch.destroy()
        return self.shares

    def create_matrix(self):
        """The matrix of the sum of the Jacobians: the union of their sparsity."""
        pattern = fem.create_sparsity_pattern(self.J[0])
        for a in self.J[1:]:
            fem.build_sparsity_pattern(pattern, a)
        pattern.finalize()
        return _cpp.la.petsc.create_matrix(self.V.mesh.comm, pattern)

    def assemble_vector(self, b, times):
        """Add every effect's residual into b (no ghost accumulation)."""
        self.update(times)
        for name, F in zip(self.names, self.F):
            with times(name):
                fpetsc.assemble_vector(b, F)

    def assemble_matrix(self, A, bcs, times, refresh=True):
        """A = the sum of the effects' Jacobians, Dirichlet rows and columns zero with 1 on
        the diagonal, assembled (as ``dolfinx.fem.petsc.assemble_jacobian``). The held
        effects' (:meth:`hold`) are assembled only if ``refresh``, else their last."""
        self.update(times)
        _bcs = [bc._cpp_object for bc in bcs]
        if self.held and self._H is None:
            self._structure(A, _bcs, times)
            refresh = True
        A.zeroEntries()
        for name, a in zip(self.names, self.J):
            if name in self.held:
                continue
            with times(name):
                _cpp.fem.petsc.assemble_matrix(A, a._cpp_object, fem.pack_constants(a),
                                               fem.pack_coefficients(a), _bcs)
        with times(BCS):
            A.assemblyBegin(PETSc.Mat.AssemblyType.FLUSH)
            A.assemblyEnd(PETSc.Mat.AssemblyType.FLUSH)
            _cpp.fem.petsc.insert_diagonal(A, self.J[0].function_spaces[0], _bcs, 1.0)
            A.assemble()
        if self.held:
            self._add_held(A, _bcs, times, refresh)

    def _structure(self, A, _bcs, times):
        """Once: every effect into A (PETSc squeezes out of A's structure what its first
        assembly leaves unset), and the held effects' matrix as a copy of that structure.
        Every later Jacobian then sums the same way (the held part added last), a restart's
        first one as the uninterrupted run's."""
        with times(self.held[0]):
            A.zeroEntries()
            for a in self.J:
                _cpp.fem.petsc.assemble_matrix(A, a._cpp_object, fem.pack_constants(a),
                                               fem.pack_coefficients(a), _bcs)
            A.assemble()
            self._H = A.duplicate(copy=False)

    def _add_held(self, A, _bcs, times, refresh):
        """Assemble the held effects into their own matrix (of A's structure) if
        ``refresh``; add it to A."""
        with times(self.held[0]):
            if refresh:
                self._H.zeroEntries()
                for name, a in zip(self.names, self.J):
                    if name in self.held:
                        _cpp.fem.petsc.assemble_matrix(self._H, a._cpp_object, fem.pack_constants(a),
                                                       fem.pack_coefficients(a), _bcs)
                self._H.assemble()
            A.axpy(1.0, self._H, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)


class Lifting:
    """The Dirichlet part of the residual of one system: ``bcs`` on the unknowns whose
    residual form(s) are ``residual`` and Jacobian form(s) ``jacobian`` (one form, or one
    per block with ``blocks`` the layout of the blocked vectors)."""

    def __init__(self, residual, jacobian, bcs, template, blocks=None):
        self.blocked = blocks is not None
        self.jacobian = jacobian
        self.bcs = bcs
        self.blocks = blocks
        if self.blocked:
            self.bcs1 = fpetsc._bcs_by_block(fpetsc._extract_function_spaces(jacobian, 1), bcs)
            self.bcs0 = fpetsc._bcs_by_block(fpetsc._extract_function_spaces(residual), bcs)
        else:
            self.bcs1, self.bcs0 = [bcs], bcs
        self.w = template.duplicate()            # g - x on the Dirichlet rows
        if blocks is not None:
            self.w.setAttr("_blocks", blocks)
        #: residual calls, and those whose lifting was zero and skipped
        self.calls = self.skipped = 0

    def is_zero(self, x) -> bool:
        """True when g - x is exactly 0.0 on every Dirichlet dof of every rank."""
        w = self.w
        with w.localForm() as wl:
            wl.set(0.0)
        fpetsc.set_bc(w, self.bcs0, x0=x, alpha=1.0)
        return w.norm(PETSc.NormType.NORM_INFINITY) == 0.0

    def apply(self, x, b):
        """Lift b (unless that adds zero), accumulate its ghosts, set the Dirichlet rows."""
        self.calls += 1
        if not self.bcs or self.is_zero(x):
            self.skipped += 1
        elif self.blocked:
            fpetsc.apply_lifting(b, self.jacobian, bcs=self.bcs1, x0=x, alpha=-1.0)
        else:
            for a in (self.jacobian if isinstance(self.jacobian, Sequence) else [self.jacobian]):
                fpetsc.apply_lifting(b, [a], bcs=self.bcs1, x0=[x], alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, self.bcs0, x0=x, alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


def assemble_residual(x, b, u, residual, lifting: Lifting, times):
    """DOLFINx's ``assemble_residual`` (u <- x, b = F(u) with the Dirichlet rows x - g),
    with the lifting skipped when it is zero (:class:`Lifting`). ``residual``: the
    :class:`EffectForms`, or (blocked) the list of the blocks' whole residual forms."""
    with times(BCS):                   # x -> u (its ghosts), b zeroed
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        fpetsc.assign(x, u)
        if lifting.blocks is not None:
            b.setAttr("_blocks", lifting.blocks)
            x.setAttr("_blocks", lifting.blocks)
        with b.localForm() as bl:
            bl.set(0.0)
    if isinstance(residual, EffectForms):
        residual.assemble_vector(b, times)
    else:
        with times("blocked_system"):
            fpetsc.assemble_vector(b, residual)
    with times(BCS):
        lifting.apply(x, b)
