"""The blank's own weight (``blank.areal_mass``): a dead load along -z.

Its potential is  Pi_w = q ∫ u_z dA  with q = m g, m the blank's mass per unit area of the
flat blank (kg/m^2, the scene's ``blank.areal_mass``), g standard gravity along -z of the
scene (the tools' stroke axis in every demo: the die below, the punch above): per unit
reference area of a shell's mid-surface, or q / thickness per unit reference volume of a
solid. The load follows the material (a dead weight: its magnitude per reference area
does not change as the blank shears or stretches), so its work is linear in u and its
Jacobian is zero: it adds nothing to Newton's matrix, only the weight to the residual.

It is applied over the first nominal increment (tau from 0 to 1 / ``process.steps``,
linearly: a cut-back first increment applies a part of it), then held: the blank settles
under its weight as the first increment begins, before the tools reach it (the double
dome's punch is 1 mm above the blank, 1 mm of its 60 mm stroke). At once, a blank over a
die's cavity, flat and unstressed, whose only stiffness across its plane is its bending,
is asked to sag under the whole weight in one Newton solve (the double dome: not
converged at any increment, |r| 1.1e-2 N after 30 iterations at each cut).

Why (issue 15, the double dome without a holder): a free flange with no weight is a
mechanism for a quasi-static solver (nothing sets where it lies once the punch lifts it
off the die); its weight sets it, on the die where it can rest there, hanging where it
cannot. A glass fabric of 0.6 kg/m^2 weighs q = 5.9e-6 N/mm^2.
"""

from __future__ import annotations

import ufl
from dolfinx import fem

from forming.terms import TermBase

#: standard gravity (m/s^2)
G = 9.80665
#: (kg/m^2) x (m/s^2) = N/m^2 = 1e-6 N/mm^2
PER_MM2 = 1e-6


def pressure(areal_mass):
    """The weight per unit area (N/mm^2) of a blank of ``areal_mass`` kg/m^2."""
    return float(areal_mass) * G * PER_MM2


class WeightTerm(TermBase):
    """q ∫ u_z dx over the blank's reference mesh (``per_volume``: divided by the
    thickness, a solid's dx being a volume)."""

    name = "weight"

    def __init__(self, areal_mass, u, thickness, per_volume, quadrature_degree, ramp):
        self.q = pressure(areal_mass)
        mesh = u.function_space.mesh
        self.full = self.q / float(thickness) if per_volume else self.q
        self.ramp = float(ramp)                 # the pseudo-time at which the whole weight acts
        self.load = fem.Constant(mesh, 0.0)      # at tau = 0 (begin_increment sets it)
        self.u = u
        self.dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})

    def begin_increment(self, tau, dtau):
        self.load.value = self.full * min(tau / self.ramp, 1.0)

    def energy(self):
        return self.load * self.u[2] * self.dx
