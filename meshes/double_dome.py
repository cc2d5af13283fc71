"""The double-dome benchmark's punch and die (Khan et al. 2010, J. Mater. Process. Technol.
210:378; issue 15's geometry), as triangulated height fields, quarter model.

The punch surface is a graph z = f(x, y) (mm; its nose at z = 0 pointing down, the base
plane at z = 60, the punch's material above):

* the ridge, |x| <= 70: the y-z section z_r(|y|): the flat nose z = 0 to y = Y1, a convex
  R10 fillet, the straight wall z = 1.5 (|y| - 20), a concave R22 fillet to the base plane,
  tangent at |y| = Y4 (Y1 = 14.648, Y4 = 71.774 to 1e-3; exact values below);
* the domes, |x| >= 95: the meridian z_d(rho) about (+-95, 0): the sphere R60 centred at
  z = 60 (its apex on the nose plane) to rho = 57.8, then a concave R22 fillet to the
  base plane, tangent at rho = RHO2 (78.994) (RHO1 = 57.80025, the exact tangency);
* 70 < |x| < 95: the smooth blend f = (1 - s) z_r(|y|) + s z_d(|y|), s = 3t^2 - 2t^3,
  t = (|x| - 70)/25: C1 with both (df/dx = 0 at both ends, as on the ridge and on the
  dome's meridian plane), the nose line y = 0, z = 0 continuing to x = 95;
* beyond the outline, the base plane z = 60.

The die cavity is the punch surface offset by 2.0 mm along its outward (downward) normal,
the punch at its closed position: every die vertex is a punch vertex moved by 2 n (the
convex R10 becomes R12, the concave R22 the die's R20 entry fillet, tangent to the die's
top plane).

Placement (the scene's frame, mm): the die's top plane z = 0, its cavity 60 deep (bottom
z = -60); the punch at the start of its 60 mm stroke, its nose at z = 2 (1 mm above a 1 mm
blank lying on the die), base plane z = 62; closed (nose at z = -58) it leaves the 2 mm
clearance. Quarter model, x >= 0, y >= 0: both meshes reach MARGIN mm beyond the mirror
planes x = 0 and y = 0 so that their open edges are out of the blank's reach; both to the
die plate's edge (470 x 270: x = 235, y = 135): the punch's base plane covers the whole
plate, as a press's upper platen does. Closed, it is 2 mm above the die's top plane, 1 mm
above the top of a flange lying on it: no holder (it never presses a flat flange), but a
flange that lifts off the die meets a plane, not an edge. With the base plane 10 mm beyond
the punch's outline only (as first made), the flange free of a holder bent up around the
R20 entry (up to 19 mm above the die at the blank's ends, 14 mm with the blank's weight)
and wrapped around that open edge from 53.4 mm of stroke (0/90, 15 mm blank): the contact
normal turns by 90 degrees across an edge, and Newton stalled there (|r| 0.7-5.8 N, 30
iterations at every cut, to dtau 1.6e-5).

The (x, y) domain is meshed by gmsh (frontal-Delaunay) with the size from the sagitta
rule h = sqrt(8 delta R) on the smallest radius R within 3 mm (delta = SAGITTA), at most
H_FLAT on the flats; the nodes are lifted onto the surface exactly.
"""

import math
import sys
from pathlib import Path

import gmsh
import numpy as np

HERE = Path(__file__).resolve().parent

R1, R2, RD, SLOPE = 10.0, 22.0, 60.0, 1.5     # convex fillet, concave fillets, dome sphere, wall dz/dy
BASE, CLEARANCE, STROKE = 60.0, 2.0, 60.0
X_RIDGE, X_DOME = 70.0, 95.0
MARGIN = 10.0
SAGITTA, H_FLAT, H_MIN = 0.05, 8.0, 1.5

# exact tangency points: the wall z = SLOPE (y - 20); a unit normal's components
_C = 1.0 / math.hypot(1.0, SLOPE)             # cos of the wall's angle
Y1 = (SLOPE * 20.0 + R1 - R1 / _C) / SLOPE     # the R10 centre (Y1, R1) at R1 above the wall
Y4 = (BASE - R2 + SLOPE * 20.0 + R2 / _C) / SLOPE   # the R22 centre (Y4, BASE - R2) at R2 below it
# the dome's fillet centre: at distance RD + R2 from (0, BASE), at z = BASE - R2
RHO2 = math.sqrt((RD + R2) ** 2 - R2**2)      # 78.994
# the sphere's tangency with the fillet, on the line of the two centres (the 57.8
# is this rounded: a meridian switching at 57.8 has a slope kink of 8e-4 there)
RHO1 = RD * RHO2 / (RD + R2)                  # 57.80025
Z_D1 = BASE - RD * R2 / (RD + R2)             # 43.902


def ridge(y):
    """z_r, dz_r/dy, curvature radius (inf on straight parts) of the ridge section, y >= 0."""
    y = np.asarray(y, float)
    z, dz, rad = np.full_like(y, BASE), np.zeros_like(y), np.full_like(y, np.inf)
    y2 = Y1 + R1 * SLOPE * _C                 # convex fillet to the wall
    y3 = Y4 - R2 * SLOPE * _C                 # the wall to the concave fillet
    a = y <= Y1
    z[a], dz[a] = 0.0, 0.0
    b = (y > Y1) & (y <= y2)
    u = y[b] - Y1
    z[b] = R1 - np.sqrt(R1**2 - u**2)
    dz[b] = u / np.sqrt(R1**2 - u**2)
    rad[b] = R1
    c = (y > y2) & (y <= y3)
    z[c], dz[c] = SLOPE * (y[c] - 20.0), SLOPE
    d = (y > y3) & (y < Y4)
    u = Y4 - y[d]
    z[d] = BASE - R2 + np.sqrt(R2**2 - u**2)
    dz[d] = u / np.sqrt(R2**2 - u**2)
    rad[d] = R2
    return z, dz, rad


def dome(rho):
    """z_d, dz_d/drho, curvature radius of the dome's meridian, rho >= 0."""
    rho = np.asarray(rho, float)
    z, dz, rad = np.full_like(rho, BASE), np.zeros_like(rho), np.full_like(rho, np.inf)
    a = rho <= RHO1
    z[a] = BASE - np.sqrt(RD**2 - rho[a] ** 2)
    dz[a] = rho[a] / np.sqrt(RD**2 - rho[a] ** 2)
    rad[a] = RD
    b = (rho > RHO1) & (rho < RHO2)
    u = RHO2 - rho[b]
    z[b] = BASE - R2 + np.sqrt(R2**2 - u**2)
    dz[b] = u / np.sqrt(R2**2 - u**2)
    rad[b] = R2
    return z, dz, rad


def surface(x, y):
    """f, df/dx, df/dy of the punch (nose at z = 0) at points (x, y), any quadrant."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ax, ay = np.abs(x), np.abs(y)
    sx, sy = np.sign(x), np.sign(y)
    zr, dzr, _ = ridge(ay)
    zs, dzs, _ = dome(ay)                     # the dome's meridian section at x = 95
    rho = np.hypot(np.maximum(ax - X_DOME, 0.0), ay)
    zd, dzd, _ = dome(rho)
    t = np.clip((ax - X_RIDGE) / (X_DOME - X_RIDGE), 0.0, 1.0)
    s, ds = 3 * t**2 - 2 * t**3, 6 * t * (1 - t) / (X_DOME - X_RIDGE)
    f = np.where(ax <= X_RIDGE, zr, np.where(ax >= X_DOME, zd, (1 - s) * zr + s * zs))
    with np.errstate(invalid="ignore", divide="ignore"):
        er = np.where(rho > 0, np.maximum(ax - X_DOME, 0.0) / rho, 0.0)
        ey = np.where(rho > 0, ay / rho, 0.0)
    fx = np.where(ax <= X_RIDGE, 0.0, np.where(ax >= X_DOME, dzd * er, ds * (zs - zr))) * sx
    fy = np.where(ax <= X_RIDGE, dzr, np.where(ax >= X_DOME, dzd * ey, (1 - s) * dzr + s * dzs)) * sy
    return f, fx, fy


def _ridge_radius(y):
    """The ridge section's curvature radius at |y| (scalar; inf on its straight parts)."""
    if Y1 < y <= Y1 + R1 * SLOPE * _C:
        return R1
    if Y4 - R2 * SLOPE * _C < y < Y4:
        return R2
    return math.inf


def _dome_radius(rho):
    """The dome meridian's curvature radius at rho (scalar)."""
    return RD if rho <= RHO1 else (R2 if rho < RHO2 else math.inf)


def radius_near(x, y, reach=3.0):
    """The smallest curvature radius within ``reach`` mm (sampled), for the mesh size."""
    best = math.inf
    for dx in (-reach, 0.0, reach):
        for dy in (-reach, 0.0, reach):
            ax, ay = abs(x + dx), abs(y + dy)
            if ax <= X_RIDGE + reach:
                best = min(best, _ridge_radius(ay))
            if ax >= X_RIDGE - reach:
                best = min(best, _dome_radius(math.hypot(max(ax - X_DOME, 0.0), ay)), _dome_radius(ay))
    return best


def size(x, y):
    R = radius_near(x, y)
    return H_FLAT if math.isinf(R) else min(max(math.sqrt(8 * SAGITTA * R), H_MIN), H_FLAT)


#: the kept files: (x_max, y_max) of the domain, from -MARGIN
PARTS = {
    # the punch's base plane as large as the die's plate: see the module's docstring
    "double-dome/punch.msh": (235.0, 135.0),
    "double-dome/die.msh": (235.0, 135.0),
}


def plane_mesh(x_max, y_max):
    """(points (n, 2), triangles (m, 3)) of the rectangle [-MARGIN, x_max] x [-MARGIN, y_max]."""
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("plane")
        gmsh.model.occ.addRectangle(-MARGIN, -MARGIN, 0.0, x_max + MARGIN, y_max + MARGIN)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.setSizeCallback(lambda dim, tag, x, y, z, lc: size(x, y))
        gmsh.model.mesh.generate(2)
        tags, xyz, _ = gmsh.model.mesh.getNodes()
        _, _, conn = gmsh.model.mesh.getElements(2)
        index = np.zeros(int(tags.max()) + 1, np.int64)
        index[tags.astype(np.int64)] = np.arange(len(tags))
        tri = index[np.asarray(conn[0], np.int64).reshape(-1, 3)]
        P = xyz.reshape(-1, 3)[:, :2]
        # counter-clockwise in (x, y): the lifted triangles' normals point up (+z)
        a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
        cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
        tri[cw] = tri[cw][:, ::-1]
        used = np.unique(tri)
        renum = np.full(len(P), -1, np.int64)
        renum[used] = np.arange(len(used))
        return P[used], renum[tri]
    finally:
        gmsh.finalize()


def lift(part, P):
    """The part's 3D vertices over the plane points P (n, 2), in the scene's frame."""
    f, fx, fy = surface(P[:, 0], P[:, 1])
    X = np.column_stack([P, f + CLEARANCE])   # the punch at the start: nose at z = 2
    if part == "punch":
        return X
    n = np.column_stack([fx, fy, -np.ones_like(f)]) / np.sqrt(1 + fx**2 + fy**2)[:, None]
    closed = X - [0.0, 0.0, STROKE]           # nose at z = -58
    return closed + CLEARANCE * n


def write(path, X, tri, name):
    """A gmsh 4.1 ASCII file of the triangles (one discrete surface, one physical group)."""
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(name)
        s = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, s, np.arange(1, len(X) + 1), X.ravel())
        gmsh.model.mesh.addElementsByType(s, 2, [], (tri + 1).ravel())
        gmsh.model.addPhysicalGroup(2, [s], name=name)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", 0)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


def build(name, path):
    part = Path(name).stem
    P, tri = plane_mesh(*PARTS[name])
    X = lift(part, P)
    # the punch faces down (out of its material, towards the blank), the die up
    write(path, X, tri[:, ::-1] if part == "punch" else tri, part)
    return len(X), len(tri)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    outdir = Path(argv[0]) if argv else HERE
    for name in PARTS:
        n, m = build(name, outdir / name)
        print(f"wrote {outdir / name}: {n} nodes, {m} triangles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
