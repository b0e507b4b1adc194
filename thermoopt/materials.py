"""Material constants and the named material library (INTERFACE.md).

Values are SI: E in Pa, nu dimensionless, k in W/(m K), alpha in 1/K.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from .errors import InvalidScene
from .hints import nearest


@dataclass(frozen=True)
class Material:
    """An isotropic, linear thermo-elastic solid.

    E: Young's modulus (Pa); nu: Poisson's ratio; k: thermal conductivity
    (W/(m K)); alpha: linear expansion coefficient (1/K).
    """

    E: float
    nu: float
    k: float
    alpha: float
    name: str = "custom"

    def __post_init__(self):
        check_material(self, "material")


#: Allowed range of each constant, as (test, text) for error messages.
#: The largest conductivity (W/(m K)) a scene may give.
MAX_K = 1e5

RANGES = {
    "E": (lambda v: v > 0, "E > 0 (Pa)"),
    "nu": (lambda v: -1 < v < 0.5, "-1 < nu < 0.5"),
    # above ~1e5 (fifty times diamond's) the pair conductances dwarf the walls' so far that the
    # temperature steps between spheres fall below the rounding of T: no state is resolved
    "k": (lambda v: 0 < v <= MAX_K, f"0 < k <= {MAX_K:g} (W/(m K))"),
    "alpha": (lambda v: True, "a finite alpha (1/K)"),
}


def check_material(m: Material, where: str) -> None:
    """Raise InvalidScene naming ``where.field`` and its range if a constant of ``m`` is not allowed."""
    for field, (ok, text) in RANGES.items():
        v = getattr(m, field)
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise InvalidScene(f"{where}.{field} = {v!r} is not a number; allowed: {text}", key=f"{where}.{field}")
        if not math.isfinite(v) or not ok(v):
            raise InvalidScene(f"{where}.{field} = {v!r} is out of range; allowed: {text}", key=f"{where}.{field}")


#: The named materials; expansion coefficients are the paper's, the rest
#: common handbook figures (the paper does not print them).
LIBRARY: dict[str, Material] = {
    "SS304": Material(E=193e9, nu=0.29, k=16.2, alpha=17.3e-6, name="SS304"),
    "Al": Material(E=70e9, nu=0.33, k=237.0, alpha=23.6e-6, name="Al"),
    "PTFE": Material(E=0.5e9, nu=0.46, k=0.25, alpha=250e-6, name="PTFE"),
}

ALIASES = {
    "ss304": "SS304",
    "al": "Al",
    "aluminium": "Al",
    "aluminum": "Al",
    "ptfe": "PTFE",
    "teflon": "PTFE",
}


def lookup(name: str, where: str = "chain.material") -> Material:
    """The library material called ``name`` (case-insensitive, aliases allowed)."""
    key = ALIASES.get(name.strip().lower()) if isinstance(name, str) else None
    if key is None:
        hint = nearest(str(name), list(LIBRARY) + ["aluminium", "aluminum", "teflon"])
        extra = f"; did you mean '{hint}'?" if hint else ""
        raise InvalidScene(
            f"unknown material {name!r} in {where}{extra} (library: {', '.join(LIBRARY)}, "
            "or an inline table {E, nu, k, alpha})",
            key=where,
        )
    return LIBRARY[key]
