"""Fast paths and what each needs: "model no more than a scene needs", as code.

Each fast path is exact where it applies and declares the model features it
needs (``Model.features``: the topology, constant properties and the contact
law's capabilities). ``auto`` and the batched solver take the paths that
apply to a scene and fall back to the full system otherwise; a new contact law
or model simply lacks a feature, and the paths that need it decline it. No
path tests a law or a model by name.

- ``DECOUPLED``: the closed form where temperatures do not depend on
  positions (alpha = 0, dT = 0, or an insulated wall): a series heat problem
  and one scalar force equation. Needs a chain, an invertible, elastic law
  and constant properties (plus the decoupled load, checked per scene).
- ``REDUCED``: the exact two-unknown march on (F, Q): every contact of a chain
  carries the same F and Q, so an invertible law gives every overlap from F.
  Needs a chain, an invertible law and constant properties (a history, such
  as Thornton-Ning's largest overlap, is a constant of the march).
- ``COMPILED``: short chains (``compiled.MAX_N``): the expansion start, Newton and
  the contact state as three compiled CasADi calls; its start is exact for a
  power law.
- ``FIXED_POINT``: the batched explicit fixed point of sweeps: at given
  temperatures the chain force is explicit, which needs a power law, and the
  answer must not depend on a load path (elastic).
"""
from __future__ import annotations

from dataclasses import dataclass

from . import contacts


@dataclass(frozen=True)
class FastPath:
    """An exact shortcut: its ``name`` and the model features it ``needs``."""

    name: str
    needs: frozenset
    doc: str = ""

    def applies(self, model) -> bool:
        """True if ``model`` offers every feature this path needs."""
        return model.has(*self.needs)

    def missing(self, model) -> list[str]:
        """The features ``model`` lacks for this path (for diagnostics)."""
        return sorted(self.needs - model.features)


DECOUPLED = FastPath("decoupled", frozenset({"chain", "constant_properties", contacts.INVERTIBLE,
                                             contacts.ELASTIC}),
                     "closed form where temperatures do not depend on positions")
REDUCED = FastPath("reduced", frozenset({"chain", "constant_properties", contacts.INVERTIBLE}),
                   "the exact (F, Q) march of a chain")
FIXED_POINT = FastPath("fixed_point", frozenset({"chain", "constant_properties", contacts.POWER_LAW,
                                                 contacts.ELASTIC}),
                       "the batched explicit fixed point of sweeps")

COMPILED = FastPath("compiled", frozenset({"chain", "constant_properties", contacts.POWER_LAW, contacts.ELASTIC}),
                    "start, Newton and contact state of a short chain as compiled CasADi calls")

ALL = (DECOUPLED, COMPILED, REDUCED, FIXED_POINT)


def applicable(model) -> list[FastPath]:
    """The fast paths that apply to ``model``, in the order ``auto`` tries them."""
    return [p for p in ALL if p.applies(model)]
