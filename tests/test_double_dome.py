"""The double-dome benchmark (issue 15, Build item 4): its punch surface as the script
meshes/double_dome.py defines it, and the kinematic (pin-jointed net) drape of it that the
benchmark compares the finite elements with (forming/net_drape.py)."""

import importlib.util
import math

import numpy as np
import pytest

from conftest import ROOT


def load_script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "meshes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


dd = load_script("double_dome")

# the issue's section, solved here from the radii (mm, the punch's frame): the ridge's
# R10 / wall / R22 tangencies, the dome sphere's tangency with its R22 fillet on the line
# of their centres (0, 60) and (RHO2, 38), 60 + 22 apart
_S = math.hypot(1.0, 1.5)
Y1 = (40.0 - 10.0 * _S) / 1.5
Y2 = Y1 + 10.0 * 1.5 / _S
Y4 = (68.0 + 22.0 * _S) / 1.5
Y3 = Y4 - 22.0 * 1.5 / _S
RHO2 = math.sqrt(82.0**2 - 22.0**2)
RHO1 = 60.0 * RHO2 / 82.0


def ridge_section(y):
    """z and dz/dy of the issue's ridge section at y >= 0 (nose, R10, wall, R22, base)."""
    y = np.asarray(y, float)
    u1, u4 = np.clip(y - Y1, 0.0, 10.0), np.clip(Y4 - y, 0.0, 22.0)
    z = np.select([y <= Y1, y <= Y2, y <= Y3, y < Y4],
                  [0.0 * y, 10.0 - np.sqrt(100.0 - u1**2), 1.5 * (y - 20.0), 38.0 + np.sqrt(484.0 - u4**2)], 60.0)
    with np.errstate(divide="ignore"):            # np.select evaluates every branch
        dz = np.select([y <= Y1, y <= Y2, y <= Y3, y < Y4],
                       [0.0 * y, u1 / np.sqrt(100.0 - u1**2), 1.5 + 0.0 * y, u4 / np.sqrt(484.0 - u4**2)], 0.0)
    return z, dz


def dome_meridian(r):
    """z and dz/drho of the issue's dome meridian at rho >= 0 (R60 sphere, R22, base)."""
    r = np.asarray(r, float)
    u = np.clip(RHO2 - r, 0.0, 22.0)
    s = np.sqrt(np.maximum(3600.0 - r**2, 1e-30))
    z = np.select([r <= RHO1, r < RHO2], [60.0 - s, 38.0 + np.sqrt(484.0 - u**2)], 60.0)
    with np.errstate(divide="ignore"):
        dz = np.select([r <= RHO1, r < RHO2], [r / s, u / np.sqrt(484.0 - u**2)], 0.0)
    return z, dz


def near(points, width=2e-3, n=41):
    """Points within +-width of each of ``points`` (where the section changes) and a sweep."""
    return np.concatenate([p + np.linspace(-width, width, n) for p in points])


def test_the_punch_surface_is_the_issues_section_to_its_slope():
    """The script's f and its gradient against the section computed here from the radii:
    on the ridge (x = 0 and x = 40, along y) and on the dome (rays from (95, 0)), densely
    within 2e-3 mm of each tangency and on a sweep. Both are closed forms of the same
    circles and lines: 1e-9 is round-off (the sqrt of 484 - u^2 near the fillets' ends
    loses ~1e-12); the issue's rounded 57.8 for the sphere's tangency (the exact one
    57.80025) put a slope error of up to 8e-4 between the two."""
    y = np.concatenate([near([Y1, Y2, Y3, Y4]), np.linspace(0.0, 100.0, 1001)])
    for x in (0.0, 40.0, -40.0):
        f, fx, fy = dd.surface(np.full_like(y, x), y)
        z, dz = ridge_section(y)
        assert np.abs(f - z).max() < 1e-9 and np.abs(fy - dz).max() < 1e-9 and np.abs(fx).max() == 0.0
    r = np.concatenate([near([RHO1, RHO2]), np.linspace(0.0, 100.0, 1001)])
    for a in np.radians([-80.0, -30.0, 0.0, 45.0, 89.0]):
        f, fx, fy = dd.surface(95.0 + r * np.cos(a), r * np.sin(a))
        z, dz = dome_meridian(r)
        assert np.abs(f - z).max() < 1e-9, np.abs(f - z).max()
        assert np.abs(fx * np.cos(a) + fy * np.sin(a) - dz).max() < 1e-9      # along the ray
        assert np.abs(-fx * np.sin(a) + fy * np.cos(a)).max() < 1e-9           # across it: level


def test_the_punch_surface_is_c1_across_every_tangency():
    """f, df/dx, df/dy continuous across each curve where the section changes (the
    ridge's four tangencies for |x| < 95, the dome's two circles about (95, 0), the
    blend's ends x = 70 and 95): the values at +-1e-9 mm of each curve differ by the
    surface's second derivative times 2e-9 (|f''| <= (1 + 3.6^2)^1.5 / 10 ~ 6 /mm on
    the steepest fillet: 1.2e-8), so 1e-6 is round-off and curvature; the issue's
    rounded 57.8 for the sphere-to-fillet circle gave a slope jump of 8e-4 there."""
    e = 1e-9
    pts = []                                          # (point, unit normal of the curve)
    for x in np.linspace(0.0, 94.0, 48):              # ridge (and blend) section tangencies
        for y in (Y1, Y2, Y3, Y4, RHO1, RHO2):
            pts.append(((x, y), (0.0, 1.0)))
    for a in np.linspace(-math.pi / 2 + 0.01, math.pi / 2 - 0.01, 48):   # the dome's circles
        for r in (RHO1, RHO2):
            pts.append(((95.0 + r * math.cos(a), r * math.sin(a)), (math.cos(a), math.sin(a))))
    for y in np.linspace(0.0, 100.0, 101):            # the blend's ends
        for x in (70.0, 95.0):
            pts.append(((x, y), (1.0, 0.0)))
    p = np.array([q for q, _ in pts])
    n = np.array([m for _, m in pts])
    plus, minus = dd.surface(*(p + e * n).T), dd.surface(*(p - e * n).T)
    for a, b, what in zip(plus, minus, ("f", "df/dx", "df/dy")):
        jump = np.abs(a - b)
        assert jump.max() < 1e-6, (what, jump.max(), p[jump.argmax()])


# ---- the kinematic net (forming/net_drape.py) -------------------------------------------

from forming import net_drape as nd  # noqa: E402


def edge_lengths(net):
    """Every placed segment's length (the net's two yarn families)."""
    X = net.X
    d = np.concatenate([np.linalg.norm(X[1:] - X[:-1], axis=-1).ravel(),
                        np.linalg.norm(X[:, 1:] - X[:, :-1], axis=-1).ravel()])
    return d[np.isfinite(d)]


def cylinder(R):
    """The lower half of a cylinder of radius R about the line y = 0, z = R (axis along x)."""
    def f(x, y):
        s = np.sqrt(R * R - y * y)
        return R - s + 0.0 * x, 0.0 * x, y / s
    return nd.HeightField(f)


@pytest.mark.parametrize("angles", [(0.0, 90.0), (45.0, -45.0), (30.0, 120.0)])
def test_a_net_on_a_plane_is_unsheared(angles):
    """Any net laid on a (tilted) plane keeps its reference angles: the shear is round-off
    (1e-9 degrees: Newton stops at |F| <= 1e-12 L^2), every segment its length."""
    plane = nd.HeightField(lambda x, y: (0.3 * x - 0.2 * y, 0.3 + 0.0 * x, -0.2 + 0.0 * y))
    net = nd.drape(plane, angles, 2.0, (0.0, 40.0, 0.0, 24.0))
    assert np.isfinite(net.shear_deg).sum() > 400
    assert np.nanmax(np.abs(net.shear_deg)) < 1e-9
    assert np.allclose(edge_lengths(net), 2.0, rtol=0, atol=1e-9)


def test_a_net_on_a_cylinder_is_unsheared():
    """A cylinder is developable: the 0/90 net (generators along the axis and round the
    hoop) is exact (1e-9, round-off); the +-45 one is made of helices of equal chords whose
    shear, measured by differences of the nodes over two chords, departs from zero by
    O((L / R)^2) (L = 2, R = 50: 1.6e-3 rad, ~0.1 degree at most; measured 0.02)."""
    net = nd.drape(cylinder(50.0), (0.0, 90.0), 2.0, (0.0, 30.0, 0.0, 60.0))
    assert np.isfinite(net.shear_deg).sum() > 400
    assert np.nanmax(np.abs(net.shear_deg)) < 1e-9
    net = nd.drape(cylinder(50.0), (45.0, -45.0), 2.0, (0.0, 40.0, 0.0, 40.0))
    assert np.isfinite(net.shear_deg).sum() > 400
    assert np.nanmax(np.abs(net.shear_deg)) < 0.1, np.nanmax(np.abs(net.shear_deg))
    assert np.allclose(edge_lengths(net), 2.0, rtol=0, atol=1e-9)


def test_the_first_cell_on_a_sphere_is_the_closed_form():
    """One cell of chords L = 30 on the sphere R = 97 from its lowest point, the generators
    in the planes y = 0 and x = 0 (great circles, angle alpha = 2 asin(L / 2R) from the
    pole): the fourth node on the diagonal plane at the polar angle beta with
    sin(beta) sin(alpha) / sqrt2 + cos(beta) cos(alpha) = cos(alpha), beta = 2 atan2(sin
    alpha / sqrt2, cos alpha). Round-off tolerance (1e-9 R)."""
    R, L = 97.0, 30.0
    net = nd.drape(nd.sphere_cap(R, (0.0, 0.0, R)), (0.0, 90.0), L, (0.0, L, 0.0, L))
    alpha = 2.0 * math.asin(L / (2.0 * R))
    beta = 2.0 * math.atan2(math.sin(alpha) / math.sqrt(2.0), math.cos(alpha))
    c = R * math.sin(beta) / math.sqrt(2.0)
    expect = {(1, 0): (R * math.sin(alpha), 0.0, R - R * math.cos(alpha)),
              (0, 1): (0.0, R * math.sin(alpha), R - R * math.cos(alpha)),
              (1, 1): (c, c, R - R * math.cos(beta))}
    for (i, j), x in expect.items():
        assert np.allclose(net.X[net.n1 + i, net.n2 + j], x, rtol=0, atol=1e-9 * R), (i, j)


def spherical_patch_area(net, ia, jb, centre):
    """Area / R^2 of the sphere's polygon through the net's boundary nodes of the patch
    [0, ia] x [0, jb] (great-circle edges; a fan of triangles from node (0, 0), each's
    excess by Van Oosterom and Strackee's formula)."""
    idx = ([(i, 0) for i in range(ia + 1)] + [(ia, j) for j in range(1, jb + 1)]
           + [(i, jb) for i in range(ia - 1, -1, -1)] + [(0, j) for j in range(jb - 1, 0, -1)])
    V = np.array([net.X[net.n1 + i, net.n2 + j] for i, j in idx]) - centre
    V /= np.linalg.norm(V, axis=1)[:, None]
    a = V[0]
    return abs(sum(2.0 * math.atan2(a @ np.cross(b, c), 1.0 + a @ b + b @ c + c @ a)
                   for b, c in zip(V[1:-1], V[2:])))


def test_the_net_on_a_sphere_obeys_hazzidakis():
    """A Chebyshev net's angle w between its yarns obeys w_uv = -K sin w (Hazzidakis): over
    the patch [0, a] x [0, b] from the pole, the curvature integral K A = A / R^2 is
    -(w(a,b) - w(a,0) - w(0,b) + w(0,0)) = gamma(a, b), the shear being zero on the
    symmetric generators and at the pole: the net's shear at (a, b) equals the area of its
    patch over R^2, a closed form computed here from the nodes' great-circle polygon.
    The discrete net approaches the smooth one as L^2: measured differences 2.3e-3,
    5.7e-4, 1.4e-4 degree at (60, 60) for L = 4, 2, 1 (ratio 4), so 2e-3 at L = 2. The
    net is symmetric about the diagonal and its generators stay on y = 0 and x = 0."""
    R, L = 97.0, 2.0
    centre = np.array([0.0, 0.0, R])
    net = nd.drape(nd.sphere_cap(R, centre), (0.0, 90.0), L, (0.0, 60.0, 0.0, 60.0))
    for a, b in [(40.0, 40.0), (60.0, 20.0), (20.0, 60.0), (60.0, 60.0)]:
        ia, jb = int(a / L), int(b / L)
        gamma = net.shear_deg[net.n1 + ia, net.n2 + jb]
        assert abs(gamma - math.degrees(spherical_patch_area(net, ia, jb, centre))) < 2e-3, (a, b, gamma)
    g = net.shear_deg[net.n1:, net.n2:]
    assert np.allclose(g, g.T, rtol=0, atol=1e-9)
    assert np.abs(net.X[:, net.n2, 1]).max() < 1e-12 and np.abs(net.X[net.n1, :, 0]).max() < 1e-12


@pytest.fixture(scope="module")
def dome_nets():
    surface = nd.HeightField(dd.surface, offset=1.0)
    return {a: nd.drape(surface, a, 5.0, (0.0, 235.0, 0.0, 135.0)) for a in ((0.0, 90.0), (45.0, -45.0))}


def test_the_double_dome_net(dome_nets):
    """The 0/90 net of the double dome (5 mm segments, over the quarter blank): inextensible
    (every segment 5 mm to 1e-9), its generators on the mirror planes (round-off), and
    unsheared on the ridge (an extruded section, developable: the nodes whose cells see
    only |x| <= 70, 1e-9); the +-45 net symmetric about y = 0: its shear at (x, y) that at
    (x, -y) (the mirror swaps the yarns, i and j), to 1e-9 (Newton's 1e-12 L^2 and the
    nodes' differences)."""
    net = dome_nets[(0.0, 90.0)]
    assert np.allclose(edge_lengths(net), 5.0, rtol=0, atol=1e-9)
    assert np.abs(net.X[:, net.n2, 1]).max() < 1e-9 and np.abs(net.X[net.n1, :, 0]).max() < 1e-9
    ref = net.reference
    ridge = (np.abs(ref[..., 0]) <= 60.0) & (ref[..., 1] >= 0) & (ref[..., 1] <= 135.0)
    assert ridge.sum() > 300 and np.abs(net.shear_deg[ridge]).max() < 1e-9
    net = dome_nets[(45.0, -45.0)]
    assert np.allclose(edge_lengths(net), 5.0, rtol=0, atol=1e-9)
    pts = np.array([[x, y] for x in np.arange(5.0, 200.0, 7.3) for y in np.arange(3.0, 120.0, 6.1)])
    # the mirror swaps the indices: both within the nodes of central differences
    st = np.abs(pts @ np.column_stack([net.a1, net.a2])) / net.length
    pts = pts[st.max(axis=1) < min(net.n1, net.n2) - 1]
    g, gm = net.shear_at(pts), net.shear_at(pts * [1.0, -1.0])
    ok = np.isfinite(g) & np.isfinite(gm)
    assert ok.sum() > 300 and np.abs(g[ok] - gm[ok]).max() < 1e-9, np.abs(g[ok] - gm[ok]).max()


# ---- the finite-element scenes (need shape = "mesh" tools, issue 15 Build item 2) -------

def _mesh_tools():
    from forming.tools import TOOL_SHAPES

    return "mesh" in TOOL_SHAPES


needs_mesh_tools = pytest.mark.skipif(not _mesh_tools(), reason='shape = "mesh" tools are not on this branch yet')


@needs_mesh_tools
@pytest.mark.parametrize("name", ["double-dome", "double-dome-45"])
def test_the_double_dome_demos_validate(name):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "forming", "validate", str(ROOT / "demos" / f"{name}.toml")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.slow
@needs_mesh_tools
def test_the_double_dome_first_increments(tmp_path):
    """The 0/90 scene on a coarse blank (30 mm), its first 3 mm: every increment converges;
    the blank, under its weight (blank.areal_mass, applied over the first nominal
    increment), sags into the die's cavity ahead of the punch: its centre is never above
    the punch's flat nose (|x| <= 95, |y| <= 14.6; the mid-surface contact, gap = nose -
    (0.5 + uz) - t/2, up to the punch's largest penetration), and sags about 8 mm, beyond
    the nose's 3 mm: the punch never touches it. While it sags the pseudo-viscous
    stabilization carries part of its weight; settled, the die carries the whole weight,
    q x 470 x 270 mm (the mirror planes carry no vertical force), to 5e-4: the solver's
    atol is 1e-5 N on a 0.75 N weight, but the last increment still sags the centre by
    0.015 mm and the stabilization holds 1.2e-4 of the weight against it (measured: 1.5e-3
    at 0.064 mm of sag per increment, in proportion)."""
    import forming
    from forming.results import read_history
    from forming.weight import pressure

    scene = forming.Scene.load(ROOT / "demos" / "double-dome.toml", overrides={
        "blank.mesh_size": 30.0, "tools.punch.motion": [0.0, 0.0, -3.0], "process.steps": 6,
        "output.images": False, "output.checkpoint_every": 0})
    weight = pressure(scene.data["blank"]["areal_mass"]) * 470.0 * 270.0
    result = forming.run(scene, out=tmp_path / "run")
    assert result.converged
    rows = read_history(tmp_path / "run" / "history.csv")
    assert rows[-1]["stroke_mm"] == pytest.approx(3.0)
    loaded = [r for r in rows if r["time_fraction"] >= 1.0 / 6.0 - 1e-12]   # the whole weight on (1 / steps)
    assert len(loaded) >= 2
    for r in loaded:
        travel = r["stroke_mm"] - 1.0
        assert r["probe0_uz_mm"] <= -travel + r["punch_penetration_mm"] + 1e-9, r
        assert r["punch_force_N"] == 0.0, r          # the sagged blank is ahead of the nose
        # the stabilization resists the sag, it never pushes: the die carries at most the weight
        assert r["die_force_N"] <= weight * (1.0 + 1e-4), r
    # settled (the centre moved 0.015 mm in the last increment, of its 8 mm sag): the weight
    assert abs(rows[-1]["probe0_uz_mm"] - rows[-2]["probe0_uz_mm"]) < 0.05
    assert rows[-1]["die_force_N"] == pytest.approx(weight, rel=5e-4)
