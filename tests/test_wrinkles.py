"""The wrinkle amplitude (forming.results.WrinkleGauge) against displacement fields whose
waviness is known in closed form, on shell and solid blanks.

The gauge must (DESIGN.md section 6) give 0 for an axisymmetric draw, see a short wave
of known amplitude at that amplitude, ignore the large-scale non-axisymmetric shape of
the draw (the lobes of an anisotropic fabric), and, being measured at fixed material
points, give the same number for the same field on different meshes and partitions.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI

from forming.blank import make_blank
from forming.kinematics import make_kinematics
from forming.results import WrinkleGauge

SIDE = 100.0        # mm, the quarter of a 200 mm blank
DEPTH = 20.0        # mm, depth of the axisymmetric dome


def blank_problem(kind, h, cell):
    b = {"kinematics": kind, "size": [2 * SIDE, 2 * SIDE], "thickness": 4.0, "z": 0.0, "symmetry": "quarter",
         "mesh_size": h, "cell": cell, "layers": 1, "degree": 2, "yarn_angles": [0.0, 90.0], "mesh_file": None}
    blank = make_blank(b, MPI.COMM_WORLD)
    kin = make_kinematics(kind, blank.mesh, 4.0, [0.0, 90.0], 0.0)
    V = fem.functionspace(blank.mesh, ("Lagrange", 2, (kin.ncomp,)))
    return SimpleNamespace(kin=kin, V=V, u=fem.Function(V), scene={"blank": b})


def dome(r):
    return -DEPTH * np.exp(-(r / 40.0) ** 2)


def set_u(problem, uz):
    """u = (small radial draw-in, uz(x, y)) on the blank's points."""
    nc = problem.kin.ncomp

    def f(x):
        r = np.hypot(x[0], x[1])
        draw = -0.02 * np.exp(-(r / 60.0) ** 2)
        return np.vstack([draw * x[0], draw * x[1], uz(x[0], x[1], r)][:nc])
    problem.u.interpolate(f)


def wave(amplitude, n, r0=60.0, width=8.0):
    """n waves around the axis in a band of half-width ``width`` around r0."""
    def uz(x, y, r):
        return dome(r) + amplitude * np.exp(-((r - r0) / width) ** 2) * np.cos(n * np.arctan2(y, x))
    return uz


@pytest.fixture(scope="module")
def shell_fine():
    return blank_problem("shell", 2.0, "quadrilateral")


def test_axisymmetric_draw_gives_zero(shell_fine):
    set_u(shell_fine, lambda x, y, r: dome(r))
    amp = WrinkleGauge(shell_fine, length=10.0)()
    # the cubic spline of zbar(r) with 2 mm knots approximates a 20 mm deep Gaussian dome
    # to ~ h^4 z''''/384 ~ 1e-5 mm; 1e-3 mm is 1/20 of the smallest amplitude asserted below
    assert amp < 1e-3


def test_short_wave_is_seen_at_its_amplitude(shell_fine):
    # cos(72 theta) at r = 60 mm: lambda = 2 pi 60 / 72 = 5.2 mm, well below the 20 mm length
    A = 0.2
    set_u(shell_fine, wave(A, 72))
    amp = WrinkleGauge(shell_fine, length=20.0)()
    # the local quadratic fit over 20 mm averages ~8 wavelengths away (its transfer at
    # lambda/L = 0.26 is below 2%), and the Q2 interpolation of a 5.2 mm wave on a 2 mm
    # mesh is within ~1%: 4% covers both
    assert amp == pytest.approx(A, rel=0.04)


def test_large_scale_lobes_are_shape_not_wrinkles(shell_fine):
    # the four-lobed shape of an anisotropic draw: cos(4 theta), wavelength 94 mm at r = 60,
    # with a broad radial envelope, 1 mm high
    def uz(x, y, r):
        return dome(r) + 1.0 * np.exp(-((r - 60.0) / 25.0) ** 2) * np.cos(4 * np.arctan2(y, x))
    set_u(shell_fine, uz)
    amp = WrinkleGauge(shell_fine, length=10.0)()
    # a quadratic fit over 10 mm follows a wave of 94 mm to (2 pi L / lambda)^3 / 6-ish, a
    # few percent of its height at most; 0.05 is 5% of the lobes' 1 mm
    assert amp < 0.05


@pytest.mark.parametrize("kind,cell", [("shell", "quadrilateral"), ("shell", "triangle"), ("solid", "hexahedron")])
def test_same_field_same_amplitude_on_two_meshes(kind, cell):
    # a resolved wave (lambda = 2 pi 60 / 24 = 15.7 mm, 6 and 3 Q2 nodes a wavelength)
    uz = wave(0.3, 24)
    amps = []
    for h in (5.0, 2.5):
        p = blank_problem(kind, h, cell)
        set_u(p, uz)
        amps.append(WrinkleGauge(p, length=30.0)())
    # Q2 interpolation of a 15.7 mm wave: relative error (h/lambda)^3 ~ 3% at h = 5 and
    # 0.4% at 2.5 mm; the two measures of the same field agree to their difference, < 4%
    assert amps[1] == pytest.approx(amps[0], rel=0.04)
    # and it sees the 0.3 mm: at lambda/L = 0.52 the local quadratic fit (weights
    # (1 - d^2/L^2)^2) follows the wave by under 1%; 5% leaves room for the interpolation
    assert amps[1] == pytest.approx(0.3, rel=0.05)


def test_plane_blank_has_no_wrinkles():
    p = blank_problem("plane", 10.0, "quadrilateral")
    assert WrinkleGauge(p)() == 0.0


def test_axisymmetric_fit_degenerate_radii_stay_finite():
    """Principle 2, never NaN: points at one or two radii (no cubic spline exists) give
    the mean, and a smooth profile is fitted to the spline's accuracy."""
    from forming.results import _axisymmetric_fit

    assert np.allclose(_axisymmetric_fit(np.full(20, 3.0), np.arange(20.0), 0.1), 9.5)
    two = np.repeat([0.0, 1.0], 5)
    assert np.allclose(_axisymmetric_fit(two, 2 * two, 0.1), 1.0)
    r = np.linspace(0.0, 10.0, 1000)
    # cubic spline, knots every 0.5: error ~ h^4 |z''''| / 384 = 1.6e-4 for sin
    assert np.abs(_axisymmetric_fit(r, np.sin(r), 0.5) - np.sin(r)).max() < 2e-4
