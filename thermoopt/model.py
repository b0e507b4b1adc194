"""The model: what is solved, built once per structure from a scene and then frozen.

A model owns the named, shaped unknowns, the layout of its parameter vector,
its contact graph (every edge a particle pair or a particle-wall contact,
each with the scene's contact law), the residual (force and heat balance per
particle, assembled from the per-contact laws of ``contacts`` and ``laws``)
and the key its CasADi functions are cached under. Methods (``methods``,
``reduced``, ``batch``) say how it is solved; a method never builds physics
of its own.

The chain of the paper is the path graph: contact 0 joins the cold wall and
particle 1, contact m particles m and m+1, contact N particle N and the hot
wall. Its residual is written with that order (``chain.residual``), which
keeps the arithmetic exact in long chains. Packings (``thermoopt.packing``)
are models with 3-D positions and arbitrary edges.

After construction a model cannot be changed (as do-mpc's ``setup()``):
nothing can alter it behind a solver's back.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from . import chain, contacts, registry
from .scene import is_frozen

#: Edge codes for the walls in the ``j`` column of the contact graph (INTERFACE.md, packings).
COLD_WALL, HOT_WALL, SIDE_WALL = -1, -2, -3


@dataclass(frozen=True)
class Variable:
    """One named unknown: ``shape``, SI ``unit``; solvers see (value - offset) / scale, with ``scale``
    and ``offset`` names of entries of the parameter mapping (e.g. ``ell``, ``T_s``, ``t_cold``)."""

    name: str
    shape: tuple[int, ...]
    unit: str
    scale: str
    offset: str | None = None


class Model:
    """Base of the frozen models. Subclasses set every attribute in ``__init__`` and call ``_freeze``."""

    kind: str = ""
    _frozen: bool = False

    def _freeze(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, name, value):
        if self._frozen:
            raise AttributeError(f"a {type(self).__name__} is frozen after construction; build a new one")
        object.__setattr__(self, name, value)

    def has(self, *needs: str) -> bool:
        """True if the model offers everything a fast path needs (see ``fastpaths``)."""
        return self.features.issuperset(needs)  # (a set test in C: asked several times per solve)


class ChainModel(Model):
    """A chain of ``n`` particles between two walls (the path graph), with one contact law.

    ``perfect``: which walls have h = inf (a structural choice: the wall law
    drops the convective term). ``law``: the contact law's name. ``tables``: the tabulated
    (temperature-dependent) properties, ((field, per-particle Table or None), ...), empty for constant
    properties; they are part of the structure (and of ``key``), so scenes with different tables never
    share a CasADi function, and the parameter vector keeps its constant-property layout.
    """

    kind = "chain"

    def __init__(self, n: int, perfect: tuple[bool, bool], law: str = contacts.DEFAULT, tables: tuple = ()):
        self.n = int(n)
        self.perfect = (bool(perfect[0]), bool(perfect[1]))
        self.law = contacts.get(law)
        self.tables = tuple(tables)
        self.key = (self.kind, self.n, self.perfect, self.law.name) + ((self.tables,) if self.tables else ())
        self.unknowns = (Variable("w", (self.n,), "m", scale="ell"),
                         Variable("T", (self.n,), "K", scale="T_s", offset="t_cold"))
        # parameter vector: the registry's scalar slots and the scales, then one entry per particle per array
        self.scalars = chain.SCALARS
        self.arrays = tuple((name, self.n) for name in chain.ARRAYS)
        self.n_p = len(self.scalars) + sum(size for _, size in self.arrays)
        idx = np.arange(self.n)
        self.edges_i = np.concatenate(([0], idx[:-1], [self.n - 1]))
        self.edges_j = np.concatenate(([COLD_WALL], idx[1:], [HOT_WALL]))
        # what this model offers the fast paths: a path graph (every contact carries the same F and Q)
        # with constant material properties, plus the law's own capabilities
        # (tabulated properties: no "constant_properties", so every fast path that needs it declines)
        base = {"chain"} if self.tables else {"chain", "constant_properties"}
        self.features = frozenset(base) | self.law.capabilities
        self._freeze()

    @property
    def n_contacts(self) -> int:
        return self.n + 1

    # ------------------------------------------------------------ numbers
    def parameters(self, scene) -> dict:
        """The numeric parameter mapping of ``scene`` (with its scales), as every solver takes it."""
        return chain.parameters(scene, chain.scales_for(scene))

    def parameter_vector(self, P: dict) -> np.ndarray:
        return chain.parameter_vector(P)

    def unpack(self, p) -> dict:
        """The parameter mapping of a (symbolic or numeric) parameter vector."""
        return chain.unpack(p, self.n, self.perfect, self.law.name, self.tables)

    def join(self, w, T, P) -> np.ndarray:
        """Scaled unknowns z (interleaved per particle) from (w, T)."""
        return chain.join(w, T, P)

    def split(self, z, P):
        """(w, T) from scaled unknowns z."""
        return chain.split(z, P)

    def contact_state(self, w, T, P) -> dict:
        return chain.contact_state(w, T, P)

    def residual(self, w, T, P, c=None):
        """Net force (N) and heat inflow (W) on every particle."""
        return chain.residual(w, T, P, c=c)

    def quantities(self, w, T, P, c=None) -> dict:
        return chain.chain_quantities(w, T, P, c=c)

    # ------------------------------------------------------------ CasADi
    @property
    def casadi(self):
        """The CasADi functions of this structure (residual, Jacobian, solvers), built once and cached."""
        from .system import system

        return system(self.n, self.perfect, self.law.name, *((self.tables,) if self.tables else ()))


@functools.lru_cache(maxsize=64)
def chain_model(n: int, perfect: tuple[bool, bool], law: str = contacts.DEFAULT, tables: tuple = ()) -> ChainModel:
    """The cached model of a chain structure."""
    return ChainModel(n, perfect, law, tables)


def scene_parameters(scene) -> dict:
    """The numeric parameters (with scales) of a scene, computed once per scene object while its
    arrays stay read-only (a scene whose arrays were unfrozen by hand is never served from the cache)."""
    arrays = (scene.radius, scene.E, scene.nu, scene.k, scene.alpha)
    if not all(is_frozen(a) for a in arrays):
        return chain.parameters(scene, chain.scales_for(scene))
    P = scene.__dict__.get("_parameters")
    if P is None:
        P = chain.parameters(scene, chain.scales_for(scene))
        object.__setattr__(scene, "_parameters", P)
    return P


def scene_parameter_vector(scene, P: dict) -> np.ndarray:
    """``chain.parameter_vector(P)``; kept beside the scene's cached parameters (read-only) when ``P`` is
    them, which are never changed in place (every changed mapping is a copy), so a repeated solve of one
    scene flattens its parameters once."""
    if P is not scene.__dict__.get("_parameters"):
        return chain.parameter_vector(P)
    p = scene.__dict__.get("_parameter_vector")
    if p is None:
        p = chain.parameter_vector(P)
        p.setflags(write=False)
        object.__setattr__(scene, "_parameter_vector", p)
    return p


def model_of(scene) -> Model:
    """The (cached, frozen) model that solves ``scene``."""
    tables = chain.used_tables(scene)  # passed only when present: constant scenes keep their cache entries
    return chain_model(scene.n, (math.isinf(scene.h_cold), math.isinf(scene.h_hot)), scene.contact,
                       *((tables,) if tables else ()))


__all__ = ["Model", "ChainModel", "Variable", "chain_model", "model_of", "scene_parameters", "scene_parameter_vector",
           "COLD_WALL", "HOT_WALL", "SIDE_WALL",
           "registry"]
