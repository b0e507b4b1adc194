"""The small-chain fast path: the start and Newton as two compiled CasADi calls.

For a short chain the numerical work of a solve is a few microseconds; what
costs is the Python around it. Here everything a solve needs is a CasADi
function of one structure, built once:

1. ``start(p)``: the expansion start of ``methods.start`` written symbolically
   (temperatures linear between the walls, radii expanded at them, overlaps
   in proportion to the law's compliance and scaled to close the gap, which
   for a power law is exactly the force the expanded chain carries),
2. CasADi's Newton rootfinder (no line search) from there.

The verifier then checks the full per-particle residual in numpy, as for
every answer; anything it rejects goes to the general path of ``auto``. Needs (``fastpaths.COMPILED``): a chain with an
elastic power law and constant properties, and at most ``MAX_N`` particles.
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import chain
from .model import ChainModel

#: Chains up to this length take the compiled path (longer ones gain nothing from it).
MAX_N = 64


class Compiled:
    """The start and the Newton rootfinder of one small chain structure, as CasADi functions."""

    def __init__(self, model: ChainModel, tol: float, max_iter: int):
        sys = model.casadi
        self.start = ca.Function("small_start", [sys._p], [_symbolic_start(sys._P, model.n)])
        self.rootfinder = sys.rootfinder("fast_newton", tol, max_iter)

    def __call__(self, p: np.ndarray):
        """(z, iterations): the scaled unknowns Newton reached from the expansion start, for parameters ``p``."""
        z = self.rootfinder(self.start(p), p)
        return np.asarray(z).ravel(), int(self.rootfinder.stats().get("iter_count", 0) or 0)


def _symbolic_start(P: dict, n: int):
    """Scaled unknowns of the expansion start as a CasADi expression of the parameters."""
    mc = chain.material_constants(P)
    X, L0 = mc["X"], mc["L0"]
    T = P["t_cold"] + (P["t_hot"] - P["t_cold"]) * X / L0
    th = chain.thermal_growth(P, T)
    R_star = chain.effective_radii(P["radius"] + th)
    law = chain.law_of(P)
    unit = law.overlap(1.0, {"E_star": mc["E_star"], "R_star": R_star})
    Rr, eps = P["radius"], P["strain"]
    need = eps * L0 + 2 * ca.sum1(th)
    half = unit[0] / 2 + ca.sum1(unit[1:-1]) + unit[-1] / 2 if n > 1 else unit[0] / 2 + unit[-1] / 2
    gamma = unit * (need / half)
    w1 = gamma[0] / 2 - th[0] - eps * Rr[0]
    if n > 1:
        steps = gamma[1:-1] - th[:-1] - th[1:] - eps * (Rr[:-1] + Rr[1:])
        w = w1 + ca.vertcat(0, ca.cumsum(steps))
    else:
        w = w1
    return ca.vec(ca.horzcat(w / P["ell"], (T - P["t_cold"]) / P["T_s"]).T)


@functools.lru_cache(maxsize=32)
def compiled(model: ChainModel, tol: float, max_iter: int) -> Compiled:
    """The cached compiled functions of a small chain model."""
    return Compiled(model, tol, max_iter)
