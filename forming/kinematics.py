"""Kinematics of the blank: solid, shell and plane behind one interface.

All three are total Lagrangian on the flat reference blank (DESIGN.md section 1).

- ``solid``: 3D reference mesh, u in R^3, F = I + grad u (3x3).
- ``shell``: 2D mesh of the mid-surface in its flat reference plane, u in R^3,
  current mid-surface phi(X) = (X, z_mid) + u(X), surface gradient F = grad phi (3x2),
  unit normal n = (phi,1 x phi,2)/|phi,1 x phi,2|, curvature b_ab = n . phi,ab.
- ``plane``: 2D mesh, u in R^2, F = I + grad u (2x2), the in-plane membrane of lab tests.

The yarn frame D1, D2 lies in the blank plane at the scene's ``yarn_angles``; solids add
D3 = e_z. Energy densities are per unit reference volume; :attr:`Kinematics.area_factor`
turns them into energies per unit reference area for the 2D kinematics (the thickness).
"""

from __future__ import annotations

import math

import numpy as np
import ufl


class Kinematics:
    """The interface every energy term uses. Subclasses: :class:`Solid`, :class:`Shell`, :class:`Plane`."""

    kind: str = ""
    #: number of displacement components
    ncomp: int = 3

    def __init__(self, mesh, thickness: float, yarn_angles_deg, z_bottom: float = 0.0):
        self.mesh = mesh
        self.tdim = mesh.topology.dim
        self.thickness = float(thickness)
        self.z_bottom = float(z_bottom)
        a1, a2 = (math.radians(a) for a in yarn_angles_deg)
        self.yarn_angles = (a1, a2)
        d1 = [math.cos(a1), math.sin(a1)]
        d2 = [math.cos(a2), math.sin(a2)]
        #: initial angle between the yarns, radians, in [0, pi]
        self.phi0 = math.acos(max(-1.0, min(1.0, d1[0] * d2[0] + d1[1] * d2[1])))
        if self.tdim == 3:
            d1.append(0.0)
            d2.append(0.0)
        self.D_np = [np.array(d1), np.array(d2)] + ([np.array([0.0, 0.0, 1.0])] if self.tdim == 3 else [])
        #: yarn directions in the reference configuration (UFL vectors of length tdim)
        self.D = [ufl.as_vector([float(c) for c in d]) for d in self.D_np]

    @property
    def mid_surface_mesh_z(self) -> float:
        """z of the reference mid-surface in the mesh's coordinates: halfway through a
        solid; 0 for the 2D meshes of shells and plane blanks (material points there)."""
        return self.z_bottom + 0.5 * self.thickness if self.tdim == 3 else 0.0

    # --- deformation ---------------------------------------------------------------
    def reference_gradient(self):
        """d(reference placement)/dX: the identity, or the 3x2 embedding for shells."""
        return ufl.Identity(self.tdim)

    def F(self, u):
        """Deformation gradient (ncomp x tdim)."""
        return self.reference_gradient() + ufl.grad(u)

    def C(self, u):
        """Right Cauchy-Green tensor (tdim x tdim)."""
        F = self.F(u)
        return F.T * F

    @property
    def area_factor(self) -> float:
        """Factor from energy per unit volume to per unit reference measure (dx)."""
        return 1.0

    def position(self, u):
        """Current position of the material point as a UFL 3-vector."""
        X = ufl.SpatialCoordinate(self.mesh)
        return ufl.as_vector([X[0] + u[0], X[1] + u[1], X[2] + u[2]])

    def normal(self, u):
        """Current unit normal of the blank's surface (shells only)."""
        raise NotImplementedError(f"{self.kind} kinematics has no mid-surface normal")


class Solid(Kinematics):
    """Thick blank meshed in 3D; z of the reference mesh is the physical height."""

    kind = "solid"
    ncomp = 3


class Plane(Kinematics):
    """In-plane membrane: 2 displacement components, energy per area = thickness x density."""

    kind = "plane"
    ncomp = 2

    @property
    def area_factor(self) -> float:
        return self.thickness

    def position(self, u):
        X = ufl.SpatialCoordinate(self.mesh)
        return ufl.as_vector([X[0] + u[0], X[1] + u[1], 0.0])


class Shell(Kinematics):
    """Thin sheet: 2D reference mid-surface, 3 displacement components."""

    kind = "shell"
    ncomp = 3

    @property
    def z_mid(self) -> float:
        return self.z_bottom + 0.5 * self.thickness

    @property
    def area_factor(self) -> float:
        return self.thickness

    def reference_gradient(self):
        return ufl.as_matrix([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])

    def position(self, u):
        X = ufl.SpatialCoordinate(self.mesh)
        return ufl.as_vector([X[0] + u[0], X[1] + u[1], self.z_mid + u[2]])

    def normal(self, u):
        F = self.F(u)
        a = ufl.cross(F[:, 0], F[:, 1])
        return a / ufl.sqrt(ufl.dot(a, a))

    def curvature(self, u, G=None):
        """b_ab = n . phi,ab; ``G`` may be a ufl.variable standing for grad grad u."""
        G = ufl.grad(ufl.grad(u)) if G is None else G
        n = self.normal(u)
        return ufl.as_matrix([[sum(n[i] * G[i, a, b] for i in range(3)) for b in range(2)] for a in range(2)])


KINEMATICS = {"solid": Solid, "shell": Shell, "plane": Plane}


def make_kinematics(kind: str, mesh, thickness: float, yarn_angles_deg, z_bottom: float = 0.0) -> Kinematics:
    return KINEMATICS[kind](mesh, thickness, yarn_angles_deg, z_bottom)
