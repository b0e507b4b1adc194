"""Inverse identification: fit scene constants to measured displacements and temperatures.

``fit(scene, data, free)`` finds the values of the free parameters (``h_wall``,
``alpha``, ``E``, ``k``, ...) for which the verified equilibrium of the chain
matches measured particle displacements u (m) and temperatures T (K) in the
weighted least-squares sense, and says how well the data determine them:
Gauss-Newton standard errors and correlations, or ``None`` where the data
cannot identify a parameter. See docs/fitting.md.

Two formulations of the same problem (``formulation=``):

- ``"reduced"`` (default): Levenberg-Marquardt over the free parameters only.
  Each trial point is an equilibrium: a Newton correction of the full 2N
  system from a first-order prediction (implicit derivatives), verified by
  the engine's residual check, with the engine's exact reduced march as the
  fallback. The Jacobian of the data is exact (implicit function theorem on
  CasADi's Jacobians).
- ``"full"``: one CasADi NLP for Ipopt over (state, parameters) with the
  per-particle equilibrium equations as equality constraints.

Both report through the same verified final solve and covariance code.

Free-parameter names: ``h_wall`` (both walls, one value), ``h_cold``,
``h_hot``, ``alpha``, ``E``, ``k``, ``nu`` (one value for every particle),
``t_ref``, ``strain``; per material in mixed chains ``alpha:SS304`` (every
particle of that material), per particle ``alpha[3]`` (1-based). The dotted
scene spellings (``load.h_wall``, ``chain.alpha``) are accepted too.

Modules: ``data`` (reading and validating measured data), ``parameters``
(free-parameter names, bounds, search units, mapping into the engine's
parameters and back into a scene), ``problem`` (the forward model: verified
equilibria and their exact derivatives), ``minimise`` (the two
formulations), ``starts`` (multi-start), ``noise`` (weights and estimated
sigmas), ``uncertainty`` (covariance and identifiability), ``result``
(``FitResult``), ``fitting`` (``fit``) and ``cli`` (``thermoopt fit``).
"""
from __future__ import annotations

from .cli import FIT_EPILOG, add_cli, run_fit
from .data import COLUMNS, Measurements, as_measurements, load_data, measurements_from_columns
from .fitting import fit
from .minimise import MAX_STEP
from .noise import SIGMA_FLOOR
from .parameters import FREE_NAMES, FreeParameter, crossover_h, fitted_scene_for, parse_free
from .problem import MARCH_FIRST, Problem
from .result import FitResult
from .uncertainty import BOUND_DCOST

__all__ = ["fit", "FitResult", "load_data", "add_cli", "run_fit", "FIT_EPILOG", "Measurements", "COLUMNS",
           "as_measurements", "measurements_from_columns", "FREE_NAMES", "FreeParameter", "parse_free",
           "crossover_h", "fitted_scene_for", "MARCH_FIRST", "MAX_STEP", "BOUND_DCOST", "SIGMA_FLOOR"]
