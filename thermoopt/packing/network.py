"""The network model of a packing (MODEL.md, "Packings"): contacts, residuals and their Jacobian.

State: centres ``x`` (N, 3) in m and temperatures ``T`` (N,) in K. A 2-D
packing moves in x and z only (``Model.axes``). Contacts are found by a
KD-tree search (scipy's cKDTree) over explicit periodic images, so boxes
narrower than two diameters (one sc column in a periodic cell) are exact too.

Pair contact i-j (through the periodic image ``shift`` of j):
gamma = R_i + R_j - |x_j + shift - x_i|, the force F(gamma) along the unit
normal n from i to j pushes j by +F n and i by -F n; heat G (T_i - T_j) flows
from i to j with G = 2 a k*. A wall contact is the sphere and its mirror
ghost: overlap 2 (R - d), R* = R/2, E* = E_g; the force pushes the sphere off
the wall; the cold and hot walls conduct (eq. 18 with h_cold, h_hot), side
walls do not. The contact law is the scene's (``thermoopt.contacts``); this
module only adds geometry and assembly.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import contacts, laws
from ..loads import WallLoad
from ..model import COLD_WALL, HOT_WALL, SIDE_WALL
from .geometry import Packing

# wall kinds: (axis, sign of the inward normal, the core's edge code for the wall: model.COLD_WALL, ...)
_WALLS = {"cold": (2, +1, COLD_WALL), "hot": (2, -1, HOT_WALL), "xlo": (0, +1, SIDE_WALL),
          "xhi": (0, -1, SIDE_WALL), "ylo": (1, +1, SIDE_WALL), "yhi": (1, -1, SIDE_WALL)}
WALL_KINDS = tuple(_WALLS)

#: Relative step of the central differences for the derivatives a law does not give.
_REL_STEP = 1e-5


@dataclass(frozen=True, eq=False)
class Model(WallLoad):
    """The numbers of one packing under one load, frozen: per-sphere constants, box, walls and scales.

    The load: the fields of ``loads.WallLoad`` (keywords). ``R_ref``,
    ``alpha``, ``E``, ``nu``, ``k``: (N,) per sphere. ``H``: the wall gap
    (1 - strain) H0 (m). ``F_s`` (N), ``Q_s`` (W), ``ell`` (m), ``T_s`` (K):
    the scales of the residual and the unknowns (``scales`` sets them).
    """

    packing: Packing
    law: contacts.ContactLaw
    #: gamma_max of every contact loaded so far (a law with history, e.g. Thornton-Ning); None: none loaded.
    history: "ContactHistory | None" = None
    F_s: float = 1.0
    Q_s: float = 1.0
    ell: float = 1.0
    T_s: float = 1.0
    _cache: dict = field(default_factory=dict, repr=False)  # contents only: memoised per-pair constants

    def __post_init__(self):
        p = self.packing
        derived = {"R_ref": p.radii, **{name: p.per_particle(name) for name in ("alpha", "E", "nu", "k")}}
        derived["E_g"] = laws.ghost_modulus(derived["E"], derived["nu"])
        derived["p_y"] = p.per_particle("p_y")  # NaN for a material without one
        derived["H"] = (1 - self.strain) * p.H0
        derived["axes"] = (0, 2) if p.dim == 2 else (0, 1, 2)
        derived["periodic_axes"] = () if not p.periodic else ((0,) if p.dim == 2 else (0, 1))
        derived["box"] = np.array([p.Lx, p.Ly, derived["H"]])
        walls = ["cold", "hot"]
        if not p.periodic:
            walls += ["xlo", "xhi"] + (["ylo", "yhi"] if p.dim == 3 else [])
        derived["walls"] = tuple(walls)
        for name, value in derived.items():  # derived once from the frozen fields
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        return self.packing.n

    def radii(self, T):
        """R_i (m) at temperatures T, eq. (8)."""
        return laws.expanded_radius(self.R_ref, self.alpha, T, self.t_ref)

    def radius_extreme_temperatures(self, largest: bool) -> np.ndarray:
        """(N,) K: the wall temperature at which each sphere is largest (or smallest). A radius is linear in
        T and a steady state's temperatures lie between the walls', so these bound every sphere's size."""
        lo, hi = sorted((self.t_cold, self.t_hot))
        grows = self.alpha >= 0
        return np.where(grows == largest, hi, lo).astype(float)

    def unsolved_temperatures(self) -> np.ndarray:
        """(N,) K at which a sphere left unsolved (a rattler) is judged: its smallest radius.

        A sphere that touches nothing conducts nothing, so any temperature is
        steady for it and MODEL.md gives it none; it is a rattler if at some
        steady temperature it touches nothing resolvable, and its smallest
        radius is the witness. (Judged at t_cold instead, as before, a cooled
        packing's rattler is at its largest: a sphere that its own
        temperature shrinks out of its contacts touched again once dropped,
        and the contact-set passes flipped it in and out.) Heated packings
        of expanding spheres: t_cold, as before.
        """
        return self.radius_extreme_temperatures(largest=False)

    def judged_temperatures(self, T: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(N,) K: the solved spheres' own T, the unsolved ones' ``unsolved_temperatures`` (the one convention
        of the verifier, the mechanics and the contact-set passes)."""
        return np.where(active, T, self.unsolved_temperatures())

    def wall_temperature(self, kind: str) -> float:
        return self.t_cold if kind == "cold" else self.t_hot

    def wall_h(self, kind: str) -> float:
        return self.h_cold if kind == "cold" else self.h_hot


def scales(model: Model) -> Model:
    """The model with its scales: ell the affine overlap, F_s its wall force, Q_s the heat one column carries."""
    p = model.packing
    Rm = float(np.mean(p.radii))
    theta = 0.5 * (model.t_cold + model.t_hot) - model.t_ref
    eps_s = max(model.strain + float(np.mean(model.alpha)) * theta, model.strain)
    gamma_s = 2 * Rm * eps_s
    Eg = float(np.mean(model.E_g))
    F_s = float(laws.hertz_force(Eg, Rm / 2, gamma_s))
    k = float(np.mean(model.k))
    a = math.sqrt(gamma_s * Rm / 2)
    layers = max(p.H0 / (2 * Rm), 1.0)
    walls = [float(laws.wall_conductance(a, k, h)) for h in (model.h_cold, model.h_hot) if h > 0]
    resist = (layers - 1) / float(laws.pair_conductance(a, k)) + sum(1 / g for g in walls)
    T_s = max(abs(model.dT), 1.0)
    return dataclasses.replace(model, F_s=F_s, Q_s=T_s / resist, ell=Rm * eps_s, T_s=T_s)


# ----------------------------------------------------------------- contact sets
@dataclass
class ContactSet:
    """Candidate contacts: pairs (i, j, periodic shift of j) and wall contacts (sphere, wall kind)."""

    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray  # (P, 3) m
    wall_i: np.ndarray
    wall_kind: np.ndarray  # (W,) index into Model.walls

    @property
    def n_pairs(self) -> int:
        return len(self.i)

    def keys(self, model: Model) -> set:
        """Hashable identities of the contacts (pairs with their image), to compare two sets."""
        img = np.round(self.shift / np.where(model.box > 0, model.box, 1)).astype(int)
        pairs = set(zip(self.i.tolist(), self.j.tolist(), *img.T.tolist()))
        return pairs | {("w", int(a), int(b)) for a, b in zip(self.wall_i, self.wall_kind)}

    def edges(self, model: Model, pairs: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The contact graph's edges (i, j) of the pairs and wall contacts selected by the masks ``pairs``
        (P,) and ``walls`` (W,): pairs first, then walls, a wall as j = its code (``model.COLD_WALL``,
        ``HOT_WALL``, ``SIDE_WALL``), as a ``ChainModel``'s edges and INTERFACE.md's contacts.j."""
        codes = np.array([_WALLS[model.walls[k]][2] for k in self.wall_kind], dtype=int)
        return (np.concatenate([self.i[pairs], self.wall_i[walls]]),
                np.concatenate([self.j[pairs], codes[walls]]))

    def restrict(self, keep: np.ndarray) -> "ContactSet":
        """The contacts among the spheres where ``keep`` (N,) is True."""
        mp = keep[self.i] & keep[self.j]
        mw = keep[self.wall_i]
        return ContactSet(self.i[mp], self.j[mp], self.shift[mp], self.wall_i[mw], self.wall_kind[mw])


def _images(model: Model, cutoff: float) -> list[np.ndarray]:
    """Periodic image shifts s (m) with s != 0 taken once per +-s pair, reaching up to ``cutoff``."""
    reach = [math.ceil(cutoff / model.box[a]) if a in model.periodic_axes else 0 for a in (0, 1)]
    out = []
    for ix in range(-reach[0], reach[0] + 1):
        for iy in range(-reach[1], reach[1] + 1):
            if (ix, iy) > (0, 0):  # lexicographic half: one of each +-s
                out.append(np.array([ix * model.box[0], iy * model.box[1], 0.0]))
    return out


def search(model: Model, x: np.ndarray, T: np.ndarray, margin: float = 0.0,
           active: np.ndarray | None = None) -> ContactSet:
    """Every pair and wall contact with gamma > -margin (m) at (x, T), by KD-tree over periodic images.

    ``active`` (N,) restricts the search to those spheres. A sphere may touch
    its own periodic image (i == j, shift != 0).
    """
    R = model.radii(T)
    idx = np.arange(model.n) if active is None else np.flatnonzero(active)
    xa, Ra = np.array(x[idx], dtype=float), R[idx]
    for a in model.periodic_axes:  # wrap into the cell so images are exact multiples of the period
        xa[:, a] = np.mod(xa[:, a], model.box[a])
    cutoff = 2 * float(Ra.max()) + margin if len(idx) else 0.0
    tree = cKDTree(xa)
    I, J, S = [], [], []
    if len(idx):
        pr = tree.query_pairs(cutoff, output_type="ndarray")
        I.append(pr[:, 0]), J.append(pr[:, 1]), S.append(np.zeros((len(pr), 3)))
        for s in _images(model, cutoff):
            # pairs (i, j) with |x_j + s - x_i| < cutoff: tree of shifted points against the original
            other = cKDTree(xa + s)
            m = tree.sparse_distance_matrix(other, cutoff, output_type="ndarray")
            if len(m):
                I.append(m["i"]), J.append(m["j"]), S.append(np.tile(s, (len(m), 1)))
    i = np.concatenate(I).astype(int) if I else np.zeros(0, int)
    j = np.concatenate(J).astype(int) if J else np.zeros(0, int)
    shift = np.concatenate(S) if S else np.zeros((0, 3))
    # shifts refer to the wrapped coordinates; refer them to the unwrapped x
    d = xa - x[idx]
    shift = shift + d[j] - d[i]
    gi, gj = idx[i], idx[j]
    dist = np.linalg.norm(x[gj] + shift - x[gi], axis=1)
    keep = R[gi] + R[gj] - dist > -margin
    wi, wk = [], []
    for w, kind in enumerate(model.walls):
        gap = wall_distance(model, kind, x[idx])
        hit = idx[2 * (Ra - gap) > -2 * margin]
        wi.append(hit), wk.append(np.full(len(hit), w))
    return ContactSet(gi[keep], gj[keep], shift[keep], np.concatenate(wi).astype(int),
                      np.concatenate(wk).astype(int))


def wall_distance(model: Model, kind: str, x: np.ndarray) -> np.ndarray:
    """Distance d (m) of centres x to wall ``kind`` (positive inside the box)."""
    axis, sign, _ = _WALLS[kind]
    return x[:, axis] if sign > 0 else model.box[axis] - x[:, axis]


# ----------------------------------------------------------------- the laws at the contacts
def _derivative(f, x, rel=_REL_STEP):
    """d f / d x by a central difference of relative step ``rel`` (0 where x = 0)."""
    h = rel * np.abs(x)
    safe = np.where(h > 0, h, 1.0)
    return np.where(h > 0, (f(x + safe) - f(x - safe)) / (2 * safe), 0.0)


class ContactHistory:
    """gamma_max (m), the largest overlap each contact has had on a load path (a law with ``history``).

    A contact is known by ``contact_codes`` (a pair by its spheres and
    periodic image, a wall contact by its sphere and wall), so a contact keeps its history
    through every new contact search; a contact not in it has never been
    loaded (gamma_max = 0). Immutable: ``updated`` returns a new one.
    """

    def __init__(self, pairs: "_Sorted | None" = None, walls: "_Sorted | None" = None):
        self._pairs = pairs or _Sorted()
        self._walls = walls or _Sorted()

    def __len__(self) -> int:
        return len(self._pairs.codes) + len(self._walls.codes)

    def at(self, model: "Model", cs: "ContactSet") -> tuple[np.ndarray, np.ndarray]:
        """(gamma_max of cs's pairs, of its wall contacts), 0 for contacts never loaded."""
        pairs, walls = contact_codes(model, cs)
        return self._pairs.lookup(pairs), self._walls.lookup(walls)

    def updated(self, model: "Model", ev: "Evaluation") -> "ContactHistory":
        """The history after the converged state ``ev``: each contact's gamma_max raised to its overlap."""
        pairs, walls = contact_codes(model, ev.cs)
        return ContactHistory(self._pairs.merged(pairs, ev.gamma), self._walls.merged(walls, ev.w_gamma))


class _Sorted:
    """Unique int64 codes -> float values, kept sorted, looked up and merged vectorised."""

    def __init__(self, codes: np.ndarray | None = None, values: np.ndarray | None = None):
        codes = np.zeros(0, dtype=np.int64) if codes is None else np.asarray(codes, dtype=np.int64)
        order = np.argsort(codes, kind="stable")
        self.codes = codes[order]
        self.values = np.zeros(0) if values is None else np.asarray(values, dtype=float)[order]

    def lookup(self, codes: np.ndarray, missing: float = 0.0) -> np.ndarray:
        """The values at ``codes``, ``missing`` where a code is not held."""
        if not len(self.codes):
            return np.full(len(codes), missing)
        at = np.minimum(np.searchsorted(self.codes, codes), len(self.codes) - 1)
        return np.where(self.codes[at] == codes, self.values[at], missing)

    def merged(self, codes: np.ndarray, gamma: np.ndarray) -> "_Sorted":
        """Each code's value raised to ``gamma`` where that is larger (new codes added)."""
        loaded = gamma > self.lookup(codes)  # only a contact whose overlap passes its gamma_max changes
        kept = ~np.isin(self.codes, codes[loaded])
        return _Sorted(np.concatenate([self.codes[kept], codes[loaded]]),
                       np.concatenate([self.values[kept], gamma[loaded]]))


def contact_codes(model: "Model", cs: "ContactSet") -> tuple[np.ndarray, np.ndarray]:
    """(one int64 per pair, one per wall contact) naming each contact the same in any search: a pair by its
    two spheres and periodic image, a wall contact by its sphere and wall."""
    return _pair_codes(model, cs), cs.wall_i.astype(np.int64) * len(WALL_KINDS) + cs.wall_kind


def _pair_codes(model: "Model", cs: "ContactSet") -> np.ndarray:
    """One int64 per pair, the same for the same two spheres and image in any search (i < j or not)."""
    img = np.round(cs.shift / np.where(model.box > 0, model.box, 1)).astype(np.int64)
    lo, hi = np.minimum(cs.i, cs.j).astype(np.int64), np.maximum(cs.i, cs.j).astype(np.int64)
    img = np.where((cs.i <= cs.j)[:, None], img, -img)  # the image of j seen from i, or of i from j
    code = (img[:, 0] + 1) * 9 + (img[:, 1] + 1) * 3 + (img[:, 2] + 1)
    return (lo * model.n + hi) * 27 + code


def contact_constants(model: "Model", cs: "ContactSet") -> tuple[dict, dict]:
    """The law's constants beyond E* and R* for cs's pairs and for its wall contacts: ``p_y`` (Pa; a pair
    the smaller of its two spheres', a wall contact its sphere's) and ``gamma_max`` (m) where the law
    declares them (``material_fields``, ``history``); ({}, {}) for Hertz."""
    law = model.law
    if not (law.material_fields or law.history):
        return {}, {}
    hit = model._cache.get("constants")
    if hit is not None and hit[0] is cs:  # the minimiser evaluates one candidate set many times
        return hit[1], hit[2]
    pair, wall = {}, {}
    if "p_y" in law.material_fields:
        pair["p_y"] = np.minimum(model.p_y[cs.i], model.p_y[cs.j])
        wall["p_y"] = model.p_y[cs.wall_i]
    if "gamma_max" in law.history:
        pair["gamma_max"], wall["gamma_max"] = (model.history or ContactHistory()).at(model, cs)
    model._cache["constants"] = (cs, pair, wall)
    return pair, wall


def law_at(law, gamma, R_star, E_star, conductance, derivatives: bool | str, extra: dict | None = None):
    """F (N), a (m), G (W/K), energy (J) of each contact and, with ``derivatives``, dF/dgamma,
    dF/dR*, dG/dgamma, dG/dR* (``derivatives="stiffness"``: dF/dgamma only, all that the
    mechanics at frozen temperatures needs). ``conductance(a)`` gives G from the contact radius.

    The law gives F, a, its energy and dF/dgamma; the rest are central
    differences (relative error ~1e-10: Newton's Jacobian, never the residual).
    """
    c = {"E_star": E_star, "R_star": R_star, **(extra or {})}
    F = law.force(gamma, c)
    closed = gamma > 0
    a = law.radius(gamma, c)
    G = np.where(closed, conductance(a), 0.0)
    out = {"F": F, "a": np.where(closed, a, 0.0), "G": G, "energy": law.energy(gamma, c)}
    if derivatives:
        out["dF_dg"] = law.stiffness(gamma, c)
    if derivatives and derivatives != "stiffness":
        out["dF_dR"] = _derivative(lambda r: law.force(gamma, {**c, "R_star": r}), R_star)
        g_pos = np.where(closed, gamma, 0.0)
        out["dG_dg"] = np.where(closed, _derivative(
            lambda g: conductance(law.radius(g, c)), g_pos), 0.0)
        out["dG_dR"] = np.where(closed, _derivative(
            lambda r: conductance(law.radius(gamma, {**c, "R_star": r})), R_star), 0.0)
    return out


def pair_modulus(model: Model, i, j):
    key = ("E*", i.tobytes(), j.tobytes())
    hit = model._cache.get("pair_modulus")
    if hit is not None and hit[0] == key:
        return hit[1]
    E_star = laws.effective_modulus(model.E[i], model.nu[i], model.E[j], model.nu[j])
    k_star = laws.harmonic_conductivity(model.k[i], model.k[j])
    model._cache["pair_modulus"] = (key, (E_star, k_star))
    return E_star, k_star


@dataclass
class Evaluation:
    """Contact quantities and residuals at one state.

    Pairs: ``gamma``, ``a``, ``F``, ``G``, ``Q`` (W, i -> j), ``n`` (P, 3),
    ``dist``, ``branch`` (x_j + shift - x_i, m). Walls: ``w_gamma`` (ghost
    overlap 2 (R - d)), ``w_a``, ``w_F``, ``w_Q`` (W, sphere -> wall),
    ``w_normal`` (inward, (W, 3)). ``force`` (N, 3): net force on each sphere;
    ``heat`` (N,): net heat inflow (W). ``energy``: elastic energy (J).
    """

    cs: ContactSet
    x: np.ndarray
    T: np.ndarray
    R: np.ndarray
    data: dict

    def __getattr__(self, name):
        d = self.__dict__.get("data", {})
        if name in d:
            return d[name]
        raise AttributeError(name)


def evaluate(model: Model, cs: ContactSet, x: np.ndarray, T: np.ndarray,
             derivatives: bool | str = False) -> Evaluation:
    """Every contact's overlap, force and heat flow, the per-sphere residuals, and (``derivatives``)
    the pieces of the Jacobian (``jacobian`` assembles them; ``"stiffness"``: those of its mechanical
    block only, without the central differences of the temperature derivatives)."""
    law = model.law
    R = model.radii(T)
    dRdT = model.R_ref * model.alpha
    i, j = cs.i, cs.j
    branch = x[j] + cs.shift - x[i]
    dist = np.sqrt(np.einsum("ij,ij->i", branch, branch))
    n = branch / np.where(dist > 0, dist, 1.0)[:, None]
    gamma = R[i] + R[j] - dist
    R_star = laws.effective_radius(R[i], R[j])
    E_star, k_star = pair_modulus(model, i, j)
    extra, wall_extra = contact_constants(model, cs)
    pl = law_at(law, gamma, R_star, E_star, lambda a: laws.pair_conductance(a, k_star), derivatives, extra)
    Q = pl["G"] * (T[i] - T[j])
    N = model.n
    force = np.zeros((N, 3))
    heat = np.zeros(N)
    f = pl["F"][:, None] * n
    for ax in range(3):
        force[:, ax] -= np.bincount(i, f[:, ax], N)
        force[:, ax] += np.bincount(j, f[:, ax], N)
    heat -= np.bincount(i, Q, N)
    heat += np.bincount(j, Q, N)
    data = {"gamma": gamma, "a": pl["a"], "F": pl["F"], "G": pl["G"], "Q": Q, "n": n, "dist": dist,
            "branch": branch, "R_star": R_star}
    energy = float(np.sum(pl["energy"]))
    # walls: sphere and mirror ghost
    wi = cs.wall_i
    kinds = np.asarray(model.walls, dtype=object)[cs.wall_kind] if len(wi) else np.zeros(0, dtype=object)
    w_gamma = np.zeros(len(wi))
    w_normal = np.zeros((len(wi), 3))
    w_Tw = np.zeros(len(wi))
    wl = {key: np.zeros(len(wi)) for key in ("F", "a", "G", "energy", "dF_dg", "dF_dR", "dG_dg", "dG_dR")}
    for w, kind in enumerate(model.walls):
        sel = np.flatnonzero(cs.wall_kind == w)
        if not len(sel):
            continue
        s = wi[sel]
        axis, sign, code = _WALLS[kind]
        d = wall_distance(model, kind, x[s])
        g = 2 * (R[s] - d)
        if code == SIDE_WALL:
            cond = lambda a: 0.0 * a
        else:
            k_s, h = model.k[s], model.wall_h(kind)
            cond = lambda a, k_s=k_s, h=h: laws.wall_conductance(a, k_s, h)
            w_Tw[sel] = model.wall_temperature(kind)
        out = law_at(law, g, R[s] / 2, model.E_g[s], cond, derivatives, {k: v[sel] for k, v in wall_extra.items()})
        for key in wl:
            if key in out:
                wl[key][sel] = out[key]
        w_gamma[sel] = g
        w_normal[sel, axis] = sign
    conducting = np.array([_WALLS[kd][2] != SIDE_WALL for kd in kinds], dtype=bool) if len(wi) else np.zeros(0, bool)
    w_Q = np.where(conducting, wl["G"] * (T[wi] - w_Tw), 0.0)
    wf = wl["F"][:, None] * w_normal
    for ax in range(3):
        force[:, ax] += np.bincount(wi, wf[:, ax], N)
    heat -= np.bincount(wi, w_Q, N)
    energy += 0.5 * float(np.sum(wl["energy"]))  # the wall moves by d while the ghost pair closes by 2d
    data.update(w_gamma=w_gamma, w_a=wl["a"], w_F=wl["F"], w_G=wl["G"], w_Q=w_Q, w_normal=w_normal,
                w_Tw=w_Tw, w_conducting=conducting, force=force, heat=heat, energy=energy)
    if derivatives:
        data.update({f"p_{k}": pl[k] for k in ("dF_dg", "dF_dR", "dG_dg", "dG_dR") if k in pl})
        data.update({f"w_{k}": wl[k] for k in ("dF_dg", "dF_dR", "dG_dg", "dG_dR")})
        data["dRdT"] = dRdT
    return Evaluation(cs=cs, x=x, T=T, R=R, data=data)


# ----------------------------------------------------------------- Jacobians
def dof_layout(model: Model, active: np.ndarray):
    """Unknown numbering: per active sphere its moving coordinates, then its temperature.

    Returns (pos, tem): ``pos`` (N, 3) the index of each coordinate (-1 where
    fixed: inactive spheres, y of a 2-D packing), ``tem`` (N,) the index of T.
    """
    d = len(model.axes)
    act = np.flatnonzero(active)
    pos = -np.ones((model.n, 3), dtype=int)
    tem = -np.ones(model.n, dtype=int)
    base = np.arange(len(act)) * (d + 1)
    for k, ax in enumerate(model.axes):
        pos[act, ax] = base + k
    tem[act] = base + d
    return pos, tem


class _Triplets:
    """COO triplets, dropping entries whose row or column is not an unknown (-1).

    With the ``Pattern`` of an earlier assembly on the same contacts and
    numbering only the values are gathered: the indices, which unknowns they
    touch and their summation are the pattern's (broadcasting and masking the
    index arrays cost 10 times the values).
    """

    def __init__(self, pattern: "Pattern | None" = None):
        self.pattern = pattern
        self.r, self.c, self.v, self.shapes = [], [], [], []

    def add(self, rows, cols, vals):
        if self.pattern is not None:
            self.v.append(np.broadcast_to(vals, self.pattern.shapes[len(self.v)]).ravel())
            return
        rows, cols, vals = np.broadcast_arrays(rows, cols, vals)
        self.shapes.append(rows.shape)
        self.r.append(rows.ravel()), self.c.append(cols.ravel()), self.v.append(vals.ravel())

    def _all(self, parts, dtype):
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    def arrays(self):
        """(rows, cols, values) of the entries on unknowns, and the mask that kept them."""
        r, c, v = self._all(self.r, int), self._all(self.c, int), self._all(self.v, float)
        keep = (r >= 0) & (c >= 0)
        return r[keep], c[keep], v[keep], keep

    def matrix(self, size: int) -> sp.spmatrix:
        if self.pattern is not None:
            return self.pattern.matrix(self._all(self.v, float))
        r, c, v, _ = self.arrays()
        return sp.csc_matrix((v, (r, c)), shape=(size, size))


def _compressed(rows: np.ndarray, cols: np.ndarray, size: int):
    """The CSR structure of a square matrix of ``size`` rows holding (rows, cols): (indices, indptr, entries,
    inverse), ``inverse`` the entry of each (row, col) pair (duplicates share one)."""
    keys, inverse = np.unique(rows.astype(np.int64) * size + cols, return_inverse=True)
    indices = (keys % size).astype(np.int32)
    indptr = np.searchsorted(keys // size, np.arange(size + 1)).astype(np.int32)
    return indices, indptr, len(keys), inverse


class Pattern:
    """The sparsity pattern of a Jacobian on a fixed contact set, computed once and reused.

    Newton's matrices on one candidate set share their triplet layout, so
    summing duplicates and sorting (the cost of a COO -> CSR conversion) is
    done once; each iteration only accumulates the values (times ``scale``,
    per kept triplet, when given). Made by ``jacobian_pattern``.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, size: int, shapes: list, keep: np.ndarray,
                 scale: np.ndarray | None = None):
        self.indices, self.indptr, entries, inverse = _compressed(rows, cols, size)
        self.size, self.shapes = size, shapes
        # one sparse product sums the triplets of every entry, scaled, over all of them (the dropped ones with
        # no column): 4 times faster than masking and a bincount
        kept = np.flatnonzero(keep)
        weight = np.ones(len(kept)) if scale is None else scale
        self._sum = sp.csr_matrix((weight, (inverse, kept)), shape=(entries, len(keep)))

    def matrix(self, vals: np.ndarray) -> sp.csr_matrix:
        """The matrix of all triplet values (kept or not, in the order of the assembly)."""
        return sp.csr_matrix((self._sum @ vals, self.indices, self.indptr), shape=(self.size, self.size))


class BlockPattern:
    """The ``Pattern`` of a mechanical Jacobian (positions only) at the level of its d x d sphere blocks.

    A trust-region minimisation at 10,000 spheres builds a pattern at every
    renewal of its Verlet list (some hundred times) and a matrix at every
    iteration: summing blocks instead of their d^2 entries makes the pattern
    10 to 100 times cheaper (10-20 ms against 0.1-2 s at 10,000 spheres), and the
    BSR matrix it gives multiplies vectors about as fast as the CSR one.
    Each pair's block K enters four blocks, as -K, +K, -K, +K; the summing
    matrix takes K once with the sign as its weight, in the order of
    ``Pattern``'s triplets, so the sums are those of ``Pattern`` to the bit
    (negation is exact). ``pos``: a layout whose moving coordinates are
    contiguous per sphere, in axis order (``dof_layout`` without
    temperatures); ``scale``: the one factor row scale x column scale of
    every entry.
    """

    def __init__(self, cs: ContactSet, pos: np.ndarray, axes, size: int, scale: float):
        d = len(axes)
        first = pos[:, axes[0]]
        block = np.where(first >= 0, first // d, -1)
        moving = first >= 0
        if not np.array_equal(pos[moving][:, list(axes)], d * block[moving, None] + np.arange(d)):
            raise ValueError("BlockPattern: the coordinates of a sphere are not contiguous in axis order")
        P, W = cs.n_pairs, len(cs.wall_i)
        bi, bj, bw = block[cs.i], block[cs.j], block[cs.wall_i]
        rows = np.concatenate([bj, bj, bi, bi, bw])
        cols = np.concatenate([bj, bi, bi, bj, bw])
        term = np.concatenate([np.tile(np.arange(P), 4), P + np.arange(W)])  # the K (or wall block) it takes
        sign = np.concatenate([np.repeat([-1.0, 1.0, -1.0, 1.0], P), np.ones(W)])
        keep = (rows >= 0) & (cols >= 0)
        self.indices, self.indptr, blocks, inverse = _compressed(rows[keep], cols[keep], size // d)
        self.axes, self.d, self.size = list(axes), d, size
        # the terms of each block in the triplets' order (a CSR built from COO would sort them by pair)
        order = np.argsort(inverse, kind="stable")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(inverse, minlength=blocks))])
        self._sum = sp.csr_matrix(((scale * sign[keep])[order], term[keep][order], indptr), shape=(blocks, P + W))

    def matrix(self, ev: Evaluation, geometric: bool = True) -> sp.bsr_matrix:
        """The scaled mechanical Jacobian at ``ev`` (its contacts those of the pattern)."""
        ax, d = self.axes, self.d
        K = pair_stiffness(ev) if geometric else ev.p_dF_dg[:, None, None] * (ev.n[:, :, None] * ev.n[:, None, :])
        if d < 3:
            K = K[:, ax][:, :, ax]
        wall = np.zeros((len(ev.cs.wall_i), d, d))
        wall[:, np.arange(d), np.arange(d)] = (-2 * ev.w_dF_dg[:, None] * ev.w_normal ** 2)[:, ax]
        vals = np.concatenate([K.reshape(-1, d * d), wall.reshape(-1, d * d)])
        data = (self._sum @ vals).reshape(-1, d, d)
        return sp.bsr_matrix((data, self.indices, self.indptr), shape=(self.size, self.size))


def pair_stiffness(ev: Evaluation):
    """(P, 3, 3) K = k_n n n^T - F/d (I - n n^T): the Hessian of a pair's energy in its branch vector."""
    n = ev.n
    nn = n[:, :, None] * n[:, None, :]
    geo = (ev.F / np.where(ev.dist > 0, ev.dist, 1.0))[:, None, None]
    # in place, the same operations: at every trust-region iteration, temporaries cost as much as the arithmetic
    transverse = np.subtract(np.eye(3)[None], nn)
    transverse *= geo
    K = np.multiply(ev.p_dF_dg[:, None, None], nn, out=nn)
    K -= transverse
    return K


def jacobian_pattern(model: Model, ev: Evaluation, pos: np.ndarray, tem: np.ndarray, size: int,
                     temperatures: bool = True, geometric: bool = True, row_scale: np.ndarray | None = None,
                     col_scale: np.ndarray | None = None) -> Pattern:
    """The ``Pattern`` of ``jacobian`` on ev's contacts and this numbering; with the scales, its matrices are
    diag(row_scale) J diag(col_scale)."""
    tr = _Triplets()
    _assemble(tr, ev, pos, tem, temperatures, geometric)
    r, c, _, keep = tr.arrays()
    scale = None if row_scale is None else row_scale[r] * col_scale[c]
    return Pattern(r, c, size, tr.shapes, keep, scale)


def jacobian(model: Model, ev: Evaluation, pos: np.ndarray, tem: np.ndarray, size: int,
             temperatures: bool = True, geometric: bool = True, pattern: Pattern | None = None) -> sp.spmatrix:
    """d(residual)/d(unknowns) in SI units: rows [force on each coordinate, heat into each sphere].

    The row of coordinate a of sphere p is ``pos[p, a]``, that of its heat
    ``tem[p]``; columns likewise. ``temperatures=False`` gives the mechanical
    block only (rows and columns of positions). ``geometric=False`` drops
    the -F/d (I - n n^T) term (a positive semi-definite stiffness).
    ``pattern``: from ``jacobian_pattern`` with the same contacts, numbering
    and flags; only the values are then computed.
    """
    tr = _Triplets(pattern)
    _assemble(tr, ev, pos, tem, temperatures, geometric)
    return tr.matrix(size)


def _assemble(tr: _Triplets, ev: Evaluation, pos: np.ndarray, tem: np.ndarray, temperatures: bool,
              geometric: bool) -> None:
    i, j = ev.cs.i, ev.cs.j
    K = pair_stiffness(ev) if geometric else ev.p_dF_dg[:, None, None] * (ev.n[:, :, None] * ev.n[:, None, :])
    # each block is added in one call (stacked over its terms): the assembly is part of every Newton and
    # trust-region iteration, and 36 small additions cost 3 times the time of one large one
    # force on j = F n; d/dx_j = -K, d/dx_i = +K; force on i the negative
    pi, pj = pos[i], pos[j]
    tr.add(np.stack([pj, pj, pi, pi])[:, :, :, None], np.stack([pj, pi, pi, pj])[:, :, None, :],
           np.stack([-K, K, -K, K]))
    wi, wn = ev.cs.wall_i, ev.w_normal
    # wall: force F e, gamma = 2 (R - d), d(d)/dx = e  ->  d(F e)/dx = -2 k_n e e^T
    tr.add(pos[wi], pos[wi], -2 * ev.w_dF_dg[:, None] * wn ** 2)
    if temperatures:
        dRdT = ev.dRdT
        R, Rs = ev.R, ev.R_star
        # pair: dF/dR_i = dF/dgamma + dF/dR* dR*/dR_i, with dR*/dR_i = (R*/R_i)^2
        dFi = (ev.p_dF_dg + ev.p_dF_dR * (Rs / R[i]) ** 2) * dRdT[i]
        dFj = (ev.p_dF_dg + ev.p_dF_dR * (Rs / R[j]) ** 2) * dRdT[j]
        dGi = (ev.p_dG_dg + ev.p_dG_dR * (Rs / R[i]) ** 2) * dRdT[i]
        dGj = (ev.p_dG_dg + ev.p_dG_dR * (Rs / R[j]) ** 2) * dRdT[j]
        n = ev.n
        ti, tj = tem[i][:, None], tem[j][:, None]
        tr.add(np.stack([pj, pj, pi, pi]), np.stack([ti, tj, ti, tj]),
               np.stack([n * dFi[:, None], n * dFj[:, None], -n * dFi[:, None], -n * dFj[:, None]]))
        dT = ev.T[i] - ev.T[j]
        dQi = ev.G + dT * dGi  # Q = G (T_i - T_j), i -> j
        dQj = -ev.G + dT * dGj
        tr.add(np.stack([tem[j], tem[j], tem[i], tem[i]]), np.stack([tem[i], tem[j], tem[i], tem[j]]),
               np.stack([dQi, dQj, -dQi, -dQj]))
        # dQ/dx_j = dG/dgamma (T_i - T_j) (-n), dQ/dx_i the negative
        dq = -(dT * ev.p_dG_dg)[:, None] * n
        tr.add(np.stack([tj, tj, ti, ti]), np.stack([pj, pi, pj, pi]), np.stack([dq, -dq, -dq, dq]))
        # walls: d gamma/dT = 2 dR/dT, R* = R/2 so dR*/dT = dR/dT / 2
        wdF = (2 * ev.w_dF_dg + 0.5 * ev.w_dF_dR) * dRdT[wi]
        wdG = (2 * ev.w_dG_dg + 0.5 * ev.w_dG_dR) * dRdT[wi]
        tw = tem[wi][:, None]
        tr.add(pos[wi], tw, wn * wdF[:, None])
        cond = ev.w_conducting
        dTw = ev.T[wi] - ev.w_Tw
        tr.add(tem[wi], tem[wi], np.where(cond, -(ev.w_G + dTw * wdG), 0.0))
        # Q_w = G (T - T_w) out of the sphere; dG/dx = dG/dgamma * (-2 e)
        tr.add(tw, pos[wi], np.where(cond, 2 * dTw * ev.w_dG_dg, 0.0)[:, None] * wn)


def gather(model: Model, ev: Evaluation, pos: np.ndarray, tem: np.ndarray, size: int) -> np.ndarray:
    """The residual vector in the unknowns' numbering: force components, then heat inflow, per sphere."""
    r = np.zeros(size)
    m = pos >= 0
    r[pos[m]] = ev.force[m]
    mt = tem >= 0
    r[tem[mt]] = ev.heat[mt]
    return r


def scatter(model: Model, z: np.ndarray, pos: np.ndarray, tem: np.ndarray, x0: np.ndarray, T0: np.ndarray):
    """Positions (m) and temperatures (K) from scaled unknowns z (ell and T_s units) about (x0, T0)."""
    x = np.array(x0, dtype=float)
    T = np.array(T0, dtype=float)
    m = pos >= 0
    x[m] = x0[m] + model.ell * z[pos[m]]
    mt = tem >= 0
    T[mt] = T0[mt] + model.T_s * z[tem[mt]]
    return x, T


def unknown_scales(model: Model, pos: np.ndarray, tem: np.ndarray, size: int):
    """(column scale, row scale) vectors: ell and T_s per unknown, 1/F_s and 1/Q_s per equation."""
    col = np.empty(size)
    row = np.empty(size)
    col[pos[pos >= 0]] = model.ell
    row[pos[pos >= 0]] = 1 / model.F_s
    col[tem[tem >= 0]] = model.T_s
    row[tem[tem >= 0]] = 1 / model.Q_s
    return col, row
