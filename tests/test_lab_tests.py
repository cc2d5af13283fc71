"""The lab tests that calibrate fabric models: picture frame and bias extension.

References are independent of the code: the picture-frame force computed by hand from
the input shear curve and the frame's kinematics, and the three-zone kinematics of the
bias extension (Cao et al. 2008).
"""

import math

import numpy as np
import pytest

from conftest import ROOT, assert_partitions_agree, read_history, run_mpi

import forming

def tau_of(gamma_deg, curve):
    """The input picture-frame curve, linear between its points."""
    return np.interp(gamma_deg, curve["angle"], curve["stress"])


def frame_force(gamma_deg, L, t, curve):
    """Hand calculation: W = t L^2 int tau dgamma, delta = sqrt(2) L (cos g/2 + sin g/2 - 1),
    F = dW/ddelta = tau t L^2 / (d delta/d gamma)."""
    g = np.radians(gamma_deg)
    ddelta = math.sqrt(2.0) * L * 0.5 * (np.cos(g / 2) - np.sin(g / 2))
    return tau_of(gamma_deg, curve) * t * L**2 / ddelta


@pytest.mark.parametrize("kinematics", ["plane", "solid", "shell"])
def test_picture_frame_force_follows_the_shear_curve(tmp_path, kinematics):
    over = {"output.images": False}
    name = "picture-frame-shell.toml" if kinematics == "shell" else "picture-frame.toml"
    if kinematics == "solid":
        over.update({"blank.kinematics": "solid", "blank.cell": "hexahedron", "material.K_ts": 1.0,
                     "material.K_c": 10.0})
    scene = forming.Scene.load(ROOT / "demos" / name, overrides=over)
    r = forming.run(scene, out=tmp_path / "out")
    assert r.converged
    g = r.history["probe0_shear_deg"]
    F = r.history["perimeter_reaction_N"]
    L, t = scene["blank"]["size"][0], scene["blank"]["thickness"]
    # the imposed shear is reached exactly (homogeneous pure shear, yarns unstretched)
    np.testing.assert_allclose(g, 50.0 * r.history["time_fraction"], atol=1e-9)
    expected = frame_force(g[1:], L, t, scene["material"]["shear"])
    # issue criterion: within 1% from 0 to 50 degrees; the discrete solution is the exact
    # homogeneous one, so the difference is the Newton tolerance
    np.testing.assert_allclose(F[1:], expected, rtol=1e-2)
    assert np.max(np.abs(F[1:] / expected - 1)) < 1e-6
    if kinematics == "shell":
        # the sheet stays flat: nothing loads it out of its plane (round-off only)
        assert np.max(np.abs(r.history["probe0_uz_mm"])) < 1e-9


def test_picture_frame_glass_matches_the_benchmark_order():
    """The glass set's normalised shear force F_sh = tau t / cos(gamma) is 0.015 N/mm at 30
    degrees, the order of the international benchmark (Cao et al. 2008)."""
    scene = forming.Scene.load(ROOT / "demos" / "picture-frame.toml")
    t = scene["blank"]["thickness"]
    f_sh = tau_of(30.0, scene["material"]["shear"]) * t / math.cos(math.radians(30.0))
    assert 0.010 < f_sh < 0.020, f_sh


def three_zone_shear(d, L0):
    return 90.0 - 2.0 * np.degrees(np.arccos((L0 + d) / (math.sqrt(2.0) * L0)))


def pin_jointed_net_shear(H, W, d, n=60):
    """The shear field (degrees, a function of the reference x, y) of the bias extension of
    an inextensible pin-jointed net with the shear energy 1/2 K sin^2(gamma): an independent
    semi-analytical reference, no finite elements.

    With s1, s2 the reference coordinates along the yarns D1 = (1, 1)/sqrt2, D2 = (1, -1)/sqrt2,
    inextensible yarns make a Chebyshev net: phi,1 and phi,2 unit vectors, and phi,12 = phi,21
    makes the rotation of the D1 yarns a function theta1(s1) alone and that of the D2 yarns
    theta2(s2) alone; the shear is gamma = theta1(s1) + theta2(s2). The clamps x = +-H/2 fix
    theta = 0 for |s| > c = (H - W)/(2 sqrt2); by the two mirror symmetries theta1 = theta2 =
    theta(s), even. The clamp displacement is d = 2 int_{-c}^{c} (cos(pi/4 - theta) - cos(pi/4))
    ds, and theta minimises int_R sin^2(theta(s1) + theta(s2)) over the specimen R:
    |s1 + s2| <= H/sqrt2, |s1 - s2| <= W/sqrt2 (midpoint rule on n cells of [-c, c], the cell
    areas cut by R exactly to 1/64). For H/W = 2 every D1 yarn of [-c, c] has the same length
    in zone A (2c) and in B, and the minimiser is the uniform three-zone field; for H/W > 2
    the yarns near the centre cross more of zone A, and it is not: the centre is sheared
    less (25.7 degrees where the three-zone kinematics gives 30 at H/W = 3).
    """
    from scipy.optimize import minimize

    r2 = math.sqrt(2.0)
    c = (H - W) / (2.0 * r2)
    h = 2.0 * c / n
    s = -c + h * (np.arange(n) + 0.5)
    sub = (np.arange(8) + 0.5) / 8 * h - h / 2
    S1 = s[:, None, None, None] + sub[None, None, :, None]
    S2 = s[None, :, None, None] + sub[None, None, None, :]
    wA = ((np.abs(S1 + S2) <= H / r2) & (np.abs(S1 - S2) <= W / r2)).mean(axis=(2, 3)) * h * h
    # zone B: the D2 yarns of s1 outside [-c, c] (clamped, theta2 = 0), both families alike
    lo, hi = s - W / r2, s + W / r2
    wB = (hi - lo - np.clip(np.minimum(hi, c) - np.maximum(lo, -c), 0.0, None)) * h
    p4 = math.pi / 4

    def energy_of(t):
        return (wA * np.sin(t[:, None] + t[None, :]) ** 2).sum() + 2.0 * (wB * np.sin(t) ** 2).sum()

    t0 = np.full(n, math.radians(three_zone_shear(d, H - W)) / 2.0)
    e0 = energy_of(t0)

    def energy(t):            # scaled to 1 at the three-zone field for the optimiser
        return energy_of(t) / e0

    def grad(t):
        g = wA * np.sin(2.0 * (t[:, None] + t[None, :]))
        return (g.sum(axis=0) + g.sum(axis=1) + 2.0 * wB * np.sin(2.0 * t)) / e0

    cons = {"type": "eq", "fun": lambda t: 2.0 * h * (np.cos(p4 - t) - math.cos(p4)).sum() - d,
            "jac": lambda t: 2.0 * h * np.sin(p4 - t)}
    res = minimize(energy, t0, jac=grad, constraints=[cons], method="SLSQP",
                   options={"maxiter": 1000, "ftol": 1e-14})
    assert res.success, res.message
    theta = res.x

    def gamma(x, y):
        def th(t):
            return np.where(np.abs(t) < c, np.interp(t, s, theta), 0.0)
        return np.degrees(th((x + y) / r2) + th((x - y) / r2))

    gamma.energy, gamma.uniform_energy = res.fun * e0, e0
    return gamma


@pytest.mark.parametrize("hw", [2.0, 3.0])
def test_pin_jointed_net_reference(hw):
    """The reference itself: for H/W = 2 the net's minimiser is the three-zone kinematics;
    for H/W = 3 the uniform zone A is not the minimiser (a lower energy with the same d)."""
    W, H = 100.0, hw * 100.0
    L0 = H - W
    d = math.sqrt(2.0) * L0 * math.cos(math.radians(30.0)) - L0
    net = pin_jointed_net_shear(H, W, d)
    centre = float(net(0.0, 0.0))
    if hw == 2.0:
        # the optimiser's tolerance (ftol 1e-14 on the scaled energy) leaves ~1e-6 degree
        assert abs(centre - 30.0) < 1e-4, centre
        assert abs(net.energy / net.uniform_energy - 1.0) < 1e-10
    else:
        assert net.energy < net.uniform_energy * (1.0 - 1e-3), (net.energy, net.uniform_energy)
        # measured 25.76 (n = 60) and 25.72 (n = 80): the centre sits on theta's kink at s = 0
        assert 25.0 < centre < 26.5, centre


def zone_a_probes(H, W, step=3.7, margin=10.0):
    """Reference points inside zone A of the quarter, ``margin`` mm off its boundary."""
    L0 = H - W
    return [[x, y] for x in np.arange(1.0, H / 2, step) for y in np.arange(1.0, W / 2, step)
            if x + y < L0 / 2 - margin]


def zone_a_grid(H, W, rows=8):
    """Cell centres of a square grid (W / 2 / rows mm) over all of zone A of the quarter:
    their mean is the zone's area-mean shear to the grid's resolution."""
    s = W / 2 / rows
    L0 = H - W
    return [[(i + 0.5) * s, (j + 0.5) * s] for i in range(int(H / 2 / s)) for j in range(rows)
            if (i + j + 1.0) * s < L0 / 2]


#: the bias extension's yarns in the tests below, K_el/K_sh = 1e4 (the demos' is 1e6): what
#: their measured figures are for, the softest yarns that pass for nearly inextensible
K_EL_1E4 = 1.0e3


def run_bias(tmp_path, kinematics, hw, h, extra_probes, zone_c=(95.0, 25.0)):
    W = 100.0
    H = hw * W
    L0 = H - W
    d30 = math.sqrt(2.0) * L0 * math.cos(math.radians(30.0)) - L0   # ideal shear 30 degrees
    over = {"blank.size": [H, W], "blank.mesh_size": h, "output.images": False, "process.steps": 6,
            "boundary.x_max.displacement": [d30 / 2, 0.0, 0.0], "material.K_el": K_EL_1E4,
            "output.probes": [[0.0, 0.0], list(zone_c)] + extra_probes}
    if kinematics == "solid":
        # one layer of hexahedra, the probes on the mid-plane; soft transverse terms
        over.update({"blank.kinematics": "solid", "blank.cell": "hexahedron", "material.K_ts": 0.1,
                     "material.K_c": 1.0,
                     "output.probes": [[p[0], p[1], 0.5] for p in over["output.probes"]]})
    name = "bias-extension-shell.toml" if kinematics == "shell" else "bias-extension.toml"
    scene = forming.Scene.load(ROOT / "demos" / name, overrides=over)
    r = forming.run(scene, out=tmp_path / "out")
    assert r.converged
    return r, L0


@pytest.mark.parametrize("kinematics,h", [("plane", 2.5), ("solid", 2.5), ("shell", 5.0)])
def test_bias_extension_three_zones(tmp_path, kinematics, h):
    """H/W = 2, K_el/K_sh = 1e4: the central zone follows the three-zone kinematics within
    1 degree up to 30 degrees, uniformly over the zone, and the zones at the clamps stay
    unsheared.

    Measured (Q2, 2x2 points on the yarn tension with hourglass control): central shear
    29.99, 29.57, 29.37 degrees at 5, 2.5, 1.25 mm for the ideal 30. The shortfall is the
    yarns' finite stiffness, not the element: on a yarn-aligned (criss-cross) P2 mesh at
    full integration the centre is 29.30, 29.86, 29.98 at K_el/K_sh = 1e4, 1e5, 1e6 (the
    nearly inextensible yarns stretch where the zones meet at the clamp and at zone C's apex).
    """
    W, H = 100.0, 200.0
    zone_a = zone_a_probes(H, W)
    r, L0 = run_bias(tmp_path, kinematics, 2.0, h, zone_a)
    d = 2 * r.history["stroke_mm"]
    ideal = three_zone_shear(d, L0)
    assert np.all(ideal <= 30.0 + 1e-6)
    # the criterion: within 1 degree up to 30 degrees, at the centre and for the
    # mean over zone A; the zone is uniform to within 1 degree (its spread at every step)
    zone = np.array([r.history[f"probe{k}_shear_deg"] for k in range(2, 2 + len(zone_a))])
    assert np.max(np.abs(r.history["probe0_shear_deg"] - ideal)) < 1.0
    assert np.max(np.abs(zone.mean(axis=0) - ideal)) < 1.0, zone.mean(axis=0) - ideal
    assert np.max(zone.max(axis=0) - zone.min(axis=0)) < 1.0, zone.max(axis=0) - zone.min(axis=0)
    # zone C at the clamps stays unsheared (below 0.2% of the central shear)
    assert np.max(np.abs(r.history["probe1_shear_deg"])) < 2e-3 * np.max(r.history["probe0_shear_deg"])
    assert_flat(r, kinematics)


def assert_flat(r, kinematics):
    """A shell in in-plane loading stays in its plane (round-off: 1e-9 mm on 100 mm)."""
    if kinematics == "shell":
        uz = [r.history[c] for c in r.history if c.endswith("_uz_mm")]
        assert np.max(np.abs(uz)) < 1e-9


def energy_balance_force(d, H, W, t, tau):
    """The clamp force of the bias extension that the input shear law ``tau`` (MPa, of gamma
    in radians) must give by the three-zone energy balance (Cao et al. 2008, the energy
    method behind their normalised shear force, Eq. 14 and 18).

    Nearly inextensible yarns split the specimen (H x W, thickness t) into zone A of area
    A_A = W (H - 3W/2), sheared by gamma; the zones B, of total area A_B = W^2, by gamma/2;
    and the zones C at the clamps (W^2/2), unsheared. The clamps' separation d sets gamma:
    cos(pi/4 - gamma/2) = (L0 + d)/(sqrt2 L0), L0 = H - W, so d d/d gamma = L0/2 (cos(gamma/2)
    - sin(gamma/2)). The clamp force's power is the rate of the shear energy (tau = dW/dgamma
    per unit reference volume, the energy conjugate of gamma):

        F dd = t (A_A tau(gamma) + A_B tau(gamma/2) / 2) dgamma.

    With the normalised shear force F_sh = tau t / cos(gamma) (the picture frame's
    normalisation, F_sh = F_frame L / (2 A cos Phi): forming.materials.fabric) this is Cao
    et al.'s relation

        F_sh(gamma) = [(H/W - 1) F (cos(gamma/2) - sin(gamma/2)) - W F_sh(gamma/2) cos(gamma/2)]
                      / ((2H - 3W) cos(gamma)),

    read here the other way: F from the input F_sh, no finite elements.
    """
    L0 = H - W
    g = np.radians(three_zone_shear(d, L0))
    A_A, A_B = W * (H - 1.5 * W), W * W
    return t * (A_A * tau(g) + 0.5 * A_B * tau(g / 2)) / (0.5 * L0 * (np.cos(g / 2) - np.sin(g / 2)))


@pytest.mark.parametrize("model,h", [("interlock", 5.0), ("fabric", 2.5)])
def test_bias_extension_force_follows_the_energy_balance(tmp_path, model, h):
    """H/W = 2 up to 30 degrees: the clamp force (x_max_reaction_N, the full specimen's)
    against :func:`energy_balance_force` of the scene's shear law at the three-zone shear of
    each step's clamp separation, within 3 % (the issue's criterion) at every step from the
    first. The laws: the interlock's 1/2 K_sh sin^2(gamma) (tau = K_sh sin(gamma)
    cos(gamma), K_el/K_sh = 1e4), and the glass fabric's tabulated picture-frame curve
    (demos/picture-frame.toml: piecewise linear, stiffening past 30 degrees; its yarns'
    toe modulus is 5e4 times its initial shear modulus).

    Measured (plane, Q2, quarter): interlock +0.53 % at the first step falling to -0.01 % at
    30 degrees on 5 mm (+2.8 % on 10 mm); fabric +2.4 % at 30 degrees on 5 mm, +0.29 % at
    most on 2.5 mm. The differences are the finite elements' zones, which are not sharp (a
    transition layer of about a cell between them, sheared between gamma/2 and gamma, and
    zone A sheared 30.4 degrees on the fabric's 5 mm mesh where its curve's slope doubles),
    and the yarns' small stretch; they fall with the mesh, so no early stage is left out.
    """
    import tomllib

    W, H = 100.0, 200.0
    L0 = H - W
    d30 = math.sqrt(2.0) * L0 * math.cos(math.radians(30.0)) - L0
    raw = tomllib.loads((ROOT / "demos" / "bias-extension.toml").read_text())
    raw["material"]["K_el"] = K_EL_1E4
    if model == "fabric":
        raw["material"] = tomllib.loads((ROOT / "demos" / "picture-frame.toml").read_text())["material"]
    over = {"blank.size": [H, W], "blank.mesh_size": h, "output.images": False, "process.steps": 6,
            "boundary.x_max.displacement": [d30 / 2, 0.0, 0.0], "output.probes": [[0.0, 0.0]]}
    scene = forming.Scene.from_dict(raw, ROOT / "demos", over)
    r = forming.run(scene, out=tmp_path / "out")
    assert r.converged
    m = scene["material"]
    if model == "fabric":
        def tau(g):
            return tau_of(np.degrees(g), m["shear"])
    else:
        def tau(g):
            return m["K_sh"] * np.sin(g) * np.cos(g)
    d = 2 * r.history["stroke_mm"]
    assert abs(three_zone_shear(d[-1], L0) - 30.0) < 1e-9
    expected = energy_balance_force(d[1:], H, W, scene["blank"]["thickness"], tau)
    F = r.history["x_max_reaction_N"][1:]
    assert np.max(np.abs(F / expected - 1.0)) < 0.03, F / expected - 1.0


@pytest.mark.parametrize("kinematics", ["plane", "solid", "shell"])
def test_bias_extension_long_specimen_follows_the_net(tmp_path, kinematics):
    """H/W = 3, K_el/K_sh = 1e4, up to the three-zone kinematics' 30 degrees: the shear over
    zone A (10 mm off its edges) follows the inextensible pin-jointed net
    (:func:`pin_jointed_net_shear`) within 0.6 degree at every step and every probe, and zone C
    stays unsheared; the zone's mean shear (its area mean) follows the three-zone kinematics
    within 1 degree (the issue's criterion for the central zone's shear angle).

    For H/W = 3 the three-zone kinematics is not this model's answer point by point: the net's own minimiser
    shears the centre by 25.7 degrees where the kinematics gives 30 (zone A from 25.7 to
    33.8), and the finite elements agree with the net, not with the kinematics: on a
    yarn-aligned criss-cross P2 mesh at full integration and K_el/K_sh = 1e6 within 0.12
    degrees of the net over zone A; with Q2 and the hourglass-controlled reduced yarn
    tension at K_el/K_sh = 1e4 on this test's 5 mm mesh within 0.107 (plane, solid) and
    0.106 degrees (shell) at the probes, the largest at 30 degrees (without the hourglass
    control zone A carried a +-3 degree oscillation of the mesh's period). Tolerance:
    0.6 degree, twice the README's claim of 0.3 (the issue's accuracy was 1 degree); the
    measured differences are the finite yarn stiffness and the mesh.
    """
    W, H = 100.0, 300.0
    zone_a = zone_a_probes(H, W, step=7.4)
    grid = zone_a_grid(H, W)
    # zone C is the triangle (100, 0), (150, +-50): the probe near its centroid
    r, L0 = run_bias(tmp_path, kinematics, 3.0, 5.0, zone_a + grid, zone_c=(135.0, 10.0))
    d = 2 * r.history["stroke_mm"]
    ideal = three_zone_shear(d, L0)
    assert np.all(ideal <= 30.0 + 1e-6)
    pts = np.array([[0.0, 0.0]] + zone_a)
    fe = np.array([r.history["probe0_shear_deg"]] + [r.history[f"probe{k}_shear_deg"]
                                                      for k in range(2, 2 + len(zone_a))])
    fe_grid = np.array([r.history[f"probe{k}_shear_deg"]
                        for k in range(2 + len(zone_a), 2 + len(zone_a) + len(grid))])
    gx, gy = np.array(grid).T
    for step in range(1, len(d)):
        net = pin_jointed_net_shear(H, W, d[step])
        ref = net(pts[:, 0], pts[:, 1])
        assert np.max(np.abs(fe[:, step] - ref)) < 0.6, (step, fe[:, step] - ref)
        # the zone's mean: measured 29.47 (plane, solid, shell) for 30 at the last step, the
        # net's own mean on the same grid 29.48 (its pointwise field spans 25.7 to 33.8; the
        # mean is below 30 because the least-sheared yarns, at the centre, cross the most of
        # zone A). Tolerance 1 degree, the issue's. Against the net's mean: measured within
        # 0.05 degree at every step; 0.2 leaves room for the mesh and the yarns' stretch,
        # which reach 0.58 degree point by point at the zone's kinks and average out
        assert abs(fe_grid[:, step].mean() - ideal[step]) < 1.0, (step, fe_grid[:, step].mean(), ideal[step])
        assert abs(fe_grid[:, step].mean() - net(gx, gy).mean()) < 0.2, step
    # zone C at the clamps stays unsheared: below 1% of the central shear. Its residual
    # shear is the yarns' elastic stretch (measured at the probe: 0.11 degrees, 0.43%, at
    # K_el/K_sh = 1e4; 0.03 degrees at 1e5), the net's is exactly zero
    assert np.max(np.abs(r.history["probe1_shear_deg"])) < 1e-2 * np.max(r.history["probe0_shear_deg"])
    assert_flat(r, kinematics)


@pytest.mark.mpi
@pytest.mark.parametrize("scene_file,sets", [
    ("picture-frame.toml", ["output.images=false", "process.steps=5"]),
    ("bias-extension.toml", ["output.images=false", "blank.mesh_size=5", "process.steps=5"]),
    ("tension-glass.toml", ["output.images=false", "process.steps=5"]),
    ("tension-interlock.toml", ["output.images=false"]),
    ("picture-frame-shell.toml", ["output.images=false", "process.steps=5"]),
    ("bias-extension-shell.toml", ["output.images=false", "blank.mesh_size=5", "process.steps=5"]),
])
def test_lab_tests_mpi_match_serial(tmp_path, scene_file, sets):
    path = ROOT / "demos" / scene_file
    serial = forming.run(forming.Scene.load(path, overrides=sets), out=tmp_path / "serial")
    assert serial.converged
    run_mpi(["run", path, "--out", tmp_path / "mpi", "--quiet", *sum((["--set", s] for s in sets), [])])
    # the criterion, 1e-8 of each column's scale
    assert_partitions_agree(read_history(tmp_path / "serial" / "history.csv"),
                            read_history(tmp_path / "mpi" / "history.csv"), rtol=1e-8)


@pytest.mark.parametrize("scene_file", ["tension-glass.toml", "tension-interlock.toml"])
def test_uniaxial_tension_follows_the_input_law(tmp_path, scene_file):
    """Tension along the warp: the yarn's nominal stress from the input (the fabric's
    piecewise-linear curve, or K_el eps for the interlock) times the full cross-section;
    the weft and the shear carry nothing, so the state is homogeneous and exact."""
    scene = forming.Scene.load(ROOT / "demos" / scene_file, overrides={"output.images": False})
    r = forming.run(scene, out=tmp_path / "out")
    assert r.converged
    m = scene["material"]
    L, W = scene["blank"]["size"]
    t = scene["blank"]["thickness"]
    eps = r.history["stroke_mm"] / (L / 2)
    if m["model"] == "fabric":
        sigma = np.interp(eps, m["tension"]["strain"], m["tension"]["stress"])
    else:
        sigma = m["K_el"] * eps
    # the homogeneous state is in the element space: Newton's tolerance only
    np.testing.assert_allclose(r.history["x_max_reaction_N"][1:], sigma[1:] * W * t, rtol=1e-6)
    assert_flat(r, scene["blank"]["kinematics"])
