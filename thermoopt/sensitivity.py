"""Sensitivities of an equilibrium: d(result quantity)/d(scene parameter).

At an equilibrium r(z, p) = 0, the implicit function theorem gives
dz/dp = -(dr/dz)^-1 dr/dp; any quantity q(z, p) then has
dq/dp = dq/dp|_z + dq/dz dz/dp. Derivatives are CasADi's (exact): dr/dz is
factorised once (sparse), and dr/dp and dq are forward-mode directional
derivatives, so a parameter costs one sparse solve and O(N) work.
"""
from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np

from . import chain, system as casadi_system
from .errors import InvalidScene

PARAMETERS = ("load.strain", "load.t_cold", "load.t_hot", "load.t_ref", "load.h_cold", "load.h_hot",
              "load.h_wall", "chain.radius", "chain.E", "chain.nu", "chain.k", "chain.alpha", "chain.p_y")
QUANTITIES = casadi_system.SCALAR_QUANTITIES + casadi_system.VECTOR_QUANTITIES
VECTOR_LAST = casadi_system.VECTOR_QUANTITIES[-1]


def parameter_columns(name: str, n: int, perfect: tuple[bool, bool], law: str = "hertz") -> list[int]:
    """Columns of the CasADi parameter vector that ``name`` moves together.

    ``chain.X`` moves every particle's X; ``chain.X[m]`` only particle m (1-based).
    X is one of ``chain.ARRAYS`` or a material field of the contact ``law`` (``p_y``).
    A perfect wall's h has no column (its derivative is zero).
    """
    per_particle = chain.ARRAYS + chain.law_arrays(law)[0]  # the layout of chain.parameter_vector
    m = re.fullmatch(r"chain\.(\w+)\[(\d+)\]", name)
    if m and m.group(1) in per_particle:
        i = int(m.group(2))
        if not 1 <= i <= n:
            raise InvalidScene(f"particle index {i} in {name!r} out of range 1..{n}", key=name)
        off = len(chain.SCALARS) + per_particle.index(m.group(1)) * n
        return [off + i - 1]
    if name.startswith("chain."):
        field = name.split(".", 1)[1]
        if field in per_particle:
            off = len(chain.SCALARS) + per_particle.index(field) * n
            return list(range(off, off + n))
    if name == "load.h_wall":
        return parameter_columns("load.h_cold", n, perfect, law) + parameter_columns("load.h_hot", n, perfect, law)
    if name.startswith("load."):
        field = name.split(".", 1)[1]
        if field in ("h_cold", "h_hot"):
            return [] if perfect[0 if field == "h_cold" else 1] else [chain.SCALARS.index(field)]
        if field in chain.SCALARS[:4]:
            return [chain.SCALARS.index(field)]
    raise InvalidScene(f"unknown sensitivity parameter {name!r}; allowed: {', '.join(PARAMETERS)} "
                       "(or chain.X[m] for particle m)", key=name)


def sensitivity(result, quantity: str, parameter: str):
    """d(quantity)/d(parameter) at the equilibrium of ``result``.

    ``quantity``: force, heat, stress, k_eff (a float) or x, T, R, u, u_nd,
    overlap, contact_radius, contact_force, contact_heat (an array).
    ``parameter``: one of ``PARAMETERS`` or ``chain.X[m]``. Units: those of
    the quantity per unit of the parameter (e.g. N/K for force/t_hot).
    """
    return sensitivities(result, [quantity], [parameter])[quantity][parameter]


def sensitivities(result, quantities, parameters) -> dict:
    """{quantity: {parameter: derivative}} for several at once (one factorisation)."""
    if not result.converged:
        raise InvalidScene("sensitivities need a converged result")
    for q in quantities:
        if q not in QUANTITIES:
            raise InvalidScene(f"unknown quantity {q!r}; allowed: {', '.join(QUANTITIES)}", key=q)
    scene = result.scene
    n, perfect, law = casadi_system.structure(scene)
    sys = casadi_system.system(n, perfect, law)
    P = result.params
    w, T = result.state
    z = chain.join(w, T, P)
    p = chain.parameter_vector(P)
    rp, dq = casadi_system.directional_functions(sys)
    cols = {name: parameter_columns(name, n, perfect, law) for name in parameters}
    Jz = sys.jac_z(z, p)
    lin = ca.Linsol("ift", "csparse", Jz.sparsity())
    lin.sfact(Jz)
    lin.nfact(Jz)
    slices = casadi_system.quantity_slices(n)
    out = {q: {} for q in quantities}
    for name, cs in cols.items():
        dp = np.zeros(len(p))
        dp[cs] = 1.0  # moving every listed column together: d/d(parameter) of the shared value
        if cs:
            dz = -np.array(lin.solve(Jz, rp(z, p, dp))).ravel()
            total = np.array(dq(z, p, dz, dp)).ravel()
        else:
            total = np.zeros(slices[VECTOR_LAST].stop)
        for q in quantities:
            v = total[slices[q]]
            out[q][name] = float(v[0]) if q in casadi_system.SCALAR_QUANTITIES else v.copy()
    return out
