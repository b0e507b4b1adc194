"""The forward model of a fit: free parameters -> verified equilibrium -> predicted data, with exact derivatives.

Each point is an equilibrium of the full 2N system, found by Newton from a
first-order prediction (implicit derivatives of the last point) or by the
engine's exact reduced march, and accepted only by the engine's residual
check. d(prediction)/d(parameters) comes from the implicit function theorem
on CasADi's Jacobians of the chain model.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import batch, chain, implicit, reduced, system as casadi_system, verify
from ..model import chain_model
from ..errors import ConvergenceError, NoEquilibrium
from ..scene import Scene
from .data import Measurements
from .parameters import (FreeParameter, base_parameters, entry_of, fitted_scene_for, parameter_mapping,
                         selection_matrix, start_value)

#: Above this many particles a trial equilibrium is found by the warm-started reduced march
#: (O(N), ~2 ms at N = 1000) before Newton on the full system (~7 ms there, but faster on short chains).
MARCH_FIRST = 50


@dataclass
class Point:
    """An equilibrium at internal parameters ``s``, with its data residual (and derivatives, once computed)."""

    s: np.ndarray
    P: dict
    w: np.ndarray
    T: np.ndarray
    pred: np.ndarray
    r: np.ndarray = None          # weighted residual (pred - d) / sigma
    cost: float = math.inf        # 0.5 * sum r^2
    dw: np.ndarray | None = None  # dw/ds (n x k)
    dT: np.ndarray | None = None  # dT/ds
    dpred: np.ndarray | None = None  # d pred/ds (m x k), unweighted
    du: np.ndarray | None = None  # du/ds (n x k)
    jac: Any = None               # the scaled residual's Jacobian at this state, when already computed


class Problem:
    """The forward model of a fit: internal parameters -> verified equilibrium -> predicted data."""

    def __init__(self, scene: Scene, free: list[FreeParameter], meas: Measurements, tol: float):
        self.scene, self.free, self.meas, self.tol = scene, free, meas, tol
        self.base = base = base_parameters(scene, free)
        self.n = scene.n
        self.perfect = (math.isinf(base["h_cold"]), math.isinf(base["h_hot"]))
        self.X = chain.reference_centres(np.asarray(scene.radius, float))
        self.iu = meas.particle_u - 1
        self.iT = meas.particle_T - 1
        self.d = np.concatenate([meas.u, meas.T])
        self.mu = len(meas.u)
        self.law = scene.contact
        self.tables = chain.used_tables(scene)  # tabulated properties: part of the structure (a fit scales them)
        self.S = selection_matrix(free, self.n, scene.contact, self.tables)
        self.model = chain_model(self.n, self.perfect, self.law, *((self.tables,) if self.tables else ()))
        self.kernel, self.dr_dtheta = _kernels(self.n, self.perfect, self.law, self.S.tobytes(), self.S.shape,
                                               self.tables)
        self.strain_col = [j for j, p in enumerate(free) if p.field is None and "strain" in p.targets]
        self.lo = np.array([p.to_internal(p.lo) for p in free])
        self.hi = np.array([p.to_internal(p.hi) for p in free])

    # -------------------------------------------------------------- what fitting.fit asks of a problem
    def start_values(self) -> list[float]:
        """The scene's own value of each free parameter (natural units): the first start."""
        return [start_value(self.scene, entry_of(p.name), p.field, p.targets) for p in self.free]

    def fitted_scene(self, values) -> Scene:
        """The scene with the fitted ``values`` (natural units) written in."""
        return fitted_scene_for(self.scene, self.free, values)

    def profiles(self, result) -> tuple[np.ndarray, np.ndarray]:
        """(u (m), T (K)) per particle of the engine's result, for the fitted profiles."""
        return result.u, result.T

    def physics_warnings(self, pt: Point, ident: dict) -> list[str]:
        from .uncertainty import physics_warnings

        return physics_warnings(self, pt, ident)

    def engine_result(self, scene: Scene, pt: Point):
        """(Result, note): the engine's own solve of the fitted scene; where it finds no equilibrium (near
        contact loss its starts can miss one), the fit's state, after the engine's check, with a note."""
        from ..result import Result
        from ..solve import scene_parameters, solve

        try:
            return solve(scene), ""
        except NoEquilibrium as exc:
            P = scene_parameters(scene)  # the mapping solve() just used
            v = verify.check(pt.w, pt.T, P, scene.solve_options["tol"])
            if not v.ok:
                raise ConvergenceError(f"the fitted state does not verify for the fitted scene ({v.reason}) and the "
                                       f"engine finds no equilibrium there: {exc}", reason="fitted state") from None
            result = Result.from_state(scene, P, pt.w, pt.T, method="fit", model="full", iterations=0,
                                       residual=v.residual, wall_time=0.0, warnings=[])
            return result, (f"thermoopt.solve finds no equilibrium at the fitted values ({exc}); the fit's own "
                            "equilibrium, checked by the engine's verifier, is reported")

    # -------------------------------------------------------------- mapping
    def natural(self, s) -> np.ndarray:
        return np.array([p.to_natural(v) for p, v in zip(self.free, s)])

    def params_at(self, s) -> dict:
        """The parameter mapping at internal values ``s``, with scales re-estimated for it."""
        return parameter_mapping(self.base, self.free, self.natural(s))

    def predict(self, P, w, T) -> np.ndarray:
        u = P["strain"] * self.X + w
        return np.concatenate([u[self.iu], T[self.iT]])

    # -------------------------------------------------------------- forward
    def point(self, s, guess: Point | None = None) -> Point:
        """The verified equilibrium at ``s``; raises NoEquilibrium where none is found.

        From a ``guess`` with derivatives: Newton from the first-order
        prediction, halving the way (a short continuation) where that fails;
        otherwise, or if that fails too, the engine's exact reduced march.
        """
        s = np.array(s, dtype=float)
        P = self.params_at(s)
        tracked = guess is not None and guess.dw is not None
        state = None
        if tracked and self.n > MARCH_FIRST:
            ds = s - guess.s
            state = self.reduced_state(P, guess.T + guess.dT @ ds, polish=False, quiet=True)
        if state is None and tracked:
            state = self._track(guess, s, P, depth=0)
        if state is None:
            state = self.reduced_state(P, None if guess is None else guess.T)
        return self.at_state(s, P, state)

    def at_state(self, s, P, state) -> Point:
        """The point at ``s`` (parameters ``P``) of a verified state (w, T) or (w, T, J)."""
        w, T = state[0], state[1]
        return Point(s=s, P=P, w=w, T=T, pred=self.predict(P, w, T), jac=state[2] if len(state) > 2 else None)

    def _track(self, base: Point, s, P, depth: int):
        ds = s - base.s
        state = self.newton_state(P, base.w + base.dw @ ds, base.T + base.dT @ ds)
        if state is not None or depth >= 3:
            return state
        mid = base.s + ds / 2
        P_mid = self.params_at(mid)
        st_mid = self._track(base, mid, P_mid, depth + 1)
        if st_mid is None:
            return None
        pm = Point(s=mid, P=P_mid, w=st_mid[0], T=st_mid[1], pred=None, jac=st_mid[2])
        try:
            self.differentiate(pm)
        except ConvergenceError:
            return None
        return self._track(pm, s, P, depth + 1)

    def _eval(self, z, p):
        """(r, J, gamma) at scaled state z: residual, its sparse Jacobian and the overlaps, in one call."""
        r, J, gamma = self.kernel(z, p)
        return np.array(r).ravel(), J, np.array(gamma).ravel()

    def newton_state(self, P, w, T, max_iter: int = 12):
        """The engine's Newton (``batch.newton``, this point as a batch of one) from a predicted state,
        verified by the one verifier after every step; None if it does not verify.

        Returns (w, T, J) with J the Jacobian at the returned state (reused for the derivatives).
        """
        z0 = chain.join(w, T, P)
        if not np.all(np.isfinite(z0)):
            return None
        z, _, ok = batch.newton(self.model.casadi, z0[:, None], batch.as_batch(P), self.tol, max_iter=max_iter)
        if not ok[0]:
            return None
        z = z[:, 0]
        return (*chain.split(z, P), self._eval(z, chain.parameter_vector(P))[1])

    def reduced_state(self, P, T0, polish: bool = True, quiet: bool = False):
        """The engine's exact reduced march (robust from any start), polished by Newton if it falls short.

        ``quiet``: one warm-started try, None instead of an error (the fast path of long chains).
        """
        last = None
        for start in ((T0, None) if T0 is not None and not quiet else (T0,)):
            try:
                F, Q, T, _ = reduced.solve(P, self.tol, 100, T0=start)
            except NoEquilibrium as exc:
                last = exc
                continue
            w = reduced.state_from_force(F, T, P)
            v = verify.check(w, T, P, self.tol)
            res, why = v.residual, v.reason
            if v.ok:
                return w, T
            state = self.newton_state(P, w, T) if polish else None
            if state is not None:
                return state
            last = ConvergenceError(f"the reduced march did not verify: {why}", reason=why, residual=res)
        if quiet:
            return None
        raise last

    # -------------------------------------------------------------- derivatives
    def differentiate(self, pt: Point) -> None:
        """Exact d(state)/ds and d(pred)/ds at an equilibrium (implicit function theorem)."""
        P = pt.P
        z = chain.join(pt.w, pt.T, P)
        p = chain.parameter_vector(P)
        J = pt.jac if pt.jac is not None else self._eval(z, p)[1]
        rhs = np.array(self.dr_dtheta(z, p)).reshape(2 * self.n, -1)
        dz = implicit.tangent(J, rhs)
        chain_rule = np.array([p_.dnatural(v) for p_, v in zip(self.free, pt.s)])
        du = P["ell"] * dz[0::2, :]
        pt.dw = du * chain_rule
        for j in self.strain_col:  # u = strain X + w
            du[:, j] += self.X
        pt.du = du * chain_rule
        pt.dT = P["T_s"] * dz[1::2, :] * chain_rule
        pt.dpred = np.vstack([pt.du[self.iu], pt.dT[self.iT]])


@functools.lru_cache(maxsize=16)
def _kernels(n: int, perfect: tuple, law: str, S_bytes: bytes, shape: tuple, tables: tuple = ()):
    """CasADi functions of one fit's structure: (z, p) -> (r, dr/dz, overlaps) and (z, p) -> dr/dp S.

    Built from the chain model (``chain.scaled_residual``, ``chain.contact_state``), once per
    number of particles, perfect walls and free-parameter layout S; one call returns all a
    Newton step and its verification need.
    """
    S = np.frombuffer(S_bytes, dtype=float).reshape(shape)
    Sym = ca.SX if n <= casadi_system.SX_LIMIT else ca.MX
    z = Sym.sym("z", 2 * n)
    p = Sym.sym("p", shape[0])
    P = chain.unpack(p, n, perfect, law, tables)
    r = chain.scaled_residual(z, P)
    gamma = chain.contact_state(*chain.split(z, P), P)["gamma"]
    kernel = ca.Function("fit_kernel", [z, p], [r, ca.jacobian(r, z), gamma])
    dr = ca.Function("fit_dr_dtheta", [z, p], [ca.jtimes(r, p, ca.DM(S))])
    return kernel, dr


def weigh(pt: Point, d: np.ndarray, wt: np.ndarray) -> None:
    """Set the point's weighted residual r = (pred - d) wt (wt = 1/sigma) and its cost 0.5 |r|^2."""
    pt.r = (pt.pred - d) * wt
    pt.cost = 0.5 * float(pt.r @ pt.r)
