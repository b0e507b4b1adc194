"""The verification every packing answer passes, as one function returning a verdict.

``verify_packing(model, x, T, active, tol)`` re-runs the KD-tree contact
search at the answer (so the contact set checked is the one the state
implies, not the one the solver used) and checks, with numpy and the same
contact laws:

- every value is finite and some sphere is joined to the walls (else the
  all-open false root: residual zero, no load path);
- completeness: every overlapping pair among the solved spheres was solved
  (a contact with a rattler must be grazing: force below the resolution);
- per-sphere force balance, relative to the mean contact force of the state,
  and heat balance, relative to the mean contact heat flow (or the scale
  Q_s when dT = 0), both within ``tol`` or the double-precision floor of
  the state (then with a note);
- every listed contact has overlap > 0.

The verdict mirrors the core's (``Status`` and ``Verdict``) so that the
lead can fold the two together.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from . import network as nw


class Status(enum.Enum):
    """What a verification found."""

    OK = "ok"
    CONTACT_LOST = "contact_lost"
    NOT_CONVERGED = "not_converged"
    INCOMPLETE = "incomplete_contact_set"
    NON_FINITE = "non_finite"


@dataclass(frozen=True)
class Verdict:
    """``status``; ``residual``: the larger relative force or heat residual; ``reason``: one line
    (empty for a plain pass; a note for a pass at the rounding floor); ``evaluation``: the contact
    state at the answer from a fresh search (None if not finite)."""

    status: Status
    residual: float
    reason: str = ""
    force_residual: float = math.nan
    heat_residual: float = math.nan
    evaluation: object = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status is Status.OK


def rounding_floor(model: nw.Model, ev: nw.Evaluation, F_ref: float, Q_ref: float) -> tuple[float, float]:
    """Relative force and heat residuals that rounding alone can leave at this state.

    A centre is known to eps |x|, so an overlap to a few eps |x|; through
    the stiffness that is k_n * 4 eps |x| of force. A heat flow is a
    difference of temperatures near T, known to G * 4 eps T.
    """
    eps = np.finfo(float).eps
    size = float(np.abs(ev.x).max()) + float(ev.R.max())
    kn = model.law.stiffness(ev.gamma, {"E_star": nw._pair_modulus(model, ev.cs.i, ev.cs.j)[0],
                                        "R_star": ev.R_star}) if len(ev.gamma) else np.zeros(0)
    fF = float(kn.max()) * 8 * eps * size if len(kn) else 0.0
    Tmax = max(model.t_cold, model.t_hot)
    gmax = max(float(ev.G.max()) if len(ev.G) else 0.0, float(ev.w_G.max()) if len(ev.w_G) else 0.0)
    fQ = gmax * 8 * eps * Tmax
    return 16 * fF / F_ref, 16 * fQ / Q_ref


def verify_packing(model: nw.Model, x: np.ndarray, T: np.ndarray, active: np.ndarray, tol: float,
                   gamma_min: float = 0.0) -> Verdict:
    """The verdict on the state (x, T) with the spheres ``active`` solved (module docstring)."""
    x = np.asarray(x, dtype=float)
    Tn = np.where(active, T, model.t_cold)
    if not (np.isfinite(x).all() and np.isfinite(Tn).all()):
        return Verdict(Status.NON_FINITE, math.inf, "the solver returned NaN or inf")
    if not active.any():
        return Verdict(Status.CONTACT_LOST, math.inf, "no sphere is joined to the walls: no load path")
    ev = nw.evaluate(model, nw.search(model, x, Tn, 0.0), x, Tn)
    cs = ev.cs
    pair_closed = ev.gamma > 0
    wall_closed = ev.w_gamma > 0
    # completeness: a closed contact touching an unsolved sphere must carry no resolvable force
    loose = pair_closed & ~(active[cs.i] & active[cs.j]) & (ev.gamma > gamma_min)
    wloose = wall_closed & ~active[cs.wall_i] & (ev.w_gamma > gamma_min)
    if loose.any() or wloose.any():
        if loose.any():
            k = int(np.flatnonzero(loose)[0])
            what = f"pair {cs.i[k]}-{cs.j[k]} (overlap {ev.gamma[k]:.3g} m)"
        else:
            k = int(np.flatnonzero(wloose)[0])
            what = f"sphere {cs.wall_i[k]} - {model.walls[cs.wall_kind[k]]} wall (overlap {ev.w_gamma[k]:.3g} m)"
        return Verdict(Status.INCOMPLETE, math.inf, f"contact {what} overlaps but one of its spheres was not solved",
                       evaluation=ev)
    hot = np.asarray(model.walls, dtype=object)[cs.wall_kind] == "hot" if len(cs.wall_i) else np.zeros(0, bool)
    if not (wall_closed & hot).any():
        return Verdict(Status.CONTACT_LOST, math.inf, "no sphere touches the hot wall: the load path is broken",
                       evaluation=ev)
    forces = np.concatenate([ev.F[pair_closed], ev.w_F[wall_closed]])
    F_ref = float(forces.mean()) if len(forces) else 0.0
    if not F_ref > 0:
        return Verdict(Status.CONTACT_LOST, math.inf, "every contact is open: the false root, not an equilibrium",
                       evaluation=ev)
    flows = np.abs(np.concatenate([ev.Q[pair_closed], ev.w_Q[wall_closed & ev.w_conducting]]))
    Q_ref = float(flows.mean()) if len(flows) and flows.mean() > 0 else model.Q_s
    f_res = np.where(active, np.linalg.norm(ev.force[:, list(model.axes)], axis=1), 0.0)
    q_res = np.where(active, np.abs(ev.heat), 0.0)
    rF = float(f_res.max()) / F_ref
    rQ = float(q_res.max()) / Q_ref
    res = max(rF, rQ)
    if not math.isfinite(res):
        return Verdict(Status.NON_FINITE, math.inf, "the residual is not finite", rF, rQ, ev)
    if res <= tol:
        return Verdict(Status.OK, res, "", rF, rQ, ev)
    fF, fQ = rounding_floor(model, ev, F_ref, Q_ref)
    if rF <= max(tol, fF) and rQ <= max(tol, fQ):
        return Verdict(Status.OK, res, f"residual {res:.3g} is at the double-precision floor of this packing "
                                       f"({max(fF, fQ):.3g}), above tol {tol:.3g}", rF, rQ, ev)
    what = "force" if rF >= rQ else "heat"
    worst = int(np.argmax(f_res if what == "force" else q_res))
    return Verdict(Status.NOT_CONVERGED, res, f"{what} residual {res:.3g} (sphere {worst}, relative to the mean "
                                              f"contact {what}) above tolerance {tol:.3g}", rF, rQ, ev)
