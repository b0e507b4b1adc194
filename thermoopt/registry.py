"""The parameter registry: every scene key that is a number of the model, in one table.

Each entry says which slots of the model's parameter mapping (``chain.parameters``)
a scene key sets, its unit and allowed range, how it is searched (log or
linear) and which features may move it: a batch of a sweep (without
rebuilding anything), a continuation, a sensitivity, a fit. The scene schema's
texts, the sweep's vector keys, the sensitivity parameters, the fit's free
parameters and the continuation keys all come from here, so adding a model
parameter is one entry.

``load.h_wall`` is the one key that sets two slots (``h_cold`` and ``h_hot``);
nothing else needs to know that.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Parameter:
    """One numeric scene key.

    ``key``: the dotted scene key (``load.t_hot``); ``slots``: the names in the
    model's parameter mapping it sets; ``per_particle``: an array with one value
    per particle (``chain.E[3]`` selects one); ``unit``: SI unit;
    ``allowed``: the allowed range, as error messages state it; ``log``:
    searched in ln(value) (quantities that span decades); ``bounds``: the default
    search bounds of a fit (natural units); ``unit_scale``/``floor``/``spread``:
    how a linear parameter is scaled in a fit (None: relative to its start,
    at least ``floor``) and how far apart extra fit starts lie, in internal units;
    ``batch``: may differ between the scenes of one batch; ``follow``: a
    continuation may move it; ``sensitivity``: d(quantity)/d(parameter) exists;
    ``fit``: the short name a fit uses for it (``h_wall``, ``alpha``), or None.
    """

    key: str
    slots: tuple[str, ...]
    unit: str
    allowed: str
    per_particle: bool = False
    log: bool = False
    bounds: tuple[float, float] = (-math.inf, math.inf)
    unit_scale: float | None = 1.0
    floor: float = 0.0
    spread: float = 1.0
    batch: bool = True
    follow: bool = False
    sensitivity: bool = True
    fit: str | None = None

    @property
    def table(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]

    @property
    def kind(self) -> str:
        """What the value is physically (h for every wall coefficient), for fit defaults."""
        return "h" if self.name.startswith("h_") else self.name


_H_ALLOWED = "h >= 0 (W/(m^2 K)) or 'inf' for a perfectly conducting wall"
_H = dict(unit="W/(m^2 K)", log=True, bounds=(1e-2, 1e12), spread=math.log(30.0))

#: Every numeric model parameter a scene can set, in the order the docs list them.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("load.strain", ("strain",), "", "compaction strain eps, 0 < eps < 1", log=True,
              bounds=(1e-8, 0.99), spread=math.log(3.0), follow=True, fit="strain"),
    Parameter("load.t_cold", ("t_cold",), "K", "fixed (cold) wall temperature (K), > 0", follow=True),
    Parameter("load.t_hot", ("t_hot",), "K", "moving (hot) wall temperature (K), > 0", follow=True),
    Parameter("load.t_ref", ("t_ref",), "K", "reference temperature (K), > 0; default t_cold",
              bounds=(1.0, 1e4), unit_scale=10.0, floor=1.0, spread=2.0, follow=True, fit="t_ref"),
    Parameter("load.h_wall", ("h_cold", "h_hot"), allowed="wall heat-transfer coefficient at both walls "
              "(W/(m^2 K)), >= 0 or 'inf'", fit="h_wall", **_H),
    Parameter("load.h_cold", ("h_cold",), allowed="heat-transfer coefficient at the cold wall, >= 0 or 'inf'",
              fit="h_cold", **_H),
    Parameter("load.h_hot", ("h_hot",), allowed="heat-transfer coefficient at the hot wall, >= 0 or 'inf'",
              fit="h_hot", **_H),
    Parameter("chain.radius", ("radius",), "m", "reference radius at t_ref (m): a number > 0 or a list of n of them",
              per_particle=True),
    Parameter("chain.E", ("E",), "Pa", "override Young's modulus of every particle (Pa), > 0", per_particle=True,
              log=True, bounds=(1e5, 1e13), spread=math.log(10.0), fit="E"),
    Parameter("chain.nu", ("nu",), "", "override Poisson's ratio of every particle, -1 < nu < 0.5",
              per_particle=True, bounds=(-0.99, 0.499), unit_scale=0.1, floor=0.01, spread=1.0, fit="nu"),
    Parameter("chain.k", ("k",), "W/(m K)", "override conductivity of every particle (W/(m K)), > 0",
              per_particle=True, log=True, bounds=(1e-4, 1e4), spread=math.log(10.0), fit="k"),
    Parameter("chain.alpha", ("alpha",), "1/K", "override expansion coefficient of every particle (1/K), finite",
              per_particle=True, bounds=(-1e-3, 1e-3), unit_scale=None, floor=1e-6, spread=0.5, fit="alpha"),
    # a constant of the thornton-ning law only (contacts.ThorntonNing.material_fields)
    Parameter("chain.p_y", ("p_y",), "Pa", "override limiting contact pressure of every particle (Pa), > 0",
              per_particle=True, log=True, bounds=(1e4, 1e11), spread=math.log(3.0), fit="p_y"),
)

BY_KEY: dict[str, Parameter] = {p.key: p for p in PARAMETERS}
BY_FIT_NAME: dict[str, Parameter] = {p.fit: p for p in PARAMETERS if p.fit}

#: Scene keys whose values are wall heat-transfer coefficients (they accept 'inf').
H_KEYS: tuple[str, ...] = tuple(p.key for p in PARAMETERS if p.kind == "h")

#: Names of the scalar and per-particle slots of the model's parameter mapping, in vector order.
SCALAR_SLOTS: tuple[str, ...] = ("strain", "t_cold", "t_hot", "t_ref", "h_cold", "h_hot")
ARRAY_SLOTS: tuple[str, ...] = ("radius", "E", "nu", "k", "alpha")
#: Per-particle slots that only a contact law that names them adds after ARRAY_SLOTS (``material_fields``).
LAW_SLOTS: tuple[str, ...] = ("p_y",)


def get(key: str) -> Parameter | None:
    """The entry of a dotted scene key, or None if the key is not a model number."""
    return BY_KEY.get(key)


def schema(table: str) -> dict[str, str]:
    """{name: allowed} of the registry's keys of one scene table (for the scene schema)."""
    return {p.name: p.allowed for p in PARAMETERS if p.table == table}


def batch_keys() -> dict[str, tuple[str, ...]]:
    """{scene key: slots} of the keys that may vary inside one batch of a sweep."""
    return {p.key: p.slots for p in PARAMETERS if p.batch}


def followable() -> dict[str, str]:
    """{slot: scene key} of the parameters a continuation may follow."""
    return {p.slots[0]: p.key for p in PARAMETERS if p.follow and len(p.slots) == 1}


def sensitivity_keys() -> tuple[str, ...]:
    """The scene keys that sensitivities may be taken with respect to."""
    return tuple(p.key for p in PARAMETERS if p.sensitivity)


def fit_names() -> tuple[str, ...]:
    """The short names of the parameters a fit may free."""
    return tuple(BY_FIT_NAME)
