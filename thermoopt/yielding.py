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
from .verify import contact_name


def contact_p_y(p_y: np.ndarray) -> np.ndarray:
    """p_y (Pa) of every contact from the particles' (N+1, cold wall first); NaN where either side is unknown.

    A pair takes the smaller p_y of its two materials, a wall contact its
    particle's (the ghost is the same material), as the Thornton-Ning law does.
    """
    p_y = np.asarray(p_y, dtype=float)
    return np.concatenate(([p_y[0]], np.minimum(p_y[:-1], p_y[1:]), [p_y[-1]]))  # minimum keeps NaN


def pressure_ratio(p_y_contacts: np.ndarray, c: dict) -> np.ndarray:
    """p0 / p_y (dimensionless) of every contact: Hertz's peak pressure over the limiting pressure."""
    return peak_pressure(c["E_star"], c["R_star"], c["a"]) / p_y_contacts


def warnings(scene, P: dict, c: dict, T=None) -> list[str]:
    """One line when an elastic law's answer has contacts beyond yield (p0 > p_y); [] otherwise.

    A tabulated p_y is taken at each particle's temperature ``T`` (the answer's)."""
    law = chain.law_of(P)
    if not law.has(contacts.ELASTIC):
        return []  # a law that models yield needs no warning about it
    p_y_table = dict(getattr(scene, "tables", ())).get("p_y")
    if p_y_table is not None and T is not None:
        from .properties import per_particle

        cached = contact_p_y(per_particle(p_y_table, scene.p_y, T))
    else:
        cached = scene.__dict__.get("_contact_p_y")  # per scene: its materials do not change
        if cached is None:
            p_y = getattr(scene, "p_y", None)
            cached = contact_p_y(p_y) if p_y is not None and np.any(np.isfinite(p_y)) else False
            object.__setattr__(scene, "_contact_p_y", cached)
    if cached is False:
        return []
    with np.errstate(invalid="ignore"):
        ratio = pressure_ratio(cached, c)
    return beyond_yield(ratio, lambda j: contact_name(j, scene.n))


def beyond_yield(ratio: np.ndarray, name) -> list[str]:
    """The one-line warning from every contact's p0 / p_y (NaN where p_y is unknown), or []; ``name(j)``
    names contact j. Chains and packings word it alike."""
    over = np.isfinite(ratio) & (ratio > 1)
    n_over = int(np.count_nonzero(over))
    if not n_over:
        return []
    j = int(np.where(over, ratio, -np.inf).argmax())  # the first largest of the contacts above p_y
    return [f"contacts beyond yield under the elastic law: Hertz's peak pressure p0 reaches {ratio[j]:.3g} p_y "
            f"(contact {name(j)}; {n_over} of {len(ratio)} contacts above p_y); "
            f"[model] contact = \"thornton-ning\" models the plastic contacts"]
