"""Reference equilibria, computed independently of the engine.

This module is the yardstick the benchmarks measure errors against, so it is
written from MODEL.md alone: it reads only scene data (radii, material
constants, loads) and imports nothing of ``thermoopt.chain``,
``thermoopt.reduced`` or ``thermoopt.laws``; of thermoopt it takes only the
declaration of the load fields, ``thermoopt.loads.WallLoad`` (no physics). It uses the two-unknown shooting
formulation: in a chain every contact carries the same force F (N) and heat
flow Q (W); given (F, Q) the temperatures follow by marching the heat flow
from the cold wall, the overlaps from the force, and two end conditions at
the hot wall remain (its heat balance and the gap closure).

Two solvers:

- ``equilibria``: double precision, vectorised over a batch of scenes with the
  same N. It nests a heat fixed point (T at fixed F) inside a bracketed
  Illinois iteration on log F. With heating (alpha >= 0, t_ref <= T) the
  force is bracketed by the explicit forces of the chain held uniformly at
  the coldest and at the hottest wall temperature, so the search is global
  and cannot land on the open-chain false root. Used as the truth of the
  stability maps and as the start of the polish below.
- ``reference``: the same equations in mpmath at ``dps`` digits (default 40),
  2-D Newton on (F, Q) from the double-precision answer, each particle's
  temperature solved to full precision in the march. Used by the
  work-precision diagram.

Conventions (MODEL.md): contacts 0..N (0: cold wall - particle 1, N: particle
N - hot wall); a wall contact is the Hertz contact with the particle's mirror
ghost (R* = R/2, E* = E / (2 (1 - nu^2))), its overlap gamma_g = 2 (R - d);
the gap closes when gamma_0/2 + sum_inner gamma_j + gamma_N/2 equals
2 sum R_m(T_m) - (1 - eps) L0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mpmath
import numpy as np

from thermoopt.loads import LOAD_FIELDS, WallLoad


class ReferenceError(RuntimeError):
    """The reference computation itself failed (never silently returns a bad answer)."""


@dataclass(frozen=True)
class ChainData(WallLoad):
    """The scene data the reference needs: per-particle arrays (cold wall first) and loads.

    radius (m, at t_ref), E (Pa), nu, k (W/(m K)), alpha (1/K); the loads are
    ``WallLoad``'s fields (keywords).
    """

    radius: np.ndarray
    E: np.ndarray
    nu: np.ndarray
    k: np.ndarray
    alpha: np.ndarray

    @classmethod
    def from_scene(cls, scene) -> "ChainData":
        """Copy the data fields of a ``thermoopt.Scene`` (nothing of its solver machinery)."""
        arr = lambda v: np.array(v, dtype=float)
        return cls(radius=arr(scene.radius), E=arr(scene.E), nu=arr(scene.nu), k=arr(scene.k),
                   alpha=arr(scene.alpha), **scene.load_fields())

    @property
    def n(self) -> int:
        return len(self.radius)

    @property
    def insulated(self) -> bool:
        """No heat can flow (a wall with h = 0, or no temperature difference)."""
        return self.h_cold == 0 or self.h_hot == 0 or self.t_hot == self.t_cold


# ===================================================================== double precision, batched
class _Batch:
    """Per-contact constants of B scenes with the same N, as (N+1, B) / (N, B) arrays."""

    def __init__(self, datas: list[ChainData]):
        n = datas[0].n
        if any(d.n != n for d in datas):
            raise ValueError("a batch needs scenes with the same number of particles")
        col = lambda name: np.stack([getattr(d, name) for d in datas], axis=1)
        row = lambda name: np.array([getattr(d, name) for d in datas], dtype=float)
        self.n = n
        self.Rref, E, nu, k, self.alpha = col("radius"), col("E"), col("nu"), col("k"), col("alpha")
        for name in LOAD_FIELDS:
            setattr(self, name, row(name))
        ghost = E / (2 * (1 - nu**2))
        c = (1 - nu**2) / E
        self.Es = np.concatenate((ghost[:1], 1 / (c[:-1] + c[1:]), ghost[-1:]), axis=0)
        self.k_wall = (k[0], k[-1])
        self.k_pair = 2 * k[:-1] * k[1:] / (k[:-1] + k[1:])
        self.L0 = 2 * self.Rref.sum(axis=0)
        self.weight = np.ones((n + 1, 1))
        self.weight[0] = self.weight[-1] = 0.5
        # a scene without heat flow has a known uniform temperature
        self.no_heat = (self.h_cold == 0) | (self.h_hot == 0) | (self.t_hot == self.t_cold)
        self.T_still = np.where(self.h_cold == 0, self.t_hot, self.t_cold)

    def radii(self, T):
        return self.Rref * (1 + self.alpha * (T - self.t_ref))

    def r_star(self, R):
        return np.concatenate((R[:1] / 2, R[:-1] * R[1:] / (R[:-1] + R[1:]), R[-1:] / 2), axis=0)

    def conductances(self, F, R):
        """Conductance (W/K) of every contact at force F (B,) and radii R (N, B)."""
        Rs = self.r_star(R)
        a = np.cbrt(3 * F * Rs / (4 * self.Es))
        return np.concatenate((self._wall(a[0], self.k_wall[0], self.h_cold)[None],
                               2 * self.k_pair * a[1:-1],
                               self._wall(a[-1], self.k_wall[1], self.h_hot)[None]), axis=0)

    @staticmethod
    def _wall(a, k, h):
        # 4 k a (ghost contact) in series with the convective h pi a^2
        with np.errstate(divide="ignore", invalid="ignore"):
            finite = 1 / (1 / (4 * k * a) + 1 / (h * math.pi * a**2))
        return np.where(np.isinf(h), 4 * k * a, np.where(h == 0, 0.0, finite))

    def unit_overlaps(self, R):
        """Weighted overlap sum at unit force: sum_j w_j (3 / (4 E*_j sqrt(R*_j)))^(2/3)."""
        Rs = self.r_star(R)
        return np.sum(self.weight * (3 / (4 * self.Es * np.sqrt(Rs))) ** (2 / 3), axis=0)

    def need(self, R):
        """Total overlap the gap imposes: 2 sum R_m - (1 - eps) L0 (m)."""
        return 2 * R.sum(axis=0) - (1 - self.strain) * self.L0

    def heat(self, F, T):
        """Temperatures (N, B) and heat flow (B,) at force F: fixed point on the series chain."""
        dT = self.t_hot - self.t_cold
        for _ in range(300):
            G = self.conductances(F, self.radii(T))
            with np.errstate(divide="ignore", invalid="ignore"):
                r = 1 / G
                Q = np.where(self.no_heat, 0.0, dT / r.sum(axis=0))
                T_new = np.where(self.no_heat, self.T_still, self.t_cold + Q * np.cumsum(r, axis=0)[:-1])
            change = np.max(np.abs(T_new - T))
            T = T_new
            if change <= 1e-14 * (np.max(np.abs(dT)) + np.max(self.t_cold)):
                return T, Q
        raise ReferenceError("the reference heat fixed point did not settle")

    def gap(self, s, T):
        """Scaled gap closure at log-force s: (need - overlaps) / L0; positive means F too small."""
        F = np.exp(s)
        T, _ = self.heat(F, T)
        R = self.radii(T)
        return (self.need(R) - F ** (2 / 3) * self.unit_overlaps(R)) / self.L0, T

    def uniform_log_force(self, T_uniform):
        """log F of the chain held at one uniform temperature (nan where the gap opens)."""
        R = self.radii(np.broadcast_to(T_uniform, self.Rref.shape))
        need = self.need(R)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(need > 0, 1.5 * np.log(need / self.unit_overlaps(R)), np.nan)


@dataclass
class BatchEquilibria:
    """Double-precision equilibria of a batch: ``exists`` (B,), ``force`` (N), ``heat`` (W), ``T`` (K, (N, B)).

    ``conductance`` (W/K): the chain's series conductance 1 / sum(1/G) at the
    equilibrium (0 with an insulating wall), a scale for comparing heat flows.
    """

    exists: np.ndarray
    force: np.ndarray
    heat: np.ndarray
    T: np.ndarray
    conductance: np.ndarray


def equilibria(datas: list[ChainData], max_iter: int = 200) -> BatchEquilibria:
    """The closed-chain equilibrium of each scene (same N), or ``exists = False`` where none exists.

    Bracketed Illinois iteration on s = log F of the gap closure, with the
    heat balance solved exactly at each force; converged to ~1e-13 relative.
    """
    b = _Batch(datas)
    B = len(datas)
    t_lo = np.minimum(b.t_cold, b.t_hot)
    t_hi = np.maximum(b.t_cold, b.t_hot)
    s1, s2 = b.uniform_log_force(t_lo), b.uniform_log_force(t_hi)
    s_hi = np.fmax(s1, s2) + 1.0
    s_lo = np.where(np.isnan(s1) | np.isnan(s2), s_hi - 80.0, np.fmin(s1, s2) - 1.0)
    s_hi = np.where(np.isnan(s_hi), 0.0, s_hi)
    s_lo = np.where(np.isnan(s_lo), -80.0, s_lo)
    T = np.broadcast_to(0.5 * (t_lo + t_hi), b.Rref.shape).copy()
    g_lo, T_lo = b.gap(s_lo, T)
    g_hi, T_hi = b.gap(s_hi, T)
    # where the ends do not bracket (an open gap at low force), scan for a closed one
    bad = ~((g_lo > 0) & (g_hi < 0))
    if np.any(bad):
        exists_scan = np.zeros(B, bool)
        for s in np.linspace(0, 1, 121)[1:-1]:
            ss = s_lo + s * (s_hi - s_lo)
            g, _ = b.gap(ss, T_lo)
            hit = bad & ~exists_scan & (g > 0)
            s_lo = np.where(hit, ss, s_lo)
            g_lo = np.where(hit, g, g_lo)
            exists_scan |= hit
        exists = ~bad | (exists_scan & (g_hi < 0))
    else:
        exists = np.ones(B, bool)
    # Illinois (modified regula falsi), all scenes in step; dead ones are carried along
    a, fa, c, fc = s_lo.copy(), g_lo.copy(), s_hi.copy(), g_hi.copy()
    T = T_lo
    for _ in range(max_iter):
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(exists, c - fc * (c - a) / (fc - fa), 0.5 * (a + c))
        s = np.where(np.isfinite(s), s, 0.5 * (a + c))
        g, T = b.gap(s, T)
        side = g * fc < 0
        a, fa = np.where(side, c, a), np.where(side, fc, fa / 2)
        c, fc = s, g
        if np.all(~exists | (np.abs(g) <= 1e-16) | (np.abs(c - a) <= 1e-15 * np.maximum(1.0, np.abs(c)))):
            break
    else:
        raise ReferenceError("the reference force iteration did not converge")
    F = np.exp(c)
    T, Q = b.heat(F, T)
    with np.errstate(divide="ignore"):
        conductance = 1 / np.sum(1 / b.conductances(F, b.radii(T)), axis=0)
    nan = np.where(exists, 1.0, np.nan)
    return BatchEquilibria(exists=exists, force=F * nan, heat=Q * nan, T=T * nan, conductance=conductance * nan)


# ===================================================================== extended precision
@dataclass
class Reference:
    """An equilibrium at extended precision (mpmath numbers).

    ``force`` (N), ``heat`` (W), per particle ``T`` (K), ``R`` (m) and ``u``
    (m, displacement X_m - x_m), per contact ``overlap`` (m); ``closure``: the
    scaled end-condition residuals left (about 10^-dps); ``dps``: digits.
    """

    force: mpmath.mpf
    heat: mpmath.mpf
    T: list
    R: list
    u: list
    overlap: list
    closure: float
    dps: int
    iterations: int

    @property
    def F(self) -> float:
        return float(self.force)

    @property
    def Q(self) -> float:
        return float(self.heat)

    def error(self, force: float, heat: float) -> float:
        """max relative error of (force, heat) against this reference (heat absolute when it is 0)."""
        eF = abs(mpmath.mpf(force) - self.force) / abs(self.force)
        eQ = abs(mpmath.mpf(heat) - self.heat) / (abs(self.heat) if self.heat != 0 else 1)
        return float(max(eF, eQ))


class _MpChain:
    """The chain's constants as mpf, and the march at fixed (F, Q)."""

    def __init__(self, d: ChainData):
        mpf = mpmath.mpf
        self.d = d
        self.n = d.n
        self.Rref = [mpf(x) for x in d.radius]
        self.alpha = [mpf(x) for x in d.alpha]
        E, nu, k = [mpf(x) for x in d.E], [mpf(x) for x in d.nu], [mpf(x) for x in d.k]
        ghost = lambda i: E[i] / (2 * (1 - nu[i] ** 2))
        c = [(1 - nu[i] ** 2) / E[i] for i in range(self.n)]
        self.Es = [ghost(0)] + [1 / (c[i] + c[i + 1]) for i in range(self.n - 1)] + [ghost(self.n - 1)]
        self.kpair = [2 * k[i] * k[i + 1] / (k[i] + k[i + 1]) for i in range(self.n - 1)]
        self.kwall = (k[0], k[-1])
        self.h = (d.h_cold, d.h_hot)
        self.t_cold, self.t_hot, self.t_ref = mpf(d.t_cold), mpf(d.t_hot), mpf(d.t_ref)
        self.strain = mpf(d.strain)
        self.L0 = 2 * mpmath.fsum(self.Rref)
        self.pi = mpmath.pi

    def radius(self, m, T):
        return self.Rref[m] * (1 + self.alpha[m] * (T - self.t_ref))

    def contact_radius(self, F, Es, Rs):
        return mpmath.cbrt(3 * F * Rs / (4 * Es))

    def wall_conductance(self, a, side):
        k, h = self.kwall[side], self.h[side]
        if math.isinf(h):
            return 4 * k * a
        if h == 0:
            return mpmath.mpf(0)
        h = mpmath.mpf(h)
        return 1 / (1 / (4 * k * a) + 1 / (h * self.pi * a**2))

    def march(self, F, Q, T_guess, thr):
        """Temperatures and radii when every contact carries (F, Q); each step solved by fixed point."""
        T_prev, R_prev = self.t_cold, None
        T_out, R_out = [], []
        for j in range(self.n):
            T = T_guess[j]
            for _ in range(200):
                R = self.radius(j, T)
                if j == 0:
                    G = self.wall_conductance(self.contact_radius(F, self.Es[0], R / 2), 0)
                else:
                    Rs = R_prev * R / (R_prev + R)
                    G = 2 * self.kpair[j - 1] * self.contact_radius(F, self.Es[j], Rs)
                T_new = T_prev + Q / G
                if abs(T_new - T) <= thr:
                    T = T_new
                    break
                T = T_new
            else:
                raise ReferenceError(f"the extended-precision march did not settle at particle {j + 1}")
            R = self.radius(j, T)
            T_out.append(T)
            R_out.append(R)
            T_prev, R_prev = T, R
        return T_out, R_out

    def overlaps(self, F, R):
        Rs = [R[0] / 2] + [R[i] * R[i + 1] / (R[i] + R[i + 1]) for i in range(self.n - 1)] + [R[-1] / 2]
        return [self.contact_radius(F, self.Es[j], Rs[j]) ** 2 / Rs[j] for j in range(self.n + 1)], Rs

    def closure(self, F, Q, T_guess, thr):
        """Scaled (gap, heat) end conditions at (F, Q), and the temperatures and radii."""
        if self.d.insulated:
            T_still = self.t_hot if self.d.h_cold == 0 else self.t_cold
            T = [T_still] * self.n
            R = [self.radius(m, T_still) for m in range(self.n)]
            e_heat = mpmath.mpf(0)
        else:
            T, R = self.march(F, Q, T_guess, thr)
            Rs = R[-1] / 2
            G = self.wall_conductance(self.contact_radius(F, self.Es[-1], Rs), 1)
            e_heat = (G * (self.t_hot - T[-1]) - Q)
        gam, _ = self.overlaps(F, R)
        total = gam[0] / 2 + mpmath.fsum(gam[1:-1]) + gam[-1] / 2
        need = 2 * mpmath.fsum(R) - (1 - self.strain) * self.L0
        return total - need, e_heat, T, R, gam


def reference(source, dps: int = 40, start: BatchEquilibria | None = None) -> Reference:
    """The equilibrium of a scene (``thermoopt.Scene`` or ``ChainData``) to about ``dps`` digits.

    Raises ReferenceError where no closed-chain equilibrium exists or the
    polish does not converge (the reference never returns an unverified state).
    """
    d = source if isinstance(source, ChainData) else ChainData.from_scene(source)
    guess = start if start is not None else equilibria([d])
    if not bool(guess.exists[0]):
        raise ReferenceError("no closed-chain equilibrium exists for this scene")
    with mpmath.workdps(dps + 10):
        ch = _MpChain(d)
        thr = mpmath.mpf(10) ** (-(dps + 6)) * max(abs(ch.t_hot), abs(ch.t_cold))
        F = mpmath.mpf(float(guess.force[0]))
        Q = mpmath.mpf(float(guess.heat[0]))
        T = [mpmath.mpf(float(t)) for t in guess.T[:, 0]]
        L_s = ch.L0 * max(ch.strain, mpmath.mpf(1e-12))
        Q_s = abs(Q) if Q != 0 else mpmath.mpf(1)
        target = mpmath.mpf(10) ** (-dps)
        heat_free = d.insulated
        it, J, last = 0, None, None
        for it in range(1, 16):
            eg, eh, T, R, _ = ch.closure(F, Q, T, thr)
            r0 = (eg / L_s, eh / Q_s)
            if J is None:
                # chord Newton: the Jacobian (forward differences at half the digits) is
                # formed once and kept while the steps shrink fast
                hF = F * mpmath.mpf(10) ** (-(dps // 2))
                hQ = Q_s * mpmath.mpf(10) ** (-(dps // 2))
                egF, ehF, _, _, _ = ch.closure(F + hF, Q, T, thr)
                a11, a21 = (egF - eg) / hF / L_s, (ehF - eh) / hF / Q_s
                if heat_free:  # one unknown: Q = 0 exactly
                    a12, a21, a22 = mpmath.mpf(0), mpmath.mpf(0), mpmath.mpf(1)
                else:
                    egQ, ehQ, _, _, _ = ch.closure(F, Q + hQ, T, thr)
                    a12, a22 = (egQ - eg) / hQ / L_s, (ehQ - eh) / hQ / Q_s
                J = (a11, a12, a21, a22)
            a11, a12, a21, a22 = J
            det = a11 * a22 - a12 * a21
            dF = -(r0[0] * a22 - a12 * r0[1]) / det
            dQ = mpmath.mpf(0) if heat_free else -(a11 * r0[1] - a21 * r0[0]) / det
            F, Q = F + dF, Q + dQ
            size = max(abs(dF) / abs(F), abs(dQ) / Q_s)
            if size <= target:
                break
            if last is not None and size > 1e-3 * last:
                J = None  # slow contraction: refresh the Jacobian
            last = size
        else:
            raise ReferenceError("the extended-precision Newton polish did not converge")
        eg, eh, T, R, gam = ch.closure(F, Q, T, thr)
        closure = float(max(abs(eg / L_s), abs(eh / Q_s)))
        if not closure <= 10.0 ** (-(dps - 8)) or min(gam) <= 0:
            raise ReferenceError(f"the reference does not close (end conditions {closure:.3g})")
        # displacement u_m = X_m - x_m, with x_1 = R_1 - gamma_0/2, x_{m+1} = x_m + R_m + R_{m+1} - gamma_m
        X, x, u = [], [], []
        for m in range(d.n):
            X.append(ch.Rref[m] + 2 * mpmath.fsum(ch.Rref[:m]))
            x.append(R[0] - gam[0] / 2 if m == 0 else x[-1] + R[m - 1] + R[m] - gam[m])
            u.append(X[-1] - x[-1])
        return Reference(force=+F, heat=+Q, T=[+t for t in T], R=[+r for r in R], u=[+v for v in u],
                         overlap=[+g for g in gam], closure=closure, dps=dps, iterations=it)
