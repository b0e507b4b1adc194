"""Contact and wall laws of MODEL.md, written once.

Every function here is pure and works on plain numbers, numpy arrays and
CasADi symbols (SX/MX) alike, so the numpy verifier, the reduced march and
every CasADi solver evaluate exactly the same physics. SI units: m, Pa, K,
N, W. Equation numbers are the paper's, as quoted in MODEL.md.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*xs) -> bool:
    for x in xs:
        if isinstance(x, _SYMBOLIC):
            return True
    return False


def sqrt(x):
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def cbrt(x):
    return x ** (1.0 / 3.0) if is_symbolic(x) else np.cbrt(x)


def positive_part(x):
    """max(x, 0): an open contact carries nothing."""
    return ca.fmax(x, 0) if is_symbolic(x) else np.maximum(x, 0.0)


def expanded_radius(r_ref, alpha, T, t_ref):
    """Radius at temperature T (m), eq. (8)."""
    return r_ref * (1 + alpha * (T - t_ref))


def effective_radius(r_m, r_n):
    """R* = (1/R_m + 1/R_n)^-1 (m), eq. (5)."""
    return r_m * r_n / (r_m + r_n)


def effective_modulus(E_m, nu_m, E_n, nu_n):
    """E* = ((1-nu_m^2)/E_m + (1-nu_n^2)/E_n)^-1 (Pa), eq. (6)."""
    return 1 / ((1 - nu_m**2) / E_m + (1 - nu_n**2) / E_n)


def ghost_modulus(E, nu):
    """E_g = E / (2 (1 - nu^2)) (Pa): E* of a sphere and its mirror ghost."""
    return E / (2 * (1 - nu**2))


def harmonic_conductivity(k_m, k_n):
    """k* = 2 k_m k_n / (k_m + k_n) (W/(m K)); k for one material (MODEL.md on eq. 10)."""
    return 2 * k_m * k_n / (k_m + k_n)


def hertz_force(E_star, R_star, gamma):
    """Compressive Hertz force (N) at overlap gamma (m), eq. (4)."""
    return 4.0 / 3.0 * E_star * sqrt(R_star) * positive_part(gamma) ** 1.5


def hertz_energy(E_star, R_star, gamma):
    """Elastic energy stored in one contact (J): the integral of eq. (4) over gamma."""
    return 8.0 / 15.0 * E_star * sqrt(R_star) * positive_part(gamma) ** 2.5


def contact_radius(R_star, gamma):
    """Contact radius a = sqrt(gamma R*) (m), eq. (11)."""
    # the floor keeps d(a)/d(gamma) finite (no NaN Jacobians) at open contacts,
    # where a ~ 1e-150 m carries no measurable heat; closed contacts are exact
    if is_symbolic(gamma):
        return sqrt(ca.fmax(gamma, 1e-300) * R_star)
    return sqrt(np.maximum(gamma, 1e-300) * R_star)


def overlap_from_force(F, E_star, R_star):
    """Overlap (m) that carries force F (N): eq. (4) inverted."""
    return (3 * F / (4 * E_star * sqrt(R_star))) ** (2.0 / 3.0)


def contact_radius_from_force(F, E_star, R_star):
    """Contact radius (m) at force F (N): a = (3 F R* / (4 E*))^(1/3)."""
    return cbrt(3 * F * R_star / (4 * E_star))


def pair_conductance(a, k_star):
    """Conductance 2 a k* (W/K) of a sphere-sphere contact, eq. (9)."""
    return 2 * a * k_star


def wall_conductance(a, k, h):
    """Conductance (W/K) of a sphere-wall contact, eq. (18).

    The ghost contact 4 k a in series with convection h pi a^2; ``h = inf``
    (a Python float) is the Dirichlet wall, where only 4 k a is left.
    """
    if not is_symbolic(h) and np.ndim(h) == 0 and math.isinf(float(h)):
        return 4 * k * a
    return 4 * k * a * (h * math.pi * a) / (4 * k + h * math.pi * a)


def wall_surface_temperature(T_particle, T_wall, a, k, h):
    """T_ws (K): the wall-side temperature of a particle-wall contact, eq. (18)."""
    if not is_symbolic(h) and np.ndim(h) == 0 and math.isinf(float(h)):
        return T_wall + 0 * T_particle
    return (4 * k * T_particle + h * math.pi * a * T_wall) / (4 * k + h * math.pi * a)
