"""Thornton and Ning's elastic-perfectly-plastic sphere contact (MODEL.md, "Elastic-plastic contacts").

One material constant, the limiting contact pressure ``p_y`` (Pa), and one
history value per contact, ``gamma_max`` (m), the largest overlap it has had.
Below the yield overlap gamma_y the contact is Hertz's; beyond it, on first
loading, the force grows linearly, F = F_y + pi p_y R* (gamma - gamma_y), and
the contact radius stays a = sqrt(R* gamma). Unloading and reloading below
gamma_max follow the Hertz curve of the flattened radius R_p, offset by the
plastic overlap gamma_p, with a = sqrt(R_p (gamma - gamma_p)).

Everything is written in the dimensionless history s = G / gamma_y with
G = max(gamma_max, gamma_y), because then (with F_max = F_y (3 s - 1) / 2)

    R_p / R* = s^(3/2) / ((3 s - 1) / 2),    gamma_p = G (1 - R* / R_p),

which is exactly R_p = R*, gamma_p = 0 at s = 1: a contact that never
yielded is Hertz's both ways, with no 0/0 and no special case. At fixed
history the force is a monotone function of the overlap (INVERTIBLE), C1 at
gamma_y (both branches have slope pi p_y R* there) and kinked at gamma_max
(unloading is stiffer: slope 2 E* a_max > pi p_y R*). Functions take numbers,
numpy arrays or CasADi symbols; branches are ``if_else``/``where``.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .. import laws
from .base import INVERTIBLE, ContactConstants, ContactLaw


def _where(cond, a, b):
    if laws.is_symbolic(cond, a, b):
        return ca.if_else(cond, a, b)
    return np.where(cond, a, b)


def _fmax(a, b):
    return ca.fmax(a, b) if laws.is_symbolic(a, b) else np.maximum(a, b)


def yield_overlap(E_star, R_star, p_y):
    """gamma_y = (pi p_y / (2 E*))^2 R* (m): where Hertz's peak pressure 2 E* a / (pi R*) reaches p_y."""
    return (math.pi * p_y / (2 * E_star)) ** 2 * R_star


def yield_force(E_star, R_star, p_y):
    """F_y = pi^3 p_y^3 R*^2 / (6 E*^2) (N): the Hertz force at gamma_y."""
    return math.pi**3 * p_y**3 * R_star**2 / (6 * E_star**2)


def peak_pressure(E_star, R_star, a):
    """Hertz's peak contact pressure p0 = 2 E* a / (pi R*) (Pa) at contact radius a (m)."""
    return 2 * E_star * a / (math.pi * R_star)


class _Branches:
    """The per-contact quantities of the law at given history, computed once for force, radius, energy."""

    def __init__(self, c: ContactConstants):
        E, R, p_y = c["E_star"], c["R_star"], c["p_y"]
        self.E, self.R, self.p_y = E, R, p_y
        self.g_y = yield_overlap(E, R, p_y)
        self.F_y = yield_force(E, R, p_y)
        G = _fmax(c["gamma_max"], self.g_y)  # a contact that never yielded unloads on Hertz's curve
        s = G / self.g_y
        self.G = G
        self.rho = s**1.5 / (1.5 * s - 0.5)  # R_p / R*
        self.R_p = self.rho * R
        self.g_p = G * (1 - 1 / self.rho)
        self.F_G = self.F_y * (1.5 * s - 0.5)  # force at G on the loading branch

    def loading(self, gamma):
        """True where gamma lies on the plastic loading line (gamma >= G >= gamma_y)."""
        return gamma >= self.G


def _clamped(gamma):
    # the floor keeps the derivative of the square roots finite at open contacts (as laws.contact_radius)
    return _fmax(gamma, 1e-300)


class ThorntonNing(ContactLaw):
    """Elastic-perfectly-plastic spheres (Thornton and Ning 1998): invertible at given history, not elastic."""

    name = "thornton-ning"
    capabilities = frozenset({INVERTIBLE})
    power = None
    material_fields = ("p_y",)
    history = ("gamma_max",)
    elastic_range = "hertz"  # below gamma_y, on first loading, the contact is Hertz's

    def force(self, gamma, c: ContactConstants):
        b = _Branches(c)
        line = b.F_y + math.pi * b.p_y * b.R * (gamma - b.g_y)
        elastic = 4.0 / 3.0 * b.E * laws.sqrt(b.R_p) * laws.positive_part(gamma - b.g_p) ** 1.5
        return _where(b.loading(gamma), line, elastic)

    def radius(self, gamma, c: ContactConstants):
        b = _Branches(c)
        return _where(b.loading(gamma), laws.sqrt(_clamped(gamma) * b.R),
                      laws.sqrt(_clamped(gamma - b.g_p) * b.R_p))

    def energy(self, gamma, c: ContactConstants):
        """The potential of the force at frozen history (J): the integral of F from the plastic overlap.

        Below gamma_max this is the elastic energy the contact gives back on
        unloading; beyond it, the work along the loading line is added (part
        of which becomes dissipation once the history is updated).
        """
        b = _Branches(c)
        e_G = 8.0 / 15.0 * b.E * laws.sqrt(b.R_p) * (b.G - b.g_p) ** 2.5
        d = gamma - b.G
        line = e_G + b.F_G * d + 0.5 * math.pi * b.p_y * b.R * d * d
        elastic = 8.0 / 15.0 * b.E * laws.sqrt(b.R_p) * laws.positive_part(gamma - b.g_p) ** 2.5
        return _where(b.loading(gamma), line, elastic)

    def stiffness(self, gamma, c: ContactConstants):
        b = _Branches(c)
        elastic = 2 * b.E * laws.sqrt(b.R_p * laws.positive_part(gamma - b.g_p)) * (laws.positive_part(gamma - b.g_p) > 0)
        return _where(b.loading(gamma), math.pi * b.p_y * b.R + 0 * gamma, elastic)

    def overlap(self, F, c: ContactConstants):
        return self._overlap(F, _Branches(c))

    @staticmethod
    def _overlap(F, b: _Branches):
        line = b.g_y + (F - b.F_y) / (math.pi * b.p_y * b.R)
        elastic = b.g_p + (3 * laws.positive_part(F) / (4 * b.E * laws.sqrt(b.R_p))) ** (2.0 / 3.0)
        return _where(F >= b.F_G, line, elastic)

    def radius_from_force(self, F, c: ContactConstants):
        b = _Branches(c)  # once: the march asks for the radii at every pass
        return _where(F >= b.F_G, laws.sqrt(b.R * _clamped(self._overlap(F, b))),
                      laws.cbrt(3 * F * b.R_p / (4 * b.E)))

    def update_history(self, gamma, c: ContactConstants) -> dict:
        """gamma_max after a converged state at overlaps ``gamma``: the larger of the old and the new."""
        return {"gamma_max": _fmax(c["gamma_max"], gamma)}

    def dissipation(self, gamma_max, c: ContactConstants):
        """Work (J) turned into plastic deformation by loading one contact from 0 to ``gamma_max``.

        The work along the loading curve minus the elastic energy given back on
        unloading from there: the area of the force-overlap loop of a contact
        loaded once to gamma_max and unloaded to F = 0. Zero below gamma_y.
        """
        b = _Branches(dict(c, gamma_max=gamma_max))
        w_y = 8.0 / 15.0 * b.E * laws.sqrt(b.R) * b.g_y**2.5  # Hertz work up to yield
        d = b.G - b.g_y
        w_load = w_y + b.F_y * d + 0.5 * math.pi * b.p_y * b.R * d * d
        return w_load - 8.0 / 15.0 * b.E * laws.sqrt(b.R_p) * (b.G - b.g_p) ** 2.5

    def is_open(self, gamma, c: ContactConstants):
        """True where the overlap is at or below the plastic overlap gamma_p: no force, no contact area."""
        return gamma <= _Branches(c).g_p

    def in_elastic_range(self, gamma, c: ContactConstants):
        """True where gamma < gamma_y and gamma_max <= gamma_y: there G = gamma_y, so s = 1, R_p = R*
        and gamma_p = 0 exactly, and force, radius and energy are Hertz's bit for bit (the loading line
        starts at gamma >= G); gamma_max stays at or below gamma_y after the state."""
        g_y = yield_overlap(c["E_star"], c["R_star"], c["p_y"])
        return (gamma < g_y) & (c["gamma_max"] <= g_y)

    def elastic_force_limit(self, c: ContactConstants):
        """F_y where the contact has not yielded (gamma_max <= gamma_y; Hertz's overlap at a smaller force
        lies below gamma_y), 0 where it has. F_y grows as R*^2."""
        g_y = yield_overlap(c["E_star"], c["R_star"], c["p_y"])
        return np.where(c["gamma_max"] <= g_y, yield_force(c["E_star"], c["R_star"], c["p_y"]), 0.0)

    def yielded(self, gamma, c: ContactConstants):
        """True where a contact at overlap ``gamma`` has passed its yield overlap."""
        return gamma > yield_overlap(c["E_star"], c["R_star"], c["p_y"])

