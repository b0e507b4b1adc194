"""The result of a packing solve: the verified state, network quantities and diagnostics (INTERFACE.md)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..result import ResultBase
from . import network as nw


@dataclass
class PackingResult(ResultBase):
    """An equilibrium of a packing scene (or, with ``on_failure="return"``, the record of a failure).

    Totals: ``force`` (N, on the hot wall), ``heat`` (W, hot to cold),
    ``stress`` (Pa, F / (Lx Ly)), ``stress_tensor`` (3x3, Pa, Love-Weber,
    compression positive), ``k_eff`` (W/(m K)), ``coordination`` (mean
    closed contacts, walls included, of the solved spheres), ``rattlers``
    (indices of unsolved spheres). Per sphere: ``x`` (N, 3) m, ``T`` (K,
    NaN for rattlers), ``R`` (m), ``u`` (N, 3) m (reference centre minus
    centre). Per contact: ``contact_i``, ``contact_j`` (-1 cold wall, -2
    hot wall, -3 side wall), ``overlap`` (m; ghost overlap 2 (R - d) at
    walls), ``contact_radius`` (m), ``contact_force`` (N), ``contact_heat``
    (W, from i to j). ``stats``: network statistics. Diagnostics as
    ``thermoopt.result.ResultBase`` (the ``status`` a name of the same
    ``verify.Status`` as a chain's), ``model`` 'network' or 'chains', ``state``
    (x, T); ``min_eigenvalue``: lowest relative stiffness eigenvalue at
    frozen T, None if not checked.
    """

    failed_model = "network"

    min_eigenvalue: float | None = None
    path: Any = field(default=None, repr=False)

    # ------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The JSON object of INTERFACE.md ("Packings")."""
        q = self.quantities
        fl = lambda v: None if v is None or not math.isfinite(v) else float(v)
        out = {
            **self.diagnostics(),
            "force": q.get("force"), "heat": q.get("heat"), "stress": q.get("stress"), "k_eff": q.get("k_eff"),
            "stress_tensor": np.asarray(q["stress_tensor"]).tolist() if "stress_tensor" in q else None,
            "coordination": q.get("coordination"),
            "rattlers": [int(i) for i in q.get("rattlers", [])],
            "box": q.get("box"),
            "particles": {
                "x": np.asarray(q["x"]).tolist() if "x" in q else [],
                "T": [fl(t) for t in q["T"]] if "T" in q else [],
                "radius": [float(r) for r in q["R"]] if "R" in q else [],
                "u": np.asarray(q["u"]).tolist() if "u" in q else [],
            },
            "contacts": {
                "i": [int(v) for v in q.get("contact_i", [])], "j": [int(v) for v in q.get("contact_j", [])],
                "overlap": [float(v) for v in q.get("overlap", [])],
                "contact_radius": [float(v) for v in q.get("contact_radius", [])],
                "force": [float(v) for v in q.get("contact_force", [])],
                "heat": [float(v) for v in q.get("contact_heat", [])],
            },
            "network": q.get("stats"),
            "warnings": list(self.warnings),
        }
        if self.path is not None:
            out["path"] = [dict(e) for e in self.path]
        if not self.converged:
            out["message"] = self.message
        return out

    def summary(self) -> str:
        """A short human-readable summary with the network statistics."""
        s = self.scene
        if not self.converged:
            return f"no equilibrium ({self.method}): {self.message}"
        q, st = self.quantities, self.quantities["stats"]
        lines = [
            f"{s.title or 'scene'}: {s.describe()}",
            self.solved_by(),
            f"  force  F        = {q['force']:.6g} N (hot wall)",
            f"  heat   Q        = {q['heat']:.6g} W (hot to cold)",
            f"  stress sigma_zz = {q['stress']:.6g} Pa",
            f"  k_eff           = {q['k_eff']:.6g} W/(m K)",
            f"  network: {st['pair_contacts']} pair + {st['wall_contacts']} wall contacts, coordination "
            f"Z = {q['coordination']:.4g}, {len(q['rattlers'])} rattlers of {len(q['R'])} spheres",
            f"  contact force / mean: std {st['force_cv']:.3g}, max {st['force_max_over_mean']:.3g}; "
            f"heat flow / mean: std {st['heat_cv']:.3g}, max {st['heat_max_over_mean']:.3g}",
        ]
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def to_vtu(self, path) -> None:
        """Write the solved packing for ParaView (``thermoopt.packing.vtk``): spheres with radius, T and
        displacement, contacts as lines with force and heat."""
        from .vtk import write_vtu

        q = self.quantities
        box = q["box"]
        write_vtu(path, q["x"], q["R"], {"T": q["T"], "displacement": q["u"]}, q["contact_i"], q["contact_j"],
                  {"force": q["contact_force"], "heat": q["contact_heat"], "overlap": q["overlap"]},
                  box=(box["Lx"], box["Ly"], box["H"]), sides=box["sides"])

    def plot(self, path=None):
        """Force and heat networks over the spheres coloured by T (a slice of a 3-D packing)."""
        from .plots import plot_network

        q = self.quantities
        box = q["box"]
        return plot_network(q["x"], q["R"], q["T"], q["contact_i"], q["contact_j"], q["contact_force"],
                            q["contact_heat"], (box["Lx"], box["Ly"], box["H"]), self.scene.packing.dim, path=path,
                            title=self.scene.title or None)


def _spread(v: np.ndarray) -> tuple[float, float]:
    """(std / mean, max / mean) of positive values v (0, 0 when empty or zero)."""
    v = np.abs(np.asarray(v, dtype=float))
    m = float(v.mean()) if len(v) else 0.0
    if not m > 0:
        return 0.0, 0.0
    return float(v.std() / m), float(v.max() / m)


def quantities(model: nw.Model, ev: nw.Evaluation, active: np.ndarray) -> dict:
    """The reported quantities (INTERFACE.md) from a verified state's evaluation ``ev`` (fresh search)."""
    p = model.packing
    cs = ev.cs
    kinds = np.asarray(model.walls, dtype=object)[cs.wall_kind] if len(cs.wall_i) else np.zeros(0, dtype=object)
    pc = ev.gamma > 0
    wc = ev.w_gamma > 0
    solved_pair = active[cs.i] & active[cs.j]
    hot, cold = (kinds == "hot") & wc, (kinds == "cold") & wc
    F = float(ev.w_F[hot].sum())
    Q_cold, Q_hot = float(ev.w_Q[cold & active[cs.wall_i]].sum()), float(-ev.w_Q[hot & active[cs.wall_i]].sum())
    Q = 0.5 * (Q_cold + Q_hot)
    V = p.Lx * p.Ly * model.H
    # Love-Weber: (1/V) sum f (x) l, pairs: F n (x) d n; walls: F e (x) d e (compression positive)
    fn = (ev.F * ev.dist)[pc]
    nP = ev.n[pc]
    sigma = np.einsum("c,ci,cj->ij", fn, nP, nP)
    d_w = ev.R[cs.wall_i] - ev.w_gamma / 2
    fw = (ev.w_F * d_w)[wc]
    nW = ev.w_normal[wc]
    sigma = (sigma + np.einsum("c,ci,cj->ij", fw, nW, nW)) / V
    if model.dT != 0:
        k_eff = Q * model.H / (p.area * model.dT)
    else:
        k_eff = network_conductance(model, ev, active) * model.H / p.area
    n_contacts = (np.bincount(cs.i[pc], minlength=p.n) + np.bincount(cs.j[pc], minlength=p.n)
                  + np.bincount(cs.wall_i[wc], minlength=p.n))
    Z = float(n_contacts[active].mean()) if active.any() else 0.0
    heat_pairs = np.where(solved_pair, ev.Q, 0.0)[pc]  # a rattler's grazing contact: no determined heat
    heat_walls = np.where(active[cs.wall_i], ev.w_Q, 0.0)[wc]
    X = p.centres
    contact_i, contact_j = cs.edges(model, pc, wc)
    fcv, fmax = _spread(ev.F[pc & solved_pair])
    qcv, qmax = _spread(ev.Q[pc & solved_pair])
    return {
        "force": F, "heat": Q, "heat_cold": Q_cold, "heat_hot": Q_hot, "stress": F / p.area,
        "stress_tensor": sigma, "k_eff": float(k_eff), "coordination": Z,
        "rattlers": np.flatnonzero(~active),
        "box": {"Lx": p.Lx, "Ly": p.Ly, "H": model.H, "sides": p.sides},
        "x": ev.x, "T": np.where(active, ev.T, np.nan), "R": ev.R, "u": X - ev.x,
        "contact_i": contact_i, "contact_j": contact_j,
        "overlap": np.concatenate([ev.gamma[pc], ev.w_gamma[wc]]),
        "contact_radius": np.concatenate([ev.a[pc], ev.w_a[wc]]),
        "contact_force": np.concatenate([ev.F[pc], ev.w_F[wc]]),
        "contact_heat": np.concatenate([heat_pairs, heat_walls]),
        "stats": {"pair_contacts": int(pc.sum()), "wall_contacts": int(wc.sum()),
                  "force_cv": fcv, "force_max_over_mean": fmax, "heat_cv": qcv, "heat_max_over_mean": qmax},
    }


def network_conductance(model: nw.Model, ev: nw.Evaluation, active: np.ndarray) -> float:
    """Conductance (W/K) between the hot and cold walls of the frozen contact network (one sparse solve)."""
    import scipy.sparse as sp

    from . import linalg

    cs = ev.cs
    idx = -np.ones(model.n, int)
    act = np.flatnonzero(active)
    idx[act] = np.arange(len(act))
    m = (ev.gamma > 0) & active[cs.i] & active[cs.j] & (cs.i != cs.j)
    i, j, g = idx[cs.i[m]], idx[cs.j[m]], ev.G[m]
    kinds = np.asarray(model.walls, dtype=object)[cs.wall_kind] if len(cs.wall_i) else np.zeros(0, dtype=object)
    wm = (ev.w_gamma > 0) & active[cs.wall_i] & ev.w_conducting
    wi, wg, hot = idx[cs.wall_i[wm]], ev.w_G[wm], kinds[wm] == "hot"
    n = len(act)
    diag = np.bincount(i, g, n) + np.bincount(j, g, n) + np.bincount(wi, wg, n)
    L = sp.coo_matrix((np.concatenate([-g, -g, diag]), (np.concatenate([i, j, np.arange(n)]),
                                                          np.concatenate([j, i, np.arange(n)]))), shape=(n, n))
    b = np.bincount(wi[hot], wg[hot], n)  # hot wall at 1 K, cold at 0
    theta = linalg.factorize(L.tocsc()).solve(b)
    return float(np.sum(wg[~hot] * theta[wi[~hot]]))
