r"""Second-gradient energy of the yarns and its C0 interior-penalty discretisation.

DESIGN.md section 3. Per unit reference measure (volume for solids, area for shells and
plane blanks) the yarn-bending energy is

    solid:  W_II = 1/2 (a1 i12,1^2 + a2 i12,2^2 + b1 i13,1^2 + b2 i23,2^2)
    shell:  W_II = 1/2 (a1 i12,1^2 + a2 i12,2^2) + 1/2 (b1 k1^2 + b2 k2^2)
    plane:  W_II = 1/2 (a1 i12,1^2 + a2 i12,2^2)

with (.),k = grad_X(.) . D_k and, for shells, the yarn curvatures
k_a = D_a . b D_a / lambda_a^2 = N . (G D_a D_a) / lambda_a^2 (b_ab = N . phi,ab the
curvature of the current mid-surface, N its unit normal, G = grad grad u). alpha = [a1, a2]
and beta = [b1, b2] are the scene's ``[second_gradient]`` (N for solids, N.mm for shells
and plane blanks: W_II is then already per unit area; no thickness factor).

Every term is 1/2 c s^2 with s = s(F; G) *linear* in G. For the angle invariants
i_ab = f_a . f_b / (lambda_a lambda_b), f_a = F D_a, lambda_a = |f_a|, the gradient is
(d i_ab / dF) : (G D_k), written out as

    i_ab,k = (h_a . f_b + f_a . h_b) / (lambda_a lambda_b)
             - i_ab (f_a . h_a / lambda_a^2 + f_b . h_b / lambda_b^2),
    h_a = G[:, J, K] D_a[J] D_k[K]  (= d f_a / dX_k),

(tests check it against ``ufl.diff`` of the invariants of invariants.py). Because s is
linear in G, the hyperstress T = dW/dG applied to a direction H is
T : H = sum c s(F; G) s(F; H), and the interior-penalty consistency term
j . T:(n x n) = T : (j x n x n) is the same closed form with h_a = j (n . D_a)(n . D_k):
small UFL expressions, hence small kernels (see benchmarks/second_gradient_cost.py).

C0 interior penalty (:func:`c0ip_energy`): on C0 Lagrange elements grad u jumps across
facets; the energy is completed by

    Pi_IP = int_dS [ -j . avg(T : (n x n)) + 1/2 eta a / h_F j . j ],
    j = jump(grad u, n) = grad u(+) n(+) + grad u(-) n(-),

T : (n x n) contracting T's last two indices with n(+) on both sides, so that ``avg`` is
a true average. ``ufl.derivative`` of the total energy then gives the consistent residual
and the exact, symmetric Jacobian. On the boundary, ``ds`` terms of the same form impose
weakly

- ``"clamped"``: grad u . n = 0, every component (the edge keeps its reference tangent
  plane); u = 0 itself is the caller's Dirichlet condition;
- ``"mirror"``: (I - N x N) grad u . n = 0, the normal derivative of the displacement
  components tangential to the mirror plane, N the facet normal embedded in the
  displacement space (for shells u_z is tangential). The normal component u . N = 0 is
  the caller's Dirichlet condition.

h_F = |K| / |F|, cell volume over facet area (averaged as 1/h_F = |F| avg(1/|K|) on
interior facets), computed pointwise from the Jacobians so that it holds for simplices,
quadrilaterals and hexahedra: 1/h_F ~ 1/h in 2D and 3D alike.

Quadrature degrees are explicit (:func:`default_degrees`): the estimated degrees of
these rational expressions are far higher and cost much more for no accuracy. Never
below 2 (:data:`MIN_DEGREE`: one-point rules are miscompiled by FFCx 0.11 next to other
rules). Meshes carrying dS integrals in parallel need ``GhostMode.shared_facet``.
"""

from __future__ import annotations

from dataclasses import dataclass

import ufl

#: volume of the reference cell of each cell type (basix/UFL reference cells)
REFERENCE_VOLUME = {"interval": 1.0, "triangle": 0.5, "quadrilateral": 1.0,
                    "tetrahedron": 1.0 / 6.0, "hexahedron": 1.0}

#: boundary kinds of ``ds_terms``
KINDS = ("mirror", "clamped")

#: the smallest quadrature degree used. FFCx 0.11 (DOLFINx 0.11) generates wrong code for a
#: form in which an integral with a one-point rule (degree 0 or 1 on any cell or facet)
#: meets another integral of the same type with another rule and a common subexpression
#: (e.g. grad u): the one-point values are reused at the other rule's points. Seen with
#: ``a(grad u)**2 * dx(degree 4) + a(grad u) * dx(degree 1)`` on triangles, quadrilaterals
#: and tetrahedra, for dx, ds and dS; degrees >= 2 are correct.
MIN_DEGREE = 2

#: the terms of W_II per kinematics: (name, coefficient, kind, data); kind "angle" with
#: data (a, b, k) is i_ab,k; kind "curvature" with data a is k_a (0-based indices)
TERMS = {
    "plane": (("i12,1", "a1", "angle", (0, 1, 0)), ("i12,2", "a2", "angle", (0, 1, 1))),
    "shell": (("i12,1", "a1", "angle", (0, 1, 0)), ("i12,2", "a2", "angle", (0, 1, 1)),
              ("k1", "b1", "curvature", 0), ("k2", "b2", "curvature", 1)),
    "solid": (("i12,1", "a1", "angle", (0, 1, 0)), ("i12,2", "a2", "angle", (0, 1, 1)),
              ("i13,1", "b1", "angle", (0, 2, 0)), ("i23,2", "b2", "angle", (1, 2, 1))),
}


def term_coefficients(kind: str, alpha, beta) -> dict:
    """{term name: coefficient} of the terms of W_II that kinematics ``kind`` has, from
    alpha = (a1, a2) and beta = (b1, b2) (plane blanks: the alpha terms only)."""
    c = {"a1": alpha[0], "a2": alpha[1], "b1": beta[0], "b2": beta[1]}
    return {name: c[key] for name, key, _, _ in TERMS[kind]}


# ------------------------------------------------------------------------------------
# generic C0 interior penalty of an energy of grad grad u


def _domain(u, mesh):
    if mesh is not None:
        return ufl.domain.as_domain(mesh)
    return ufl.domain.extract_unique_domain(u)


def _element_degree(u, default: int = 2) -> int:
    try:
        return int(u.ufl_function_space().ufl_element().degree)
    except AttributeError:  # a UFL expression rather than a Function
        return default


def default_degrees(degree: int, cellname: str) -> dict:
    """Quadrature degrees ``{"dx", "dS", "ds"}`` for Lagrange degree ``degree``.

    With p the degree, grad u is of degree p - 1 and grad grad u of degree p - 2 on
    affine simplices. Facets: degree 2(p - 1), exact for the quadratic part of the facet
    terms (j . j and j . T:nn with frozen coefficients); fewer points would leave part of
    the jump unpenalised. Cells: on simplices 2(p - 2), exact for the linearised W_II,
    but at least 2: a one-point rule (degree 0 or 1) is miscompiled by FFCx 0.11 whenever
    the form has another integral of the same type with another rule (see
    :data:`MIN_DEGREE`). On quadrilaterals and hexahedra grad grad u is of degree p in the
    other directions and 2(p - 1) is needed (fewer points lose the convergence of the
    linear biharmonic test).
    """
    q_facet = max(2 * (degree - 1), MIN_DEGREE)
    q_cell = 2 * (degree - 1) if cellname in ("quadrilateral", "hexahedron") else 2 * (degree - 2)
    return {"dx": max(q_cell, MIN_DEGREE), "dS": q_facet, "ds": q_facet}


def _degrees(quadrature_degree, u, domain) -> dict:
    q = default_degrees(_element_degree(u), domain.ufl_cell().cellname)
    if isinstance(quadrature_degree, int):
        q = dict.fromkeys(q, quadrature_degree)
    elif quadrature_degree:
        q.update(quadrature_degree)
    return q


def _with_degree(measure, degree):
    md = dict(measure.metadata())
    md.setdefault("quadrature_degree", degree)
    if md["quadrature_degree"] < MIN_DEGREE:
        raise ValueError(f"quadrature degree {md['quadrature_degree']} for {measure.integral_type()}: "
                         f"use {MIN_DEGREE} or more (one-point rules are miscompiled next to other "
                         "rules by FFCx 0.11, see MIN_DEGREE)")
    return measure.reconstruct(metadata=md)


def inverse_facet_size(domain, interior: bool = True):
    """1/h_F = |F| / |K|, facet area over cell volume; on an interior facet |F| avg(1/|K|).

    Both measures are |det J| times the reference measure, pointwise: exact for affine
    cells, the local value for bilinear quadrilaterals and trilinear hexahedra.
    """
    cell = domain.ufl_cell()
    facet = cell.facet_types[0].cellname
    vol = abs(ufl.JacobianDeterminant(domain)) * REFERENCE_VOLUME[cell.cellname]
    area = abs(ufl.geometry.FacetJacobianDeterminant(domain)) * REFERENCE_VOLUME[facet]
    if interior:
        return area("+") * ufl.avg(1.0 / vol)
    return area / vol


def _embedded_normal(n, ncomp: int):
    """The facet normal as a vector of the displacement space (zero padded)."""
    tdim = n.ufl_shape[0]
    return ufl.as_vector([n[i] if i < tdim else 0.0 for i in range(ncomp)])


def c0ip_energy(W, G, u, *, stiffness, penalty, dS, ds_terms=(), mesh=None,
                hyperstress_nn=None, quadrature_degree=None) -> ufl.Form:
    r"""\int W dx plus the C0 interior-penalty terms of the module docstring.

    ``W``: a UFL expression of the ``ufl.variable`` ``G`` (standing for grad grad u) and
    of ``u``; the hyperstress is T = dW/dG. ``stiffness``: the stiffness scale a of the
    penalty, ``penalty``: the dimensionless eta (floats or Constants). ``dS``: the interior
    facet measure (its subdomain id and data are kept). ``ds_terms``: pairs
    ``(ds_measure, kind)``, ``kind`` in ``{"mirror", "clamped"}``, each measure restricted
    to its facets, e.g. ``ds(3)`` of a measure with facet tags. ``mesh``: the mesh if
    ``u`` does not tell it.

    ``hyperstress_nn(side, j, n)``, optional: T : (j x n x n) on ``side`` ("+", "-" or
    None on the boundary), for energies that know it in closed form (cheaper kernels);
    by default ``inner(diff(W, G)(side) . n . n, j)``.
    ``quadrature_degree``: an int for every term or a dict with keys "dx", "dS", "ds"
    overriding :func:`default_degrees`; a degree already in a measure's metadata wins.
    """
    domain = _domain(u, mesh)
    q = _degrees(quadrature_degree, u, domain)
    dx = _with_degree(ufl.Measure("dx", domain=domain), q["dx"])
    n = ufl.FacetNormal(domain)
    scale = penalty * stiffness

    if hyperstress_nn is None:
        T = ufl.diff(W, G)

        def hyperstress_nn(side, jv, nv):
            Ts = T if side is None else T(side)
            return ufl.inner(ufl.dot(ufl.dot(Ts, nv), nv), jv)

    j = ufl.jump(ufl.grad(u), n)
    consistency = 0.5 * (hyperstress_nn("+", j, n("+")) + hyperstress_nn("-", j, n("+")))
    energy = W * dx + (-consistency + 0.5 * scale * inverse_facet_size(domain) * ufl.inner(j, j)) \
        * _with_degree(dS, q["dS"])

    for ds, kind in ds_terms:
        if kind not in KINDS:
            raise ValueError(f"unknown boundary kind {kind!r}: one of {KINDS}")
        jb = ufl.dot(ufl.grad(u), n)
        if kind == "mirror":
            if len(u.ufl_shape) != 1:
                raise ValueError("a mirror condition needs a vector displacement")
            N = _embedded_normal(n, u.ufl_shape[0])
            jb = jb - ufl.inner(jb, N) * N
        energy += (-hyperstress_nn(None, jb, n)
                   + 0.5 * scale * inverse_facet_size(domain, interior=False) * ufl.inner(jb, jb)) \
            * _with_degree(ds, q["ds"])
    return energy


# ------------------------------------------------------------------------------------
# the yarns' second-gradient energy


def _pair(v) -> tuple[float, float]:
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise ValueError(f"expected a number or a pair [warp, weft], got {v!r}")
        return float(v[0]), float(v[1])
    return float(v), float(v)


def _dot(x, y):
    return sum(a * b for a, b in zip(x, y))


def _combine(vec, weights):
    """sum_J vec[J] w[J] for numeric weights, skipping (round-off) zeros: yarns along the
    axes give shorter expressions."""
    terms = [vec[J] * float(w) for J, w in enumerate(weights) if abs(w) > 1e-14]
    return sum(terms[1:], terms[0])


class _YarnFrame:
    """The yarn vectors f_a = F D_a, their metric and (shells) the unit normal, as
    explicit scalar UFL expressions of F (restricted if F is)."""

    def __init__(self, kin, F, normal=None):
        self.D = kin.D_np
        nc = F.ufl_shape[0]
        self.f = [[_combine([F[i, J] for J in range(F.ufl_shape[1])], d) for i in range(nc)] for d in self.D]
        nd = len(self.D)
        self.inv_c = [1.0 / _dot(self.f[a], self.f[a]) for a in range(nd)]     # 1 / lambda_a^2
        self._cache = {}
        self.normal = normal

    def angle(self, a, b):
        """(i_ab, 1/(lambda_a lambda_b))."""
        if (a, b) not in self._cache:
            r = ufl.sqrt(self.inv_c[a] * self.inv_c[b])
            self._cache[a, b] = (_dot(self.f[a], self.f[b]) * r, r)
        return self._cache[a, b]

    def angle_gradient(self, a, b, h_a, h_b):
        """i_ab,k with h_a = d f_a / dX_k, h_b = d f_b / dX_k (linear in h)."""
        i_ab, r = self.angle(a, b)
        fa, fb = self.f[a], self.f[b]
        return ((_dot(h_a, fb) + _dot(fa, h_b)) * r
                - i_ab * (_dot(fa, h_a) * self.inv_c[a] + _dot(fb, h_b) * self.inv_c[b]))

    def curvature(self, a, h_aa):
        """k_a = N . h_aa / lambda_a^2 with h_aa = G D_a D_a (linear in h)."""
        return _dot(self.normal, h_aa) * self.inv_c[a]


def _second_derivative_direction(G, D):
    """h(a, k) = G[:, J, K] D_a[J] D_k[K] as a list of scalars."""
    nc, tdim = G.ufl_shape[0], G.ufl_shape[1]

    def h(a, k):
        return [_combine([_combine([G[i, J, K] for K in range(tdim)], D[k]) for J in range(tdim)], D[a])
                for i in range(nc)]
    return h


def _jump_direction(jv, nv, D):
    """h(a, k) for H = j x n x n: j (n . D_a)(n . D_k)."""
    nD = [_combine([nv[J] for J in range(nv.ufl_shape[0])], d) for d in D]

    def h(a, k):
        return [jv[i] * (nD[a] * nD[k]) for i in range(jv.ufl_shape[0])]
    return h


#: interior-facet tag of :func:`interior_facet_tags`: facets whose terms can be nonzero
SEEN_FACETS = 1


def facets_across_the_thickness(mesh, D):
    """Boolean per local facet (owned and ghost): the facet's normal is the thickness
    direction D3 of a solid (the facets between its layers, its top and bottom faces).

    On a facet of normal n the singular part of grad grad u of a C0 field is j x n x n
    (only the normal derivative jumps), and every term of W_II reads it through
    h(a, k) = j (n . D_a)(n . D_k) with D_k an in-plane yarn (k = 1, 2): on these facets
    n . D_k = 0, the consistency terms vanish identically, and W_II controls no jump (and
    prescribes no normal derivative) there that a penalty would have to enforce. None for
    shells and plane blanks, where every facet counts."""
    import numpy as np
    from dolfinx import mesh as dmesh

    if mesh.topology.dim != 3 or len(D) != 3:
        return None
    fdim = 2
    mesh.topology.create_entities(fdim)
    mesh.topology.create_connectivity(fdim, 3)
    imap = mesh.topology.index_map(fdim)
    nf = imap.size_local + imap.num_ghosts                       # ghosts too: dS needs both sides
    X = mesh.geometry.x[dmesh.entities_to_geometry(mesh, fdim, np.arange(nf, dtype=np.int32))]
    a = X[:, 1] - X[:, 0]                                         # an edge and (quads) a diagonal
    b = X[:, -1] - X[:, 0]
    normal = np.cross(a, b)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return np.abs(normal @ np.asarray(D[2], dtype=float)) > 1.0 - 1e-10


def interior_facet_tags(mesh, D, across=None):
    """Facet tags marking with :data:`SEEN_FACETS` the facets on which W_II can see a jump,
    or None when that is every facet: all but :func:`facets_across_the_thickness` (L layers
    on an n x n grid: (L - 1) n^2 of the 2 n (n - 1) L + (L - 1) n^2 interior facets, 22 %
    for two layers on 10 x 10). ``across``: that function's result, if already at hand."""
    import numpy as np
    from dolfinx import mesh as dmesh

    if across is None:
        across = facets_across_the_thickness(mesh, D)
    if across is None:
        return None
    seen = np.flatnonzero(~across).astype(np.int32)
    return dmesh.meshtags(mesh, 2, seen, np.full(len(seen), SEEN_FACETS, dtype=np.int32))


@dataclass
class SecondGradient:
    """W_II of DESIGN.md section 3 on the kinematics ``kin``, with its C0-IP terms.

    ``alpha`` = (a1, a2) in-plane yarn bending; ``beta`` = (b1, b2) out-of-plane bending
    (i13,1 and i23,2 for solids, the yarn curvatures k1, k2 for shells; unused for plane
    blanks); ``penalty`` the interior-penalty factor eta. The coefficients are per unit
    reference measure, as the SPEC gives them (N for solids, N.mm for shells and plane
    blanks); ``area_factor`` multiplies them (1 by default).
    ``quadrature_degree``: None for :func:`default_degrees`, an int, or a dict.
    """

    kin: object
    alpha: tuple = (0.0, 0.0)
    beta: tuple = (0.0, 0.0)
    penalty: float = 10.0
    area_factor: float = 1.0
    quadrature_degree: object = None

    def __post_init__(self):
        self.alpha = _pair(self.alpha)
        self.beta = _pair(self.beta)
        self.penalty = float(self.penalty)
        self.area_factor = float(self.area_factor)

    def __add__(self, other: "SecondGradient") -> "SecondGradient":
        """The sum of two energies on the same kinematics (e.g. ``[second_gradient]`` and a
        fabric's shell bending): one set of interior-penalty terms instead of two."""
        if other.kin is not self.kin:
            raise ValueError("second-gradient energies on different kinematics")
        a = [self.area_factor * x + other.area_factor * y for x, y in zip(self.alpha, other.alpha)]
        b = [self.area_factor * x + other.area_factor * y for x, y in zip(self.beta, other.beta)]
        return SecondGradient(self.kin, alpha=a, beta=b, penalty=max(self.penalty, other.penalty),
                              quadrature_degree=self.quadrature_degree or other.quadrature_degree)

    @classmethod
    def from_table(cls, table, kin, area_factor=None, **kwargs) -> "SecondGradient":
        """From the validated ``[second_gradient]`` table {"alpha", "beta", "penalty"};
        beta defaults to alpha, penalty to 10."""
        alpha = table["alpha"]
        beta = table.get("beta")
        return cls(kin, alpha=alpha, beta=alpha if beta is None else beta,
                   penalty=table.get("penalty", 10.0),
                   area_factor=1.0 if area_factor is None else area_factor, **kwargs)

    # --- coefficients ------------------------------------------------------------------
    @property
    def coefficients(self) -> dict:
        """{term name: coefficient (times area_factor)} of the terms this kinematics has."""
        return {name: self.area_factor * c
                for name, c in term_coefficients(self.kin.kind, self.alpha, self.beta).items()}

    @property
    def stiffness(self) -> float:
        """The stiffness scale a of the penalty: the largest coefficient."""
        return max(self.coefficients.values())

    @property
    def active(self) -> bool:
        return self.stiffness > 0.0

    # --- the measures s(F; H), linear in H ---------------------------------------------
    def _frame(self, u, side=None):
        F = self.kin.F(u)
        N = self.kin.normal(u) if self.kin.kind == "shell" else None
        if side is not None:
            F = F(side)
            N = None if N is None else N(side)
        nrm = None if N is None else [N[i] for i in range(3)]
        return _YarnFrame(self.kin, F, nrm)

    def _measures(self, frame, h):
        """{name: s} for the terms with a nonzero coefficient, h(a, k) the direction."""
        c = self.coefficients
        out = {}
        for name, _, kind, data in TERMS[self.kin.kind]:
            if c[name] == 0.0:
                continue
            if kind == "angle":
                a, b, k = data
                out[name] = frame.angle_gradient(a, b, h(a, k), h(b, k))
            else:
                out[name] = frame.curvature(data, h(data, data))
        return out

    def gradients(self, u, G=None) -> dict:
        """The quantities of W_II ({"i12,1": ..., "k1": ...}) as UFL expressions of u
        (and of G, grad grad u by default), for the terms with a nonzero coefficient."""
        G = ufl.grad(ufl.grad(u)) if G is None else G
        return self._measures(self._frame(u), _second_derivative_direction(G, self.kin.D_np))

    def density(self, u, G=None, coefficients=None):
        """W_II per unit reference measure (UFL; G defaults to grad grad u). The
        coefficients are :attr:`coefficients` unless given (e.g. as Constants)."""
        c = self.coefficients if coefficients is None else coefficients
        s = self.gradients(u, G)
        terms = [0.5 * c[name] * v ** 2 for name, v in s.items()]
        return sum(terms[1:], terms[0]) if terms else ufl.as_ufl(0.0)

    def hyperstress_nn(self, u, side, jv, nv, coefficients=None):
        """T : (j x n x n) = sum c s(F; G) s(F; j x n x n) on ``side`` (None: boundary)."""
        c = self.coefficients if coefficients is None else coefficients
        D = self.kin.D_np
        frame = self._frame(u, side)
        G = ufl.grad(ufl.grad(u))
        G = G if side is None else G(side)
        sG = self._measures(frame, _second_derivative_direction(G, D))
        sJ = self._measures(frame, _jump_direction(jv, nv, D))
        terms = [c[name] * sG[name] * sJ[name] for name in sG]
        return sum(terms[1:], terms[0])

    def energy(self, u, dS, ds_terms=()) -> ufl.Form:
        """int W_II dx + its C0-IP terms on ``dS`` and ``ds_terms`` (see
        :func:`c0ip_energy`); an empty form when every coefficient is zero.

        The coefficients, the stiffness scale and the penalty enter as ``fem.Constant``s:
        blanks that differ only in their values (a study over alpha) share the compiled
        kernels. Only which coefficients are zero changes the form."""
        if not self.active:
            return ufl.Form([])
        from dolfinx import fem

        msh = self.kin.mesh
        c = {name: fem.Constant(msh, value) for name, value in self.coefficients.items() if value != 0.0}
        G = ufl.variable(ufl.grad(ufl.grad(u)))
        return c0ip_energy(self.density(u, G, c), G, u, stiffness=fem.Constant(msh, self.stiffness),
                           penalty=fem.Constant(msh, self.penalty), dS=dS, ds_terms=ds_terms, mesh=msh,
                           hyperstress_nn=lambda side, jv, nv: self.hyperstress_nn(u, side, jv, nv, c),
                           quadrature_degree=self.quadrature_degree)


def shell_bending(bending, kin, penalty: float = 10.0, **kwargs) -> SecondGradient:
    """The fabric's bending stiffness B (N.mm, a number or [warp, weft]) of a shell:
    1/2 B (k1^2 + k2^2) per unit area with its C0-IP terms (a :class:`SecondGradient`
    with alpha = 0, beta = B)."""
    if kin.kind != "shell":
        raise ValueError(f"bending stiffness is for shells, not {kin.kind} kinematics")
    return SecondGradient(kin, alpha=0.0, beta=bending, penalty=penalty, **kwargs)
