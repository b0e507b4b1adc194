"""The packing's side of the one verifier (``thermoopt.verify``): what its network computes at a state.

``verify_packing(model, x, T, active, tol)`` re-runs the KD-tree contact
search at the answer (so the contact set checked is the one the state
implies, not the one the solver used), computes with numpy and the same
contact laws what the core's ``verify.judge`` needs, and returns the core's
``Verdict`` with the core's ``Status``: a packing and a chain are judged by
one rule. The packing supplies

- the load path: some sphere solved, some touching the hot wall, some
  contact closed (else ``CONTACT_OPEN``: the all-open false root has
  residual zero and carries nothing);
- completeness: every overlapping pair among the solved spheres was solved
  (a contact with a rattler must be grazing: force below the resolution;
  else ``INCOMPLETE``);
- the per-sphere force and heat residuals, relative to the state's own mean
  contact force and mean contact heat flow (or the scale Q_s where no heat
  flows), and their rounding floor. There is no spread test: the contact
  forces of a network differ at equilibrium.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..verify import Verdict, judge, not_finite
from . import network as nw


def rounding_floor(model: nw.Model, ev: nw.Evaluation, F_ref: float, Q_ref: float) -> tuple[float, float]:
    """Relative force and heat residuals that rounding alone can leave at this state.

    A centre is known to eps |x|, so an overlap to a few eps |x|; through
    the stiffness that is k_n * 4 eps |x| of force. A heat flow is a
    difference of temperatures near T, known to G * 4 eps T.
    """
    eps = np.finfo(float).eps
    size = float(np.abs(ev.x).max()) + float(ev.R.max())
    kn = model.law.stiffness(ev.gamma, {"E_star": nw.pair_modulus(model, ev.cs.i, ev.cs.j)[0], "R_star": ev.R_star,
                                        **nw.contact_constants(model, ev.cs)[0]}) if len(ev.gamma) else np.zeros(0)
    fF = float(kn.max()) * 8 * eps * size if len(kn) else 0.0
    Tmax = max(model.t_cold, model.t_hot)
    gmax = max(float(ev.G.max()) if len(ev.G) else 0.0, float(ev.w_G.max()) if len(ev.w_G) else 0.0)
    fQ = gmax * 8 * eps * Tmax
    return 16 * fF / F_ref, 16 * fQ / Q_ref


@np.errstate(over="ignore", invalid="ignore", divide="ignore")  # a bad state is judged, not warned about
def verify_packing(model: nw.Model, x: np.ndarray, T: np.ndarray, active: np.ndarray, tol: float,
                   gamma_min: float = 0.0) -> Verdict:
    """The core's verdict on the state (x (m), T (K)) with the spheres ``active`` solved (module docstring).

    ``gamma_min`` (m): the overlap below which a contact with an unsolved sphere is grazing. The
    verdict's ``contacts`` is the network's ``Evaluation`` at the state.
    """
    x = np.asarray(x, dtype=float)
    Tn = model.judged_temperatures(T, active)  # a rattler at its smallest radius
    if not (np.isfinite(x).all() and np.isfinite(Tn).all()):
        return not_finite(tol)
    ev = nw.evaluate(model, nw.search(model, x, Tn, 0.0), x, Tn)
    cs = ev.cs
    pair_closed = ev.gamma > 0
    wall_closed = ev.w_gamma > 0
    # completeness: a closed contact touching an unsolved sphere must carry no resolvable force
    loose = pair_closed & ~(active[cs.i] & active[cs.j]) & (ev.gamma > gamma_min)
    wloose = wall_closed & ~active[cs.wall_i] & (ev.w_gamma > gamma_min)
    complete = not active.any() or not (loose.any() or wloose.any())  # no sphere solved: a broken load path
    hot = np.asarray(model.walls, dtype=object)[cs.wall_kind] == "hot" if len(cs.wall_i) else np.zeros(0, bool)
    forces = np.concatenate([ev.F[pair_closed], ev.w_F[wall_closed]])
    F_ref = float(forces.mean()) if len(forces) else 0.0
    flows = np.abs(np.concatenate([ev.Q[pair_closed], ev.w_Q[wall_closed & ev.w_conducting]]))
    Q_ref = float(flows.mean()) if len(flows) and flows.mean() > 0 else model.Q_s
    if not complete:
        if loose.any():
            k = int(np.flatnonzero(loose)[0])
            what = f"pair {cs.i[k]}-{cs.j[k]} (overlap {ev.gamma[k]:.3g} m)"
        else:
            k = int(np.flatnonzero(wloose)[0])
            what = f"sphere {cs.wall_i[k]} - {model.walls[cs.wall_kind[k]]} wall (overlap {ev.w_gamma[k]:.3g} m)"
        detail = f"contact {what} overlaps but one of its spheres was not solved"
    elif not active.any():
        detail = "no sphere is joined to the walls: no load path"
    elif not (wall_closed & hot).any():
        detail = "no sphere touches the hot wall: the load path is broken"
    elif not F_ref > 0:
        detail = "every contact is open: the false root, not an equilibrium"
    else:
        detail = ""
    # the load path as the core's open contact: one entry, open where any of the tests above fails
    broken = np.array([bool(detail) and complete])
    f_res = np.where(active, np.linalg.norm(ev.force[:, list(model.axes)], axis=1), 0.0)
    q_res = np.where(active, np.abs(ev.heat), 0.0)
    # a broken load path carries no force: judge its residual on the pre-solve scale, so it stays finite
    per = np.maximum(f_res / (F_ref if F_ref > 0 else model.F_s), q_res / Q_ref)
    overlaps = np.concatenate([ev.gamma[pair_closed], ev.w_gamma[wall_closed]])
    v = judge(per, 0.0, broken, True, tol, lambda: max(rounding_floor(model, ev, F_ref, Q_ref)), F_ref, Q_ref,
              ev, overlaps.min() if len(overlaps) else math.nan, complete=complete, detail=detail)
    if not v.ok and not detail:  # a residual failure: name the sphere by its 0-based index, as the JSON does
        return dataclasses.replace(v, detail=f"sphere {v.worst}")
    return v
