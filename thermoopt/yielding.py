"""Yield under the elastic law: where Hertz's answer has left its own range (MODEL.md, last paragraph).

Hertz's peak pressure p0 = 2 E* a / (pi R*) (Pa) exceeds the limiting
contact pressure p_y at a contact that, physically, has yielded. The
elastic law does not know it; the result then says so in one line, and
names the law that models it.
"""
from __future__ import annotations

import numpy as np

from . import chain, contacts
from .contacts.thornton_ning import peak_pressure


def pressure_ratio(P: dict, c: dict) -> np.ndarray:
    """p0 / p_y (dimensionless) of every contact (N+1, cold wall first); NaN where p_y is unknown.

    A pair takes the smaller p_y of its two materials, a wall contact its
    particle's (the ghost is the same material), as the Thornton-Ning law does.
    """
    p_y = np.asarray(P.get("p_y", np.full(len(P["radius"]), np.nan)), dtype=float)
    pair = np.concatenate(([p_y[0]], np.fmin(p_y[:-1], p_y[1:]) if len(p_y) > 1 else [], [p_y[-1]]))
    # fmin above skips one unknown side; a contact yields at the known, smaller one only if both are known
    if len(p_y) > 1:
        both = np.isfinite(p_y[:-1]) & np.isfinite(p_y[1:])
        pair[1:-1] = np.where(both, pair[1:-1], np.nan)
    p0 = peak_pressure(c["E_star"], c["R_star"], c["a"])
    return p0 / pair


def warnings(scene, P: dict, c: dict) -> list[str]:
    """One line when an elastic law's answer has contacts beyond yield (p0 > p_y); [] otherwise."""
    law = chain.law_of(P)
    if not law.has(contacts.ELASTIC):
        return []  # a law that models yield needs no warning about it
    p_y = getattr(scene, "p_y", None)
    if p_y is None or not np.any(np.isfinite(p_y)):
        return []
    ratio = pressure_ratio(dict(P, p_y=p_y), c)
    over = np.isfinite(ratio) & (ratio > 1)
    if not over.any():
        return []
    j = int(np.nanargmax(np.where(over, ratio, np.nan)))
    from .methods import contact_name

    return [f"contacts beyond yield under the elastic law: Hertz's peak pressure p0 reaches {ratio[j]:.3g} p_y "
            f"(contact {contact_name(j, scene.n)}; {int(over.sum())} of {len(ratio)} contacts above p_y); "
            f"[model] contact = \"thornton-ning\" models the plastic contacts"]
