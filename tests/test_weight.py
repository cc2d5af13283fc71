"""The blank's own weight (``blank.areal_mass``, forming/weight.py): a blank resting on a
flat die under its weight alone. Its equilibrium is the weight balance: the die carries
the whole weight, q A (q = m g, the full blank's area A, also for a quarter model), and
the penalty contact, pressure K g_n, sinks it by q / K; the scene's validation of the key."""

import tomllib

import pytest

import forming
from conftest import ROOT, assert_partitions_agree, read_history, run_mpi, write_scene  # noqa: F401

M, G = 0.6, 9.80665              # kg/m^2 (a glass fabric), m/s^2
Q = M * G * 1e-6                 # N/mm^2
K = 0.01                         # N/mm^3: soft, so that the sink q/K = 5.9e-4 mm is well above round-off
SIDE = 100.0                     # mm, the full blank's side
# mm: the blank starts this far into the die, so that its contact is active from Newton's
# first iteration (at zero gap the penalty's kink gives a membrane no stiffness across its
# plane: a singular matrix); the equilibrium does not depend on where it starts
Z0 = 1e-3


#: the shell scene, quarter, one increment; :func:`scene` varies it, the 2-rank test runs it
#: from a file (the same text)
SCENE = f"""
name = "weight"
[blank]
kinematics = "shell"
size = [{SIDE}, {SIDE}]
thickness = 2.0
z = {-Z0}
symmetry = "quarter"
mesh_size = 25.0
degree = 2
areal_mass = {M}
[material]
model = "svk-orthotropic"
E1 = 100.0
E2 = 100.0
nu12 = 0.3
G12 = 38.0
[[tools]]
name = "die"
shape = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[contact]
method = "penalty"
stiffness = {K}
[process]
steps = 1
[solver]
rtol = 1e-12
atol = 1e-14
[output]
images = false
checkpoint_every = 0
"""


def material(kinematics):
    m = tomllib.loads(SCENE)["material"]
    if kinematics == "solid":
        m.update(E3=100.0, nu13=0.3, nu23=0.3, G13=38.0, G23=38.0)
    return m


def scene(kinematics, areal_mass=M, symmetry="quarter"):
    raw = tomllib.loads(SCENE)
    blank = raw["blank"]
    blank.update(kinematics=kinematics, symmetry=symmetry)
    if kinematics == "solid":
        blank.update(cell="hexahedron", layers=1)
    if areal_mass is None:
        del blank["areal_mass"]
    else:
        blank["areal_mass"] = areal_mass
    raw["material"] = material(kinematics)
    return forming.Scene.from_dict(raw)


@pytest.mark.parametrize("kinematics", ["shell", "solid"])
def test_the_die_carries_the_blanks_weight(tmp_path, kinematics):
    """Sum of the reactions = the weight: the die force is q A of the full blank (quarter
    model: 4 x its quarter) to 1e-6 (the solver's tolerances are 1e-12 relative; the weight
    is 5.9e-2 N); the penalty's sink is q / K: the shell's to 1e-6 (its contact pressure is
    uniform: pressed down only, in-plane free of load), the solid's (the largest over its
    bottom face) to 5e-3 (its weight, spread through its 2 mm, squeezes it and the Poisson
    effect makes the bottom's pressure not quite uniform near the free edges: measured
    0.08 % above q / K there)."""
    result = forming.run(scene(kinematics), out=tmp_path / "run")
    assert result.converged
    last = read_history(tmp_path / "run" / "history.csv")[-1]
    assert last["die_force_N"] == pytest.approx(Q * SIDE**2, rel=1e-6)
    assert last["die_penetration_mm"] == pytest.approx(Q / K, rel=1e-6 if kinematics == "shell" else 5e-3)


def test_without_areal_mass_there_is_no_weight(tmp_path):
    """Absent, the key builds nothing: the blank lies on the die unloaded (force 0) and
    the scene has no such key (summary.json's scene unchanged)."""
    s = scene("shell", areal_mass=None)
    assert "areal_mass" not in s.data["blank"]
    result = forming.run(s, out=tmp_path / "run")
    assert result.converged
    assert abs(read_history(tmp_path / "run" / "history.csv")[-1]["die_force_N"]) < 1e-12


@pytest.mark.parametrize("value, kinematics", [(0.0, "shell"), (-1.0, "shell"), ("heavy", "shell"), (0.6, "plane")])
def test_bad_areal_mass_is_named(value, kinematics):
    from forming.scene import SceneError

    raw = {"name": "w", "blank": {"kinematics": kinematics, "size": [10.0, 10.0], "thickness": 1.0, "mesh_size": 5.0,
                                  "areal_mass": value},
           "material": material(kinematics)}
    with pytest.raises(SceneError) as e:
        forming.Scene.from_dict(raw)
    assert "blank.areal_mass" in str(e.value)


@pytest.mark.mpi
def test_two_ranks_match_serial(tmp_path):
    """The weight on 2 ranks: the serial history to 1e-8 of each column's scale (the lab
    tests' criterion), on a finer blank (64 cells, so both ranks own some)."""
    finer = ["blank.mesh_size=6.25", "process.steps=2"]
    path = write_scene(tmp_path / "weight.toml", SCENE)
    serial = forming.run(forming.Scene.load(path, overrides=finer), out=tmp_path / "serial")
    assert serial.converged
    run_mpi(["run", path, *(a for f in finer for a in ("--set", f)), "--out", tmp_path / "mpi", "--quiet"])
    hist = read_history(tmp_path / "serial" / "history.csv")
    assert hist[-1]["die_force_N"] == pytest.approx(Q * SIDE**2, rel=1e-6)
    assert_partitions_agree(hist, read_history(tmp_path / "mpi" / "history.csv"), rtol=1e-8)
