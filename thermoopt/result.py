"""The result of a solve: state, derived quantities, diagnostics; serialises and plots itself."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import chain
from .io import JsonOutput


@dataclass
class ContinuationPath:
    """The states visited by a continuation, against its parameter.

    ``key``: the scene key followed (e.g. ``load.t_hot``); ``values``: its
    values (K or strain); ``force`` (N), ``heat`` (W) and ``states`` (the
    scaled unknowns) at each accepted step; ``steps``: accepted step sizes.
    """

    key: str
    values: list = field(default_factory=list)
    force: list = field(default_factory=list)
    heat: list = field(default_factory=list)
    states: list = field(default_factory=list)
    rejected: int = 0

    def to_dict(self) -> dict:
        return {"key": self.key, "values": list(map(float, self.values)), "force": list(map(float, self.force)),
                "heat": list(map(float, self.heat)), "rejected": self.rejected}

    def plot(self, ax=None):
        from .plots import plot_path

        return plot_path(self, ax=ax)


class PendingQuantities:
    """The reported quantities of a verified state, not yet computed: a solve returns before they are
    (for a short chain they cost about as much as the verified solve itself), and ``Result.quantities``
    computes them once, on first access."""

    __slots__ = ("w", "T", "P", "c")

    def __init__(self, w, T, P: dict, c: dict):
        self.w, self.T, self.P, self.c = w, T, P, c

    def compute(self) -> dict:
        return chain.chain_quantities(self.w, self.T, self.P, self.c)


def _get_quantities(self) -> dict:
    q = self.__dict__.get("_quantities", {})
    if type(q) is PendingQuantities:
        q = self.__dict__["_quantities"] = q.compute()
    return q


def _set_quantities(self, value) -> None:
    self.__dict__["_quantities"] = value


@dataclass
class ResultBase(JsonOutput):
    """What a chain's ``Result`` and a packing's ``PackingResult`` share: the diagnostics of a solve.

    ``converged``; ``method``; ``model`` (the model kind that answered);
    ``iterations``; ``residual`` (the verifier's largest per-particle residual,
    relative to the answer's own force and heat flow); ``wall_time`` (s);
    ``warnings``; ``message`` (why there is no answer); ``quantities`` (read as
    attributes: ``result.force``); ``state``: the verified unknowns;
    ``error``: the exception of a failure; ``status``: the name of the one
    verifier's ``verify.Status`` (CONVERGED, AT_FLOOR, or why there is no answer).
    """

    #: ``model`` of a failure whose error does not name one
    failed_model = ""

    scene: Any
    converged: bool
    method: str
    model: str
    iterations: int
    residual: float
    wall_time: float
    warnings: list
    message: str = ""
    quantities: dict = field(default_factory=dict, repr=False)
    state: tuple | None = field(default=None, repr=False)
    error: Exception | None = field(default=None, repr=False)
    status: str = "CONVERGED"

    def __getattr__(self, name):
        if name.startswith("__") or "_quantities" not in self.__dict__:  # (copy and pickle probe before __init__)
            raise AttributeError(name)
        q = self.quantities
        if name in q:
            return q[name]
        raise AttributeError(name)

    @staticmethod
    def pending_quantities(w, T, P: dict, c: dict) -> "PendingQuantities":
        """The quantities of the state (w (m), T (K)) with contact state ``c``, computed on first access."""
        return PendingQuantities(w, T, P, c)

    @classmethod
    def failure(cls, scene, error: Exception, method: str, wall_time: float) -> "ResultBase":
        """The record of a solve that raised ``error`` (``on_failure="return"``); ``wall_time`` in s."""
        from .verify import failure_status

        info = getattr(error, "info", {})
        res = info.get("residual")
        return cls(status=failure_status(error).name, scene=scene, converged=False, method=method,
                   model=info.get("model", cls.failed_model), iterations=int(info.get("iterations", 0) or 0),
                   residual=float(res) if res is not None else math.nan, wall_time=wall_time,
                   warnings=list(info.get("backend", [])), message=str(error), error=error)

    def diagnostics(self) -> dict:
        """The JSON keys every result starts with (INTERFACE.md)."""
        return {"converged": self.converged, "status": self.status, "method": self.method, "model": self.model,
                "iterations": int(self.iterations),
                "residual": None if not math.isfinite(self.residual) else float(self.residual),
                "wall_time": float(self.wall_time)}

    def solved_by(self) -> str:
        """The summary's line on how the answer was found."""
        return (f"solved by {self.method} ({self.model} model) in {self.iterations} iterations, "
                f"{self.wall_time * 1e3:.3g} ms, residual {self.residual:.2e}")


# After @dataclass: the __init__ of every result assigns ``quantities`` through this property, which may
# store a PendingQuantities (solve does) and turns it into the dict on first read.
ResultBase.quantities = property(_get_quantities, _set_quantities,
                                 doc="The reported quantities (dict), computed on first access.")


@dataclass
class Result(ResultBase):
    """An equilibrium of a scene (or, with ``on_failure="return"``, the record of a failure).

    Chain: ``force`` (N), ``heat`` (W, hot to cold), ``stress`` (Pa), ``k_eff``
    (W/(m K)). Per particle (cold wall first): ``x`` (m), ``T`` (K), ``R`` (m),
    ``u`` (m), ``u_nd``. Per contact (wall-1, 1-2, ..., N-wall): ``overlap``
    (m), ``contact_radius`` (m), ``contact_force`` (N), ``contact_heat`` (W).
    Diagnostics as ``ResultBase``, ``model`` 'decoupled', 'reduced' or 'full';
    ``state`` is (w, T), ``params`` the parameter mapping. ``path``: one summary per
    ``load.path`` entry (``force``, ``heat``, ``converged``, the load
    reached, ``steps``, ``turns``, ``dissipated``; see ``thermoopt.paths``),
    empty without a path; ``continuation``: the states a continuation visited.
    A result of a scene with a path is its last state (``params`` hold that
    load and the contacts' history); a failed one keeps the entries reached
    in ``path``, and the last state reached in ``state`` and ``params``.
    """

    continuation: ContinuationPath | None = field(default=None, repr=False)
    path: list = field(default_factory=list, repr=False)
    params: dict | None = field(default=None, repr=False)

    @classmethod
    def from_state(cls, scene, P, w, T, **diag) -> "Result":
        q = {k: (float(v) if np.ndim(v) == 0 else np.asarray(v, dtype=float))
             for k, v in chain.chain_quantities(w, T, P).items()}
        return cls(scene=scene, converged=True, quantities=q, state=(np.asarray(w), np.asarray(T)), params=P, **diag)

    # ------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The JSON object of INTERFACE.md."""
        q = self.quantities
        lst = lambda k: [float(v) for v in q[k]] if k in q else []
        out = {
            **self.diagnostics(),
            "force": q.get("force"), "heat": q.get("heat"), "stress": q.get("stress"), "k_eff": q.get("k_eff"),
            "particles": {"x": lst("x"), "T": lst("T"), "radius": lst("R"), "u": lst("u"), "u_nd": lst("u_nd")},
            "contacts": {"overlap": lst("overlap"), "contact_radius": lst("contact_radius"),
                         "force": lst("contact_force"), "heat": lst("contact_heat")},
            "warnings": list(self.warnings),
        }
        if not self.converged:
            out["message"] = self.message
        out["path"] = [dict(e) for e in self.path]
        if self.continuation is not None:
            out["continuation"] = self.continuation.to_dict()
        return out

    def summary(self) -> str:
        """A short human-readable summary."""
        s = self.scene
        if not self.converged:
            return f"no equilibrium ({self.method}): {self.message}"
        q = self.quantities
        lines = [
            f"{s.title or 'scene'}: {s.describe()}" + (f", {s.contact} contacts" if s.contact != "hertz" else ""),
            self.solved_by(),
            f"  force  F     = {q['force']:.6g} N",
            f"  heat   Q     = {q['heat']:.6g} W",
            f"  stress sigma = {q['stress']:.6g} Pa",
            f"  k_eff        = {q['k_eff']:.6g} W/(m K)",
        ]
        n = len(q["T"])
        idx = range(n) if n <= 12 else sorted(set(np.linspace(0, n - 1, 8).astype(int)))
        lines.append("  particle      T (K)      u_nd")
        for i in idx:
            lines.append(f"  {i + 1:8d} {q['T'][i]:10.4f} {q['u_nd'][i]:9.5f}")
        if self.path:
            lines.append("  path entry   strain    t_cold     t_hot      force (N)     heat (W)")
            for k, e in enumerate(self.path, start=1):
                lines.append(f"  {k:10d} {e['strain']:8.5g} {e['t_cold']:9.5g} {e['t_hot']:9.5g} "
                             f"{e['force']:14.6g} {e['heat']:12.6g}")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def plot(self, path=None):
        """Draw the chain (spheres coloured by T, contact radii) above the T and u_nd profiles."""
        from .plots import plot_result

        return plot_result(self, path)

    def sensitivity(self, quantity: str, parameter: str):
        """d(quantity)/d(parameter) at this equilibrium (implicit differentiation; see ``thermoopt.sensitivity``)."""
        from .sensitivity import sensitivity

        return sensitivity(self, quantity, parameter)

