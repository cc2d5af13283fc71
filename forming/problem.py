"""The discrete problem: the energy composed from the effects the scene names.

Only what the scene names is built: the material's energy always; the second gradient
only with ``[second_gradient]`` (or a shell fabric's ``bending``); one contact term per
tool only with ``[[tools]]``; the pseudo-viscous term only with ``process.stabilization``,
the normal contact damping only with ``process.contact_damping``; the blank's weight only
with ``blank.areal_mass`` (forming.weight).
Each effect is an :class:`forming.terms.EnergyTerm`; the residual is the derivative of the
sum of their energies plus the non-potential parts (friction), the Jacobian its derivative.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from forming.invariants import Invariants, shear_angle_deg
from forming.kinematics import make_kinematics
from forming.materials import make_material
from forming.terms import EnergyTerm, TermBase, quadrature_degree, reduced_quadrature_degree  # noqa: F401

#: the four sides that ``where = "perimeter"`` names
PERIMETER = ("x_min", "x_max", "y_min", "y_max")

#: number of copies a face of a quarter blank has in the full blank (SPEC "Results")
QUARTER_COPIES = {"x_max": 2, "y_max": 2, "x_min": 2, "y_min": 2, "top": 4, "bottom": 4}


@dataclass
class MaterialTerm(TermBase):
    """The first-gradient strain energy  ∫ area_factor W(F) dx.

    Materials that split their energy as ``energy_parts(kin, F) -> (yarn_tension, rest)``
    get selective reduced integration on quadrilaterals and hexahedra: the yarn-tension
    part with Gauss points of degree 2(p - 1) (2x2 for Q2), which removes the tension
    locking of nearly inextensible yarns that are not aligned with the mesh, the rest
    (shear, transverse terms) fully integrated, which keeps the element free of spurious
    zero-energy modes (full reduced integration showed a checkerboard of shear in the bias
    extension, and a strip of Q2 hexahedra with a displacement 75% off).
    """

    kin: object
    material: object
    u: object
    quadrature_degree: int
    reduced_degree: int | None = None
    name: str = "material"

    def density(self):
        return self.kin.area_factor * self.material.energy_density(self.kin, self.kin.F(self.u))

    def energy(self):
        mesh = self.kin.mesh
        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": self.quadrature_degree})
        parts = getattr(self.material, "energy_parts", None)
        if self.reduced_degree is None or parts is None:
            return self.density() * dx
        tension, rest = parts(self.kin, self.kin.F(self.u))
        dx_r = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": self.reduced_degree})
        a = self.kin.area_factor
        return a * tension * dx_r + a * rest * dx


@dataclass
class SecondGradientTerm(TermBase):
    """Yarn bending: W_II and its C0 interior-penalty terms (forming.second_gradient), the
    scene's [second_gradient] and a shell fabric's ``bending`` summed into one energy so
    that the interior facets are integrated once."""

    model: object
    u: object
    dS: object
    ds_terms: tuple
    name: str = "second_gradient"

    def energy(self):
        return self.model.energy(self.u, self.dS, self.ds_terms)


def second_gradient_terms(scene, kin, blank, u):
    """The second-gradient term of the scene, or none when every coefficient is zero.

    Weak boundary conditions on the normal derivative: mirror planes of a quarter blank,
    and clamps (boundaries with every component prescribed, the yarns held in jaws).
    Solids leave out the facets across the thickness (normal D3: between the layers, and
    a clamped top or bottom face), where W_II reads no normal derivative
    (forming.second_gradient.facets_across_the_thickness): a clamped bottom must not
    also hold du/dz = 0."""
    from forming.second_gradient import SecondGradient, shell_bending

    models = []
    if scene["second_gradient"] is not None:
        models.append(SecondGradient.from_table(scene["second_gradient"], kin))
    bending = scene["material"].get("bending")
    if kin.kind == "shell" and bending:
        penalty = (scene["second_gradient"] or {}).get("penalty", 10.0)
        models.append(shell_bending(bending, kin, penalty=penalty))
    model = models[0] if len(models) == 1 else models[0] + models[1]
    if not model.active:
        return []
    if (scene["second_gradient"] or {}).get("method") == "micromorphic":
        return [_micromorphic_term(scene, kin, blank, u, model)]
    from forming.second_gradient import SEEN_FACETS, facets_across_the_thickness, interior_facet_tags

    mesh = blank.mesh
    across = facets_across_the_thickness(mesh, kin.D_np)
    tags = interior_facet_tags(mesh, kin.D_np, across)
    dS = ufl.Measure("dS", domain=mesh) if tags is None else \
        ufl.Measure("dS", domain=mesh, subdomain_data=tags)(SEEN_FACETS)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=blank.facet_tags)

    def seen(tag):
        """False for a boundary all of whose facets lie across the thickness (on every rank)."""
        if across is None:
            return True
        facets = blank.facet_tags.find(tag)
        return mesh.comm.allreduce(int(np.any(~across[facets])), op=MPI.MAX) == 1

    ds_terms = [(ds(blank.boundaries[name]), "mirror") for name in blank.mirrors
                if seen(blank.boundaries[name])]
    ds_terms += [(ds(blank.boundaries[name]), "clamped") for name in _clamped_boundaries(scene, blank)
                 if seen(blank.boundaries[name])]
    return [SecondGradientTerm(model, u, dS, tuple(ds_terms))]


def _clamped_boundaries(scene, blank):
    """Names of the tagged boundaries whose every displacement component is prescribed
    (``perimeter`` as its four sides): the yarns held in jaws, where the second gradient
    prescribes the normal derivative."""
    names = []
    for e in scene["boundary"]:
        if e.get("displacement") is None or "free" in e["displacement"]:
            continue
        sides = PERIMETER if e["where"] == "perimeter" else (e["where"],)
        names += [n for n in sides if n in blank.boundaries and n not in names]
    return names


def _micromorphic_term(scene, kin, blank, u, model):
    """W_II by its micromorphic discretisation (forming.micromorphic): theta for i12,
    fixed to the reference on the clamped boundaries."""
    from forming.micromorphic import MicromorphicTerm

    c = model.coefficients
    names = _clamped_boundaries(scene, blank)
    facets = np.unique(np.concatenate([boundary_facets(blank, n) for n in names])) if names else []
    return MicromorphicTerm(kin, u, (c["i12,1"], c["i12,2"]), model.penalty, np.asarray(facets, dtype=np.int32),
                            scene["blank"]["degree"])


@dataclass
class StabilizationTerm(TermBase):
    """Pseudo-viscous damping against buckling: 1/2 (c k / dtau) ∫ |u - u_prev|^2 dx with
    k = area_factor E_ref / L^2 (E_ref the material's reference stiffness, L the blank's
    largest side: the stiffness of a membrane of the blank's size), so that c is
    dimensionless; its dissipation per step is (c k / dtau) ∫ |u - u_prev|^2 dx. (k with
    the mesh size instead of L made c = 1e-4 dissipate 40 times the strain energy on the
    glass hemisphere.)"""

    c: float
    stiffness: float
    u: object
    u_prev: object
    name: str = "stabilization"
    inv_dtau: object = None

    def __post_init__(self):
        self.inv_dtau = fem.Constant(self.u.function_space.mesh, 1.0)

    def energy(self):
        du = self.u - self.u_prev
        return 0.5 * self.c * self.stiffness * self.inv_dtau * ufl.dot(du, du) * ufl.dx

    def dissipation_form(self):
        du = self.u - self.u_prev
        return self.c * self.stiffness * self.inv_dtau * ufl.dot(du, du) * ufl.dx

    def begin_increment(self, tau, dtau):
        self.inv_dtau.value = 1.0 / dtau


#: the normal contact damping's clearance, as a fraction of the blank's thickness: it acts
#: where the blank was within this of a fixed tool and of another tool at the increment's
#: start (a flange held between the die and the holder is within the contact's
#: penetration of both, ~1e-3 mm on the glass hemisphere)
DAMPING_CLEARANCE = 0.1


class ContactDampingTerm(TermBase):
    """Normal contact damping (``process.contact_damping`` = c) of a blank held between
    tools: a viscous pressure against the change of the blank's gap to every fixed tool
    (no motion, no force: the die), where at the increment's start the blank was within
    the clearance h = DAMPING_CLEARANCE x thickness of that tool and of another (the
    holder), the flange under the blank holder,

        p_d = c K (dtau0 / dtau) w (g - g_prev),
        w = clamp(1 - g_prev / h, 0, 1) max_other clamp(1 - g'_prev / h, 0, 1),

    K the contact stiffness (``contact.stiffness``), dtau0 = 1 / ``process.steps`` (at the
    nominal increment the damping's normal stiffness is c K, stiffer when the increment is
    cut back, as a viscosity is), g the gap (the contact's, forming.contact), g_prev and w
    those of the increment's start (fixed within the increment). The term is the
    increment's pseudo-potential ½ c K (dtau0/dtau) ∫ w (g - g_prev)² dA: the blank sliding
    along the tool (the draw-in) is not damped, only its motion towards and away from it.
    Its dissipation in a step is the damping pressure's work on that motion,
    c K (dtau0/dtau) ∫ w (g - g_prev)² dA (:meth:`dissipation_form`), reported in the
    history with the pseudo-viscous ``stabilization``'s.

    Why: on the glass hemisphere the flange between the die and the holder floats within
    the penalty's penetration (1e-3 mm) of both; from 55 mm of stroke hundreds of its
    nodes flip in and out of contact with one or the other from one Newton iteration to
    the next, each flip switching its friction on or off, and the in-plane friction
    residual of the flange is what holds Newton for 10-28 iterations (benchmarks/reports/
    flange.md). The damping gives the flange's normal motion a stiffness within the
    increment, so that it no longer jumps across the contact's kink."""

    name = "contact_damping"

    def __init__(self, c, stiffness, fixed, others, kin, u, u_prev, clearance, dtau0):
        mesh = u.function_space.mesh
        self.c = float(c)
        self.factor = fem.Constant(mesh, float(c))
        self.scale = fem.Constant(mesh, 1.0)          # K dtau0 / dtau
        self.stiffness, self.dtau0, self.clearance = float(stiffness), float(dtau0), float(clearance)
        self.u, self.u_prev = u, u_prev
        self.tools = [t.tool.name for t in fixed]
        h = self.clearance

        def closeness(t):
            # the tool where it was accepted (its offset at the increment's start: the
            # current offset cancels, so the weight does not depend on a force-controlled
            # tool's position, an unknown of the bordered system)
            surf = t.surface
            x_prev = surf.point(u_prev) + t.tool.offset - t.offset_start
            g_prev = surf.gap(t.tool, x_prev)
            return ufl.max_value(ufl.min_value(1.0 - g_prev / h, 1.0), 0.0), g_prev

        near = [closeness(t) for t in fixed + others]
        self._parts = []
        for i, t in enumerate(fixed):
            w_t, g_prev = near[i]
            other = [near[j][0] for j in range(len(near)) if j != i]
            if not other:
                continue
            held = other[0]
            for o in other[1:]:
                held = ufl.max_value(held, o)
            self._parts.append((w_t * held, t.gap - g_prev, t.surface.measure))
        if not self._parts:
            raise ValueError("process.contact_damping needs a fixed tool and another one")

    def _quadratic(self):
        forms = [w * dg * dg * dm for w, dg, dm in self._parts]
        return self.factor * self.scale * sum(forms[1:], forms[0])

    def energy(self):
        return 0.5 * self._quadratic()

    def dissipation_form(self):
        return self._quadratic()

    def begin_increment(self, tau, dtau):
        self.scale.value = self.stiffness * self.dtau0 / dtau


def _contact_damping_term(scene, kin, terms, u, u_prev):
    """The ContactDampingTerm of ``process.contact_damping``: the fixed analytic tools
    damped, held against any other tool."""
    contacts = [t for t in terms if hasattr(t, "tool") and t.tool.shape != "mesh"]
    fixed = [t for t in contacts if not getattr(t, "controlled", False)
             and (t.tool.motion is None or not np.any(t.tool.motion))]
    others = [t for t in contacts if t not in fixed]
    return ContactDampingTerm(scene["process"]["contact_damping"], scene["contact"]["stiffness"], fixed, others,
                              kin, u, u_prev, DAMPING_CLEARANCE * kin.thickness, 1.0 / scene["process"]["steps"])


@dataclass
class PrescribedBoundary:
    """A [[boundary]] entry: components prescribed on a tagged boundary, ramped with tau.

    Its reaction is the generalised force conjugate to the boundary's stroke s(tau):
    R = sum_i r_i du_i/dtau / (ds/dtau), r the residual (the force the boundary applies to
    the blank) at the boundary's dofs. For a uniform displacement d that is r . d/|d|; a
    clamp (d = 0) reports |sum r|.
    """

    where: str
    target: np.ndarray            # full prescribed displacement (nan where free)
    dofs: list                    # per component: dof indices (parent, unrolled, local)
    values: list                  # per component: Constant holding tau * target (None where free)
    bcs: list
    copies: int = 1

    def set_time(self, tau):
        for comp, value in enumerate(self.values):
            if value is not None:
                value.value = tau * self.target[comp]

    def stroke(self, tau):
        return tau * float(np.linalg.norm(np.nan_to_num(self.target)))

    def reaction(self, r, nown, comm):
        comps = np.zeros(3)
        for c, dofs in enumerate(self.dofs):
            if dofs is not None:
                comps[c] = r[dofs[dofs < nown]].sum()
        comps = comm.allreduce(comps, op=MPI.SUM) * self.copies
        t = np.nan_to_num(self.target)
        n = np.linalg.norm(t)
        if n > 0:
            return float(comps[: len(t)] @ t / n)
        return float(np.linalg.norm(comps))


@dataclass
class PictureFrame:
    """The picture-frame test: the hinged frame's pure shear imposed on the whole perimeter.

    With the yarns along the frame's arms, both arms rotate by gamma/2 towards the pulled
    diagonal: F(gamma) = [[cos g/2, sin g/2], [sin g/2, cos g/2]] in the yarn frame, u = (F - I) X
    (X from the blank's centre), gamma = tau * gamma_max. The stroke is the extension of the
    pulled diagonal, delta = sqrt(2) L (cos g/2 + sin g/2 - 1), and the reaction the frame
    force along it, R = sum_i r_i du_i/dgamma / (d delta/dgamma) (the jaw force of the test).
    """

    where: str
    gamma_max: float              # radians
    side: float
    kin: object
    V: object
    values: object                # Function: the frame's displacement at the current tau
    rate: object                  # Function: du/dgamma
    dofs: np.ndarray
    bcs: list
    copies: int = 1
    tau: float = 0.0

    def _field(self, gamma, derivative=False):
        kin = self.kin
        a = kin.yarn_angles[0]
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        c, s = np.cos(gamma / 2), np.sin(gamma / 2)
        if derivative:
            H = 0.5 * np.array([[-s, c], [c, -s]])
        else:
            H = np.array([[c - 1.0, s], [s, c - 1.0]])
        H = R @ H @ R.T
        n = kin.ncomp

        def f(x):
            out = np.zeros((n, x.shape[1]))
            out[0] = H[0, 0] * x[0] + H[0, 1] * x[1]
            out[1] = H[1, 0] * x[0] + H[1, 1] * x[1]
            return out

        return f

    def set_time(self, tau):
        self.tau = tau
        self.values.interpolate(self._field(tau * self.gamma_max))
        self.rate.interpolate(self._field(tau * self.gamma_max, derivative=True))

    def stroke(self, tau):
        g = tau * self.gamma_max
        return np.sqrt(2.0) * self.side * (np.cos(g / 2) + np.sin(g / 2) - 1.0)

    def reaction(self, r, nown, comm):
        g = self.tau * self.gamma_max
        own = self.dofs[self.dofs < nown]
        work = comm.allreduce(float(r[own] @ self.rate.x.array[own]), op=MPI.SUM)
        ddelta = np.sqrt(2.0) * self.side * 0.5 * (np.cos(g / 2) - np.sin(g / 2))
        return work / ddelta


@dataclass
class Problem:
    scene: object
    blank: object
    kin: object
    V: object
    u: object
    u_prev: object
    terms: list
    boundaries: list
    mirror_bcs: list
    copies: float
    quadrature_degree: int
    tools: list = field(default_factory=list)

    @property
    def bcs(self):
        return self.mirror_bcs + [bc for b in self.boundaries for bc in b.bcs]

    def set_time(self, tau: float, dtau: float):
        """Move every prescribed boundary and tool to pseudo-time tau."""
        for b in self.boundaries:
            b.set_time(tau)
        for t in self.terms:
            t.begin_increment(tau, dtau)

    def total_energy(self):
        forms = [e for e in (t.energy() for t in self.terms) if e is not None]
        return sum(forms[1:], forms[0])

    def strain_energy(self):
        forms = [e for t in self.terms if t.name in ("material", "second_gradient")
                 for e in [t.energy()] if e is not None]
        return sum(forms[1:], forms[0])

    @property
    def unknowns(self):
        """[(Function, Dirichlet conditions)]: the displacement, then the fields that terms
        add to it (the micromorphic second gradient's theta); one block each."""
        out = [(self.u, self.bcs)]
        for t in self.terms:
            out += getattr(t, "unknowns", [])
        return out

    def residual(self):
        """The residual of the displacement (dPi/du plus the non-potential terms)."""
        v = ufl.TestFunction(self.V)
        F = ufl.derivative(self.total_energy(), self.u, v)
        for t in self.terms:
            r = t.residual(v)
            if r is not None:
                F = F + r
        return F

    def residuals(self):
        """One residual per unknown: [residual()] and dPi/d(field) for the extra fields."""
        Pi = self.total_energy()
        extra = [ufl.derivative(Pi, f, ufl.TestFunction(f.function_space)) for f, _ in self.unknowns[1:]]
        return [self.residual()] + extra

    @property
    def is_potential(self) -> bool:
        v = ufl.TestFunction(self.V)
        return all(t.residual(v) is None for t in self.terms)

    def invariants(self):
        return Invariants.of(self.kin, self.u)

    def shear_angle_deg(self):
        return shear_angle_deg(self.invariants())


def boundary_facets(blank, where):
    """Facets of a named boundary; 'perimeter' is the union of the four sides."""
    names = PERIMETER if where == "perimeter" else (where,)
    return np.unique(np.concatenate([blank.facet_tags.find(blank.boundaries[n]) for n in names]))


def _picture_frame(V, blank, entry, kin, size):
    fdim = blank.mesh.topology.dim - 1
    dofs = fem.locate_dofs_topological(V, fdim, boundary_facets(blank, "perimeter"))
    values, rate = fem.Function(V), fem.Function(V)
    bcs = [fem.dirichletbc(values, dofs)]
    bs = V.dofmap.index_map_bs
    unrolled = (bs * dofs[:, None] + np.arange(bs)[None, :]).reshape(-1)
    return PictureFrame("perimeter", np.radians(entry["picture_frame"]), size, kin, V, values, rate,
                        unrolled, bcs)


def _boundary(V, blank, where, target, copies, kin):
    fdim = blank.mesh.topology.dim - 1
    facets = boundary_facets(blank, where)
    dofs, values, bcs = [], [], []
    for comp in range(kin.ncomp):
        if np.isnan(target[comp]):
            dofs.append(None)
            values.append(None)
            continue
        Vc = V.sub(comp)
        cd = fem.locate_dofs_topological(Vc, fdim, facets)
        value = fem.Constant(blank.mesh, 0.0)
        dofs.append(cd)
        values.append(value)
        bcs.append(fem.dirichletbc(value, cd, Vc))
    return PrescribedBoundary(where, target, dofs, values, bcs, copies)


def build_problem(scene, blank, make_extra_terms=None) -> Problem:
    """Compose the energy terms the scene names on ``blank``."""
    b = scene["blank"]
    kin = make_kinematics(b["kinematics"], blank.mesh, b["thickness"], b["yarn_angles"], b["z"])
    V = fem.functionspace(blank.mesh, ("Lagrange", b["degree"], (kin.ncomp,)))
    u = fem.Function(V, name="displacement")
    u_prev = fem.Function(V, name="previous_displacement")
    qdeg = quadrature_degree(kin, b["degree"], b["cell"])
    material = make_material(scene["material"], kin.kind)
    terms = [MaterialTerm(kin, material, u, qdeg, reduced_quadrature_degree(b["degree"], b["cell"]))]
    quarter = b["symmetry"] == "quarter"
    copies = 4.0 if quarter else 1.0
    if scene["second_gradient"] is not None or (kin.kind == "shell" and scene["material"].get("bending")):
        terms += second_gradient_terms(scene, kin, blank, u)
    if make_extra_terms is not None:
        terms += make_extra_terms(kin, V, u, u_prev)
    if b.get("areal_mass"):                              # absent: no weight, not compiled
        from forming.weight import WeightTerm

        terms.append(WeightTerm(b["areal_mass"], u, b["thickness"], kin.kind == "solid", b["degree"] + 1,
                                1.0 / scene["process"]["steps"]))
    stab = scene["process"].get("stabilization")
    if stab:
        e_ref = getattr(material, "reference_stiffness", lambda: 1.0)()
        x = blank.mesh.geometry.x
        L = blank.mesh.comm.allreduce(float(np.ptp(x[:, :2], axis=0).max()) if len(x) else 0.0, op=MPI.MAX)
        if b["symmetry"] == "quarter":
            L *= 2.0
        terms.append(StabilizationTerm(float(stab), kin.area_factor * e_ref / L**2, u, u_prev))
    if scene["process"].get("contact_damping"):          # 0 or absent: off, not compiled
        terms.append(_contact_damping_term(scene, kin, terms, u, u_prev))

    fdim = blank.mesh.topology.dim - 1
    mirror_bcs = []
    for name, normal in blank.mirrors.items():
        comp = int(np.argmax(np.abs(normal)))
        Vc = V.sub(comp)
        dofs = fem.locate_dofs_topological(Vc, fdim, blank.facet_tags.find(blank.boundaries[name]))
        mirror_bcs.append(fem.dirichletbc(0.0, dofs, Vc))
    boundaries = []
    for entry in scene["boundary"]:
        if entry.get("picture_frame"):
            boundaries.append(_picture_frame(V, blank, entry, kin, b["size"][0]))
            continue
        target = np.array([np.nan if c == "free" else float(c) for c in entry["displacement"]])[: kin.ncomp]
        n_copies = QUARTER_COPIES.get(entry["where"], 1) if quarter else 1
        boundaries.append(_boundary(V, blank, entry["where"], target, n_copies, kin))
    return Problem(scene, blank, kin, V, u, u_prev, terms, boundaries, mirror_bcs, copies, qdeg)
