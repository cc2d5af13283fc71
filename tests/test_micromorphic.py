"""The micromorphic discretisation of W_II (forming.micromorphic, plane blanks).

Checked against what is independent of it: a homogeneous shear, where the exact W_II is
zero and theta = i12 holds exactly; the C0 interior penalty, another discretisation of the
same energy, towards which it converges with the mesh; the compiled forms (no interior
facets, no ghosting); restart and 2 ranks against the uninterrupted serial run.
"""

import numpy as np
import pytest
import ufl
from dolfinx import fem

from conftest import ROOT, assert_partitions_agree, assert_restart_identical, read_history, run_mpi

import forming
from forming.invariants import Invariants, shear_angle_deg
from forming.results import load_checkpoint
from forming.solver import Process

MICROMORPHIC = {"second_gradient.alpha": 1.6, "second_gradient.method": "micromorphic"}
#: the yarn stiffness the bias-extension comparisons were measured at (K_el/K_sh = 1e4; the
#: demo's is 1e6): their measured differences and bounds are for it
AT_1E4 = {"material.K_el": 1.0e3}


@pytest.mark.parametrize("cell,degree", [("quadrilateral", 2), ("triangle", 2), ("quadrilateral", 1)])
def test_homogeneous_shear_is_left_as_it_is(tmp_path, cell, degree):
    """The picture frame imposes a homogeneous shear: i12 is uniform, so theta = i12 makes
    both micromorphic terms vanish and the frame force is the first-gradient one. 1e-8:
    both runs stop at the Newton tolerance (rtol 1e-10 of forces of ~1 N). Degree 1 is
    allowed with this method (no second derivatives of u), not with the interior penalty."""
    base = {"output.images": False, "process.steps": 5, "blank.cell": cell, "blank.degree": degree}
    ref = forming.run(forming.Scene.load(ROOT / "demos" / "picture-frame.toml", overrides=base),
                      out=tmp_path / "ref")
    r = forming.run(forming.Scene.load(ROOT / "demos" / "picture-frame.toml", overrides={**base, **MICROMORPHIC}),
                    out=tmp_path / "mm")
    assert ref.converged and r.converged
    f_ref = np.array(ref.history["perimeter_reaction_N"])
    f = np.array(r.history["perimeter_reaction_N"])
    assert np.abs(f - f_ref).max() <= 1e-8 * np.abs(f_ref).max()
    term = next(t for t in r.problem.terms if t.name == "second_gradient")
    i12 = Invariants.of(r.problem.kin, r.problem.u).i12
    mismatch = fem.assemble_scalar(fem.form((term.theta - i12) ** 2 * ufl.dx))
    scale = fem.assemble_scalar(fem.form(i12 ** 2 * ufl.dx))
    assert mismatch <= 1e-16 * scale            # theta = i12 to 1e-8 (relative, L2)


def _bias(tmp_path, h, method):
    over = {**AT_1E4, "blank.mesh_size": h, "second_gradient.alpha": 1.6, "output.images": False,
            "process.steps": 8, "output.probes": []}
    if method:
        over["second_gradient.method"] = method
    r = forming.run(forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides=over),
                    out=tmp_path / f"{method}-{h}")
    assert r.converged
    return r


def test_bias_extension_converges_to_the_interior_penalty(tmp_path):
    """Both discretise W_II; the micromorphic one with a length sqrt(alpha/k) = h/sqrt(eta)
    of its own, so the two shear fields approach each other as the mesh is refined.
    Measured: 0.71 % (h = 5 mm) and 0.40 % (2.5 mm) in L2, reactions 0.42 % and 0.25 %
    apart. Asserted: the difference falls by at least 1.5x when h halves (a rate above
    0.58; measured 0.85), and is below 0.6 % on 2.5 mm. A fixed k (no convergence) or a
    wrong i12 would fail both."""
    diffs = []
    for h in (5.0, 2.5):
        ip, mm = _bias(tmp_path, h, None), _bias(tmp_path, h, "micromorphic")
        p = ip.problem
        u_mm = fem.Function(p.V)
        u_mm.x.array[:] = mm.problem.u.x.array           # the same mesh and space
        g_ip = p.shear_angle_deg()
        g_mm = shear_angle_deg(Invariants.of(p.kin, u_mm))
        d = fem.assemble_scalar(fem.form((g_ip - g_mm) ** 2 * ufl.dx))
        n = fem.assemble_scalar(fem.form(g_ip ** 2 * ufl.dx))
        diffs.append(np.sqrt(d / n))
        f_ip, f_mm = ip.history["x_max_reaction_N"][-1], mm.history["x_max_reaction_N"][-1]
        assert abs(f_mm / f_ip - 1.0) < 0.006
        # the jaws hold the yarns' directions: theta = i12 of the reference (D1 . D2, 0 up to
        # round-off at +-45 deg), exactly
        term = next(t for t in mm.problem.terms if t.name == "second_gradient")
        clamped = term.bcs[0].dof_indices()[0]
        assert abs(term.reference) < 1e-15
        assert clamped.size > 0 and np.all(term.theta.x.array[clamped] == term.reference)
    assert diffs[1] < diffs[0] / 1.5, diffs
    assert diffs[1] < 0.006, diffs


def test_quarter_blank_is_the_full_one(tmp_path):
    """theta is left free on the mirror planes: i12 is even across them, so its natural
    condition is their symmetry. The full specimen (x_min clamped, x_max pulled by d)
    against the quarter (x_max pulled by d/2): the full blank's structured mesh is the
    quarter's mirrored, so the reaction and the shear at the probes agree to the Newton
    tolerance (1e-8 asserted, 1e-12 measured; the interior penalty, whose mirror terms are
    weak, differs by 2e-5 here)."""
    over = {**MICROMORPHIC, **AT_1E4, "blank.mesh_size": 5.0, "process.steps": 8, "output.images": False,
            "output.probes": [[0.0, 0.0], [50.0, 0.0]]}
    quarter = forming.run(forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides=over),
                          out=tmp_path / "quarter")
    full = forming.run(forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides={
        **over, "blank.symmetry": "full",
        "boundary": [{"where": "x_min", "displacement": [-12.5, 0.0, 0.0]},
                     {"where": "x_max", "displacement": [12.5, 0.0, 0.0]}]}), out=tmp_path / "full")
    assert quarter.converged and full.converged
    for col in ("x_max_reaction_N", "probe0_shear_deg", "probe1_shear_deg"):
        q, f = quarter.history[col][-1], full.history[col][-1]
        assert abs(q - f) <= 1e-8 * abs(q), (col, q, f)


def test_no_interior_facets_and_no_ghosts(tmp_path):
    scene = forming.Scene.load(ROOT / "demos" / "bias-extension.toml",
                               overrides={**MICROMORPHIC, **AT_1E4, "blank.mesh_size": 10.0})
    p = Process(scene, out=tmp_path)
    s = p.solver
    forms = list(s.F) + [a for row in s.J for a in row if a is not None]
    types = {str(t) for a in forms for t in a.integral_types}
    assert not any("interior" in t for t in types), types
    assert not p.blank.ghosted
    assert s.blocked and len(p.problem.unknowns) == 2


def test_restart_continues_identically(tmp_path):
    """theta is part of the checkpoint: a run stopped after 3 of 6 steps and restarted
    gives the uninterrupted history to 1e-10 (the restart criterion of the process)."""
    scene = forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides={
        **MICROMORPHIC, **AT_1E4, "blank.mesh_size": 10.0, "process.steps": 6, "output.images": False})
    full = forming.run(scene, out=tmp_path / "full")
    run = Process(scene, out=tmp_path / "part")
    part = run.run(stop_after=3)
    assert full.converged and part.summary["stopped_for_restart"]
    # the checkpoint holds theta and its previous state exactly (the history alone would not
    # show a lost theta: rtol 1e-12 makes the converged state independent of the start)
    stopped = Process(scene, out=tmp_path / "probe")
    load_checkpoint(tmp_path / "part" / "checkpoint", stopped.checkpoints.functions())
    assert len(stopped.unknowns) == 2
    for f_loaded, f_run in zip(stopped.unknowns + stopped.old, run.unknowns + run.old):
        assert np.array_equal(f_loaded.x.array, f_run.x.array), f_loaded.name
    again = forming.run(scene, out=tmp_path / "part", restart=tmp_path / "part")
    assert again.converged
    assert_restart_identical(read_history(tmp_path / "full" / "history.csv"),
                             read_history(tmp_path / "part" / "history.csv"), rtol=1e-10, atol=1e-12)


@pytest.mark.mpi
def test_two_ranks_match_serial(tmp_path):
    sets = ["output.images=false", "blank.mesh_size=5", "process.steps=5", "second_gradient.alpha=1.6",
            "second_gradient.method=micromorphic", *(f"{k}={v}" for k, v in AT_1E4.items())]
    path = ROOT / "demos" / "bias-extension.toml"
    serial = forming.run(forming.Scene.load(path, overrides=sets), out=tmp_path / "serial")
    assert serial.converged
    run_mpi(["run", path, "--out", tmp_path / "mpi", "--quiet", *sum((["--set", s] for s in sets), [])])
    # the lab tests' criterion, 1e-8 of each column's scale
    assert_partitions_agree(read_history(tmp_path / "serial" / "history.csv"),
                            read_history(tmp_path / "mpi" / "history.csv"), rtol=1e-8)


def test_a_failed_step_restores_theta(tmp_path):
    """A failed Newton solve restores every unknown, theta too, before the cut-back retry.
    The first attempt of the second step is made to fail after scrambling theta (1e3,
    where |i12| < 1): the retry must start from the restored theta (|theta| < 1), and the
    run ends where an undisturbed one does (a hyperelastic equilibrium: to 1e-8, the
    Newton tolerance, of the reaction)."""
    over = {**MICROMORPHIC, **AT_1E4, "blank.mesh_size": 10.0, "process.steps": 4, "output.images": False}
    scene = forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides=over)
    clean = forming.run(scene, out=tmp_path / "clean")
    proc = Process(scene, out=tmp_path / "disturbed")
    theta = next(t for t in proc.problem.terms if t.name == "second_gradient").theta
    solve, calls, starts = proc.solver.solve, [], []

    def disturbed():
        calls.append(1)
        starts.append(float(np.abs(theta.x.array).max()))
        if len(calls) == 2:
            theta.x.array[:] = 1e3
            return False, 1, 1.0, -3
        return solve()

    proc.solver.solve = disturbed
    r = proc.run()
    assert r.converged and r.summary["cutbacks"] == 1
    assert starts[2] < 1.0, starts                 # the retry starts from the restored theta
    f, f_clean = r.history["x_max_reaction_N"][-1], clean.history["x_max_reaction_N"][-1]
    assert abs(f - f_clean) <= 1e-8 * abs(f_clean)
