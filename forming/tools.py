"""Analytic rigid tools: signed distance and outward normal, in UFL and numpy.

Every tool is a fixed shape moved by a translation ``t`` (the *offset*): the
gap of a point x is the signed distance d(x - t) of the untranslated shape,
> 0 outside the tool, and the normal is its gradient, the unit outward normal
of the tool at the closest point (it points from the tool towards x).

The UFL forms (:meth:`Tool.gap`, :meth:`Tool.normal`) take the current point
x as a UFL 3-vector (e.g. ``X + u``) and read the translation from the
:class:`dolfinx.fem.Constant` ``tool.offset`` created by :meth:`Tool.attach`,
so that a moving tool costs no recompilation; the numpy twins
(:meth:`Tool.gap_np`, :meth:`Tool.normal_np`) evaluate the same formulas.

Region switches are ``ufl.conditional`` on the Voronoi regions of the
surface's pieces; the distance is exact everywhere (not only near the
surface) and C1 across the switches wherever it is differentiable. Radii
(distances to an axis or a centre) are regularised as sqrt(r² + ε²),
ε = :data:`RADIUS_EPS`, so that no derivative divides by zero on an axis;
this shifts the distance by at most ε²/(2r), and by ε on the axis itself.
"""

import inspect
from pathlib import Path
from typing import NamedTuple

import numpy as np
import ufl
from dolfinx import default_scalar_type, fem

from forming.schema import Key

RADIUS_EPS = 1e-9
"""mm; regularisation of radii, sqrt(r² + ε²)."""

SURFACES = ("curved", "flat")
"""A mesh tool's ``surface``: its gap against Nagata patches or the flat triangles."""


def _unit(vector, what):
    vector = np.asarray(vector, dtype=float).reshape(3)
    length = np.linalg.norm(vector)
    if not length > 0.0:
        raise ValueError(f"{what} must be a non-zero 3-vector, got {vector.tolist()}")
    return vector / length


def _point(vector):
    return np.asarray(vector, dtype=float).reshape(3)


def _positive(value, what, allow_zero=False):
    value = float(value)
    if not (value >= 0.0 if allow_zero else value > 0.0):
        raise ValueError(f"{what} must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return value


def _safe_norm_ufl(v):
    return ufl.sqrt(ufl.dot(v, v) + RADIUS_EPS**2)


def _safe_norm_np(v):
    return np.sqrt(np.einsum("ij,ij->i", v, v) + RADIUS_EPS**2)


class Tool:
    """A rigid tool: a shape translated by ``offset``, driven by ``motion`` or ``force``.

    ``motion`` is the prescribed total displacement (mm), ramped by the process;
    ``force`` the target total force on the full blank (N) under force control.
    ``direction`` (unit) is the way the tool advances into the blank: along a
    non-zero ``motion``, otherwise the shape's ``approach`` direction (the
    normal of a plane or ring, the axis of a hemisphere). Under force control
    the tool is pushed along ``direction``; its force is reported along it,
    positive when the blank resists.
    """

    shape = ""
    #: the keys of a [[tools]] entry besides ``name``, ``shape`` and the shape's ``KEYS``
    #: (forming.schema; neither motion nor force: a fixed tool)
    DRIVE_KEYS = {"motion": Key("vector", None, n=3, unit="mm", doc="total displacement, ramped by the process"),
                  "force": Key("positive", None, unit="N", doc="target force on the full blank (force control)")}
    #: the shape's own keys
    KEYS: dict = {}
    #: whether a ``force`` may push the tool (along its approach direction)
    force_control = False

    def __init__(self, name, approach, motion=None, force=None):
        if motion is not None and force is not None:
            raise ValueError(f"tool {name!r}: give either motion or force, not both")
        self.name = name
        self.motion = None if motion is None else _point(motion)
        self.force = None if force is None else float(force)
        if self.motion is not None and np.linalg.norm(self.motion) > 0.0:
            self.direction = _unit(self.motion, f"tool {name!r} motion")
        else:
            self.direction = _unit(approach, f"tool {name!r} approach direction")
        self.offset = None
        self._translation = np.zeros(3)

    def attach(self, mesh):
        """Create ``self.offset``, the translation as a Constant on ``mesh``."""
        self.offset = fem.Constant(mesh, self._translation.astype(default_scalar_type))

    def set_offset(self, vec):
        """Set the current translation (3,), in mm."""
        self._translation = _point(vec).copy()
        if self.offset is not None:
            self.offset.value[:] = self._translation

    def gap(self, x):
        """Signed distance of the current point x (UFL 3-vector), > 0 outside the tool."""
        return self._distance_ufl(self._local_ufl(x))

    def normal(self, x):
        """Unit outward normal at the closest point (UFL 3-vector) = grad of :meth:`gap`."""
        return self._normal_ufl(self._local_ufl(x))

    def gap_np(self, points, offset=None):
        """Signed distance (N,) of points (N, 3); offset defaults to the current one."""
        return self._distance_np(self._local_np(points, offset))

    def normal_np(self, points, offset=None):
        """Unit outward normal (N, 3) at points (N, 3); offset defaults to the current one."""
        return self._normal_np(self._local_np(points, offset))

    def _local_ufl(self, x):
        if self.offset is None:
            raise RuntimeError(f"tool {self.name!r}: call attach(mesh) before building forms")
        return x - self.offset

    def _local_np(self, points, offset):
        translation = self._translation if offset is None else _point(offset)
        return np.atleast_2d(np.asarray(points, dtype=float)) - translation


class Plane(Tool):
    """Half-space behind a plane through ``point`` with unit ``normal`` towards the blank.

    d = (x - p)·n,  ν = n.
    """

    shape = "plane"
    KEYS = {"point": Key("vector", n=3, unit="mm", doc="a point of the plane"),
            "normal": Key("vector", n=3, nonzero=True, doc="towards the blank")}
    force_control = True

    def __init__(self, name, point, normal, motion=None, force=None):
        self.point = _point(point)
        self.unit_normal = _unit(normal, f"tool {name!r} normal")
        super().__init__(name, self.unit_normal, motion, force)

    def _distance_ufl(self, y):
        return ufl.dot(y - ufl.as_vector(self.point), ufl.as_vector(self.unit_normal))

    def _normal_ufl(self, y):
        return ufl.as_vector(self.unit_normal)

    def _distance_np(self, y):
        return (y - self.point) @ self.unit_normal

    def _normal_np(self, y):
        return np.broadcast_to(self.unit_normal, y.shape).copy()


class Sphere(Tool):
    """Ball of ``radius`` R around ``center`` c.

    d = |x - c| - R,  ν = (x - c)/|x - c|.
    A sphere has no axis: it approaches the blank along ``axis`` (default
    [0, 0, -1], down onto a horizontal blank) unless its motion says otherwise.
    """

    shape = "sphere"
    KEYS = {"radius": Key("positive", unit="mm"), "center": Key("vector", n=3, unit="mm"),
            "axis": Key("vector", [0.0, 0.0, -1.0], n=3, nonzero=True, doc="the approach direction")}

    def __init__(self, name, center, radius, axis=(0.0, 0.0, -1.0), motion=None, force=None):
        self.center = _point(center)
        self.radius = _positive(radius, f"tool {name!r} radius")
        super().__init__(name, _unit(axis, f"tool {name!r} axis"), motion, force)

    def _distance_ufl(self, y):
        return _safe_norm_ufl(y - ufl.as_vector(self.center)) - self.radius

    def _normal_ufl(self, y):
        v = y - ufl.as_vector(self.center)
        return v / _safe_norm_ufl(v)

    def _distance_np(self, y):
        return _safe_norm_np(y - self.center) - self.radius

    def _normal_np(self, y):
        v = y - self.center
        return v / _safe_norm_np(v)[:, None]


class Hemisphere(Tool):
    """Spherical head of ``radius`` R around ``center`` c pointing along unit ``axis`` a,
    on a half-infinite cylinder of the same radius extending from c opposite to a.

    With v = x - c, h = v·a, ρ = v - h a, r = |ρ|:
    d = |v| - R, ν = v/|v| for h >= 0 (head);  d = r - R, ν = ρ/r for h < 0 (cylinder).
    Both agree with their gradients at h = 0, so d is C1 (exact everywhere).
    """

    shape = "hemisphere"
    KEYS = {"radius": Key("positive", unit="mm"), "center": Key("vector", n=3, unit="mm"),
            "axis": Key("vector", [0.0, 0.0, -1.0], n=3, nonzero=True, doc="from the centre towards the head")}

    def __init__(self, name, center, radius, axis, motion=None, force=None):
        self.center = _point(center)
        self.radius = _positive(radius, f"tool {name!r} radius")
        self.axis = _unit(axis, f"tool {name!r} axis")
        super().__init__(name, self.axis, motion, force)

    def _parts_ufl(self, y):
        v = y - ufl.as_vector(self.center)
        h = ufl.dot(v, ufl.as_vector(self.axis))
        return v, h, v - h * ufl.as_vector(self.axis)

    def _distance_ufl(self, y):
        v, h, rho = self._parts_ufl(y)
        return ufl.conditional(ufl.ge(h, 0.0), _safe_norm_ufl(v), _safe_norm_ufl(rho)) - self.radius

    def _normal_ufl(self, y):
        v, h, rho = self._parts_ufl(y)
        return ufl.conditional(ufl.ge(h, 0.0), v / _safe_norm_ufl(v), rho / _safe_norm_ufl(rho))

    def _parts_np(self, y):
        v = y - self.center
        h = v @ self.axis
        return v, h, v - h[:, None] * self.axis

    def _distance_np(self, y):
        v, h, rho = self._parts_np(y)
        return np.where(h >= 0.0, _safe_norm_np(v), _safe_norm_np(rho)) - self.radius

    def _normal_np(self, y):
        v, h, rho = self._parts_np(y)
        return np.where((h >= 0.0)[:, None], v / _safe_norm_np(v)[:, None],
                        rho / _safe_norm_np(rho)[:, None])


class Ring(Tool):
    """Plane tool through ``point`` p with unit ``normal`` n (towards the blank), with a
    circular hole of radius Rh = ``hole_radius`` around the axis (p, n) and its edge
    rounded by a fillet of radius rf = ``fillet``.

    The tool is {h <= 0, r >= Rh} with the corner (Rh, 0) rounded, in the meridian
    coordinates h = (x - p)·n, ρ = (x - p) - h n, r = |ρ|, e = ρ/r. Relative to
    the fillet centre, q = (r - Rh - rf, h + rf) picks the closest piece:
      q_r <= 0, q_h >= 0: arc,   d = |q| - rf,  ν = (q_r e + q_h n)/|q|
      q_r >  0, q_h >= 0: plane, d = h,         ν = n
      q_r <= 0, q_h <  0: wall,  d = Rh - r,    ν = -e
      q_r >  0, q_h <  0: deep inside (beyond rf from plane and wall), d = max(h, Rh - r).
    d is exact everywhere and C1 across q_r = 0 and q_h = 0 (the arc is tangent to the
    plane and the wall); its only kink is the medial axis h = Rh - r of the deep part.
    """

    shape = "ring"
    KEYS = {**Plane.KEYS, "hole_radius": Key("positive", unit="mm"),
            "fillet": Key("number", 0.0, unit="mm", lo=0.0, what="a number >= 0", doc="radius of the hole's edge")}
    force_control = True

    def __init__(self, name, point, normal, hole_radius, fillet, motion=None, force=None):
        self.point = _point(point)
        self.unit_normal = _unit(normal, f"tool {name!r} normal")
        self.hole_radius = _positive(hole_radius, f"tool {name!r} hole_radius")
        self.fillet = _positive(fillet, f"tool {name!r} fillet", allow_zero=True)
        super().__init__(name, self.unit_normal, motion, force)

    def _parts_ufl(self, y):
        n = ufl.as_vector(self.unit_normal)
        v = y - ufl.as_vector(self.point)
        h = ufl.dot(v, n)
        rho = v - h * n
        r = _safe_norm_ufl(rho)
        q_r = r - (self.hole_radius + self.fillet)
        q_h = h + self.fillet
        return n, h, rho / r, r, q_r, q_h

    def _distance_ufl(self, y):
        n, h, e, r, q_r, q_h = self._parts_ufl(y)
        arc = ufl.sqrt(q_r**2 + q_h**2 + RADIUS_EPS**2) - self.fillet
        wall = self.hole_radius - r
        return ufl.conditional(
            ufl.le(q_r, 0.0),
            ufl.conditional(ufl.ge(q_h, 0.0), arc, wall),
            ufl.conditional(ufl.ge(q_h, 0.0), h, ufl.max_value(h, wall)),
        )

    def _normal_ufl(self, y):
        n, h, e, r, q_r, q_h = self._parts_ufl(y)
        arc = (q_r * e + q_h * n) / ufl.sqrt(q_r**2 + q_h**2 + RADIUS_EPS**2)
        deep = ufl.conditional(ufl.ge(h, self.hole_radius - r), n, -e)
        return ufl.conditional(
            ufl.le(q_r, 0.0),
            ufl.conditional(ufl.ge(q_h, 0.0), arc, -e),
            ufl.conditional(ufl.ge(q_h, 0.0), n, deep),
        )

    def _parts_np(self, y):
        n = self.unit_normal
        v = y - self.point
        h = v @ n
        rho = v - h[:, None] * n
        r = _safe_norm_np(rho)
        q_r = r - (self.hole_radius + self.fillet)
        q_h = h + self.fillet
        return n, h, rho / r[:, None], r, q_r, q_h

    def _distance_np(self, y):
        n, h, e, r, q_r, q_h = self._parts_np(y)
        arc = np.sqrt(q_r**2 + q_h**2 + RADIUS_EPS**2) - self.fillet
        wall = self.hole_radius - r
        return np.where(q_r <= 0.0, np.where(q_h >= 0.0, arc, wall),
                        np.where(q_h >= 0.0, h, np.maximum(h, wall)))

    def _normal_np(self, y):
        n, h, e, r, q_r, q_h = self._parts_np(y)
        arc = (q_r[:, None] * e + q_h[:, None] * n) / np.sqrt(
            q_r**2 + q_h**2 + RADIUS_EPS**2)[:, None]
        n = np.broadcast_to(n, e.shape)
        deep = np.where((h >= self.hole_radius - r)[:, None], n, -e)
        return np.where((q_r <= 0.0)[:, None], np.where((q_h >= 0.0)[:, None], arc, -e),
                        np.where((q_h >= 0.0)[:, None], n, deep))


class MeshTool(Tool):
    """A tool whose surface is a triangulated mesh (``file``: gmsh .msh or .stl, read and
    checked by :mod:`forming.tool_mesh`), its triangles facing the blank.

    The gap and normal come from the closest point of the (translated) surface. The
    contact (forming.contact) keeps, at the nodes of the blank's contact surface, with y
    = x - t the node's point in the tool's frame (t the translation), P its closest point
    and N the unit normal there, the gap G = (y - P)·N, N and y as Functions of the
    displacement's degree, updated from the current positions before each assembly
    (:meth:`update_closest`), and integrates

        d = G + (x - t - Y)·N,   ν = N,

    interpolated between the nodes with the displacement's own shape functions: exact at
    the nodes, its linearisation is N (P and N held: first order consistent, the omitted
    terms vanish with the gap). ``surface = "curved"`` (the default): P is the foot on the
    triangles' Nagata patches (:func:`project_on_patches`; vertex normals
    :meth:`forming.tool_mesh.ToolMesh.patch_normals`) and N the quadratic normal field there
    (:func:`quadratic_normal`): continuous across the triangles, within O((h/R)^3) of the
    patch's own normal (the gap's gradient) and exact on a sphere; ``"flat"``: P on the triangles and N the closest point's barycentric
    mean of the area-weighted vertex normals (:meth:`forming.tool_mesh.ToolMesh.vertex_normals`),
    continuous across the triangles. The search: the triangles' bounding boxes padded by
    the search radius in a DOLFINx bounding-box tree (every triangle within the radius of
    a point is a candidate), the exact closest point on each candidate (vectorised), the
    nearest kept (curved: the start of the patches' Newton); between calls, the feet are
    followed (:meth:`closest`). A point with no triangle within ``search_radius`` gets the
    gap ``search_radius`` and the normal ``axis``: far from the tool, no pressure.

    ``axis`` is the side the blank is on (the approach direction, as a sphere's axis);
    default ±z, the way the triangles face on average (their area-weighted mean normal).
    """

    shape = "mesh"
    KEYS = {"file": Key("string", doc="a triangulated surface, gmsh .msh or .stl: relative to the scene "
                                      "file, else to the working directory; its triangles face the blank"),
            "axis": Key("vector", None, n=3, nonzero=True,
                        doc="the side the blank is on (default +z or -z, the way the triangles face)"),
            "search_radius": Key("positive", None, unit="mm",
                                 doc="contact is sought within this distance (default 4 x the blank's thickness)"),
            "surface": Key("choice", "curved", choices=SURFACES,
                           doc="the gap against a Nagata patch per triangle (curved) or the flat triangles")}
    force_control = True

    def __init__(self, name, file, axis=None, search_radius=None, surface="curved", motion=None, force=None):
        from forming.tool_mesh import read_tool_mesh

        if surface not in SURFACES:
            raise ValueError(f"tool {name!r}: surface must be one of {', '.join(map(repr, SURFACES))}, got {surface!r}")
        self.surface = surface
        self.surface_mesh = tm = read_tool_mesh(file)
        self.file = tm.path
        if axis is None:
            axis = default_axis(tm)
        self.axis = _unit(axis, f"tool {name!r} axis")
        super().__init__(name, self.axis, motion, force)
        self.search_radius = None if search_radius is None else _positive(search_radius, f"tool {name!r} search_radius")
        self._corners = tm.points[tm.triangles]          # (m, 3, 3)
        if surface == "curved":
            self.vertex_normals = tm.patch_normals()
            self._patches = NagataPatches.of(tm, self.vertex_normals)
        else:
            self.vertex_normals = tm.vertex_normals()
        self._trees = {}
        self._caches = {}
        self._tracks = {}
        self.G = self.N = None
        self.searches = 0                                # closest-point searches done
        self.tree_queries = 0                            # of which the bounding-box tree was asked (not the cache)
        self.tree_points = 0                             # the points it was asked for

    # --- the search (numpy) ---------------------------------------------------------------
    def _tree(self, radius):
        """The DOLFINx bounding-box tree of the triangles padded by ``radius``, and the map
        from its cells to the triangles (the tool mesh on this rank alone)."""
        if radius not in self._trees:
            import basix.ufl
            from dolfinx import geometry
            from dolfinx import mesh as dmesh
            from mpi4py import MPI

            if not self._trees:
                tm = self.surface_mesh
                element = basix.ufl.element("Lagrange", "triangle", 1, shape=(3,))
                self._dmesh = dmesh.create_mesh(MPI.COMM_SELF, tm.triangles.astype(np.int64),
                                                ufl.Mesh(element), tm.points.copy())
                self._triangle_of = np.asarray(self._dmesh.topology.original_cell_index, np.int64)
            self._trees[radius] = geometry.bb_tree(self._dmesh, 2, padding=float(radius))
        return self._trees[radius], self._triangle_of

    def _candidates(self, y, radius):
        """(point, triangle) pairs: every triangle whose bounding box padded by ``radius``
        holds the point (so every triangle within ``radius`` of it), grouped by point."""
        from dolfinx import geometry

        tree, triangle_of = self._tree(float(radius))
        col = geometry.compute_collisions_points(tree, np.ascontiguousarray(y))
        self.tree_queries += 1
        self.tree_points += len(y)
        return np.repeat(np.arange(len(y)), np.diff(col.offsets)), triangle_of[col.array]

    def _cached_candidates(self, y, radius, cache):
        """The candidate pairs of points y for a search within ``radius``, from the cache
        named ``cache`` where each point has moved less than its margin m = radius / 4
        since the cache was made (the triangles within min(d, radius) + 2 m of the point
        then, d its distance to the nearest: the nearest now and every one within
        ``radius`` now are among them), from the tree (within radius + 2 m) for the others;
        the cache is renewed for those."""
        m = 0.25 * radius
        c = self._caches.get(cache)
        if c is None or len(c["y"]) != len(y) or c["radius"] != radius:
            c = self._caches[cache] = {"y": y.copy(), "radius": radius,
                                       "point": np.zeros(0, np.int64), "tri": np.zeros(0, np.int64)}
            stale = np.arange(len(y))
        else:
            moved = np.einsum("ij,ij->i", y - c["y"], y - c["y"])
            stale = np.flatnonzero(moved >= m * m)
        if len(stale):
            pt, tri = self._candidates(y[stale], radius + 2.0 * m)
            pt = stale[pt]
            d2 = _distance2(y[pt], self._corners[tri])
            nearest = np.full(len(y), np.inf)
            np.minimum.at(nearest, pt, d2)
            reach = np.minimum(np.sqrt(nearest[pt]), radius) + 2.0 * m
            keep = d2 <= reach * reach
            fresh = np.zeros(len(y), bool)
            fresh[stale] = True
            old = ~fresh[c["point"]]
            point = np.concatenate([c["point"][old], pt[keep]])
            tri = np.concatenate([c["tri"][old], tri[keep]])
            order = np.argsort(point, kind="stable")
            c["point"], c["tri"] = point[order], tri[order]
            c["y"][stale] = y[stale]
        return c["point"], c["tri"]

    def closest(self, y, radius=None, cache=None):
        """For points y (n, 3) in the tool's own frame: the closest point P (n, 3) and the
        unit normal N (n, 3) used for the gap (y - P)·N; where no triangle is within
        ``radius`` (default the search radius, else unbounded), P = y - radius N, N = axis.
        ``surface = "flat"``: P on the triangles, N the barycentric mean of the vertex
        normals there; ``"curved"``: P the foot on the triangles' Nagata patches
        (:func:`project_on_patches`), N the quadratic normal field there. ``cache`` names what is
        kept between calls for the same points (one per point set: the fields' points, the
        nodes): curved, each point's foot, followed from there while the point moves less
        than a quarter of the radius (:meth:`_closest_followed`); flat, each point's
        candidate triangles, valid as long (:meth:`_cached_candidates`)."""
        y = np.ascontiguousarray(np.atleast_2d(y), dtype=np.float64)
        if radius is None:
            radius = self.search_radius
        if radius is None:
            lo, hi = self.surface_mesh.points.min(axis=0), self.surface_mesh.points.max(axis=0)
            span = float(np.linalg.norm(hi - lo))
            far = np.linalg.norm(np.maximum(np.maximum(lo - y, y - hi), 0.0), axis=1).max(initial=0.0)
            radius = 2.0 * (span + far) + 1.0                  # every triangle is a candidate
            cache = None
        if cache is not None and self.surface == "curved":
            return self._closest_followed(y, float(radius), cache)
        P, N, _, _, _ = self._search(y, radius, cache)
        return P, N

    def _search(self, y, radius, cache=None, extra=0.0):
        """closest() by the search: (P, N, the feet's triangles (-1: none within the radius),
        their barycentrics, each point's distance to the flat triangles where that is over
        the radius and below the radius + ``extra``, else 0 or inf), the candidates from the
        tree or the named cache. Found: a flat triangle within the radius."""
        n = len(y)
        P = y - radius * self.axis
        N = np.broadcast_to(self.axis, y.shape).copy()
        tri_of, bary_of, far = np.full(n, -1, np.int64), np.zeros((n, 3)), np.full(n, np.inf)
        if n == 0:
            return P, N, tri_of, bary_of, far
        reach = radius
        if cache is None:
            point, tri = self._candidates(y, reach + extra)
        else:
            point, tri = self._cached_candidates(y, float(reach), cache)
        self.searches += 1
        if len(point) == 0:
            return P, N, tri_of, bary_of, far
        counts = np.bincount(point, minlength=n)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        Q, bary = closest_on_triangles(y[point], self._corners[tri])
        d2 = np.einsum("ij,ij->i", y[point] - Q, y[point] - Q)
        # the nearest candidate of each point (ties: the first, an edge or vertex both share)
        some = counts > 0
        smallest = np.minimum.reduceat(d2, offsets[:-1][some])
        at_min = np.flatnonzero(d2 == np.repeat(smallest, counts[some]))
        # the pairs are grouped by point: the first of each group's minima
        best = at_min[np.concatenate([[True], point[at_min][1:] != point[at_min][:-1]])]
        near = point[best]
        far[near] = np.sqrt(d2[best])
        keep = d2[best] <= reach * reach
        near, best = near[keep], best[keep]
        if self.surface == "curved":
            x, nrm, t, b, _ = project_on_patches(y[near], tri[best], bary[best], self._patches, Q[best], full=True)
            P[near], N[near], tri_of[near], bary_of[near] = x, nrm, t, b
        else:
            nv = np.einsum("ij,ijk->ik", bary[best],
                           self.vertex_normals[self.surface_mesh.triangles[tri[best]]])
            P[near] = Q[best]
            N[near] = nv / np.linalg.norm(nv, axis=1)[:, None]
            tri_of[near], bary_of[near] = tri[best], bary[best]
        far[tri_of >= 0] = 0.0
        return P, N, tri_of, bary_of, far

    def _closest_followed(self, y, radius, cache):
        """closest() on the curved patches, each point's foot followed from its last one
        (Newton from the last foot's triangle and barycentrics, going on across edges) while
        the point is within a quarter of the radius of where it was last searched for and
        the foot settles (not found while it is farther than the radius); a point found
        farther than the radius plus its move since is still not within it; the others are
        searched for (:meth:`_search`, the candidates gathered a quarter of the radius
        farther). Whether a point is within the radius is decided on the patches for a
        followed point, on the flat triangles for a searched one: they may differ within
        the patches' bulge of the radius, where the gap is about the radius either way (no
        pressure). On a surface whose closest point moves continuously with the point
        (every point closer to it than the radius of curvature of its concave parts: a
        contact point is within the blank's thickness) both give the same foot."""
        n = len(y)
        st = self._tracks.get(cache)
        if st is None or len(st["y"]) != n or st["radius"] != radius:
            st = self._tracks[cache] = {"y": y.copy(), "radius": radius, "far": np.zeros(n),
                                        "tri": np.full(n, -1, np.int64), "b": np.zeros((n, 3))}
        P = y - radius * self.axis
        N = np.broadcast_to(self.axis, y.shape).copy()
        m = 0.25 * radius
        d = y - st["y"]
        moved2 = np.einsum("ij,ij->i", d, d)
        near = moved2 < m * m
        follow = (st["tri"] >= 0) & near
        away = (st["tri"] < 0) & near & (st["far"] - np.sqrt(moved2) > radius)
        pt = self._patches
        i = np.flatnonzero(follow)
        # on a plane's patch and still inside it: the projection on its plane (what
        # project_on_patches finds there, without its machinery: most of a die's points)
        j = np.flatnonzero(pt.flat[st["tri"][i]])
        if len(j):
            t = st["tri"][i[j]]
            C = pt.corners[t]
            u = _on_plane(y[i[j]], C)
            inside = np.all(u >= 0.0, axis=1) & (u.sum(axis=1) <= 1.0)
            j, t, u, C = j[inside], t[inside], u[inside], C[inside]
            b = np.column_stack([1.0 - u.sum(axis=1), u])
            x = np.einsum("ij,ijk->ik", b, C)
            r = y[i[j]] - x
            within = np.einsum("ij,ij->i", r, r) <= radius * radius
            P[i[j[within]]], N[i[j[within]]] = x[within], pt.face_normals[t[within]]
            st["b"][i[j]] = b
            i = np.delete(i, j)
        if len(i):
            x, nrm, tri, b, unsettled = project_on_patches(y[i], st["tri"][i], st["b"][i], self._patches,
                                                           full=True, steps=2, strict=True)
            r = y[i] - x
            within = ~unsettled & (np.einsum("ij,ij->i", r, r) <= radius * radius)
            P[i[within]], N[i[within]] = x[within], nrm[within]
            st["tri"][i[~unsettled]], st["b"][i[~unsettled]] = tri[~unsettled], b[~unsettled]
            follow[i[unsettled]] = False
        rest = np.flatnonzero(~follow & ~away)
        if len(rest):
            P[rest], N[rest], st["tri"][rest], st["b"][rest], st["far"][rest] = self._search(y[rest], radius, extra=m)
            st["y"][rest] = y[rest]
        self.searches += 1
        return P, N

    def gap_np(self, points, offset=None):
        y = self._local_np(points, offset)
        P, N = self.closest(y)
        return np.einsum("ij,ij->i", y - P, N)

    def normal_np(self, points, offset=None):
        return self.closest(self._local_np(points, offset))[1]

    # --- the UFL forms: gaps and normals as Functions, updated by the contact -----------
    def bind(self, V, x, cells, thickness, quadrature_degree=None):
        """Create the fields G, N, Y of the contact surface, with ``x`` the UFL current
        point of it: at the quadrature points of ``quadrature_degree`` of every cell (a
        shell's mid-surface, integrated over the cells: Quadrature elements), else (a
        solid's face, integrated over facets) at the nodes of V (the displacement's
        space, 3 components; G on the scalar space of its degree) of ``cells``; the search
        radius defaults to 4 x the blank ``thickness``."""
        import basix
        import basix.ufl
        from dolfinx import fem

        if self.search_radius is None:
            self.search_radius = 4.0 * float(thickness)
        mesh = V.mesh
        degree = V.ufl_element().degree
        W = fem.functionspace(mesh, ("Lagrange", degree))
        if not np.array_equal(W.tabulate_dof_coordinates(), V.tabulate_dof_coordinates()):
            raise RuntimeError("the scalar and the vector Lagrange spaces number their nodes differently")
        # the nodes (nodal gaps: penetration, AL multipliers), always
        self._xn = fem.Function(V)
        self._xn_expr = fem.Expression(x, V.element.interpolation_points)
        self._cells = cells
        nodes = (np.arange(V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) if cells is None
                 else np.unique(V.dofmap.list[cells].ravel()))
        self._nodes = nodes
        self.at_quadrature = quadrature_degree is not None
        if self.at_quadrature:
            cell = mesh.basix_cell()
            points, _ = basix.make_quadrature(cell, quadrature_degree)
            QV = fem.functionspace(mesh, basix.ufl.quadrature_element(cell, (3,), degree=quadrature_degree))
            QS = fem.functionspace(mesh, basix.ufl.quadrature_element(cell, (), degree=quadrature_degree))
            self._x_expr = fem.Expression(x, points)
            self._qcells = np.arange(mesh.topology.index_map(mesh.topology.dim).size_local, dtype=np.int32)
            self._qdofs = QS.dofmap.list[self._qcells]            # (cells, points)
            if not np.array_equal(QV.dofmap.list, QS.dofmap.list):
                raise RuntimeError("the scalar and the vector quadrature spaces number their points differently")
        else:
            QV, QS = V, W
        #: the gap G = (y - P)·N, the unit normal N and the point y = x - t where they were
        #: found (P the closest point, t the translation), at the points of the fields
        self.G = fem.Function(QS, name=f"{self.name}_gap_found")
        self.N = fem.Function(QV, name=f"{self.name}_tool_normal")
        self.Y = fem.Function(QV, name=f"{self.name}_searched_point")
        self._last = None

    def _node_points(self):
        """The tool-frame points y = x - t (all, the surface's nodes first) of V's nodes."""
        if self._cells is None:
            self._xn.interpolate(self._xn_expr)
        else:
            self._xn.interpolate(self._xn_expr, cells0=self._cells)
        return self._xn.x.array.reshape(-1, 3)[self._nodes] - self._translation

    def update_closest(self):
        """G, N and Y from the current positions and translation; nothing when neither
        changed since the last call."""
        if self.at_quadrature:
            y = self._x_expr.eval(self.Y.function_space.mesh, self._qcells).reshape(-1, 3) - self._translation
        else:
            y = self._node_points()
        if self._last is not None and np.array_equal(self._last, y):
            return
        self._last = y.copy()
        P, N = self.closest(y, cache="fields")
        where = self._qdofs.ravel() if self.at_quadrature else self._nodes
        self.G.x.array[where] = np.einsum("ij,ij->i", y - P, N)
        self.N.x.array.reshape(-1, 3)[where] = N
        self.Y.x.array.reshape(-1, 3)[where] = y

    def nodal_gaps(self, out):
        """The tool's gap (y - P)·N at V's nodes of the contact surface, into the array
        ``out`` (numbered as V's nodes; the others untouched)."""
        y = self._node_points()
        P, N = self.closest(y, cache="nodes")
        out[self._nodes] = np.einsum("ij,ij->i", y - P, N)
        return out

    def gap(self, x):
        """G + (x - t - Y)·N: the gap found, linear in x about the point it was found at
        (x - t = Y there). On nodes (solids), G is interpolated between them; not (x - t -
        P)·N with P interpolated: that product of two interpolants dips below both nodal
        gaps where the closest points lie on differently tilted triangles."""
        if self.G is None:
            raise RuntimeError(f"tool {self.name!r}: bind() the mesh tool to the blank before building forms")
        return self.G + ufl.dot(self._local_ufl(x) - self.Y, self.N)

    def normal(self, x):
        if self.N is None:
            raise RuntimeError(f"tool {self.name!r}: bind() the mesh tool to the blank before building forms")
        return self.N


def resolve_tool_file(name, base_dir):
    """A tool mesh's path: relative to the scene file's directory (``base_dir``) when it is
    there, else to the working directory; the scene's one when neither has it."""
    path = Path(name).expanduser()
    if path.is_absolute():
        return path
    for base in (Path(base_dir), Path.cwd()):
        if (base / path).is_file():
            return (base / path).resolve()
    return (Path(base_dir) / path).resolve()


def check_mesh_tool(ck, entry, scene, base_dir):
    """Scene validation of a ``shape = "mesh"`` tool, before any computation: the file
    resolved (``entry["file"]`` becomes its absolute path), read and checked as a surface
    (forming.tool_mesh), its triangles facing the blank, and no open edge of it within the
    blank's reach. Problems are added to ``ck`` under ``tools.NAME.file``."""
    from forming.tool_mesh import ToolMeshError, read_tool_mesh

    name, value = entry.get("name"), entry.get("file")
    if value is None:
        return
    key = f"tools.{name}.file"
    path = resolve_tool_file(value, base_dir)
    entry["file"] = str(path)
    try:
        tm = read_tool_mesh(path)
        box = blank_box(scene["blank"])
        axis = entry.get("axis")
        if axis is not None:
            side = _unit(axis, "axis")
        elif box is not None:
            # the blank's side from the geometry alone: above or below the tool's middle
            lo, hi = tm.points.min(axis=0), tm.points.max(axis=0)
            side = np.array([0.0, 0.0, 1.0 if 0.5 * (box[0][2] + box[1][2]) > 0.5 * (lo[2] + hi[2]) else -1.0])
        else:
            side = default_axis(tm)
        tm.check_faces(direction=side)
        if box is not None:
            _check_reach(tm, entry, scene, box)
    except (ToolMeshError, ValueError) as err:
        ck.add(key, value, f"a tool surface mesh facing the blank, closed where the blank can reach ({err})")


def blank_box(blank):
    """(lo, hi): the bounding box of the blank's reference placement (mm), or None when the
    blank's keys are not valid."""
    try:
        z, t = float(blank["z"]), float(blank["thickness"])
        if blank.get("mesh_file"):
            from forming.gmsh_session import gmsh_session

            with gmsh_session() as gmsh:
                gmsh.open(str(blank["mesh_file"]))
                xyz = gmsh.model.mesh.getNodes()[1].reshape(-1, 3)
            lo, hi = xyz.min(axis=0), xyz.max(axis=0)
            if blank.get("kinematics") == "shell":
                lo[2], hi[2] = z, z + t
            return lo, hi
        hx, hy = 0.5 * float(blank["size"][0]), 0.5 * float(blank["size"][1])
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    quarter = blank.get("symmetry") == "quarter"
    return np.array([0.0 if quarter else -hx, 0.0 if quarter else -hy, z]), np.array([hx, hy, z + t])


def _check_reach(tm, entry, scene, box):
    """No open edge of the tool mesh inside the blank's reach, in the tool's own frame: the
    blank's box widened by every tool's motion (the blank is pushed at most that far), then
    by this tool's own travel the other way."""
    lo, hi = box[0].astype(float).copy(), box[1].astype(float).copy()
    motions = [np.asarray(t["motion"], float) for t in scene["tools"] if t.get("motion")]
    for m in motions:
        lo, hi = np.minimum(lo, box[0] + np.minimum(m, 0.0)), np.maximum(hi, box[1] + np.maximum(m, 0.0))
    own = np.asarray(entry["motion"], float) if entry.get("motion") else np.zeros(3)
    lo, hi = lo - np.maximum(own, 0.0), hi - np.minimum(own, 0.0)
    edges = tm.open_edges()
    if not len(edges):
        return
    # inside in x and y (an edge that ends where the blank's outline is, as a die plate cut
    # at the blank's edge, is not under it: the blank draws in), and in z its faces
    # included (a tool that starts on the blank's face)
    tol = 1e-6 * float(np.linalg.norm(hi - lo))
    a, b = tm.points[edges[:, 0]], tm.points[edges[:, 1]]
    for s in (0.0, 0.25, 0.5, 0.75, 1.0):
        q = (1.0 - s) * a + s * b
        inside = np.all((q[:, :2] > lo[:2] + tol) & (q[:, :2] < hi[:2] - tol), axis=1) \
            & (q[:, 2] >= lo[2] - tol) & (q[:, 2] <= hi[2] + tol)
        if inside.any():
            k = int(np.argmax(inside))
            raise ValueError(
                f"{tm.path}: open where the blank can reach: its boundary edge {np.round(a[k], 6).tolist()} - "
                f"{np.round(b[k], 6).tolist()} (a hole, or where the surface stops) is inside the blank's reach "
                f"x in [{lo[0]:g}, {hi[0]:g}], y in [{lo[1]:g}, {hi[1]:g}], z in [{lo[2]:g}, {hi[2]:g}] "
                "(the tool's frame)")


def default_axis(tool_mesh):
    """+z or -z: the way a tool mesh's triangles face on average (the z component of their
    area-weighted mean normal); ValueError naming the file when that is 0 (a closed surface)."""
    mean = tool_mesh.face_normals(unit=False).sum(axis=0)
    scale = 2.0 * tool_mesh.areas().sum()
    if not abs(mean[2]) > 1e-9 * scale:
        raise ValueError(f"{tool_mesh.path}: its triangles face neither up nor down on average "
                         "(a closed or vertical surface): give the tool's axis, the side the blank is on")
    return np.array([0.0, 0.0, np.sign(mean[2])])


def closest_on_triangles(p, corners):
    """The closest points (n, 3) to points p (n, 3) on triangles ``corners`` (n, 3, 3), and
    their barycentric coordinates (n, 3) (Ericson, Real-Time Collision Detection, 5.1.5:
    the Voronoi regions of the vertices, the edges and the face, vectorised)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac = b - a, c - a

    def dot(u, v):
        return np.einsum("ij,ij->i", u, v)

    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    bary = np.empty((len(p), 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        bary[:, 1], bary[:, 2] = vb / denom, vc / denom          # the face (the default)
        bary[:, 0] = 1.0 - bary[:, 1] - bary[:, 2]
        regions = [  # (where, barycentrics), the later ones first as Ericson tests them
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),        # edge bc
             lambda w: (0.0 * w, 1.0 - w, w), (d4 - d3) / ((d4 - d3) + (d5 - d6))),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda w: (1.0 - w, 0.0 * w, w), d2 / (d2 - d6)),  # ac
            ((d6 >= 0) & (d5 <= d6), lambda w: (0.0 * w, 0.0 * w, 1.0 + 0.0 * w), d6),            # c
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda v: (1.0 - v, v, 0.0 * v), d1 / (d1 - d3)),  # ab
            ((d3 >= 0) & (d4 <= d3), lambda w: (0.0 * w, 1.0 + 0.0 * w, 0.0 * w), d3),            # b
            ((d1 <= 0) & (d2 <= 0), lambda w: (1.0 + 0.0 * w, 0.0 * w, 0.0 * w), d1),              # a
        ]
        for where, coords, t in regions:
            if where.any():
                bary[where] = np.stack(coords(t[where]), axis=1)
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return q, bary


def _distance2(p, corners):
    q, _ = closest_on_triangles(p, corners)
    return np.einsum("ij,ij->i", p - q, p - q)


# --- Nagata patches ------------------------------------------------------------------------
#
# T. Nagata, "Simple local interpolation of surfaces using normal vectors", Computer Aided
# Geometric Design 22 (2005) 327-347; for contact, D. M. Neto, M. C. Oliveira, L. F.
# Menezes, J. L. Alves, "Applying Nagata patches to smooth discretized surfaces used in 3D
# frictional contact problems", CMAME 271 (2014) 296-320. In barycentric coordinates b of
# a triangle p0 p1 p2 with unit vertex normals n0 n1 n2 the patch is
#
#     x(b) = sum_i b_i p_i - c01 b0 b1 - c12 b1 b2 - c02 b0 b2,
#
# quadratic, through the vertices; on the edge ij (b_k = 0, s = b_j) it is the curve
# p_i + (d - c) s + c s², d = p_j - p_i, which depends on that edge's two vertices and
# normals alone, so neighbouring patches share it (the surface is continuous). Its
# tangents are d - c at p_i and d + c at p_j; c is the smallest vector (in the span of
# n_i and n_j) that makes both perpendicular to their normals: with v = (n_i + n_j)/2,
# Δv = (n_i - n_j)/2, γ = n_i·n_j,
#
#     c = 2 (d·Δv)/(1 + γ) v + 2 (d·v)/(1 - γ) Δv.
#
# The second term is 0 on a circle (and on a sphere's or a cylinder's edges with their
# exact normals). Where the curvature jumps (a plane or a wall tangent to a fillet, whose
# vertex normal is a mean of both sides) d·v does not vanish with 1 - γ: the term grows
# like |d| and mostly along d, which only reparametrises the edge but to a point where
# its tangent vanishes or turns back (a loop: measured, a 0.65 mm excursion on the glass
# die's R8 fillet with area-weighted normals, and Newton stalling at the die's wall with
# Max's). So c keeps only its part across the edge (c - (c·d̂) d̂: unchanged on a circle,
# where c is along v, perpendicular to d), and the second term is limited to |d| (Neto
# et al. 2013 likewise drop it for nearly parallel normals). Measured against the
# analytic tools: the glass die's gap within 2.1e-2 mm on its wall, 3.0e-2 on the fillet,
# 3.6e-3 on the plane next to it (the flat triangles: 6.6e-2 overall; c = the first term
# alone: 2.5e-2 on that plane).

NAGATA_LIMIT = 1.0
"""The largest |second term of c| / |d| (see the notes above)."""


def nagata_edge(d, n0, n1):
    """The curvature coefficients c (k, 3) of the edges d = p1 - p0 (k, 3) between unit
    normals n0, n1 (k, 3) (see the notes above :data:`NAGATA_LIMIT`)."""
    def dot(u, v):
        return np.einsum("ij,ij->i", u, v)

    v, dv = 0.5 * (n0 + n1), 0.5 * (n0 - n1)
    gamma = np.clip(dot(n0, n1), -1.0, 1.0)
    c = (2.0 * dot(d, dv) / (1.0 + gamma))[:, None] * v
    one_minus = 1.0 - gamma
    with np.errstate(divide="ignore", invalid="ignore"):
        second = np.where(one_minus[:, None] > 1e-12,
                          (2.0 * dot(d, v) / one_minus)[:, None] * dv, 0.0)
    size = np.linalg.norm(second, axis=1)
    cap = NAGATA_LIMIT * np.linalg.norm(d, axis=1)
    scale = np.where(size > cap, cap / np.where(size > 0.0, size, 1.0), 1.0)
    c = c + scale[:, None] * second
    along = d / np.linalg.norm(d, axis=1)[:, None]
    return c - np.einsum("ij,ij->i", c, along)[:, None] * along


def nagata_coefficients(corners, normals):
    """(m, 3, 3): the coefficients c01, c12, c02 of the triangles ``corners`` (m, 3, 3)
    with unit vertex normals ``normals`` (m, 3, 3)."""
    p, n = corners, normals
    return np.stack([nagata_edge(p[:, 1] - p[:, 0], n[:, 0], n[:, 1]),
                     nagata_edge(p[:, 2] - p[:, 1], n[:, 1], n[:, 2]),
                     nagata_edge(p[:, 2] - p[:, 0], n[:, 0], n[:, 2])], axis=1)


def nagata_point(b, corners, coef):
    """The patch's point x (k, 3) and its tangents T1 = dx/db1, T2 = dx/db2 (b0 = 1 - b1 - b2)
    at barycentrics b (k, 3) of triangles ``corners`` (k, 3, 3) with ``coef`` (k, 3, 3)."""
    p0, p1, p2 = corners[:, 0], corners[:, 1], corners[:, 2]
    c01, c12, c02 = coef[:, 0], coef[:, 1], coef[:, 2]
    b0, b1, b2 = b[:, 0:1], b[:, 1:2], b[:, 2:3]
    c01b0, c12b1, c02b0 = c01 * b0, c12 * b1, c02 * b0      # shared by x and the tangents
    x = b0 * p0 + b1 * p1 + b2 * p2 - c01b0 * b1 - c12b1 * b2 - c02b0 * b2
    d0 = p0 - c01 * b1 - c02 * b2
    T1 = p1 - c01b0 - c12 * b2 - d0
    T2 = p2 - c12b1 - c02b0 - d0
    return x, T1, T2


#: Newton iterations per triangle (from the flat foot, whose parameters are off by about
#: the patch's bulge over its size, ~1e-2: 1e-4, 1e-8, then round-off), triangles
#: visited per point at most
NAGATA_ITERATIONS, NAGATA_HOPS = 4, 4


def edge_mid_normals(corners, normals):
    """(m, 3, 3): the mid-edge coefficients m01, m12, m02 of the quadratic normal field
    (:func:`quadratic_normal`) of triangles ``corners`` (m, 3, 3) with unit vertex normals
    ``normals`` (m, 3, 3). On the edge d = p_j - p_i, v = n_i + n_j reflected in the plane
    perpendicular to the edge, h = v - 2 (d·v)/(d·d) d (the mid-edge normal of Vlachos,
    Peters, Boyd and Mitchell's PN triangles, "Curved PN triangles", I3D 2001), scaled to
    the length 4/|v|: m = 4 h/|v|². From the edge's two vertices and normals alone, so
    neighbouring triangles share it. The length makes the field exact on a sphere: with p_i
    = o + R n_i, Nagata's patch is x(b) = o + R (sum_i b_i² n_i + sum_ij b_i b_j (n_i + n_j
    - c_ij/R)) (sum_i b_i = 1), and on a sphere n_i + n_j - c_ij/R is along h with the
    length 2 cos(a) + 2 sin(a)²/cos(a) = 2/cos(a) = 4/|v| (2a the angle between the
    normals, |c_ij| = 2 R sin(a)²/cos(a)), so N is the direction from the centre to the
    patch's point; on a plane (equal normals) m = 2 n and N = n."""
    p, n = corners, normals
    out = np.empty_like(p)
    for e, (i, j) in enumerate(((0, 1), (1, 2), (0, 2))):
        d, v = p[:, j] - p[:, i], n[:, i] + n[:, j]
        h = v - (2.0 * np.einsum("ij,ij->i", d, v) / np.einsum("ij,ij->i", d, d))[:, None] * d
        v2 = np.einsum("ij,ij->i", v, v)
        # opposite vertex normals (no direction between them; 2a over 177 degrees): 0
        out[:, e] = np.where(v2[:, None] > 1e-3, 4.0 * h / np.where(v2 > 1e-3, v2, 1.0)[:, None], 0.0)
    return out


def quadratic_normal(b, normals, mids):
    """The unit normals (k, 3) of the quadratic normal field at barycentrics b (k, 3) of
    triangles with unit vertex normals ``normals`` (k, 3, 3) and mid-edge coefficients
    ``mids`` (k, 3, 3; :func:`edge_mid_normals`):

        n(b) = sum_i b_i² n_i + b0 b1 n01 + b1 b2 n12 + b0 b2 n02,   N = n / |n|.

    On the edge ij (b_k = 0) it depends on that edge's vertices and normals alone:
    continuous across the triangles (the patches' own normals are not: they differ along a
    common edge by O((h/R)^3)). It is the vertex normal at a vertex; at an edge's midpoint
    it is perpendicular to the edge (the Nagata edge curve's tangent there); on a sphere
    with its exact vertex normals, the direction from the centre to the patch's point,
    within O((h/R)^3) of the patch normal (the patch being within O(h^4/R^3) of the
    sphere)."""
    b0, b1, b2 = b[:, 0:1], b[:, 1:2], b[:, 2:3]
    n = (b0 * b0 * normals[:, 0] + b1 * b1 * normals[:, 1] + b2 * b2 * normals[:, 2]
         + b0 * b1 * mids[:, 0] + b1 * b2 * mids[:, 1] + b0 * b2 * mids[:, 2])
    return n / np.linalg.norm(n, axis=1)[:, None]


class NagataPatches(NamedTuple):
    """A tool mesh's Nagata patches: per triangle its ``corners`` (m, 3, 3), coefficients
    ``coef`` (m, 3, 3: c01, c12, c02), ``neighbours`` (m, 3: across the edge opposite each
    vertex, -1 none), unit ``face_normals`` (m, 3), whether it is ``flat`` (m,: c = 0 and
    every vertex normal the face's), its unit vertex ``normals`` (m, 3, 3) and mid-edge
    normals ``mids`` (m, 3, 3: :func:`edge_mid_normals`)."""

    corners: np.ndarray
    coef: np.ndarray
    neighbours: np.ndarray
    face_normals: np.ndarray
    flat: np.ndarray
    normals: np.ndarray
    mids: np.ndarray

    @classmethod
    def of(cls, tool_mesh, vertex_normals):
        corners = tool_mesh.points[tool_mesh.triangles]
        normals = vertex_normals[tool_mesh.triangles]
        coef = nagata_coefficients(corners, normals)
        face = tool_mesh.face_normals()
        # flat: its plane, and its normal field the face's to round-off (the quadratic
        # field of equal vertex normals perpendicular to the edges is that normal)
        flat = ~np.any(coef != 0.0, axis=(1, 2)) & np.all(np.abs(normals - face[:, None, :]) < 1e-12, axis=(1, 2))
        return cls(corners, coef, tool_mesh.edge_neighbours(), face, flat, normals,
                   edge_mid_normals(corners, normals))


def project_on_patches(y, tri, bary, patches, flat_foot=None, full=False, steps=None, strict=False):
    """The foot P (k, 3) of points y (k, 3) on the Nagata patches and the unit normal N (k,
    3) there (the quadratic normal field, :func:`quadratic_normal`: continuous across the
    triangles, so a foot on a common edge has the same N from either side), from the nearest flat triangles ``tri`` (k,) and the barycentrics
    ``bary`` (k, 3) of the flat closest points: :data:`NAGATA_ITERATIONS` Newton steps on
    |y - x(b)|² over (b1, b2) (its Hessian T_a·T_b - (y - x)·x_ab, Gauss-Newton where that
    is not positive), each clamped to the triangle; where the last unclamped step lies
    beyond an edge with a triangle on its other side, the search goes on there (from that
    triangle's flat closest point), not back to the triangle it came from, up to
    :data:`NAGATA_HOPS` triangles; else the clamped point is kept (a foot on the surface's
    boundary). A flat patch (c = 0) with the flat foot inside it keeps that foot
    (``flat_foot``, the flat closest points, when given) and its triangle's unit normal.
    Every point's result depends on its own data alone (the same on any partition).
    ``full``: also the feet's triangles, barycentrics and whether the search was still
    leaving its last triangle when the hops ran out (unsettled). ``steps``: the Newton
    steps on the first triangle (default :data:`NAGATA_ITERATIONS`; fewer from a foot
    already close, as the last one of a point that moved little), two more wherever the
    last step was above 1e-6 (below, the error left is about its square, 1e-12).
    ``strict``: a point that would go back to the triangle it came from is unsettled too
    (from the flat nearest triangle that is a foot on their common edge; from elsewhere, it
    may be a start on the wrong side)."""
    corners, coef, neighbours = patches.corners, patches.coef, patches.neighbours
    k = len(y)
    tri = np.asarray(tri, np.int64).copy()
    b = np.asarray(bary, float).copy()
    came = np.full(k, -1, np.int64)
    # a flat patch (every c = 0: a plane's inner triangles) with the flat foot inside it:
    # the foot is the flat one already
    flat = patches.flat[tri] & np.all(b > 0.0, axis=1) & (flat_foot is not None)
    todo = np.flatnonzero(~flat)
    unsettled = np.zeros(k, bool)
    for hop in range(NAGATA_HOPS):
        if not len(todo):
            break
        t = tri[todo]
        u, free = b[todo, 1:].copy(), np.empty((len(todo), 2))
        # a flat patch: the projection on its plane
        g = np.flatnonzero(patches.flat[t])
        if len(g):
            free[g] = _on_plane(y[todo[g]], corners[t[g]])
            u[g] = _clamp_to_triangle(free[g])
        g = np.flatnonzero(~patches.flat[t])
        if len(g):
            n_steps = NAGATA_ITERATIONS if steps is None or hop > 0 else steps
            u[g], free[g], last = _newton_on_patches(y[todo[g]], corners[t[g]], coef[t[g]], u[g], n_steps)
            g = g[last > 1e-6]
            if len(g):
                u[g], free[g], _ = _newton_on_patches(y[todo[g]], corners[t[g]], coef[t[g]], u[g], 2)
        b[todo] = np.column_stack([1.0 - u.sum(axis=1), u])
        # beyond an edge (the most negative barycentric of the last unclamped step) with a
        # triangle on its other side, not the one it came from: go on there
        fb = np.column_stack([1.0 - free.sum(axis=1), free])
        e = np.argmin(fb, axis=1)
        nb = neighbours[t, e]
        wants = (fb[np.arange(len(todo)), e] < -1e-12) & (nb >= 0)
        leave = wants & (nb != came[todo])
        if strict:
            unsettled[todo[wants & ~leave]] = True
        if hop == NAGATA_HOPS - 1:
            unsettled[todo[leave]] = True
            break
        moving = todo[leave]
        came[moving] = tri[moving]
        tri[moving] = nb[leave]
        _, b[moving] = closest_on_triangles(y[moving], corners[tri[moving]])
        todo = moving
    x, N = np.empty_like(y), np.empty_like(y)
    if flat.any():
        x[flat], N[flat] = flat_foot[flat], patches.face_normals[tri[flat]]
    plane = ~flat & patches.flat[tri]
    x[plane] = np.einsum("ij,ijk->ik", b[plane], corners[tri[plane]])
    N[plane] = patches.face_normals[tri[plane]]
    curved = ~flat & ~plane
    t = tri[curved]
    x[curved], _, _ = nagata_point(b[curved], corners[t], coef[t])
    N[curved] = quadratic_normal(b[curved], patches.normals[t], patches.mids[t])
    if full:
        return x, N, tri, b, unsettled
    return x, N


def _on_plane(Y, C):
    """The parameters (b1, b2) (k, 2) of the points Y (k, 3) projected on the planes of the
    triangles C (k, 3, 3)."""
    e1, e2, r = C[:, 1] - C[:, 0], C[:, 2] - C[:, 0], Y - C[:, 0]
    a11, a12, a22 = (np.einsum("ij,ij->i", p, q) for p, q in ((e1, e1), (e1, e2), (e2, e2)))
    r1, r2 = np.einsum("ij,ij->i", r, e1), np.einsum("ij,ij->i", r, e2)
    det = a11 * a22 - a12 * a12
    return np.column_stack([(a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det])


def _newton_on_patches(Y, C, K, u, steps):
    """``steps`` Newton steps of :func:`project_on_patches` from the parameters u (k, 2):
    (the clamped parameters, the last unclamped ones, the last step's size).

    The dot products with the fixed coefficients are taken in one einsum, the clamp
    without fancy indexing (fewer numpy calls: the cost is per call, not per point)."""
    # the Hessian's coefficients: x_11 = -2 c01, x_22 = -2 c02, x_12 = c12 - c01 - c02
    KK = np.stack([K[:, 0], K[:, 2], K[:, 0] + K[:, 2] - K[:, 1]], axis=1)
    for _ in range(steps):
        x, T1, T2 = nagata_point(np.column_stack([1.0 - (u[:, 0] + u[:, 1]), u]), C, K)
        T = np.stack([T1, T2], axis=1)
        r = Y - x
        rT = np.einsum("ij,ikj->ik", r, T)
        rK = np.einsum("ij,ikj->ik", r, KK)
        g1, g2 = -rT[:, 0], -rT[:, 1]
        a11, a12, a22 = np.einsum("ij,ij->i", T1, T1), np.einsum("ij,ij->i", T1, T2), np.einsum("ij,ij->i", T2, T2)
        h11, h22, h12 = a11 - 2.0 * rK[:, 0], a22 - 2.0 * rK[:, 1], a12 - rK[:, 2]
        det = h11 * h22 - h12 * h12
        gn = ~(det > 0.1 * (a11 * a22 - a12 * a12)) | ~(h11 > 0.0)
        h11, h12, h22 = np.where(gn, a11, h11), np.where(gn, a12, h12), np.where(gn, a22, h22)
        det = h11 * h22 - h12 * h12
        free = np.empty_like(u)
        free[:, 0] = u[:, 0] + -(h22 * g1 - h12 * g2) / det
        free[:, 1] = u[:, 1] + -(h11 * g2 - h12 * g1) / det
        new = _clamp_to_triangle(free)
        last = np.abs(new - u).max(axis=1)
        u = new
    return u, free, last


def _clamp_to_triangle(u):
    """(b1, b2) pairs (k, 2) moved into the triangle b1, b2 >= 0, b1 + b2 <= 1 (beyond the
    hypotenuse: along it's normal in the parameter plane)."""
    u = np.maximum(u, 0.0)
    over = (u[:, 0] + u[:, 1]) - 1.0
    # subtracting 0.0 where inside leaves u as it is, to the bit
    u -= np.where(over > 0.0, 0.5 * over, 0.0)[:, None]
    return np.clip(u, 0.0, 1.0, out=u)


TOOL_SHAPES = {cls.shape: cls for cls in (Sphere, Hemisphere, Plane, Ring, MeshTool)}


def make_tool(spec):
    """Build a tool from a validated ``[[tools]]`` table (a dict with SPEC's keys).

    Keys that the shape does not take (e.g. those of other modules) are ignored.
    """
    shape = spec.get("shape")
    if shape not in TOOL_SHAPES:
        raise ValueError(f"tool shape must be one of {sorted(TOOL_SHAPES)}, got {shape!r}")
    cls = TOOL_SHAPES[shape]
    accepted = inspect.signature(cls).parameters
    kwargs = {key: value for key, value in spec.items() if key in accepted}
    kwargs.setdefault("name", shape)
    return cls(**kwargs)
