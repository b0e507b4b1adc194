"""The outcome of a fit (``FitResult``): fitted values, uncertainties, diagnostics; JSON and summary."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..io import JsonOutput
from .data import UNITS
from .parameters import entry_of


@dataclass
class FitResult(JsonOutput):
    """The outcome of ``fit``.

    ``params``: fitted values (natural units: h in W/(m^2 K), alpha in 1/K, E
    in Pa, k in W/(m K), t_ref in K); ``stderr``: 1-sigma standard errors from
    the Gauss-Newton covariance, ``None`` where the data cannot identify the
    parameter (``identifiable`` says which, ``warnings`` why); ``correlation``:
    {a: {b: r}} (``None`` rows for unidentified ones); ``cost``: 0.5 sum of
    squared weighted residuals ((pred - data)/sigma); ``starts_agreed``: every
    start that reached an equilibrium converged to the same minimum.
    ``result``: the engine's verified equilibrium at the fitted values, and
    ``fitted``: per-particle u, T with their 1-sigma prediction bands.
    """

    json_allow_nan = False  # every number a fit reports is finite

    params: dict
    stderr: dict
    correlation: dict
    converged: bool
    cost: float
    starts_agreed: bool
    warnings: list
    iterations: int
    identifiable: dict
    formulation: str
    n_data: int
    dof: int
    sigma: dict
    rms: dict
    starts: list
    fitted: dict
    wall_time: float
    scene: Any = field(default=None, repr=False)
    result: Any = field(default=None, repr=False)
    covariance: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """The JSON object of INTERFACE.md ("params", "stderr", "converged", "cost", "warnings") plus extras."""
        # a packing's rattlers have no fitted T (NaN in the arrays): null in the JSON
        lst = lambda v: None if v is None else [float(x) if np.isfinite(x) else None for x in v]
        return {
            "params": {k: float(v) for k, v in self.params.items()},
            "stderr": {k: (None if v is None else float(v)) for k, v in self.stderr.items()},
            "converged": bool(self.converged), "cost": float(self.cost), "warnings": list(self.warnings),
            "correlation": {a: (None if row is None else {b: (None if v is None else float(v))
                                                          for b, v in row.items()})
                            for a, row in self.correlation.items()},
            "identifiable": dict(self.identifiable), "starts_agreed": bool(self.starts_agreed),
            "iterations": int(self.iterations), "formulation": self.formulation, "n_data": int(self.n_data),
            "dof": int(self.dof), "sigma": self.sigma, "rms": self.rms, "starts": self.starts,
            "fitted": {k: lst(v) for k, v in self.fitted.items()}, "wall_time": float(self.wall_time),
        }


    def summary(self) -> str:
        agreed = sum(1 for s in self.starts if s.get("agrees"))
        lines = [f"fit of {', '.join(self.params)} to {self.n_data} data ({self.formulation} formulation): "
                 f"{'converged' if self.converged else 'NOT converged'}, cost {self.cost:.6g}, "
                 f"{agreed}/{len(self.starts)} starts agreed, {self.iterations} iterations, "
                 f"{self.wall_time * 1e3:.3g} ms"]
        width = max(len(k) for k in self.params)
        for k, v in self.params.items():
            se = self.stderr[k]
            unit = entry_of(k).unit
            unc = f"+- {se:.3g}" if se is not None else "(not identified by the data)"
            lines.append(f"  {k:<{width}} = {v:.8g} {unc} {unit}".rstrip())
        names = [k for k in self.params if self.correlation.get(k)]
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                c = self.correlation[a].get(b)
                if c is not None:
                    lines.append(f"  correlation {a}, {b}: {c:+.3f}")
        for kind, v in self.rms.items():
            lines.append(f"  rms residual {kind}: {v:.3g} {UNITS[kind]}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)
