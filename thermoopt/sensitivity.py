"""Sensitivities of an equilibrium: d(result quantity)/d(scene parameter).

At an equilibrium r(z, p) = 0, the implicit function theorem gives
dz/dp = -(dr/dz)^-1 dr/dp; any quantity q(z, p) then has
dq/dp = dq/dp|_z + dq/dz dz/dp. Derivatives are CasADi's (exact): dr/dz is
factorised once (sparse), and dr/dp and dq are forward-mode directional
derivatives, so a parameter costs one sparse solve and O(N) work.
"""
from __future__ import annotations

import re

import numpy as np

from . import chain, implicit, registry, system as casadi_system
from .errors import InvalidScene
from .model import model_of

PARAMETERS = registry.sensitivity_keys()
QUANTITIES = casadi_system.SCALAR_QUANTITIES + casadi_system.VECTOR_QUANTITIES
VECTOR_LAST = casadi_system.VECTOR_QUANTITIES[-1]


def parameter_columns(name: str, n: int, perfect: tuple[bool, bool], law: str = "hertz") -> list[int]:
    """Columns of the CasADi parameter vector that ``name`` moves together.

    ``chain.X`` moves every particle's X; ``chain.X[m]`` only particle m (1-based).
    X is one of ``chain.ARRAYS`` or a material field of the contact ``law`` (``p_y``).
    A perfect wall's h has no column (its derivative is zero).
    """
    per_particle = chain.ARRAYS + chain.law_arrays(law)[0]  # the layout of chain.parameter_vector
    m = re.fullmatch(r"(\w+\.\w+)\[(\d+)\]", name)
    entry = registry.get(m.group(1) if m else name)
    if entry is not None and entry.sensitivity and (entry.per_particle or not m) \
            and (not entry.per_particle or entry.slots[0] in per_particle):
        if entry.per_particle:
            off = len(chain.SCALARS) + per_particle.index(entry.slots[0]) * n
            if not m:
                return list(range(off, off + n))
            i = int(m.group(2))
            if not 1 <= i <= n:
                raise InvalidScene(f"particle index {i} in {name!r} out of range 1..{n}", key=name)
            return [off + i - 1]
        walls = {"h_cold": perfect[0], "h_hot": perfect[1]}
        return [chain.SCALARS.index(s) for s in entry.slots if not walls.get(s, False)]
    raise InvalidScene(f"unknown sensitivity parameter {name!r}; allowed: {', '.join(PARAMETERS)} "
                       "(or chain.X[m] for particle m)", key=name)


def table_entry_columns(scene, name: str, n_p: int) -> list[int]:
    """The column of ``chain.X@T`` (or ``chain.X:NAME@T``): the correction of the entry at knot T (K) of
    X's table, the last entries of the parameter vector (``chain.KNOTS``); resolved as a fit's name."""
    from .inverse.parameters import _NAME_RE, _knot_target

    m = _NAME_RE.match(name.strip())
    if not m or m.group(4) is None or m.group(1) not in chain.ARRAYS + chain.law_arrays(scene.contact)[0]:
        raise InvalidScene(f"unknown sensitivity parameter {name!r}; a table entry is chain.X@T or chain.X:NAME@T "
                           f"with X one of {', '.join(chain.ARRAYS + chain.law_arrays(scene.contact)[0])}", key=name)
    (k,), _ = _knot_target(scene, m.group(1), m.group(2), m.group(3), m.group(4), name)
    return [n_p - chain.knot_count(chain.used_tables(scene)) + k]


def sensitivity(result, quantity: str, parameter: str):
    """d(quantity)/d(parameter) at the equilibrium of ``result``.

    ``quantity``: force, heat, stress, k_eff (a float) or x, T, R, u, u_nd,
    overlap, contact_radius, contact_force, contact_heat (an array).
    ``parameter``: one of ``PARAMETERS``, ``chain.X[m]``, or ``chain.X@T`` / ``chain.X:NAME@T`` (the
    entry at knot T (K) of X's table, the other entries held). Units: those of the quantity per unit
    of the parameter (e.g. N/K for force/t_hot; W per W/(m K) for heat/chain.k@400).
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
    model = model_of(scene)
    n, perfect, law, sys = model.n, model.perfect, model.law.name, model.casadi
    P = result.params
    w, T = result.state
    z = chain.join(w, T, P)
    p = chain.parameter_vector(P)
    rp, dq = casadi_system.directional_functions(sys)
    cols = {name: table_entry_columns(scene, name, len(p)) if "@" in name else parameter_columns(name, n, perfect, law)
            for name in parameters}
    lin = implicit.Linearisation(sys.jac_z(z, p))
    slices = casadi_system.quantity_slices(n)
    out = {q: {} for q in quantities}
    for name, cs in cols.items():
        dp = np.zeros(len(p))
        dp[cs] = 1.0  # moving every listed column together: d/d(parameter) of the shared value
        if cs:
            dz = lin.tangent(np.array(rp(z, p, dp)).ravel())
            total = np.array(dq(z, p, dz, dp)).ravel()
        else:
            total = np.zeros(slices[VECTOR_LAST].stop)
        for q in quantities:
            v = total[slices[q]]
            out[q][name] = float(v[0]) if q in casadi_system.SCALAR_QUANTITIES else v.copy()
    return out
