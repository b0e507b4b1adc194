"""Hertz's elastic sphere contact, eq. (4) and (11) of MODEL.md: the paper's law and the default."""
from __future__ import annotations

from .. import laws
from .base import ELASTIC, INVERTIBLE, POWER_LAW, ContactConstants, ContactLaw


class Hertz(ContactLaw):
    """F = 4/3 E* sqrt(R*) gamma^(3/2), a = sqrt(R* gamma): elastic, invertible, a power law."""

    name = "hertz"
    capabilities = frozenset({ELASTIC, INVERTIBLE, POWER_LAW})
    power = 1.5

    def force(self, gamma, c: ContactConstants):
        return laws.hertz_force(c["E_star"], c["R_star"], gamma)

    def radius(self, gamma, c: ContactConstants):
        return laws.contact_radius(c["R_star"], gamma)

    def energy(self, gamma, c: ContactConstants):
        return laws.hertz_energy(c["E_star"], c["R_star"], gamma)

    def stiffness(self, gamma, c: ContactConstants):
        # dF/dgamma = 2 E* a: the normal stiffness of a Hertz contact
        return 2 * c["E_star"] * laws.contact_radius(c["R_star"], gamma) * (laws.positive_part(gamma) > 0)

    def overlap(self, F, c: ContactConstants):
        return laws.overlap_from_force(F, c["E_star"], c["R_star"])

    def radius_from_force(self, F, c: ContactConstants):
        return laws.contact_radius_from_force(F, c["E_star"], c["R_star"])
