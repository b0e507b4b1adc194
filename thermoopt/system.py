"""The chain model in CasADi: symbolic residual, Jacobians and outputs, cached by structure.

Building these functions is the expensive part of a solve, so one
``ChainSystem`` is kept per structure (number of particles, which walls are
perfect); loads, materials and scales are parameters, so re-solving a scene
with new values rebuilds nothing.
"""
from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from . import chain, implicit

#: Above this many particles the symbolic graph is built from mapped per-contact
#: functions (MX) instead of one scalar expression graph (SX), to bound memory.
SX_LIMIT = 50_000

#: The Newton rootfinders stop when a step is at most this (inf-norm of the scaled unknowns): CasADi's abstolStep.
ABSTOL_STEP = 1e-14


class ChainSystem:
    """CasADi functions of a chain with ``n`` particles and the given perfect walls.

    ``residual(z, p)``: the scaled per-particle residual (2n) of ``chain``;
    ``jac_z`` its sparse Jacobian; rootfinders and NLPs built on them, cached.
    """

    def __init__(self, n: int, perfect: tuple[bool, bool], law: str = "hertz", tables: tuple = ()):
        self.n, self.perfect, self.law, self.tables = n, perfect, law, tables
        self.n_p = chain.parameter_count(n, law, tables)
        Sym = ca.SX if n <= SX_LIMIT else ca.MX
        z = Sym.sym("z", 2 * n)
        p = Sym.sym("p", self.n_p)
        P = chain.unpack(p, n, perfect, law, tables)
        r = chain.scaled_residual(z, P)
        self.residual = ca.Function("residual", [z, p], [r], ["z", "p"], ["r"])
        self._z, self._p, self._r, self._P = z, p, r, P
        self._cache: dict = {}

    # The Jacobian is built on first use: a plain solve does not need it (the
    # rootfinders differentiate the residual themselves), and for long chains
    # it dominates the build time. Parameter derivatives are directional
    # (``directional_functions``), never a dense dr/dp.
    @property
    def jac_z(self) -> ca.Function:
        if "jac_z" not in self._cache:
            self._cache["jac_z"] = ca.Function("jac_z", [self._z, self._p], [ca.jacobian(self._r, self._z)])
        return self._cache["jac_z"]

    # ------------------------------------------------------------ solvers
    def rootfinder(self, plugin: str, tol: float, max_iter: int):
        key = ("rf", plugin, tol, max_iter)
        if key not in self._cache:
            if plugin == "newton":
                opts = {"abstol": tol, "abstolStep": ABSTOL_STEP, "max_iter": max_iter, "linear_solver": "csparse",
                        "error_on_fail": False, "line_search": True}
            elif plugin == "fast_newton":
                # no line search; used by ``auto`` from the expansion start, with fallbacks
                opts = {"abstol": tol, "abstolStep": ABSTOL_STEP, "max_iter": max_iter, "linear_solver": "csparse",
                        "error_on_fail": False}
            elif plugin == "kinsol":
                opts = {"abstol": tol, "max_iter": max_iter, "strategy": "linesearch",
                        "linear_solver_type": "user_defined", "linear_solver": "csparse",
                        "u_scale": [1.0] * (2 * self.n), "f_scale": [1.0] * (2 * self.n),
                        "error_on_fail": False, "disable_internal_warnings": True}
            else:  # pragma: no cover - guarded by the method registry
                raise ValueError(plugin)
            self._cache[key] = ca.rootfinder(f"rf_{plugin}", plugin, self.residual, opts)
        return self._cache[key]

    def ipopt(self, tol: float, max_iter: int):
        """The square system as an NLP: find z with r(z, p) = 0 (zero objective)."""
        key = ("ipopt", tol, max_iter)
        if key not in self._cache:
            nlp = {"x": self._z, "p": self._p, "f": 0, "g": self._r}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.tol": tol, "ipopt.constr_viol_tol": tol, "ipopt.max_iter": max_iter,
                    "error_on_fail": False}
            self._cache[key] = ca.nlpsol("ipopt_square", "ipopt", nlp, opts)
        return self._cache[key]

    def energy_minimiser(self, tol: float, max_iter: int):
        """Ipopt on the elastic energy over positions at frozen temperatures (params: tau, p)."""
        key = ("energy", tol, max_iter)
        if key not in self._cache:
            Sym = type(self._z)
            v = Sym.sym("v", self.n)
            tau = Sym.sym("tau", self.n)
            z = ca.vec(ca.horzcat(v, tau).T)
            P = self._P
            w, T = chain.split(z, P)
            c = chain.contact_state(w, T, P)
            f = ca.sum1(c["energy"]) / (P["F_s"] * P["ell"])
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
                    "ipopt.max_iter": max_iter, "error_on_fail": False}
            nlp = {"x": v, "p": ca.vertcat(tau, self._p), "f": f}
            self._cache[key] = ca.nlpsol("energy_min", "ipopt", nlp, opts)
        return self._cache[key]


@functools.lru_cache(maxsize=32)
def system(n: int, perfect: tuple[bool, bool], law: str = "hertz", tables: tuple = ()) -> ChainSystem:
    """The cached ``ChainSystem`` of a structure (``tables``: tabulated properties, part of the key)."""
    return ChainSystem(n, perfect, law, tables)


def sensitivities_column(sys: ChainSystem, z: np.ndarray, p: np.ndarray, idx: int) -> np.ndarray:
    """dz/dp_idx at an equilibrium (implicit function theorem): one sparse solve, with dr/dp_idx
    as a forward-mode directional derivative."""
    rp, _ = directional_functions(sys)
    dp = np.zeros(len(p))
    dp[idx] = 1.0
    return implicit.tangent(sys.jac_z(z, p), np.array(rp(z, p, dp)).ravel())


#: Reported quantities in the order the stacked CasADi output holds them.
SCALAR_QUANTITIES = ("force", "heat", "stress", "k_eff")
VECTOR_QUANTITIES = ("x", "T", "R", "u", "u_nd", "overlap", "contact_radius", "contact_force", "contact_heat")


def directional_functions(sys: ChainSystem):
    """Forward-mode derivatives along one parameter direction dp (O(N), no dense Jacobians):
    ``rp(z, p, dp) = dr/dp . dp`` and ``dq(z, p, dz, dp) = dq/dz . dz + dq/dp . dp``."""
    if "directional" not in sys._cache:
        z, p, P = sys._z, sys._p, sys._P
        Sym = type(z)
        dz, dp = Sym.sym("dz", z.shape[0]), Sym.sym("dp", p.shape[0])
        w, T = chain.split(z, P)
        q = chain.chain_quantities(w, T, P)
        stacked = ca.vertcat(*[q[k] for k in SCALAR_QUANTITIES + VECTOR_QUANTITIES])
        rp = ca.jtimes(sys._r, p, dp)
        dq = ca.jtimes(stacked, z, dz) + ca.jtimes(stacked, p, dp)
        sys._cache["directional"] = (ca.Function("rp", [z, p, dp], [rp]),
                                     ca.Function("dq", [z, p, dz, dp], [dq]))
    return sys._cache["directional"]


def quantity_slices(n: int) -> dict:
    """Where each quantity sits in the stacked output."""
    out, i = {}, 0
    for k in SCALAR_QUANTITIES:
        out[k] = slice(i, i + 1)
        i += 1
    for k in VECTOR_QUANTITIES:
        m = n + 1 if k in ("overlap", "contact_radius", "contact_force", "contact_heat") else n
        out[k] = slice(i, i + m)
        i += m
    return out
