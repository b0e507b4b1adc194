"""The chain model (PMA): overlaps, contact quantities and per-particle residuals.

State: ``w`` (m), the displacement of each centre beyond the affine
compression (``u = strain * X + w``), and ``T`` (K). Writing overlaps as
thermal growth + affine strain + jumps of ``w`` keeps full precision in long
chains, where absolute coordinates are large and overlaps small.

Contacts are indexed 0..N: 0 is wall 1 (cold) with particle 1, j is particle
j with particle j+1, N is particle N with wall 2 (hot). Functions take
numpy arrays or CasADi column vectors; ``P`` maps parameter names to values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import contacts, laws, properties, registry

#: The layout of the parameter vector: the registry's scalar slots and the solver's scales, then per-particle arrays.
SCALARS = registry.SCALAR_SLOTS + ("F_s", "Q_s", "ell", "T_s")
ARRAYS = registry.ARRAY_SLOTS


def law_arrays(law) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """What a law adds to the parameters after ``ARRAYS``: its per-particle material fields
    (e.g. ``p_y``, N values each) and its per-contact history (e.g. ``gamma_max``, N+1 values each).

    Appended at the end, so the layout of every elastic law (and the offsets of
    ``SCALARS`` and ``ARRAYS``) is the same as without them.
    """
    law = contacts.get(law) if isinstance(law, str) else law
    return tuple(law.material_fields), tuple(law.history)


def _cat(*parts):
    """Stack per-contact pieces along axis 0 (CasADi vertcat, or numpy).

    numpy arrays may carry trailing batch axes (shape (N, B) for B scenes);
    single-contact pieces then have the batch shape and get axis 0 added.
    """
    if laws.is_symbolic(*parts):
        # CasADi slices a 1-vector to an empty 1x0, which vertcat counts as a row (N = 1): drop empties
        return ca.vertcat(*[p for p in parts if not (hasattr(p, "numel") and p.numel() == 0)])
    flat = []  # the common case, one scene: scalars and 1-D arrays (kept cheap: it is on the hot path)
    for p in parts:
        nd = getattr(p, "ndim", 0)
        if nd > 1:
            break
        flat.append(p if nd == 1 else (p,))
    else:
        return np.concatenate(flat).astype(float, copy=False)
    arrs = [np.asarray(p, dtype=float) for p in parts]
    nd = max(a.ndim for a in arrs)
    if nd <= 1:
        return np.concatenate([a if a.ndim else a.reshape(1) for a in arrs])
    trail = np.broadcast_shapes(*[a.shape[1:] if a.ndim == nd else a.shape for a in arrs])
    return np.concatenate([np.broadcast_to(a, (a.shape[0],) + trail) if a.ndim == nd
                           else np.broadcast_to(a, (1,) + trail) for a in arrs], axis=0)


def _lr(x):
    """(x[:-1], x[1:]): the left and right neighbours of each particle-particle contact.

    CasADi slices a 1x1 column into a 1x0 row, so single-particle chains get
    explicit 0x1 empties.
    """
    if laws.is_symbolic(x) and x.shape[0] == 1:
        empty = type(x)(0, 1)
        return empty, empty
    return x[:-1], x[1:]


def law_of(P):
    """The contact law of a parameter mapping (Hertz unless the scene named another)."""
    return P.get("law") or contacts.LAWS[contacts.DEFAULT]


def thermal_growth(P, T):
    """R_m - R_ref_m (m) at temperatures T: R_ref alpha (T - t_ref), or R_ref times the integral of a
    tabulated alpha from t_ref to T."""
    tabs = P.get("tables")
    if tabs and "alpha" in tabs:
        return P["radius"] * properties.per_particle_growth(tabs["alpha"], P["alpha"], T, P["t_ref"],
                                                            knot_corrections(P, "alpha"))
    return P["radius"] * P["alpha"] * (T - P["t_ref"])


def at_temperature(P, T):
    """``P`` with every tabulated material property (``P["tables"]``) taken at each particle's own
    temperature T; ``P`` itself where all properties are constant (the usual case, untouched)."""
    tabs = P.get("tables")
    if not tabs:
        return P
    Pt = {key: v for key, v in P.items() if key != "_materials"}
    for f, per in tabs.items():
        if f != "alpha":  # alpha enters through its integral (thermal_growth)
            Pt[f] = properties.per_particle(per, P[f], T, knot_corrections(P, f))
    return Pt


#: The parameter key of the per-knot corrections of a structure's tables (0: each table as the scene gives it).
KNOTS = "knots"


def table_knots(tables) -> tuple:
    """((field, Table), ...): the distinct tables of a structure (``tables`` as in ``P["tables"]`` or
    ``used_tables``), in order. Their knots follow the constant layout at the end of the parameter
    vector, one correction per knot, so one entry of a table is a parameter (a fit or a sensitivity
    moves it) while the tables stay structure."""
    items = tables.items() if isinstance(tables, dict) else tables
    out = []
    for f, per in items:
        for e in per:
            if e is not None and (f, e[0]) not in out:
                out.append((f, e[0]))
    return tuple(out)


def knot_slices(tables) -> dict:
    """{(field, Table): slice of ``P[KNOTS]``} for the distinct tables of a structure."""
    out, off = {}, 0
    for key in table_knots(tables):
        out[key] = slice(off, off + len(key[1].t))
        off += len(key[1].t)
    return out


def knot_count(tables) -> int:
    """Number of knot corrections (parameter entries) of a structure's tables."""
    return sum(len(t.t) for _, t in table_knots(tables))


def knot_corrections(P, field: str) -> dict | None:
    """{Table: its per-knot corrections} for the tables of ``field`` (None where P carries none)."""
    d = P.get(KNOTS)
    if d is None:
        return None
    return {t: d[sl] for (f, t), sl in knot_slices(P["tables"]).items() if f == field}


def material_constants(P) -> dict:
    """Per-contact constants that depend on the materials only: E* (Pa), pair k* (W/(m K)),
    and the energy weights (a wall contact stores half the energy of the sphere-ghost
    pair: the wall moves by d while the pair's overlap changes by 2d).

    For numpy parameters the result is kept in ``P`` and reused while the
    material arrays are the same objects (scene arrays are read-only).
    """
    law = law_of(P)
    fields = law.material_fields
    arrays = (P["radius"], P["E"], P["nu"], P["k"]) + tuple(P[f] for f in fields)
    symbolic = laws.is_symbolic(*arrays)
    if not symbolic:
        cached = P.get("_materials")
        if cached is not None and all(x is y for x, y in zip(cached[0], arrays)):
            return cached[1]
    E, nu, k = P["E"], P["nu"], P["k"]
    (E_l, E_r), (nu_l, nu_r), (k_l, k_r) = _lr(E), _lr(nu), _lr(k)
    E_star = _cat(laws.ghost_modulus(E[0], nu[0]), laws.effective_modulus(E_l, nu_l, E_r, nu_r),
                  laws.ghost_modulus(E[-1], nu[-1]))
    ones = 0 * E_star + 1
    half = _cat(0.5 * ones[0], ones[1:-1], 0.5 * ones[-1])
    out = {"E_star": E_star, "k_star": laws.harmonic_conductivity(k_l, k_r), "half": half,
           "X": reference_centres(P["radius"]), "L0": 2 * (ca.sum1(P["radius"]) if symbolic else np.sum(P["radius"], axis=0))}
    out.update(contact_fields(P, law))
    if not symbolic and isinstance(P, dict):
        P["_materials"] = (arrays, out)
    return out


def contact_fields(P, law) -> dict:
    """Per-contact values of the law's material fields (e.g. p_y, Pa): a pair takes ``law.pair_value``
    of its two particles', a wall contact its particle's own (the ghost is the same material)."""
    out = {}
    for f in law.material_fields:
        v = P[f]
        l, r = _lr(v)
        out[f] = _cat(v[0], law.pair_value(f, l, r), v[-1])
    return out


def fields_at(P, T) -> dict:
    """The per-contact values of P's law's material fields (``contact_fields``) at particle temperatures
    ``T`` (K): the cached ``material_constants`` of P where every property is constant (they hold the
    fields, computed once per parameter set), else computed at each particle's temperature."""
    if not P.get("tables"):
        return material_constants(P)
    return contact_fields(at_temperature(P, T), law_of(P))


def half_sum(g):
    """Total overlap (m) with the two wall overlaps counted half: the length the chain gives up
    (a wall moves by d while the sphere-ghost overlap changes by 2 d). Axis 0 is the contacts;
    a trailing scene axis is kept."""
    return g[0] / 2 + np.sum(g[1:-1], axis=0) + g[-1] / 2


def linear_profile(P: dict) -> np.ndarray:
    """Temperatures (K) linear in the reference position between the wall temperatures ((N,) or (N, B))."""
    mc = material_constants(P)
    return P["t_cold"] + (P["t_hot"] - P["t_cold"]) * (mc["X"] / mc["L0"])


def effective_radii(R):
    """R* (m) of every contact from the particle radii R: R/2 at the walls (sphere and ghost), eq. (5) between."""
    R_l, R_r = _lr(R)
    return _cat(R[0] / 2, laws.effective_radius(R_l, R_r), R[-1] / 2)


def conductances(a, P, k_star):
    """Conductance (W/K) of every contact at contact radii ``a``: walls (eq. 18) and pairs (eq. 9)."""
    k = P["k"]
    return _cat(laws.wall_conductance(a[0], k[0], P["h_cold"]),
                laws.pair_conductance(a[1:-1], k_star),
                laws.wall_conductance(a[-1], k[-1], P["h_hot"]))


def law_constants(P, mc: dict, E_star, R_star) -> dict:
    """The per-contact constants ``c`` a law takes: E* (Pa), R* (m), its material fields and its history."""
    law = law_of(P)
    c = {"E_star": E_star, "R_star": R_star}
    for f in law.material_fields:
        c[f] = mc[f]
    for h in law.history:
        c[h] = P[h]
    return c


def contact_state(w, T, P) -> dict:
    """Overlap, radius, force, conductance and heat flow at every contact.

    Heat flow ``Q`` is positive from the hot wall towards the cold wall.
    Returns a dict of (N+1)-vectors (``R`` is the N particle radii).
    """
    Rr = P["radius"]
    eps = P["strain"]
    th = thermal_growth(P, T)
    P = at_temperature(P, T)
    mc = material_constants(P)
    E_star = mc["E_star"]
    R = Rr + th
    (th_l, th_r), (Rr_l, Rr_r), (w_l, w_r) = _lr(th), _lr(Rr), _lr(w)
    gamma = _cat(
        2 * (th[0] + eps * Rr[0] + w[0]),
        th_l + th_r + eps * (Rr_l + Rr_r) + w_r - w_l,
        2 * (th[-1] + eps * Rr[-1] - w[-1]),
    )
    R_star = effective_radii(R)
    law = law_of(P)
    k = law_constants(P, mc, E_star, R_star)
    a = law.radius(gamma, k)
    F = law.force(gamma, k)
    G = conductances(a, P, mc["k_star"])
    Q = G * (_cat(T, P["t_hot"]) - _cat(P["t_cold"], T))
    energy = mc["half"] * law.energy(gamma, k)
    return {"gamma": gamma, "a": a, "F": F, "G": G, "Q": Q, "R": R, "R_star": R_star,
            "E_star": E_star, "energy": energy, "law_constants": k}


def residual(w, T, P, c=None):
    """Net force (N, towards +x) and net heat inflow (W) on each particle (``c``: its contact_state, if known)."""
    c = contact_state(w, T, P) if c is None else c
    F, Q = c["F"], c["Q"]
    return F[:-1] - F[1:], Q[1:] - Q[:-1]


# ---------------------------------------------------------------- scaling
@dataclass(frozen=True)
class Scales:
    """Characteristic force F_s (N), heat flow Q_s (W), length ell (m), temperature T_s (K).

    Estimated from the scene before solving, so one tolerance on the scaled
    residual means the same relative accuracy for any size or material.
    """

    F_s: float
    Q_s: float
    ell: float
    T_s: float


def _strain_scale(scene) -> tuple[float, float]:
    """(mean radius (m), expected effective strain): the affine compression plus the mean thermal growth."""
    Rm = float(np.mean(scene.radius))
    theta = 0.5 * (scene.t_cold + scene.t_hot) - scene.t_ref
    return Rm, max(scene.strain + float(np.mean(scene.alpha)) * theta, scene.strain)


def force_scale(scene, law=None) -> float:
    """F_s (N): the force of ``law`` (default the scene's) at the affine overlap of a wall contact on
    first loading. It only sets units; ``law`` lets a scene be solved with its law's elastic range."""
    Rm, eps_s = _strain_scale(scene)
    Eg = float(np.mean(laws.ghost_modulus(scene.E, scene.nu)))
    law = contacts.get(getattr(scene, "contact", contacts.DEFAULT)) if law is None else law
    c = {"E_star": Eg, "R_star": Rm / 2}
    c.update({f: float(np.min(getattr(scene, f))) for f in law.material_fields})
    c.update({h: 0.0 for h in law.history})
    return float(law.force(2 * Rm * eps_s, c))


def scales_for(scene) -> Scales:
    Rm, eps_s = _strain_scale(scene)
    T_s = max(abs(scene.dT), 1.0)
    gamma_s = 2 * Rm * eps_s
    F_s = force_scale(scene)
    a = np.sqrt(gamma_s * scene.radius / 2)
    k = scene.k
    resist = 1 / float(laws.wall_conductance(a[0], k[0], scene.h_cold)) if scene.h_cold > 0 else math.inf
    resist_hot = 1 / float(laws.wall_conductance(a[-1], k[-1], scene.h_hot)) if scene.h_hot > 0 else math.inf
    pairs = laws.pair_conductance(np.sqrt(gamma_s * Rm / 2), laws.harmonic_conductivity(k[:-1], k[1:]))
    r_chain = float(np.sum(1 / pairs)) if scene.n > 1 else 0.0
    # an insulated wall carries no heat; scale by the conducting path alone
    total = r_chain + min(resist, resist_hot) if math.isinf(max(resist, resist_hot)) else r_chain + resist + resist_hot
    Q_s = T_s / total
    return Scales(F_s=F_s, Q_s=Q_s, ell=Rm * eps_s, T_s=T_s)


def parameters(scene, sc: Scales) -> dict:
    """The numeric parameter mapping ``P`` of a scene (walls with h = inf stay inf)."""
    P = {name: getattr(scene, name) for name in ("strain", "t_cold", "t_hot", "t_ref", "h_cold", "h_hot")}
    P["law"] = contacts.get(scene.contact)
    P.update(F_s=sc.F_s, Q_s=sc.Q_s, ell=sc.ell, T_s=sc.T_s)
    for name in ARRAYS:
        P[name] = np.asarray(getattr(scene, name), dtype=float)
    fields, history = law_arrays(P["law"])
    for name in fields:
        P[name] = np.asarray(getattr(scene, name), dtype=float)
    for name in history:  # the reference state: nothing has been loaded yet
        P[name] = np.zeros(scene.n + 1)
    tables = used_tables(scene)
    if tables:  # temperature-dependent properties: part of the structure; their knot corrections are parameters
        P["tables"] = dict(tables)
        P[KNOTS] = np.zeros(knot_count(tables))
    return P


def for_law(P: dict, law, F_s: float) -> dict:
    """``P`` as the parameters of the same scene under another contact law ``law`` with force scale
    ``F_s`` (N): what ``parameters`` gives for that scene, derived instead of rebuilt. The fields,
    history and field tables of P's law that ``law`` lacks are dropped; the material constants
    (computed once here) are shared, so neither parameter set recomputes them."""
    own = set(law_arrays(law_of(P))[0] + law_arrays(law_of(P))[1]) - set(law_arrays(law)[0] + law_arrays(law)[1])
    mc = material_constants(P)
    out = {k: v for k, v in P.items() if k not in own and k not in ("_materials", "tables")}
    out.update(law=law, F_s=F_s)
    tables = {f: per for f, per in P.get("tables", {}).items() if f not in own}
    out.pop(KNOTS, None)
    if tables:
        out["tables"] = tables
        old = knot_slices(P["tables"])
        d = P.get(KNOTS, np.zeros(knot_count(P["tables"])))
        out[KNOTS] = np.concatenate([np.asarray(d[old[key]], dtype=float) for key in table_knots(tables)])
    arrays = (P["radius"], P["E"], P["nu"], P["k"]) + tuple(P[f] for f in law.material_fields)
    out["_materials"] = (arrays, {k: v for k, v in mc.items() if k not in own})
    return out


def used_tables(scene) -> tuple:
    """The scene's tabulated properties that its model uses: the material arrays and its law's fields
    (a p_y table under the elastic law changes nothing, so it does not change the structure either)."""
    tables = getattr(scene, "tables", ())
    if not tables:  # the usual case, asked on every solve (model_of)
        return ()
    used = set(ARRAYS) | set(law_arrays(scene.contact)[0])
    return tuple((f, per) for f, per in tables if f in used)


def parameter_vector(P: dict) -> np.ndarray:
    """Flatten ``P`` in the layout of the CasADi parameter vector (inf walls as 0: unused)."""
    head = [0.0 if math.isinf(P[s]) else float(P[s]) for s in SCALARS]
    fields, history = law_arrays(law_of(P))
    knots = [np.asarray(P.get(KNOTS, np.zeros(knot_count(P["tables"]))), dtype=float)] if P.get("tables") else []
    return np.concatenate([head] + [np.asarray(P[a], dtype=float) for a in ARRAYS + fields + history] + knots)


def unpack(p, n: int, perfect: tuple[bool, bool], law: str = contacts.DEFAULT, tables: tuple = ()) -> dict:
    """Inverse of ``parameter_vector`` for a symbolic (or numeric) vector ``p``; ``law`` names the contact law,
    ``tables`` the tabulated properties ((field, per-particle Table or None), ...), baked into the structure."""
    P = {s: p[i] for i, s in enumerate(SCALARS)}
    P["law"] = contacts.get(law)
    if tables:
        P["tables"] = dict(tables)
    if perfect[0]:
        P["h_cold"] = math.inf
    if perfect[1]:
        P["h_hot"] = math.inf
    off = len(SCALARS)
    fields, history = law_arrays(P["law"])
    for name in ARRAYS + fields:
        P[name] = p[off: off + n]
        off += n
    for name in history:
        P[name] = p[off: off + n + 1]
        off += n + 1
    if tables:
        P[KNOTS] = p[off: off + knot_count(tables)]
    return P


def parameter_count(n: int, law=contacts.DEFAULT, tables: tuple = ()) -> int:
    """Length of the parameter vector of a chain of ``n`` particles under ``law`` with ``tables``."""
    fields, history = law_arrays(law)
    return len(SCALARS) + (len(ARRAYS) + len(fields)) * n + len(history) * (n + 1) + knot_count(tables)


def split(z, P):
    """Scaled unknowns z = [v1, tau1, v2, tau2, ...] to (w, T)."""
    return P["ell"] * z[0::2], P["t_cold"] + P["T_s"] * z[1::2]


def join(w, T, P) -> np.ndarray:
    z = np.empty(2 * len(w))
    z[0::2] = np.asarray(w) / P["ell"]
    z[1::2] = (np.asarray(T) - P["t_cold"]) / P["T_s"]
    return z


def scaled_residual(z, P):
    """Per-particle residual, interleaved [force_1, heat_1, ...], in units of F_s and Q_s."""
    w, T = split(z, P)
    rF, rQ = residual(w, T, P)
    rF, rQ = rF / P["F_s"], rQ / P["Q_s"]
    if laws.is_symbolic(rF):
        return ca.vec(ca.horzcat(rF, rQ).T)
    out = np.empty(2 * len(rF))
    out[0::2], out[1::2] = rF, rQ
    return out


def residual_floor(w, T, P, c=None, F_s=None, Q_s=None) -> float:
    """The scaled residual that double-precision rounding alone can produce at this state.

    Scaled by ``F_s`` (N) and ``Q_s`` (W), by default P's scales (the verifier
    passes the state's own force and heat flow).

    Each contact's overlap is a sum of terms of size |w|, |thermal growth| and
    strain * R, and its heat flow a difference of temperatures of size |T|;
    their rounding errors, carried through the contact laws, bound what any
    solver can reach. Long chains (small temperature steps) raise the floor.
    """
    c = contact_state(w, T, P) if c is None else c
    eps = np.finfo(float).eps
    w, T = np.abs(np.asarray(w, float)), np.abs(np.asarray(T, float))
    th = np.abs(thermal_growth(P, T)) + P["strain"] * P["radius"]
    size = _cat(w[0] + th[0], w[:-1] + w[1:] + th[:-1] + th[1:], w[-1] + th[-1])
    k_n = law_of(P).stiffness(c["gamma"], c["law_constants"])
    fF = k_n * eps * 4 * size + 4 * eps * c["F"]
    temps = _cat(T, P["t_hot"]) + _cat(P["t_cold"], T)
    fQ = c["G"] * eps * 4 * temps + 4 * eps * np.abs(c["Q"])
    # axis 0: a batch of states (particles on axis 0, scenes on axis 1) gets one floor per scene
    F_s, Q_s = (P["F_s"] if F_s is None else F_s), (P["Q_s"] if Q_s is None else Q_s)
    out = 8 * np.maximum(np.max(fF[:-1] + fF[1:], axis=0) / F_s, np.max(fQ[:-1] + fQ[1:], axis=0) / Q_s)
    return float(out) if np.ndim(out) == 0 else out


def residual_norm(w, T, P) -> float:
    """max |per-particle residual| on the pre-solve scales F_s, Q_s: a stopping test for iterations
    (the staggered corrector); whether an answer is accepted is ``verify.check``'s verdict."""
    rF, rQ = residual(np.asarray(w, float), np.asarray(T, float), P)
    if not (np.all(np.isfinite(rF)) and np.all(np.isfinite(rQ))):
        return math.inf
    return float(max(np.max(np.abs(rF)) / P["F_s"], np.max(np.abs(rQ)) / P["Q_s"]))


def reference_centres(radius):
    """Reference centre X_m (m) of each particle: R_ref_m + sum_{j<m} 2 R_ref_j."""
    if laws.is_symbolic(radius):
        left = _lr(radius)[0]
        return radius + ca.vertcat(0, ca.cumsum(2 * left)) if left.shape[0] else radius
    radius = np.asarray(radius, dtype=float)
    return radius + np.concatenate((np.zeros((1,) + radius.shape[1:]), np.cumsum(2 * radius, axis=0)[:-1]))


def chain_quantities(w, T, P, c=None) -> dict:
    """The reported quantities of MODEL.md from a state (numpy or CasADi).

    force (N) and heat (W) are the means over contacts (equal at equilibrium);
    stress (Pa) = F / (2 R)^2 and k_eff (W/(m K)) = L / ((2 R)^2 sum 1/G), with
    R the mean reference radius; since every contact carries Q, sum 1/G =
    dT / Q, so this is Q L / ((2R)^2 dT), and it stays defined at dT = 0.
    """
    c = contact_state(w, T, P) if c is None else c
    Rr = P["radius"]
    sym = laws.is_symbolic(w, T)
    n = Rr.shape[0]
    mean = (lambda v: ca.sum1(v) / v.shape[0]) if sym else (lambda v: np.mean(v, axis=0))
    total = ca.sum1 if sym else (lambda v: np.sum(v, axis=0))
    X = material_constants(P)["X"]
    u = P["strain"] * X + w
    R_mean = total(Rr) / n
    area = (2 * R_mean) ** 2
    L = (1 - P["strain"]) * 2 * total(Rr)
    force, heat = mean(c["F"]), mean(c["Q"])
    if sym:
        resistance = total(1 / c["G"])
    else:
        with np.errstate(divide="ignore"):  # an insulated wall: infinite resistance, k_eff = 0
            resistance = total(1 / c["G"])
    if n > 1:
        u_nd = (u - u[0]) / (u[n - 1] - u[0])
    else:
        u_nd = 0 * u
    return {"force": force, "heat": heat, "stress": force / area, "k_eff": L / (area * resistance),
            "x": X - u, "T": T, "R": c["R"], "u": u, "u_nd": u_nd, "overlap": c["gamma"],
            "contact_radius": c["a"], "contact_force": c["F"], "contact_heat": c["Q"],
            "energy": total(c["energy"])}
