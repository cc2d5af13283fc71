"""Newton's rate on the glass hemisphere (issue 14, benchmarks/reports/newton-rate.md): the
Jacobian SNES iterates with is the derivative of its residual.

The Jacobian of the whole Newton system of the small glass hemisphere (the fabric, its
bending, the punch, the die, the force-controlled holder whose position is the bordered
system's extra unknown, Coulomb friction 0.2, the contact damping) against central
differences of its residual, at the first iterate of an increment (the predictor's state:
the punch pushed on, every slip non-zero). The glass hemisphere's slow increments converge
quadratically at their end (the report): their iterations come from the start of the
increment, not from an inconsistent tangent, and this test keeps it so.
"""

import numpy as np
import pytest

from conftest import ROOT

import forming
from forming.solver import Process

BASE = ROOT / "tests" / "hard_cases" / "hemisphere-small.toml"


@pytest.fixture(scope="module")
def first_iterate(tmp_path_factory):
    """The small hemisphere after 2 of 10 increments of a 12 mm stroke (the holder closed,
    the punch in contact), moved to the third increment and predicted: the state at which
    Newton's first Jacobian is assembled."""
    out = tmp_path_factory.mktemp("fd")
    scene = forming.Scene.load(BASE, overrides={
        "tools.punch.motion": [0.0, 0.0, -12.0], "process.contact_damping": 1.0,
        # compressed yarns as stiff as stretched ones: no kink at zero yarn strain, where the
        # unstrained flange sits (|strain| < 1e-7 there: central differences of 1e-6 mm
        # straddle the kink and average its two slopes, 6.8e-2 off the Jacobian, which is
        # one of them; at 1e-9 mm they agree to 3.7e-7, the round-off). The other
        # breakpoints (0.3 % and 0.6 %) are far from this state
        "material.compression_ratio": 1.0,
        # every iteration's Jacobian assembled whole (the held bending's is the first
        # iteration's by design: tests/test_held_jacobian.py)
        "solver.bending_jacobian": "iteration",
        "output.images": False, "output.checkpoint_every": 0, "output.directory": str(out)})
    proc = Process(scene, out=out)
    res = proc.run(stop_after=2)
    assert res.summary["steps"] == 2
    tau = float(res.history["time_fraction"][-1])
    dtau = 1.0 / scene["process"]["steps"]
    proc.problem.set_time(tau + dtau, dtau)
    proc.predictor(dtau, dtau)
    return proc


def _residual(system, snes, X):
    F = X.duplicate()
    system.residual(snes, X, F)
    return F


def test_the_bordered_jacobian_is_the_derivative_of_the_residual(first_iterate):
    proc = first_iterate
    solver, system = proc.solver, proc.solver.system
    snes = solver.snes
    assert hasattr(system, "controls")               # the holder's position is an unknown
    X = system.x.duplicate()
    system.load(X)
    # a direction of unit largest entry on every free dof, zero on the Dirichlet dofs (whose
    # rows are x - g and the identity; moved, they would also lift the residual)
    rng = np.random.default_rng(7)
    d = X.duplicate()
    a = rng.uniform(-1.0, 1.0, X.getLocalSize())
    a[np.concatenate([bc.dof_indices()[0] for bc in proc.problem.bcs])] = 0.0
    d.setArray(a)
    system.jacobian(snes, X, system.J, system.J)
    Jd = X.duplicate()
    system.J.mult(d, Jd)
    # central differences with h = 1e-6 mm: the truncation error is h^2 |R'''| (relative
    # ~1e-12 for the smooth parts); round-off is eps |R| / h ~ 1e-10 relative. What is left
    # are the kinks of the residual (the penalty's K max(-g, 0), the fabric curves'
    # breakpoints, the contact damping's clamps) crossed within +-1e-6 mm by a quadrature
    # point: measured 3.9e-9 relative over the whole system. 1e-5 is far below any term
    # left out or of the wrong sign (the breaks in the commit message)
    h = 1e-6
    Xp, Xm = X.copy(), X.copy()
    Xp.axpy(h, d)
    Xm.axpy(-h, d)
    fd = _residual(system, snes, Xp)
    fd.axpy(-1.0, _residual(system, snes, Xm))
    fd.scale(1.0 / (2.0 * h))
    system.store(X)                                   # back to the state
    err = fd.copy()
    err.axpy(-1.0, Jd)
    rel = err.norm() / Jd.norm()
    assert rel <= 1e-5, rel
    # and the holder's row alone (the border: the force equation's derivative along d)
    n = system.n
    if proc.comm.rank == 0:
        fs, js = fd.getArray(readonly=True)[n:], Jd.getArray(readonly=True)[n:]
        assert np.all(np.abs(fs - js) <= 1e-5 * np.abs(js)), (fs, js)
