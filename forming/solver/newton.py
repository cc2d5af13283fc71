"""Newton's method on the problem's unknowns: SNES with timed assembly and a finite check.

:class:`NonlinearSolver` owns the compiled residual and Jacobian, the matrix, SNES and its
options, and the convergence test; *what* SNES iterates on is a *system*: by default the
problem's own unknowns (:class:`FieldSystem`: the displacement, or the displacement and
the fields that terms add, as one block system), or the displacement and the positions of
force-controlled tools (:class:`forming.solver.force_control.BorderedSystem`), installed
with :meth:`NonlinearSolver.use`. A system provides

- ``x``, ``b`` (PETSc vectors of its unknowns and residual) and ``J`` (its Jacobian);
- ``residual(snes, x, b)``, ``jacobian(snes, x, J, P)``, ``objective(snes, x)``;
- ``load(x)`` (unknowns -> x), ``store(x)`` (x -> unknowns), ``arrays()`` (what must be
  finite for a converged step);
- ``configure(ksp)``: its linear solver, once SNES is set from the options.
"""

from __future__ import annotations

import math
import time
import weakref

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fpetsc
from mpi4py import MPI
from petsc4py import PETSc

from forming.solver.assembly import BCS, EffectForms, EffectTimes, Lifting, assemble_residual

def weakly(method):
    """``method`` (a bound method) as a callback PETSc keeps, through a weak reference to
    its object. What petsc4py hands PETSc (a SNES's function, Jacobian, objective and
    monitor, a shell matrix's or preconditioner's context) is held in the PETSc object,
    where Python's garbage collector does not see it: a strong reference back to the
    owner (solver -> SNES -> callback -> solver) is a cycle that is never collected. Every
    run would then keep its mesh, spaces and forms alive, and with them the MPI
    communicators DOLFINx duplicates for each (MPICH has 2048 context ids per process:
    the serial test suite, about 700 runs in one process, ran out of them and died in
    an MPI call, with exit code 15 or a segmentation fault)."""
    ref = weakref.WeakMethod(method)

    def call(*args, **kwargs):
        return ref()(*args, **kwargs)

    return call


#: the effects whose Jacobian ``solver.bending_jacobian = "increment"`` assembles once per
#: increment: the bending's interior-facet Jacobian (0.48 s of a 0.69 s Jacobian on the
#: glass hemisphere at 4 mm; it depends on u through the yarns' frame and normal only,
#: which change little within an increment: with the frame frozen the Jacobian differs
#: by 7e-4 in norm after a 20 mm deflection). The residual stays exact, so the converged
#: state is the same to the solver's tolerances; Newton's contraction in the bending part
#: becomes linear with that small factor
HELD_EFFECTS = ("second_gradient",)

#: seconds a run waits for another process compiling the same form (DOLFINx's JIT default,
#: 10 s, is less than the second-gradient kernels take to compile: two runs started
#: together on a cold cache failed with "JIT compilation timed out"). A user's
#: dolfinx_jit_options.json still takes precedence.
JIT_WAIT_SECONDS = 900


def _wait_for_concurrent_compiles(seconds=JIT_WAIT_SECONDS):
    import dolfinx.jit

    value, doc = dolfinx.jit.DOLFINX_DEFAULT_JIT_OPTIONS["timeout"]
    if value < seconds:
        dolfinx.jit.DOLFINX_DEFAULT_JIT_OPTIONS["timeout"] = (seconds, doc)


_wait_for_concurrent_compiles()


class FieldSystem:
    """The problem's own unknowns: the displacement alone, or (blocked) the displacement
    and the fields some terms add (the micromorphic theta), one block each, solved
    together as one monolithic system."""

    def __init__(self, solver):
        self.solver = solver
        self.fields = solver.fields
        self.blocked = solver.blocked
        V = solver.problem.V
        kind = "mpi" if self.blocked else None
        spaces = [f.function_space for f in self.fields] if self.blocked else V
        self.J = solver.A
        self.b = fpetsc.create_vector(spaces, kind=kind)
        self.x = fpetsc.create_vector(spaces, kind=kind)
        #: what x stands for: the list of fields, or the displacement alone
        self._unknown = u_ctx = self.fields if self.blocked else solver.problem.u
        blocks = self.b.getAttr("_blocks") if self.blocked else None   # the layout of the blocks in b
        self.lifting = Lifting(solver.F, solver.J, solver.bcs, self.b, blocks)
        self._jac_ctx = {"u": u_ctx, "jacobian": solver.J, "preconditioner": None, "bcs": solver.bcs}
        self.effects = solver.effects

    def residual(self, snes, x, b):
        assemble_residual(x, b, self._unknown, self.solver.F, self.lifting, self.effects)

    def jacobian(self, snes, x, A, P):
        if self.blocked:
            with self.effects("blocked_system"):
                fpetsc.assemble_jacobian(snes, x, A, P, **self._jac_ctx)
            return
        with self.effects(BCS):          # x -> u (its ghosts)
            x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            fpetsc.assign(x, self._unknown)
        self.solver.F.assemble_matrix(A, self.solver.bcs, self.effects, refresh=self.solver.refresh_held(snes))

    def objective(self, snes, x):
        self.store(x)
        return self.solver.energy_value(self.solver.energy)

    def load(self, x):
        fpetsc.assign(self._unknown, x)

    def store(self, x):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        fpetsc.assign(x, self._unknown)

    def arrays(self):
        return [f.x.array for f in self.fields]

    def configure(self, ksp):
        pass                          # the scene's [solver] options, as set from the options

    def destroy(self):
        for o in (self.b, self.x):
            o.destroy()


class FullStep:
    """Take a Newton step whole, without the line search, when its largest nodal entry
    |dx|_inf is below ``length`` (mm): after the linear solve (a KSP post-solve hook, the
    line search not yet started) the SNES line search is set to ``basic`` for this step, or
    back to the scene's own. SNES still evaluates the residual at the new iterate and judges
    convergence on it. Why: the yarns' tension/compression kink (the fabric's
    compression_ratio) makes the backtracking search cut small steps that cross it into
    tiny ones (the glass hemisphere: 45% of its iterations cut)."""

    def __init__(self, snes, length, line_search):
        self.ls = snes.getLineSearch()
        self.length, self.line_search = length, line_search
        #: Newton steps taken whole, and judged by the line search; the largest |dx|_inf
        #: taken whole and the smallest searched
        self.whole = self.searched = 0
        self.largest_whole, self.smallest_searched = 0.0, math.inf

    @classmethod
    def attach(cls, snes, length, line_search):
        if not length > 0.0 or line_search == "basic":
            return None
        self = cls(snes, length, line_search)
        snes.getKSP().setPostSolve(self)
        return self

    def __call__(self, ksp, rhs, dx):
        size = dx.norm(PETSc.NormType.NORM_INFINITY)
        small = size < self.length
        want = "basic" if small else self.line_search
        if small:
            self.whole += 1
            self.largest_whole = max(self.largest_whole, size)
        else:
            self.searched += 1
            self.smallest_searched = min(self.smallest_searched, size)
        if self.ls.getType() != want:
            self.ls.setType(want)


class NonlinearSolver:
    """SNES on the problem's residual and Jacobian, with assembly timed separately from
    the linear solves, and (optionally) the total energy as the line-search objective."""

    def __init__(self, problem, cfg: dict, timer, prefix="forming_"):
        self.problem = problem
        self.timer = timer
        u = problem.u
        comm = u.function_space.mesh.comm
        unknowns = problem.unknowns
        #: one block per unknown (the displacement, then the fields some terms add, e.g. the
        #: micromorphic theta) solved together as one monolithic system; else the
        #: displacement alone
        self.blocked = len(unknowns) > 1
        self.fields = [f for f, _ in unknowns]
        self._compile(problem, cfg, timer)
        self.bcs = [bc for _, bcs in unknowns for bc in bcs] if self.blocked else problem.bcs
        self.A = fpetsc.create_matrix(self.J, kind="mpi") if self.blocked else self.F.create_matrix()
        # DOLFINx 0.11's la.petsc.create_matrix (EffectForms.create_matrix) returns the Mat
        # with one Python reference too many, so its wrapper never dies: the matrix (and
        # its communicators) is destroyed when this solver is
        weakref.finalize(self, self.A.destroy)
        if not self.blocked:
            with timer("setup"):
                self.F.friction_shares(self.A)
        self._reaction_vector = fpetsc.create_vector(problem.V)
        self.snes = PETSc.SNES().create(comm)
        self.snes.setOptionsPrefix(prefix)
        self.assembly_seconds = 0.0
        #: assembly seconds per effect (forming.solver.assembly), and the iterations they served
        self.effects = EffectTimes()
        #: linear-solve seconds spent inside the timed assembly callbacks (a system that
        #: factorises its matrix with its Jacobian, the BorderedSystem), moved to linear_solve
        self.callback_solve_seconds = 0.0
        self.rtol, self.atol = float(cfg["rtol"]), float(cfg["atol"])
        #: the force scale of the run: the largest initial residual norm of any increment so
        #: far. A step converges when |r| <= max(atol, rtol |r0|, rtol * force_scale): a
        #: cut-back increment starts from a small |r0|, and rtol |r0| alone would then ask
        #: for a residual below round-off (observed: the glass hemisphere cut its increments
        #: to 1e-8 at 73 mm with |r| stuck at 3e-7 for forces of 40 N)
        self.force_scale = 0.0
        #: the reaction of the last converged state (N, modelled part): the sum of the
        #: magnitudes of the tools' forces and the boundaries' reactions
        #: (:meth:`set_reaction`). A step also converges when |r| <= reaction_tolerance *
        #: reaction once Newton stagnates (STAGNATION, :meth:`_monitor`): on a flange that
        #: floats over the die at the end of the glass hemisphere's stroke, a few nodes at
        #: g = 0 flip in and out of contact from one iteration to the next and hold |r| at 2-3e-5 N (forces of 35 N) while the line
        #: search cuts the steps to 1/250, where rtol * force_scale asks for 6e-6 N
        self.reaction = 0.0
        self.reaction_tolerance = reaction_tolerance(self.rtol)
        self._atol_strict, self._atol_relaxed, self._last_norm = self.atol, math.inf, math.inf
        self.first_norm = 0.0
        self.tolerance = self.atol
        self.residual_norm = 0.0
        self.reason = 0
        #: ``solver.bending_jacobian = "increment"``: the bending's Jacobian assembled at the
        #: first Newton iteration of each solve only (:meth:`refresh_held`)
        if cfg.get("bending_jacobian", "iteration") == "increment" and not self.blocked:
            self.F.hold(HELD_EFFECTS)
        self.system = FieldSystem(self)
        self._connect(self.system)
        opts = PETSc.Options()
        for k, v in self.options(cfg).items():
            opts[f"{prefix}{k}"] = v
        self.snes.setFromOptions()
        self.snes.setMonitor(weakly(self._monitor))
        self.full_step = FullStep.attach(self.snes, float(cfg.get("full_step") or 0.0), cfg["line_search"])
        if cfg["linear"] == "gamg":
            self.near_null_space, self._null_arrays = rigid_body_modes(problem.V)
            self.A.setNearNullSpace(self.near_null_space)

    def _compile(self, problem, cfg, timer):
        if self.blocked:
            F = problem.residuals()
            J = [[ufl.derivative(Fi, f, ufl.TrialFunction(f.function_space)) for f in self.fields] for Fi in F]
        # "auto" is the residual norm: the energy as line-search objective (DESIGN section 5)
        # stalled near convergence here (round-off of the energy change), cutting the AL
        # flat punch into ~90 steps; "energy" remains available for potential problems
        use_energy = cfg["objective"] == "energy" and problem.is_potential
        with timer("compile"):
            if self.blocked:
                self.F, self.J = fem.form(F), fem.form(J)
            else:
                #: one residual and one Jacobian form per effect (forming.solver.assembly)
                self.F = EffectForms(problem)
                self.J = self.F.J
            self.energy = fem.form(problem.total_energy()) if use_energy else None
            self.strain_energy = fem.form(problem.strain_energy())
            #: the displacement's residual alone (reactions)
            self.F_u = [self.F[0]] if self.blocked else self.F.F

    @staticmethod
    def refresh_held(snes) -> bool:
        """Whether this Jacobian assembles the held effects' (``solver.bending_jacobian``)
        anew: at the first Newton iteration of every solve (an increment, or its retry
        after a cutback), so that no held state outlives its increment (a restart repeats
        the uninterrupted run's arithmetic)."""
        return snes.getIterationNumber() == 0

    def _connect(self, system):
        self.snes.setFunction(weakly(self._residual), system.b)
        self.snes.setJacobian(weakly(self._jacobian), system.J, system.J if system.J is not self.A else None)
        if self.energy is not None:
            self.snes.setObjective(weakly(self._objective))

    def use(self, system):
        """Iterate on ``system`` from now on (e.g. a BorderedSystem: the displacement and the
        force-controlled tools' positions); call once SNES is set from the options."""
        self.system = system
        self._connect(system)
        system.configure(self.snes.getKSP())
        return system

    @property
    def x(self):
        """The unknowns' vector of the current system."""
        return self.system.x

    @property
    def b(self):
        """The residual's vector of the current system."""
        return self.system.b

    @staticmethod
    def options(cfg):
        o = {"snes_type": "newtonls",
             "snes_linesearch_type": cfg["line_search"],   # bt: backtracking, needed with contact
             "snes_rtol": cfg["rtol"], "snes_atol": cfg["atol"], "snes_stol": cfg["stol"],
             "snes_max_it": cfg["max_iterations"],
             "snes_divergence_tolerance": -1,              # judge divergence by the reason, not by growth
             "snes_max_funcs": 100 * cfg["max_iterations"]}
        if cfg["linear"] in ("mumps", "superlu_dist"):
            o.update({"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": cfg["linear"]})
            if cfg["linear"] == "mumps":
                o["mat_mumps_icntl_14"] = 200              # workspace margin for pivoting
        else:
            # GMRES (friction makes the Jacobian non-symmetric) with smoothed aggregation AMG
            o.update({"ksp_type": "gmres", "ksp_rtol": min(1e-3, cfg["rtol"] * 1e3), "ksp_max_it": 500,
                      "pc_type": "gamg", "pc_gamg_type": "agg", "mg_levels_ksp_type": "chebyshev",
                      "mg_levels_pc_type": "jacobi"})
        return o

    # --- SNES callbacks: the system's, with the assembly timed --------------------------
    def _monitor(self, snes, it, fnorm):
        fnorm = float(fnorm)
        if it == 0:
            self.first_norm = fnorm
        elif (fnorm <= self.reaction_tolerance * self.reaction < self._atol_relaxed
              and fnorm > STAGNATION * self._last_norm):
            # a residual floor (contact chatter) below the reaction's tolerance: accept it
            # (SNES tests convergence after the monitor, with this atol)
            self._atol_relaxed = self.reaction_tolerance * self.reaction
            snes.setTolerances(atol=max(self._atol_strict, self._atol_relaxed))
        self._last_norm = fnorm

    def _residual(self, snes, x, b):
        t0 = time.perf_counter()
        self.system.residual(snes, x, b)
        self.assembly_seconds += time.perf_counter() - t0

    def _jacobian(self, snes, x, A, P):
        t0 = time.perf_counter()
        self.system.jacobian(snes, x, A, P)
        self.assembly_seconds += time.perf_counter() - t0

    def _objective(self, snes, x):
        t0 = time.perf_counter()
        with self.effects("objective"):
            val = self.system.objective(snes, x)
        self.assembly_seconds += time.perf_counter() - t0
        return val

    # --- one solve ----------------------------------------------------------------------
    def solve(self):
        """Newton from the current unknowns; returns (converged, iterations, residual norm, reason)."""
        s = self.system
        return self.run_snes(s.x, s.load, s.store, s.arrays)

    def run_snes(self, x, load, store, arrays):
        """Load x, run SNES, store x back; time the assembly apart from the linear solves;
        converged only when SNES says so and the residual and ``arrays()`` are finite."""
        self.assembly_seconds = 0.0
        self.callback_solve_seconds = 0.0
        t0 = time.perf_counter()
        load(x)
        self._atol_strict = max(self.atol, self.rtol * self.force_scale)
        self._atol_relaxed = math.inf            # until the residual stagnates (_monitor)
        self._last_norm = math.inf
        self.snes.setTolerances(atol=self._atol_strict)
        self.snes.solve(None, x)
        store(x)
        wall = time.perf_counter() - t0
        assembly = max(self.assembly_seconds - self.callback_solve_seconds, 0.0)
        self.timer.add("assembly", assembly)
        self.timer.add("linear_solve", max(wall - assembly, 0.0))
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        self.effects.iterations += its
        rnorm = self.snes.getFunctionNorm()
        finite = math.isfinite(rnorm) and bool(self.problem.V.mesh.comm.allreduce(
            all(bool(np.all(np.isfinite(a))) for a in arrays()), op=MPI.LAND))
        self.tolerance = max(self.atol, self.rtol * max(self.force_scale, self.first_norm),
                             self._atol_relaxed if math.isfinite(self._atol_relaxed) else 0.0)
        # SNES's reasons: 2 |r| <= atol, 3 |r| <= rtol |r0| (both within self.tolerance),
        # 4 the Newton update below stol relative to u (the iterate no longer changes in
        # floating point: a residual floor of round-off above a very small rtol |r0|)
        converged = reason > 0 and finite
        self.residual_norm = rnorm
        self.reason = reason
        if converged and math.isfinite(self.first_norm):
            self.force_scale = max(self.force_scale, self.first_norm)
        return converged, its, rnorm, reason

    def set_reaction(self, forces):
        """The reaction scale of the next steps from the converged state's forces (N, the
        modelled part): the sum of their magnitudes."""
        self.reaction = float(sum(abs(f) for f in forces if math.isfinite(f)))

    # --- quantities of the current state ------------------------------------------------
    def reactions(self):
        """The residual without Dirichlet rows: the force each dof's support applies (a
        vector of this solver's, overwritten by the next call)."""
        r = self._reaction_vector
        with r.localForm() as rl:
            rl.set(0.0)
        for F in self.F_u:
            fpetsc.assemble_vector(r, F)
        r.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return r

    def energy_value(self, form=None):
        form = form or self.strain_energy
        return self.problem.V.mesh.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def destroy(self):
        for o in (self.snes, self.A, self._reaction_vector):
            o.destroy()

        self.system.destroy()


#: a Newton iteration that reduces the residual by less than this factor (|r_k| > STAGNATION
#: |r_k-1|) has stagnated: quadratic (or the held bending's fast linear) convergence near
#: the solution divides it by far more. Only then does the reaction's tolerance apply, so a
#: step that converges normally still converges to rtol and atol
STAGNATION = 0.1


def reaction_tolerance(rtol):
    """The residual a converged step may keep, relative to the reaction (the forces the
    tools and boundaries apply): 1e3 rtol, at most 1e-5. An out-of-balance force of 1e-5 of
    the forces that hold the blank moves a force or a shear angle by about as much,
    relative, and it is the size of the nodal forces of contact chatter (nodes flipping
    in and out of contact at g = 0) on the glass hemisphere's flange; rtol itself is
    relative to the first residual, which a small increment makes small."""
    return min(1e-5, 1e3 * rtol)


def rigid_body_modes(V):
    """Near null-space of elasticity (translations and rotations) for GAMG: the PETSc
    null space and the dolfinx vectors whose arrays it wraps."""
    from dolfinx import la
    from dolfinx.la.petsc import create_vector_wrap

    mesh = V.mesh
    bs = V.dofmap.index_map_bs
    nloc = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:nloc]
    modes = []
    for i in range(bs):
        m = np.zeros((nloc, bs))
        m[:, i] = 1.0
        modes.append(m)
    if bs == 2:
        m = np.zeros((nloc, 2)); m[:, 0], m[:, 1] = -x[:, 1], x[:, 0]; modes.append(m)
    elif bs == 3:
        for (a, b) in ((0, 1), (1, 2), (2, 0)):
            m = np.zeros((nloc, 3)); m[:, a], m[:, b] = -x[:, b], x[:, a]; modes.append(m)
    vecs = [la.vector(V.dofmap.index_map, bs) for _ in modes]
    for v, m in zip(vecs, modes):
        v.array[: nloc * bs] = m.reshape(-1)
    la.orthonormalize(vecs)
    out = [create_vector_wrap(v) for v in vecs]
    # the PETSc vectors wrap the arrays of ``vecs``: the caller keeps both alive
    return PETSc.NullSpace().create(vectors=out, comm=mesh.comm), vecs
