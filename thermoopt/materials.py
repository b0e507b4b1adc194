"""Material constants and the named material library (INTERFACE.md).

Values are SI: E in Pa, nu dimensionless, k in W/(m K), alpha in 1/K, and
the optional limiting contact pressure p_y in Pa (the Thornton-Ning law's
constant, MODEL.md "Elastic-plastic contacts").

Limiting contact pressures of the library, p_y = 1.6 Y from the yield
strength Y (0.2 % offset, room temperature):

=========  =========  ========  =====================================================
material   Y (MPa)    p_y (MPa) source of Y
=========  =========  ========  =====================================================
SS304      215        344       annealed AISI 304 (ASTM A240 minimum 205 MPa; typical
                                215 MPa, ASM Handbook vol. 1 / AK Steel 304 data sheet)
Al         276        441.6     6061-T6 (ASM Handbook vol. 2; Aluminum Association
                                "Aluminum Standards and Data")
PTFE       12         19.2      unfilled PTFE at 23 C, tensile/compressive yield 9-12 MPa
                                (DuPont/Chemours Teflon PTFE properties handbook)
=========  =========  ========  =====================================================

The rule. Thornton and Ning's contact yields when Hertz's peak pressure
p0 = 2 E* a / (pi R*) reaches p_y and is capped there afterwards. Von Mises
yield first occurs below the surface of a Hertz contact at p0 = 1.6 Y
(nu about 0.3; Johnson, Contact Mechanics, 1985, sec. 6.2), while a fully
plastic indentation carries a mean pressure of about 2.8 Y. The factor 1.6
makes the law's yield onset the physical one (MODEL.md's onset strains:
about 7e-6 for SS304, 8e-5 for Al, 2e-3 for PTFE) and is the value of the
INTERFACE.md example (p_y = 3.4e8 Pa for SS304). Since the law's mean
pressure tends to p_y under full plasticity, its plastic force is then
about 1.6 / 2.8 of a fully plastic indentation's: a lower bound. A scene
that wants the other end sets p_y = 2.8 Y itself (inline ``p_y`` or
``chain.p_y``).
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
    (W/(m K)); alpha: linear expansion coefficient (1/K); p_y: limiting
    contact pressure (Pa) of the Thornton-Ning law, or None where unknown.
    """

    E: float
    nu: float
    k: float
    alpha: float
    name: str = "custom"
    p_y: float | None = None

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
    "p_y": (lambda v: v > 0, "p_y > 0 (Pa), the limiting contact pressure"),
}

#: p_y = YIELD_FACTOR * Y: the onset of yield under a Hertz contact (see the module docstring).
YIELD_FACTOR = 1.6


def check_material(m: Material, where: str) -> None:
    """Raise InvalidScene naming ``where.field`` and its range if a constant of ``m`` is not allowed."""
    for field, (ok, text) in RANGES.items():
        v = getattr(m, field)
        if field == "p_y" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise InvalidScene(f"{where}.{field} = {v!r} is not a number; allowed: {text}", key=f"{where}.{field}")
        if not math.isfinite(v) or not ok(v):
            raise InvalidScene(f"{where}.{field} = {v!r} is out of range; allowed: {text}", key=f"{where}.{field}")


#: The named materials; expansion coefficients are the paper's, the rest
#: common handbook figures (the paper does not print them).
LIBRARY: dict[str, Material] = {
    "SS304": Material(E=193e9, nu=0.29, k=16.2, alpha=17.3e-6, name="SS304", p_y=YIELD_FACTOR * 215e6),
    "Al": Material(E=70e9, nu=0.33, k=237.0, alpha=23.6e-6, name="Al", p_y=YIELD_FACTOR * 276e6),
    "PTFE": Material(E=0.5e9, nu=0.46, k=0.25, alpha=250e-6, name="PTFE", p_y=YIELD_FACTOR * 12e6),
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
