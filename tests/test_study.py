"""``forming study`` (SPEC.md "Outputs"): its three files, their columns, and the
differences to the most accurate variant, on a cheap two-variant bias extension (the
mesh size varied: the coarser mesh's reaction and energy differ from the finer one's by a
discretisation error of 6e-3 to 0.16, far above the solver's tolerance); the error
estimates (Richardson extrapolation, on exact power laws independent of any FE run);
the kinds of keys; --target; --jobs; restarting a study; bad input."""

import csv
import math

import pytest

from conftest import ROOT, read_history

from forming.cli import main

#: SPEC: one row per variant, the varied values, dofs, wall time, Newton iterations, the
#: final quantities of interest and their difference to the most accurate variant
FIXED_COLUMNS = ["variant", "blank.mesh_size", "dofs", "wall_s", "steps", "newton_iterations", "compile_s",
                 "assembly_ms_per_iteration", "converged"]
QUANTITIES = ["max_shear_deg", "mean_shear_deg", "wrinkle_amplitude_mm", "energy_mJ", "x_max_reaction_N",
              *[f"probe{k}_{c}" for k in (0, 1) for c in ("ux_mm", "uy_mm", "uz_mm", "shear_deg")]]
#: the quantities that the mesh changes (a plane blank does not wrinkle: 0 on both meshes)
MESH_DEPENDENT = ["max_shear_deg", "mean_shear_deg", "energy_mJ", "x_max_reaction_N"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    code = main(["study", str(ROOT / "demos" / "bias-extension.toml"), "--vary", "blank.mesh_size=20,10",
                 "--set", "process.steps=2", "--set", "output.images=false", "--out", str(out), "--quiet",
                 *YARNS_1E4,
                 "--target", "mean_shear_deg=5%", "--target", "max_shear_deg=1e-6"])
    assert code == 0
    with open(out / "study.csv") as f:
        rows = list(csv.DictReader(f))
    return out, rows


def test_study_files(study):
    out, rows = study
    assert (out / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / "study.csv").read_text().splitlines()[0].split(",")
    assert header == (FIXED_COLUMNS + QUANTITIES + [f"{q}_diff" for q in QUANTITIES]
                      + [f"{q}_err" for q in QUANTITIES] + ["status"])
    assert [r["variant"] for r in rows] == ["0", "1"]
    assert [float(r["blank.mesh_size"]) for r in rows] == [20.0, 10.0]
    md = (out / "study.md").read_text()
    # the reference is the variant with the most unknowns: the 10 mm mesh
    assert "Reference (most accurate) variant: 1 (blank.mesh_size = 10)" in md
    # the table a person reads: settings, cost, status, each quantity (value ± estimate)
    md_header = ["variant", "blank.mesh_size", "dofs", "wall_s", "steps", "newton_iterations", "status"] + QUANTITIES
    assert "| " + " | ".join(md_header) + " |" in md
    assert sum(line.startswith("| ") for line in md.splitlines()) == 1 + len(rows)


def test_study_values_are_the_variants_final_values(study):
    """Each row's quantities are its own run's final history values, and its differences
    are |q - q_ref| / |q_ref| against the reference row: exactly 0 for the reference, of the
    order of the discretisation error for the coarse variant."""
    out, rows = study
    assert int(rows[1]["dofs"]) > int(rows[0]["dofs"])
    for i, row in enumerate(rows):
        assert row["converged"] == "True"
        final = read_history(out / f"variant{i}" / "history.csv")[-1]
        for q in QUANTITIES:
            assert float(row[q]) == final[q], (i, q)
    ref = rows[1]
    for q in QUANTITIES:
        assert float(ref[f"{q}_diff"]) == 0.0, q
        a, b = float(rows[0][q]), float(ref[q])
        expected = abs(a - b) / abs(b) if b else abs(a - b)
        assert math.isclose(float(rows[0][f"{q}_diff"]), expected, rel_tol=1e-12, abs_tol=1e-300), q
    for q in MESH_DEPENDENT:
        # measured 6e-3 (mean shear) to 0.16 (max shear) between the 20 and 10 mm meshes,
        # far above the solver's tolerance (rtol 1e-12): a difference below 1e-5 is a study
        # that compared a row with itself
        assert float(rows[0][f"{q}_diff"]) > 1e-5, q


def test_two_levels_are_extrapolated_with_the_assumed_order(study):
    """Two meshes of the bias extension: the estimate assumes the lower expected order,
    1 for a nearly inextensible fabric (K_el/K_sh = 1e4: the yarn-line kinks cut the
    cells, see test_expected_order_comes_from_the_solutions_regularity), f0 = f_fine +
    (f_fine - f_coarse) / (r^1 - 1) with r = 20/10 = 2, and the report says the order is
    assumed; the mesh size is a discretisation key."""
    out, rows = study
    for q in MESH_DEPENDENT:
        fc, ff = float(rows[0][q]), float(rows[1][q])
        f0 = ff + (ff - fc) / (2.0**1 - 1)
        # the same arithmetic in another order: equal to round-off (1e-12 relative)
        assert math.isclose(float(rows[1][f"{q}_err"]), abs(ff - f0), rel_tol=1e-12), q
        assert math.isclose(float(rows[0][f"{q}_err"]), abs(fc - f0), rel_tol=1e-12), q
    md = (out / "study.md").read_text()
    assert "`blank.mesh_size`: discretisation key" in md
    assert "two levels, assumed order 1" in md
    assert [r["status"] for r in rows] == ["converged", "converged"]


# --- Richardson extrapolation on exact power laws (no FE) ---------------------------------

def test_observed_order_of_an_exact_power_law():
    """f(h) = f0 + C h^p exactly, on levels of unequal ratios: the observed order is p,
    the extrapolated value f0 and each level's error C h^p, to round-off (1e-9: the
    bisection on p converges to 1e-15, the rest is arithmetic on O(1) numbers)."""
    from forming.study import richardson

    f0, c, p = 3.25, -0.7, 1.5
    h = [10.0, 6.0, 2.5, 1.25]
    a = richardson(h, [f0 + c * x**p for x in h], expected=(1.0, 2.0))
    assert a["status"] == "extrapolated"
    assert abs(a["order"] - p) < 1e-9
    assert all(abs(o - p) < 1e-9 for o in a["orders"])
    assert abs(a["value"] - f0) < 1e-9
    assert all(abs(e - abs(c) * x**p) < 1e-9 for e, x in zip(a["errors"], h))
    # the levels in any order: the same estimate, each error with its own level
    b = richardson(h[::-1], [f0 + c * x**p for x in h[::-1]], expected=(1.0, 2.0))
    assert abs(b["value"] - f0) < 1e-9 and all(abs(e - abs(c) * x**p) < 1e-9 for e, x in zip(b["errors"], h[::-1]))


def test_sequences_outside_the_asymptotic_range_are_flagged_not_extrapolated():
    from forming.study import richardson

    h = [4.0, 2.0, 1.0]
    # not monotone: the finest value is kept; its error is its difference to the next level
    # (1), the others' their difference to it plus that (1 + 1, 1 + 1)
    a = richardson(h, [1.0, 3.0, 2.0], expected=(2.0, 4.0))
    assert a["status"] == "not monotone" and a["value"] == 2.0 and a["errors"] == [2.0, 2.0, 1.0]
    # four levels whose three finest are monotone (3, 2, 1.5) but whose coarsest is out of
    # line (a probe of ~1e-4 mm on the bias extension: 3.9e-5, 3.3e-4, 4.5e-5, -8.7e-5):
    # the sequence is not monotone, not extrapolated
    a = richardson([8.0, *h], [1.0, 3.0, 2.0, 1.5], expected=(1.0, 4.0))
    assert a["status"] == "not monotone" and a["value"] == 1.5
    # an exact h^1 law where h^2 to h^4 is expected: off order by 1 > 0.3
    a = richardson(h, [1 + x for x in h], expected=(2.0, 4.0))
    assert a["status"] == "off order" and abs(a["order"] - 1) < 1e-9 and a["value"] == 2.0
    # within 0.3 of the range: extrapolated
    a = richardson(h, [1 + x**1.8 for x in h], expected=(2.0, 4.0))
    assert a["status"] == "extrapolated" and abs(a["value"] - 1) < 1e-9
    # no variation beyond the solver's tolerance: nothing to extrapolate
    a = richardson(h, [5.0, 5.0 + 1e-10, 5.0], expected=(1.0, 2.0))
    assert a["status"] == "converged to solver tolerance" and a["value"] == 5.0
    # two levels: the lower expected order is assumed, f0 = f2 + (f2 - f1)/(r^p - 1)
    a = richardson([2.0, 1.0], [5.0, 4.5], expected=(2.0, 4.0))
    assert a["status"] == "two levels, assumed order" and a["order"] == 2.0
    assert abs(a["value"] - (4.5 - 0.5 / 3)) < 1e-12


def test_expected_order_comes_from_the_solutions_regularity():
    """The mesh size's expected order: a smooth solution gives the element's p (gradients)
    to 2p (energies, reactions); a nearly inextensible fabric (yarns >= 100 times stiffer
    than its shear: the interlock's K_el/K_sh, the fabric's tension slope over its shear
    slope per radian) has kinks along yarn lines, approximated to h^1/2 in the energy norm
    by any degree, so its range starts at 1 (the energy, reactions and interior values at
    h^1). The orthotropic strip (E/G = 10) is smooth."""
    import forming
    from forming.study import expected_order, stiffness_ratio

    bias = forming.Scene.load(BIAS).data
    lo, hi, why = expected_order("blank.mesh_size", bias)
    assert (lo, hi) == (1.0, 4.0) and "kinks" in why
    assert stiffness_ratio(bias["material"]) == 1.0e5 / 0.1      # the demo's glass-like 1e6
    strip = forming.Scene.load(ROOT / "demos" / "strip-svk.toml").data
    assert expected_order("blank.mesh_size", strip)[:2] == (2.0, 4.0)
    glass = forming.Scene.load(ROOT / "demos" / "tension-glass.toml").data["material"]
    # the glass curve: steepest tension slope (234 - 30)/(0.02 - 0.006) MPa over the first
    # shear slope 0.0068 MPa per 10 degrees, per radian
    assert math.isclose(stiffness_ratio(glass), (204 / 0.014) / (0.0068 / math.radians(10.0)), rel_tol=1e-12)


def test_key_kinds():
    from forming.study import key_kind

    for k in ("blank.mesh_size", "blank.degree", "process.steps", "contact.stiffness", "solver.rtol"):
        assert key_kind(k) == "discretisation", k
    for k in ("contact.friction", "second_gradient.alpha", "material.K_sh", "tools.holder.force"):
        assert key_kind(k) == "physical", k


# --- --target ----------------------------------------------------------------------------

def _rows(errs, walls):
    return [{"variant": i, "blank.mesh_size": h, "converged": True, "wall_s": w, "q": 10.0, "q_err": e}
            for i, (h, e, w) in enumerate(zip([4, 2, 1], errs, walls))]


def test_recommend_the_cheapest_variant_meeting_every_target():
    from forming.study import recommend

    an = [{"key": "blank.mesh_size", "quantity": "q", "members": [0, 1, 2], "value": 10.0, "errors": [0.4, 0.1, 0.025],
           "status": "extrapolated"}]
    rows = _rows([0.4, 0.1, 0.025], [1.0, 3.0, 9.0])
    assert recommend(rows, [("q", 0.2, False)], an)[0] == 1            # 0.1 <= 0.2, cheaper than 2
    assert "is variant 1 (blank.mesh_size = 2, 3 s)." in recommend(rows, [("q", 0.2, False)], an, ["blank.mesh_size"])[1]
    assert recommend(rows, [("q", 0.5, False)], an)[0] == 0
    assert recommend(rows, [("q", 0.003, True)], an)[0] == 2            # 0.3% of 10 = 0.03
    # a wall time that makes the finer variant cheaper: it is named
    assert recommend(_rows([0.4, 0.1, 0.025], [1.0, 9.0, 3.0]), [("q", 0.2, False)], an)[0] == 2
    best, text = recommend(rows, [("q", 0.01, False)], an)
    assert best is None and "refine blank.mesh_size next" in text and "q misses it by a factor 2.5" in text
    # the named variant's estimate is from a flagged (not asymptotic) sequence: said
    assert "not from an extrapolation" not in recommend(rows, [("q", 0.2, False)], [dict(an[0], status="extrapolated")])[1]
    assert "not from an extrapolation" in recommend(rows, [("q", 0.2, False)], [dict(an[0], status="off order")])[1]


def test_target_report_is_consistent_with_the_table(study):
    """With 5% on the mean shear and 1e-6 degrees on the largest: no variant's estimated
    errors (the table's _err columns) meet both, and the report says so and which key to
    refine (the only one varied)."""
    out, rows = study
    md = (out / "study.md").read_text()
    assert "Targets: mean_shear_deg within 5%, max_shear_deg within 1e-06." in md
    ok = [r for r in rows if float(r["mean_shear_deg_err"]) <= 0.05 * abs(float(r["mean_shear_deg"]))
          and float(r["max_shear_deg_err"]) <= 1e-6]
    # the two meshes' max shear differ by 16%: no estimate of either is below 1e-6 degrees
    assert not ok
    assert "No variant meets every target: max_shear_deg misses it" in md and "refine blank.mesh_size next" in md


@pytest.mark.parametrize("args, key, words", [
    (["--vary", "blank.mesh_size"], "--vary", "KEY=V1,V2"),
    (["--vary", "blank.mesh_size=4,2", "--vary", "blank.mesh_size=1"], "--vary", "each key once"),
    (["--vary", "blank.mesh_size=4,4"], "--vary", "distinct values"),
    (["--vary", "blank.mesh_size=4,-2"], "--vary", "positive numbers"),
    (["--vary", "blank.mesh_size=20,10", "--target", "max_shear"], "--target", "QUANTITY=TOL"),
    (["--vary", "blank.mesh_size=20,10", "--target", "punch_force_N=1"], "--target", "a quantity of the study"),
    (["--vary", "blank.mesh_size=20,10", "--target", "max_shear_deg=-1%"], "--target", "a positive tolerance"),
    (["--vary", "blank.mesh_size=20,10", "--target", "max_shear_deg=abc"], "--target", "a positive tolerance"),
    (["--vary", "material.K_sh=0.1,0.2", "--target", "max_shear_deg=1"], "--target", "a discretisation key"),
    (["--vary", "blank.mesh_size=20,10", "--jobs", "0"], "--jobs", "a positive number"),
])
def test_bad_study_input_is_exit_2_before_anything_runs(tmp_path, capsys, args, key, words):
    out = tmp_path / "study"
    code = main(["study", str(ROOT / "demos" / "bias-extension.toml"), *args, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"forming: invalid scene: {key}: " in err and words in err, err
    assert not out.exists()


# --- --jobs, restart, failed variants -----------------------------------------------------

BIAS = str(ROOT / "demos" / "bias-extension.toml")
#: the yarns these small studies were measured with (K_el/K_sh = 1e4; the demo's 1e6 needs
#: more Newton iterations on a 20 mm mesh in 2 steps, and its coarse reaction is not yet at
#: the kinks' order): the study's mechanics, not the demo's physics
K_EL_1E4 = "material.K_el=1e3"
YARNS_1E4 = ["--set", K_EL_1E4]
AS_SHIPPED = ["--set", "process.steps=2", "--set", "output.images=false", "--quiet"]
CHEAP = [*AS_SHIPPED, *YARNS_1E4]
SAME = ["dofs", "steps", "newton_iterations", "converged", *QUANTITIES]


def _csv(out):
    with open(out / "study.csv") as f:
        return list(csv.DictReader(f))


def test_jobs_2_gives_the_results_of_jobs_1_and_a_restart_runs_only_what_is_missing(study, tmp_path, capsys):
    """--jobs 2 runs each variant in its own 1-rank process: the same code on one rank,
    so the same numbers to the last digit as the fixture's in-process --jobs 1 study. The
    study run again with one more mesh reuses the two complete variants (their
    summary.json untouched) and runs only the new one; with another base scene (3 steps)
    nothing is reused."""
    out = tmp_path / "s"
    assert main(["study", BIAS, "--vary", "blank.mesh_size=20,10", "--jobs", "2", *CHEAP, "--out", str(out)]) == 0
    rows = _csv(out)
    for a, b in zip(rows, study[1]):
        for c in SAME:
            assert a[c] == b[c], c
    assert (out / "variant0.log").exists() and (out / "variant1.log").exists()
    capsys.readouterr()
    mtimes = [(out / f"variant{i}" / "summary.json").stat().st_mtime_ns for i in range(2)]
    assert main(["study", BIAS, "--vary", "blank.mesh_size=20,10,5", *CHEAP, "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert [(out / f"variant{i}" / "summary.json").stat().st_mtime_ns for i in range(2)] == mtimes
    assert "variant 1/3 (blank.mesh_size=20): already complete, not run again" in said
    assert "variant 2/3 (blank.mesh_size=10): already complete, not run again" in said
    assert "variant 3/3 (blank.mesh_size=5): run, converged" in said
    rows = _csv(out)
    assert [r["blank.mesh_size"] for r in rows] == ["20", "10", "5"] and rows[0]["dofs"] == study[1][0]["dofs"]
    # three levels: an observed order (or a flag) for every quantity
    md = (out / "study.md").read_text()
    assert md.count("along `blank.mesh_size` (20: ") == len(QUANTITIES)
    # the central shear and the reaction converge at the rate of the yarn-line kinks that
    # cut the cells (h^1; measured 1.01 and 0.96 on these meshes, 1.05 and 1.06 on 10 to
    # 1.25 mm): within the 0.3 of it, extrapolated
    for q in ("probe0_shear_deg", "x_max_reaction_N"):
        line = next(ln for ln in md.splitlines() if ln.startswith(f"- {q} along"))
        assert ": extrapolated, observed order " in line, line
        p = float(line.split("observed order ")[1].split(" ")[0])
        assert abs(p - 1.0) <= 0.3, line
    assert main(["study", BIAS, "--vary", "blank.mesh_size=20,10,5", *CHEAP, "--set", "process.steps=3",
                 "--out", str(out)]) == 0
    assert "already complete" not in capsys.readouterr().out
    assert all((out / f"variant{i}" / "summary.json").stat().st_mtime_ns > m for i, m in enumerate(mtimes))


def test_a_failed_variant_stays_in_the_table_marked_and_is_not_rerun(tmp_path, capsys):
    """One Newton iteration and no cutback cannot solve the nonlinear first step (the
    default 25 do): that variant ends with exit 3, the study goes on (exit 0), its row says
    so, and a restart does not run it again."""
    out = tmp_path / "f"
    args = ["study", BIAS, "--vary", "solver.max_iterations=1,25", "--set", "blank.mesh_size=20",
            "--set", "process.max_cutbacks=0", *CHEAP, "--out", str(out)]
    assert main(args) == 0
    rows = _csv(out)
    assert [r["status"] for r in rows] == ["not converged (exit 3)", "converged"]
    assert [r["converged"] for r in rows] == ["False", "True"]
    md = (out / "study.md").read_text()
    assert "| not converged (exit 3) |" in md and "`solver.max_iterations`: physical parameter" in md
    capsys.readouterr()
    assert main(args) == 0
    said = capsys.readouterr().out
    assert "variant 1/2 (solver.max_iterations=1): already complete, not run again, not converged (exit 3)" in said


# --- the report: written as it is known; physical keys ------------------------------------

def test_the_table_is_written_as_each_variant_is_known(study, tmp_path):
    """When a variant's progress line is printed, study.csv already has its row (a
    long study shows its table while it runs). The fixture's complete folder, copied:
    nothing is rerun, the report is rebuilt variant by variant."""
    import shutil

    from forming.scene import Scene
    from forming.study import run_study

    out = tmp_path / "copy"
    shutil.copytree(study[0], out)
    (out / "study.csv").unlink()
    seen = []

    def progress(line):
        seen.append((line, [r["variant"] for r in _csv(out)]))

    scene = Scene.load(BIAS, overrides=["process.steps=2", "output.images=false", K_EL_1E4])
    run_study(scene, {"blank.mesh_size": [20, 10]}, out=out, progress=progress)
    assert [s[1] for s in seen] == [["0"], ["0", "1"]]
    assert all("already complete, not run again" in s[0] for s in seen)


def test_a_physical_key_is_an_effect_study(tmp_path):
    """material.K_sh = 0.1, 0.2 on one mesh: the same dofs, no error estimates (nothing
    converges along a physical parameter), the differences against the first value, and
    each quantity against K_sh with each run's cost. Doubling the shear modulus at fixed
    displacements at most doubles the energy (E2(u2) <= E2(u1) <= 2 E1(u1): minimum
    energy, the shear part linear in K_sh) and at least keeps it (E2(u2) >= E1(u2) >=
    E1(u1)); with nearly inextensible yarns the kinematics barely relax: measured
    +97.3%, > 90% asserted."""
    out = tmp_path / "p"
    assert main(["study", BIAS, "--vary", "material.K_sh=0.1,0.2", "--set", "blank.mesh_size=20", *CHEAP,
                 "--out", str(out)]) == 0
    rows = _csv(out)
    assert rows[0]["dofs"] == rows[1]["dofs"]
    assert all(r[f"{q}_err"] == "nan" for r in rows for q in QUANTITIES)
    assert all(float(rows[0][f"{q}_diff"]) == 0.0 for q in QUANTITIES)
    e0, e1 = float(rows[0]["energy_mJ"]), float(rows[1]["energy_mJ"])
    assert math.isclose(float(rows[1]["energy_mJ_diff"]), (e1 - e0) / e0, rel_tol=1e-12)
    assert 0.9 < (e1 - e0) / e0 < 1.0
    md = (out / "study.md").read_text()
    assert "`material.K_sh`: physical parameter" in md and "Reference (most accurate)" not in md
    assert "## Error estimates" not in md
    assert f"- energy_mJ against `material.K_sh`: 0.1: {e0:.4g}, 0.2: {e1:.4g}" in md
    assert "- cost against `material.K_sh`: 0.1: " in md and "ms of assembly per iteration (material " in md


def test_a_key_that_switches_an_effect_off_shows_what_it_changes_and_costs():
    """Synthetic rows: friction 0 (off) and 0.2; the line gives each quantity's change
    against the effect switched off, the cost ratios per run (with and without the forms'
    compilation), of the Newton iterations and of the assembly per iteration, and the
    effect's own terms (those the run without it does not have)."""
    from forming.study import _physical_lines

    rows = [{"contact.friction": 0.2, "converged": True, "wall_s": 6.0, "compile_s": 2.0, "newton_iterations": 20,
             "assembly_ms_per_iteration": 15.0, "effects_ms": {"material": 10.0, "friction.punch": 5.0}, "q": 12.0},
            {"contact.friction": 0, "converged": True, "wall_s": 2.0, "compile_s": 1.0, "newton_iterations": 10,
             "assembly_ms_per_iteration": 10.0, "effects_ms": {"material": 10.0}, "q": 10.0}]
    lines = _physical_lines(rows, ["contact.friction"], ["contact.friction"], ["q"])
    assert ("- the effect of `contact.friction` = 0.2 (against 0, off): q +2 (+20%); it costs 3 times the wall "
            "time per run (4 without compiling forms), 2 times the Newton iterations and 1.5 times the assembly "
            "per Newton iteration (its own terms: friction.punch 5 ms of 15 ms)") in lines
    assert ("- cost against `contact.friction`: 0.2: 6 s per run (2 s of it compiling forms), 20 Newton iterations, "
            "15 ms of assembly per iteration (material 10, friction.punch 5); 0: 2 s per run (1 s of it compiling "
            "forms), 10 Newton iterations, 10 ms of assembly per iteration (material 10)") in lines


def test_growing_differences_and_round_off_zeros_are_told_apart():
    from forming.study import richardson

    h = [4.0, 2.0, 1.0]
    # monotone, but the differences grow (0.8 then 0.9): no positive order, not converging
    a = richardson(h, [36.0, 35.2, 34.3], expected=(2.0, 4.0))
    assert a["status"].startswith("not converging") and a["value"] == 34.3
    # a mirror plane's displacement, 1e-16 mm halving with h: zero to round-off, not a
    # sequence to extrapolate
    a = richardson(h, [6e-16, 3e-16, 1.5e-16], expected=(2.0, 4.0))
    assert a["status"] == "converged to solver tolerance"


def three_zone_shear(d, L0):
    """Cao et al. 2008: the central zone of an inextensible bias-extension specimen."""
    return 90.0 - 2.0 * math.degrees(math.acos((L0 + d) / (math.sqrt(2.0) * L0)))


def test_extrapolated_central_shear_is_closer_to_the_three_zone_kinematics(tmp_path):
    """The bias extension as shipped (demos/bias-extension.toml: K_el/K_sh = 1e6, a glass
    fabric's ratio), where the model's own limit is within 0.1 degree of the inextensible
    three-zone kinematics (the yarns' stress channels ~ L sqrt(K_sh / K_el) = 0.1 mm wide):
    on the structured quadrilaterals (20, 10, 5 mm, 2 steps) the central shear converges at
    the kinks' order 1 (measured 1.13), and the extrapolated value (measured 34.38) is closer
    to the three-zone 34.23 degrees than the finest run (35.17). With the yarns of K_el/K_sh
    = 1e4 the model's limit is 33.2 (the yarns stretch) and the extrapolation goes there, 1
    degree from the three-zone value (benchmarks/reports/bias-extension-study.md); run with
    them (--set material.K_el=1e3) this test fails."""
    from forming.study import richardson

    out = tmp_path / "demo"
    assert main(["study", BIAS, "--vary", "blank.mesh_size=20,10,5", *AS_SHIPPED, "--out", str(out)]) == 0
    rows = _csv(out)
    f = [float(r["probe0_shear_deg"]) for r in rows]
    ref = three_zone_shear(25.0, 100.0)
    a = richardson([20.0, 10.0, 5.0], f, expected=(1.0, 4.0))
    md = (out / "study.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("- probe0_shear_deg along"))
    assert ": extrapolated, observed order " in line and f"extrapolated value {a['value']:.4g}" in line, line
    assert abs(a["order"] - 1.0) <= 0.3, a["order"]
    assert abs(a["value"] - ref) < abs(f[-1] - ref), (a["value"], f[-1], ref)
    # the finest's estimated error (the table's) is its distance to the extrapolated value
    assert math.isclose(float(rows[-1]["probe0_shear_deg_err"]), abs(f[-1] - a["value"]), rel_tol=1e-9)


# --- physical keys on small scenes: friction and the second gradient ----------------------

def test_friction_is_an_effect_study_with_its_cost_per_iteration(tmp_path):
    """contact.friction = 0, 0.2, 0.4 on the draw-in strip (a holder pressed with 100 N,
    the strip drawn out under it): a physical parameter, no error estimates; the pulling
    force is Coulomb's mu N (0, 20, 40 N, to the regularisation's 1e-3 mm of slip and the
    solver's tolerance: 1e-3 N asserted, measured 5e-5), the holder keeps its 100 N; the
    cost of each run and of its assembly per Newton iteration is summary.json's, and the
    effect line names the friction's own term, absent without friction."""
    import json

    out = tmp_path / "mu"
    assert main(["study", str(ROOT / "demos" / "contact-draw-in.toml"), "--vary", "contact.friction=0,0.2,0.4",
                 "--set", "blank.mesh_size=5", "--set", "process.steps=4", "--quiet", "--out", str(out)]) == 0
    rows = _csv(out)
    for r, mu in zip(rows, (0.0, 0.2, 0.4)):
        assert abs(float(r["x_max_reaction_N"]) - mu * 100.0) < 1e-3, r["x_max_reaction_N"]
        assert abs(float(r["holder_force_N"]) - 100.0) < 1e-3
        s = json.loads((out / f"variant{r['variant']}" / "summary.json").read_text())
        assert float(r["assembly_ms_per_iteration"]) == sum(s["assembly_per_iteration_ms"].values())
        assert float(r["compile_s"]) == s["time_s"]["compile"]
        assert ("friction.holder" in s["assembly_per_iteration_ms"]) == (mu > 0)
        assert r["x_max_reaction_N_err"] == "nan"
    md = (out / "study.md").read_text()
    assert "`contact.friction`: physical parameter" in md and "## Error estimates" not in md
    assert "- x_max_reaction_N against `contact.friction`: 0: " in md and ", 0.2: 20, 0.4: 40" in md
    effects = [ln for ln in md.splitlines() if ln.startswith("- the effect of `contact.friction`")]
    assert len(effects) == 2
    # the pulling force without friction is zero to round-off (1e-13 N): its change is
    # told in N, not as a relative change against round-off
    assert "x_max_reaction_N +20;" in effects[0] and "x_max_reaction_N +40;" in effects[1], effects
    for ln in effects:
        assert "times the assembly per Newton iteration (its own terms: " \
            "friction.holder " in ln, ln
    assert "ms of assembly per iteration (" in md


def test_second_gradient_alpha_is_an_effect_study(tmp_path):
    """second_gradient.alpha = 0, 1, 3 on a coarse bias extension: 0 switches the
    effect off (no second_gradient term in the assembly), and the energy at the same
    clamp displacement grows with alpha (minimum energy: E_a(u_a) >= E_0(u_a) >= E_0(u_0),
    the added term nonnegative and nondecreasing in alpha; measured 132.2, 134.3, 138.2 mJ)."""
    import json

    out = tmp_path / "alpha"
    assert main(["study", BIAS, "--vary", "second_gradient.alpha=0,1,3", "--set", "blank.mesh_size=20", *CHEAP,
                 "--out", str(out)]) == 0
    rows = _csv(out)
    e = [float(r["energy_mJ"]) for r in rows]
    # strictly: the interior penalty's jump term is positive wherever the shear varies
    # (the three zones), far above the solver's rtol 1e-12
    assert e[0] < e[1] < e[2], e
    for r, a in zip(rows, (0, 1, 3)):
        s = json.loads((out / f"variant{r['variant']}" / "summary.json").read_text())
        assert ("second_gradient" in s["assembly_per_iteration_ms"]) == (a > 0)
    md = (out / "study.md").read_text()
    assert "`second_gradient.alpha`: physical parameter" in md and "## Error estimates" not in md
    assert md.count("- the effect of `second_gradient.alpha` = ") == 2
    assert "(its own terms: second_gradient " in md


# --- --jobs under MPI: each variant on its own share of the ranks -------------------------

def test_rank_groups_and_the_assignment_of_variants():
    """K ranks, N jobs: contiguous groups of K // N or K // N + 1 ranks; the variants go
    to the groups longest first, each to the group that would finish it soonest."""
    from forming.study import _groups, assign

    assert _groups(2, 2) == [[0], [1]]
    assert _groups(5, 2) == [[0, 1, 2], [3, 4]]
    assert _groups(4, 4) == [[0], [1], [2], [3]]
    # a mesh sequence costs 1, 8, 64, 512: the finest alone, the rest together
    assert assign([1.0, 8.0, 64.0, 512.0], [1, 1]) == [[3], [0, 1, 2]]
    # equal costs: alternate; a group of two ranks takes twice the share
    assert assign([1.0] * 4, [1, 1]) == [[0, 2], [1, 3]]
    assert assign([1.0] * 3, [2, 1]) == [[0, 1], [2]]


@pytest.mark.mpi
def test_jobs_2_on_2_ranks_gives_the_serial_results(study, tmp_path):
    """mpirun -n 2 forming study --jobs 2: two groups of one rank, each running one
    variant in the study's own processes: the same numbers as the fixture's serial study
    (one rank each: the same arithmetic); --jobs 3 on 2 ranks is exit 2 before anything runs."""
    from conftest import run_mpi

    out = tmp_path / "m"
    proc = run_mpi(["study", BIAS, "--vary", "blank.mesh_size=20,10", "--jobs", "2", *CHEAP, "--out", out])
    assert "variant 1/2 (blank.mesh_size=20): run on rank " in proc.stdout
    assert "variant 2/2 (blank.mesh_size=10): run on rank " in proc.stdout
    assert {ln.split("run on rank ")[1][0] for ln in proc.stdout.splitlines() if "run on rank" in ln} == {"0", "1"}
    rows = _csv(out)
    for a, b in zip(rows, study[1]):
        for c in SAME:
            assert a[c] == b[c], c
    bad = run_mpi(["study", BIAS, "--vary", "blank.mesh_size=20,10", "--jobs", "3", *CHEAP, "--out",
                   tmp_path / "bad"], check=False)
    assert bad.returncode == 2 and "--jobs: " in bad.stderr and "at most the study's 2 MPI ranks" in bad.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.skipif(not __import__("os").path.isdir("/proc"), reason="finds the children in Linux's /proc")
def test_a_terminated_study_ends_the_variants_it_runs(tmp_path):
    """--jobs 2 on one rank: the children are session leaders of their own (so that a
    busy machine's per-session CPU share does not make them share one), hence out of the
    terminal's reach: a study terminated (SIGTERM, as Ctrl-C or a batch system's kill)
    ends them before it exits, leaving no variant running."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "t"
    args = [sys.executable, "-m", "forming", "study", BIAS, "--vary", "blank.mesh_size=1.25,1.2", "--jobs", "2",
            "--set", "output.images=false", "--quiet", "--out", str(out)]
    proc = subprocess.Popen(args, cwd=ROOT, env=dict(os.environ, OMP_NUM_THREADS="1"))

    def children():
        kids = []
        for d in os.listdir("/proc"):
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if d.isdigit() and int(fields[1]) == proc.pid and fields[0] != "Z":
                kids.append(int(d))
        return kids

    kids = []
    try:
        deadline = time.time() + 300
        while len(children()) < 2 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
        kids = children()
        assert len(kids) == 2 and all(os.getsid(k) == k for k in kids), kids
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) != 0
        for k in kids:
            assert not os.path.exists(f"/proc/{k}"), f"variant process {k} still runs"
        assert not (out / "variant0" / "summary.json").exists()
    finally:            # whatever failed: leave nothing running
        for pid in [proc.pid, *kids]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait()
