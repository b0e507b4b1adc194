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
    #: temperature-dependent properties: ((field, properties.Table), ...); the constant of a tabulated
    #: field is its table's value at the table's first temperature (a scene takes it at its t_ref)
    tables: tuple = ()

    def __post_init__(self):
        check_material(self, "material")

    def table(self, field: str):
        """The Table of ``field``, or None where it is a constant."""
        return dict(self.tables).get(field)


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


# ------------------------------------------------------------------ temperature-dependent library data
#: Handbook tables (T in K) of the library materials, used where a scene sets
#: ``[model] properties = "temperature"`` (the default, "constant", keeps the
#: paper's constants above). Values between knots are interpolated linearly;
#: the tables span 250..1000 K, their end knots (marked *) are linear extrapolations
#: of the neighbouring handbook points. nu stays 0.29.
#:
#: SS304 (annealed AISI 304):
#:
#: - k (W/(m K)): Incropera and DeWitt, "Fundamentals of Heat and Mass Transfer",
#:   Table A.1 (AISI 304): 300 K 14.9, 400 K 16.6, 600 K 19.8, 800 K 22.6, 1000 K 25.4;
#:   250 K* 14.05. (The paper's constant 16.2 is the 373 K value.)
#: - E (Pa): ASME BPVC Section II Part D, Table TM-1 (austenitic stainless, group G):
#:   70 F 28.3, 200 F 27.6, 400 F 26.5, 600 F 25.3, 800 F 24.1, 1000 F 22.8, 1200 F 21.5 (1e6 psi),
#:   i.e. 294 K 195 GPa, 366 K 190, 478 K 183, 589 K 174, 700 K 166, 811 K 157, 922 K 148; 250 K* 198,
#:   1000 K* 142.
#: - alpha (1/K), instantaneous (the derivative of the thermal strain): the rise of ASME TM-1's
#:   instantaneous coefficient of 18Cr-8Ni steels (about +0.4e-6 per 100 K), anchored at the
#:   paper's 17.3e-6 at 300 K: 250 K* 17.1e-6, 300 K 17.3e-6, 400 K 17.7e-6, 600 K 18.5e-6,
#:   800 K 19.2e-6, 1000 K* 19.8e-6.
#: - p_y (Pa) = 1.6 Y (the rule of this module's docstring), Y the 0.2 % yield strength of
#:   ASME BPVC II-D Table Y-1 (SA-240 type 304): 100 F 30.0, 200 F 25.0, 400 F 20.7, 600 F 18.4,
#:   800 F 16.9, 1000 F 15.6, 1200 F 14.3 ksi, with 215 MPa at 300 K (the constant above):
#:   Y = 300 K 215, 366 K 172, 478 K 143, 589 K 127, 700 K 117, 811 K 108, 922 K 98.6 MPa;
#:   250 K* 229, 1000 K* 91.6 MPa.
_SS304_TABLES = {
    "k": ((250.0, 14.05), (300.0, 14.9), (400.0, 16.6), (600.0, 19.8), (800.0, 22.6), (1000.0, 25.4)),
    "E": ((250.0, 198e9), (294.0, 195e9), (366.0, 190e9), (478.0, 183e9), (589.0, 174e9), (700.0, 166e9),
          (811.0, 157e9), (922.0, 148e9), (1000.0, 142e9)),
    "alpha": ((250.0, 17.1e-6), (300.0, 17.3e-6), (400.0, 17.7e-6), (600.0, 18.5e-6), (800.0, 19.2e-6),
              (1000.0, 19.8e-6)),
    "p_y": tuple((t, YIELD_FACTOR * y * 1e6) for t, y in ((250.0, 229.0), (300.0, 215.0), (366.0, 172.0),
                 (478.0, 143.0), (589.0, 127.0), (700.0, 117.0), (811.0, 108.0), (922.0, 98.6), (1000.0, 91.6))),
}

#: Library materials with temperature tables: {name: {field: ((T, value), ...)}}.
TEMPERATURE_DATA = {"SS304": _SS304_TABLES}


def temperature_dependent(m: Material, where: str = "chain.material") -> Material:
    """The library material ``m`` with its handbook tables (``[model] properties = "temperature"``)."""
    from .properties import Table

    if m is not LIBRARY.get(m.name):  # an inline material: its own tables (or constants) stand
        return m
    data = TEMPERATURE_DATA.get(m.name)
    if data is None:
        raise InvalidScene(f"{where} = {m.name!r} has no temperature tables in the library (model.properties = "
                           f"'temperature'; tabulated: {', '.join(TEMPERATURE_DATA)}); give an inline material "
                           "with tables or use model.properties = 'constant'", key=where)
    tables = tuple((f, Table(tuple(t for t, _ in pts), tuple(v for _, v in pts))) for f, pts in data.items())
    return Material(E=m.E, nu=m.nu, k=m.k, alpha=m.alpha, name=m.name, p_y=m.p_y, tables=tables)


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
