"""What a contact law is: the interface every law implements, and the capabilities it declares.

A contact law maps the overlap of one contact (m) to its normal force (N),
its contact radius (m, through which heat flows) and its stored energy (J).
Every method is pure and takes plain numbers, numpy arrays or CasADi symbols
alike, so the numpy verifier, the reduced march, the batched solver and every
CasADi model evaluate the same physics.

Per-contact constants travel in one mapping ``c`` (``ContactConstants``):
``E_star`` (Pa) and ``R_star`` (m) always; a law lists any further material
constants it needs in ``material_fields`` (e.g. ``p_y``, Pa) and any history
it carries from one loaded state to the next in ``history`` (e.g.
``gamma_max``, m). A wall contact is the sphere and its mirror ghost: the
same law with R* = R/2 and E* = E_g.

Fast paths of the engine declare what they need in terms of ``capabilities``
and skip a law that lacks one, instead of testing for a law by name:

- ``ELASTIC``: the force depends on the overlap alone (no history), so an
  answer does not depend on the load path.
- ``INVERTIBLE``: ``overlap(F, c)`` and ``radius_from_force(F, c)`` exist
  (explicit inverses, monotone force).
- ``POWER_LAW``: F = K(c) gamma^``power`` with K independent of the overlap,
  so every overlap of a chain is c_j F^(1/power) and the chain force at given
  temperatures is explicit.
"""
from __future__ import annotations

from typing import Any, Mapping

ELASTIC = "elastic"
INVERTIBLE = "invertible"
POWER_LAW = "power_law"

#: Per-contact constants of a law: E_star (Pa), R_star (m), and the law's own fields.
ContactConstants = Mapping[str, Any]


class ContactLaw:
    """Base class of contact laws. Subclasses set the class attributes and implement the methods.

    ``name``: the scene's ``[model] contact`` value; ``capabilities``: a
    frozenset of ELASTIC, INVERTIBLE, POWER_LAW; ``power``: the exponent of a
    power law (else None); ``material_fields``: material constants beyond
    E, nu (e.g. ``("p_y",)``); ``history``: per-contact state carried along a
    load path (e.g. ``("gamma_max",)``).
    """

    name: str = ""
    capabilities: frozenset = frozenset()
    power: float | None = None
    material_fields: tuple[str, ...] = ()
    history: tuple[str, ...] = ()
    #: The elastic law this one equals while no contact has yielded (e.g. "hertz"), or None: a state
    #: with no contact beyond yield may be solved with it, and its fast paths.
    elastic_range: str | None = None

    def has(self, *capabilities: str) -> bool:
        """True if the law offers every one of ``capabilities`` (what a fast path declares it needs)."""
        return self.capabilities.issuperset(capabilities)  # (a set test in C: asked several times per solve)

    # -- the law: overlap -> force, radius, energy, stiffness
    def force(self, gamma, c: ContactConstants):
        """Compressive normal force (N) at overlap ``gamma`` (m); 0 where the contact is open."""
        raise NotImplementedError

    def radius(self, gamma, c: ContactConstants):
        """Contact radius a (m) at overlap ``gamma`` (m): the area heat flows through."""
        raise NotImplementedError

    def energy(self, gamma, c: ContactConstants):
        """Elastic energy (J) stored in the contact: the integral of the force over the overlap."""
        raise NotImplementedError

    def stiffness(self, gamma, c: ContactConstants):
        """dF/dgamma (N/m) at overlap ``gamma``: the normal stiffness k_n."""
        raise NotImplementedError

    # -- inverses (INVERTIBLE)
    def overlap(self, F, c: ContactConstants):
        """The overlap (m) that carries force ``F`` (N) > 0."""
        raise NotImplementedError(f"the {self.name} law offers no force -> overlap inverse")

    def radius_from_force(self, F, c: ContactConstants):
        """The contact radius (m) at force ``F`` (N) > 0."""
        raise NotImplementedError(f"the {self.name} law offers no force -> radius inverse")

    # -- along a load path
    def update_history(self, gamma, c: ContactConstants) -> dict:
        """The history after a converged state at overlaps ``gamma`` (empty for an elastic law)."""
        return {}

    def is_open(self, gamma, c: ContactConstants):
        """True where a contact at overlap ``gamma`` carries no force (for Hertz: gamma <= 0)."""
        return gamma <= 0

    def dissipation(self, gamma_max, c: ContactConstants):
        """Work (J) dissipated in one contact whose largest overlap so far is ``gamma_max`` (0 if elastic)."""
        return 0 * gamma_max

    def yielded(self, gamma, c: ContactConstants):
        """True where a contact at overlap ``gamma`` has left the elastic range (never, for an elastic law)."""
        return 0 * gamma > 0

    def in_elastic_range(self, gamma, c: ContactConstants):
        """True where a contact at overlap ``gamma`` (m), with the history in ``c``, is exactly the
        ``elastic_range`` law: same force, radius and energy, and a history that this state leaves
        as it found it. Never, for a law without an elastic range (numpy only: a routing test)."""
        return 0 * gamma > 0

    def elastic_force_limit(self, c: ContactConstants):
        """The force (N) below which a contact with the history in ``c`` is in the elastic range: the
        ``elastic_range`` law's overlap carrying any smaller force passes ``in_elastic_range``. It does not
        fall as the contact's R* grows (``paths`` bounds a load leg with it at the smallest and largest
        radii it can have). 0 for a law without an elastic range (numpy only: a routing test)."""
        return 0 * c["R_star"]

    def pair_value(self, field: str, left, right):
        """A material field (one of ``material_fields``) of a contact of two materials with these values.

        The default is the smaller one (for p_y: the softer sphere yields first);
        a wall contact takes its particle's value (the ghost is the same material).
        """
        import casadi as ca
        import numpy as np

        from .. import laws

        return ca.fmin(left, right) if laws.is_symbolic(left, right) else np.minimum(left, right)

    def __repr__(self) -> str:
        return f"<contact law {self.name}>"
