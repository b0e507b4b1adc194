"""The packing solver: positions and temperatures of every sphere, the contact set, and its checks.

Outline (docs/engine.md, "Packings"):

1. Contact set: a KD-tree search at the current state finds every contact
   within a margin of closing; the spheres joined to the cold or hot wall by
   closed contacts are solved, the others (rattlers, floating clusters) are
   reported and left out. After each solve the search is repeated at the
   answer, and the solve repeated, until no overlapping pair is missing and
   the solved set no longer changes.
2. Inner solve on a fixed candidate set: ``newton`` is Newton on the coupled
   per-sphere force and heat balance (analytic sparse Jacobian, backtracking
   line search on the scaled residual); ``staggered`` (``relaxed_newton``)
   minimises the elastic energy at frozen temperatures (trust-region
   Newton-CG on the full stiffness k_n n n^T - F/d (I - n n^T), contacts
   from a Verlet list), then takes coupled Newton steps, each followed by a
   re-minimisation of the mechanics and accepted if the coupled residual
   fell, and finishes with plain coupled Newton.
3. Zero modes (periodic sides: rigid lateral translation; columns of an sc
   lattice with clearance sliding sideways; any frictionless mechanism) make
   the Jacobian singular. Every linear solve uses J - mu I with mu = 1e-9 of
   the largest diagonal entry (a proximal, Levenberg-Marquardt-like shift):
   the step along a zero mode is then (its residual component)/mu = 0, the
   fixed point (r = 0) is unchanged, and the convergence rate on the other
   modes is changed by mu / lambda, i.e. not at all.
4. Stability: the lowest eigenvalue of the stiffness at frozen temperatures
   must not be negative beyond rounding (zero modes allowed).
5. Every answer passes the one verifier (``verify.verify_packing``, the packing's client of ``thermoopt.verify``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .. import contacts, laws, yielding
from ..contacts.thornton_ning import peak_pressure
from ..errors import ContactLost, ConvergenceError, InvalidScene, NoEquilibrium
from . import linalg, loadpath
from . import network as nw

#: Regularisation of every Newton system, relative to its largest diagonal entry (see the module docstring).
REGULARISATION = 1e-9
#: Stability is checked by a sparse eigenvalue solve up to this many unknown coordinates.
STABILITY_MAX_DOF = 6_000
#: The inner solves aim this much below tol: the verifier measures residuals against the state's own
#: (mean) contact forces, which in a disordered packing are below the scale F_s; quadratic convergence
#: makes the extra digits cost about one iteration.
TIGHTER = 1e-2
#: Skin of the minimisation's Verlet list, in search margins: a wider skin means fewer restarts (each loses the
#: trust region) for a few more candidate pairs (N = 1,000: 3x gives 10 % fewer iterations, 6x 27 %).
MINIMISE_SKIN = 3.0
#: Iterations of one energy minimisation, per max_iter (Newton's limit): a random packing's first one takes
#: about 300 at N = 1,000 and more than 1,000 at N = 10,000.
MINIMISE_BUDGET = 50
#: ... and at most this many per sphere, plus MINIMISE_BASE: a packing letting go (cooled below its strain)
#: has an energy whose curvature vanishes with the overlaps (Hertz: ~ gamma^(1/2)), and the trust region then
#: creeps to the budget; a 32-sphere lattice spent 4,000 iterations per minimisation there (2 minutes before
#: the continuation could say ContactLost), where a solvable state needs far fewer than this.
MINIMISE_PER_SPHERE = 2
MINIMISE_BASE = 300
#: Scaled force (2-norm) at which a minimisation that stalls on rounding still counts as at the minimum.
STALLED = 1e-4
#: scipy.optimize.minimize method of the energy minimisation (a trust-region Newton with Hessian products).
MINIMISER = "trust-krylov"
#: Mechanical minimisations end at this scaled force (2-norm); coupled Newton takes the rest.
MINIMISED = 1e-9
#: Coupled residual (scaled) below which the minimisations stop and plain coupled Newton finishes.
POLISH = 1e-6
#: Passes of moving the unsolved spheres out of their last overlaps (``clear_unsolved``), and by how much
#: more than the overlap (a contact cleared by exactly its overlap still touches by rounding).
CLEAR_PASSES = 20
CLEAR_FACTOR = 1.5
#: Outer passes (search, solve, search again) before giving up on a stable contact set.
MAX_OUTER = 12


@dataclass
class Answer:
    """A solved state: centres x (N, 3) m, temperatures T (N,) K (NaN for unsolved spheres),
    the solved spheres ``active``, and the solve's diagnostics."""

    x: np.ndarray
    T: np.ndarray
    active: np.ndarray
    iterations: int
    method: str
    notes: list = field(default_factory=list)
    min_eigenvalue: float | None = None
    model_kind: str = "network"


def build_model(scene, t_hot: float | None = None, strain: float | None = None) -> nw.Model:
    """The network model of a packing scene (optionally at another t_hot or strain, for continuation)."""
    return nw.scales(nw.Model(scene.packing, contacts.get(scene.contact), history=getattr(scene, "history", None),
                              **scene.load_fields(strain=strain, t_hot=t_hot)))


def start_state(model: nw.Model) -> tuple[np.ndarray, np.ndarray]:
    """The affine compression of the reference centres, temperatures linear in z between the walls."""
    x = np.array(model.packing.centres, dtype=float)
    x[:, 2] *= 1 - model.strain
    T = model.t_cold + model.dT * np.clip(x[:, 2] / model.H, 0, 1)
    return x, T


# ----------------------------------------------------------------- degeneracies
def grazing_overlap(model: nw.Model, tol: float) -> float:
    """Overlap (m) below which a contact's force is under the solve's resolution (about 10 tol F_s).

    Such grazing contacts still count as contacts (they are listed, with
    their force and heat) but join nothing to the load path: a sphere held
    only by them is a rattler. Without this, a sphere with one contact, whose
    equilibrium is that contact just opening, would end barely touching and
    leave its temperature hanging on a vanishing conductance.
    """
    return 2 * model.ell * 5 * tol ** (2 / 3)


def _wall_labels(model: nw.Model, ev: nw.Evaluation, gamma_min: float) -> np.ndarray:
    """Connected-component labels of the spheres (N,), the cold wall (index N) and the hot wall (N + 1),
    joined by contacts with overlap > ``gamma_min``."""
    N = model.n
    closed = ev.gamma > gamma_min
    wclosed = (ev.w_gamma > gamma_min) & ev.w_conducting  # cold and hot walls: the load path's ends
    wall_node = np.where(np.asarray(model.walls, dtype=object)[ev.cs.wall_kind] == "cold", N, N + 1) \
        if len(ev.cs.wall_i) else np.zeros(0, int)
    rows = np.concatenate([ev.cs.i[closed], ev.cs.wall_i[wclosed]])
    cols = np.concatenate([ev.cs.j[closed], wall_node[wclosed].astype(int)])
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(N + 2, N + 2))
    return connected_components(g, directed=False)[1]


def wall_connected(model: nw.Model, ev: nw.Evaluation, gamma_min: float = 0.0) -> np.ndarray:
    """(N,) True for spheres that contacts with overlap > ``gamma_min`` join to the cold or hot wall."""
    label = _wall_labels(model, ev, gamma_min)
    return np.isin(label[:model.n], [label[model.n], label[model.n + 1]])


def walls_joined(model: nw.Model, ev: nw.Evaluation, gamma_min: float = 0.0) -> bool:
    """Whether contacts with overlap > ``gamma_min`` join the cold wall to the hot wall (a load path)."""
    label = _wall_labels(model, ev, gamma_min)
    return bool(label[model.n] == label[model.n + 1])


def closed_keys(model: nw.Model, ev: nw.Evaluation, active: np.ndarray) -> set:
    """The identities of the closed contacts (overlap > 0) among the spheres where ``active``."""
    cs = ev.cs
    sel = (ev.gamma > 0) & active[cs.i] & active[cs.j]
    wsel = (ev.w_gamma > 0) & active[cs.wall_i]
    sub = nw.ContactSet(cs.i[sel], cs.j[sel], cs.shift[sel], cs.wall_i[wsel], cs.wall_kind[wsel])
    return sub.keys(model)


# ----------------------------------------------------------------- Newton
class _System:
    """The scaled residual and Jacobian of one inner solve (fixed candidate contacts and solved spheres)."""

    def __init__(self, model: nw.Model, cs: nw.ContactSet, active: np.ndarray, x0, T0, unknowns: str,
                 krylov: dict | None = None):
        self.model, self.cs, self.x0, self.T0 = model, cs, x0, T0
        pos, tem = nw.dof_layout(model, active)
        if unknowns == "heat":
            pos = -np.ones_like(pos)
        if unknowns == "mechanics":
            tem = -np.ones_like(tem)
        # renumber the remaining unknowns contiguously
        used = np.concatenate([pos[pos >= 0], tem[tem >= 0]])
        remap = -np.ones(max(int(used.max()) + 1, 1) if len(used) else 1, dtype=int)
        remap[np.sort(used)] = np.arange(len(used))
        self.pos = np.where(pos >= 0, remap[np.maximum(pos, 0)], -1)
        self.tem = np.where(tem >= 0, remap[np.maximum(tem, 0)], -1)
        self.size = len(used)
        self.col, self.row = nw.unknown_scales(model, self.pos, self.tem, self.size)
        self.with_T = unknowns != "mechanics"
        self._patterns: dict = {}
        # multigrid preconditioners (and whether they fail), reused across this system's Newton steps and, where
        # the caller passes its own dict, across the systems of one solve
        self._krylov: dict = {} if krylov is None else krylov

    def keys(self) -> np.ndarray:
        """A label per unknown, the same in any system of the model: sphere * 4 + axis (0-2) or 3 (T)."""
        if getattr(self, "_keys", None) is None:
            keys = np.empty(self.size, dtype=np.int64)
            i, ax = np.nonzero(self.pos >= 0)
            keys[self.pos[i, ax]] = 4 * i + ax
            (i,) = np.nonzero(self.tem >= 0)
            keys[self.tem[i]] = 4 * i + 3
            self._keys = keys
        return self._keys

    def state(self, z):
        return nw.scatter(self.model, z, self.pos, self.tem, self.x0, self.T0)

    def residual(self, z, derivatives=False):
        x, T = self.state(z)
        if derivatives and not self.with_T:
            derivatives = "stiffness"  # the temperature derivatives' central differences would go unused
        ev = nw.evaluate(self.model, self.cs, x, T, derivatives=derivatives)
        return self.row * nw.gather(self.model, ev, self.pos, self.tem, self.size), ev

    def hessian(self, ev):
        """The scaled Hessian of the energy, -jacobian(ev), of a mechanics system: assembled at every
        trust-region iteration, so by sphere blocks (``nw.BlockPattern``; the same numbers)."""
        if self.with_T:
            raise ValueError("hessian: only a mechanics system is the gradient of an energy")
        if self._patterns.get("blocks") is None:
            # the scale's sign makes the sums those of -J exactly (negating every term negates every sum)
            self._patterns["blocks"] = nw.BlockPattern(self.cs, self.pos, self.model.axes, self.size,
                                                       -float(self.row[0] * self.col[0]) if self.size else -1.0)
        return self._patterns["blocks"].matrix(ev)

    def jacobian(self, ev, geometric=True):
        pattern = self._patterns.get(geometric)
        if pattern is None:  # one pattern per candidate set (and variant)
            pattern = self._patterns[geometric] = nw.jacobian_pattern(
                self.model, ev, self.pos, self.tem, self.size, temperatures=self.with_T, geometric=geometric,
                row_scale=self.row, col_scale=self.col)
        return nw.jacobian(self.model, ev, self.pos, self.tem, self.size, temperatures=self.with_T,
                           geometric=geometric, pattern=pattern)


def _regularised_solve(J: sp.spmatrix, rhs: np.ndarray, sys: "_System | None" = None,
                       symmetric: bool = False) -> np.ndarray:
    """dz with (J - mu I) dz = rhs; J is the (negative semi-definite) force/heat Jacobian."""
    d = np.abs(J.diagonal())
    mu = REGULARISATION * (float(d.max()) if len(d) and d.max() > 0 else 1.0)
    A = -(J - mu * sp.identity(J.shape[0], format="csc"))  # positive: stiffness and conductance
    split, dim = None, 1
    if sys is not None:
        p, t = sys.pos[sys.pos >= 0], sys.tem[sys.tem >= 0]
        dim = len(sys.model.axes) if len(p) else 1
        if len(p) and len(t):
            split = (p, t)
    cache = sys._krylov.setdefault(symmetric, {}) if sys is not None else None
    return linalg.solve(A, -rhs, symmetric=symmetric, split=split, dim=dim, cache=cache,
                        keys=sys.keys() if sys is not None else None)


def _cap(sys: _System, dz: np.ndarray) -> float:
    """Largest step fraction that moves no centre by more than R/4 and no temperature by more than |dT|/2."""
    m = sys.model
    frac = 1.0
    p = sys.pos[sys.pos >= 0]
    if len(p):
        big = float(np.abs(dz[p]).max()) * m.ell
        limit = 0.25 * float(m.R_ref.min())
        if big > limit:
            frac = limit / big
    t = sys.tem[sys.tem >= 0]
    if len(t):
        big = float(np.abs(dz[t]).max()) * m.T_s
        limit = 0.5 * max(abs(m.dT), 1.0)
        if big > limit:
            frac = min(frac, limit / big)
    return frac


def _newton_step(sys: _System, ev: nw.Evaluation, r: np.ndarray, method: str, iterations: int,
                 norm: float) -> np.ndarray:
    """The (regularised) Newton step dz of the scaled residual r at ``ev``; ConvergenceError if singular."""
    try:
        return _regularised_solve(sys.jacobian(ev), -r, sys)
    except linalg.SingularMatrix as exc:
        raise ConvergenceError(f"{method}: singular Jacobian ({exc})", reason="singular", iterations=iterations,
                               residual=norm) from None


def newton(sys: _System, tol: float, max_iter: int, accept: float | None = None) -> tuple[np.ndarray, int, float]:
    """Newton with backtracking on the scaled residual; returns (z, iterations, max |r|).

    Iterates to ``tol``; a stall (no decrease, or the limit) at a residual
    within ``accept`` (default tol) still returns. Raises ConvergenceError otherwise.
    """
    accept = tol if accept is None else max(accept, tol)
    z = np.zeros(sys.size)
    r, ev = sys.residual(z, derivatives=True)
    norm = float(np.abs(r).max()) if len(r) else 0.0
    for it in range(1, max_iter + 1):
        if norm <= tol:
            return z, it - 1, norm
        dz = _newton_step(sys, ev, r, "newton", it, norm)
        t = _cap(sys, dz)
        phi = float(r @ r)
        for _ in range(30):
            r_new, ev_new = sys.residual(z + t * dz)
            phi_new = float(r_new @ r_new)
            if math.isfinite(phi_new) and phi_new <= (1 - 1e-4 * t) * phi:
                break
            t *= 0.5
        else:
            if norm <= accept:
                return z, it, norm
            raise ConvergenceError(f"newton: the line search found no decrease of the residual (at {norm:.3g})",
                                   reason="line search", iterations=it, residual=norm)
        z = z + t * dz
        r = r_new
        norm, before = float(np.abs(r).max()), norm
        if norm <= accept and norm > 0.25 * before:  # at the rounding floor: more digits are not there
            return z, it, norm
        if norm > tol:
            r, ev = sys.residual(z, derivatives=True)
    if norm <= accept:
        return z, max_iter, norm
    raise ConvergenceError(f"newton: no convergence in {max_iter} iterations (residual {norm:.3g} > tol {tol:.3g})",
                           reason="max_iter", iterations=max_iter, residual=norm)


def stiffness_eigen(model: nw.Model, ev: nw.Evaluation, sys: _System):
    """(lowest eigenvalue of the scaled stiffness / its largest diagonal, eigenvector), or (None, None)
    when there are more unknowns than ``STABILITY_MAX_DOF``."""
    pos = sys.pos
    size = int(pos.max()) + 1 if (pos >= 0).any() else 0
    if size == 0 or size > STABILITY_MAX_DOF:
        return None, None
    K = -nw.jacobian(model, ev, pos, -np.ones(model.n, int), size, temperatures=False)
    K = 0.5 * (K + K.T) / model.F_s * model.ell
    d = float(np.abs(K.diagonal()).max())
    if d == 0:
        return None, None
    geo = ev.F / np.where(ev.dist > 0, ev.dist, 1.0) * model.ell / model.F_s
    zmax = max(int(np.bincount(np.concatenate([ev.cs.i, ev.cs.j]), minlength=model.n).max()) if len(ev.cs.i) else 1, 1)
    shift = max(4 * zmax * (float(geo.max()) if len(geo) else 0.0), 1e-6 * d)
    try:
        lam, v = linalg.lowest_eigenvalue(K, shift)
    except Exception:  # ARPACK not converging says nothing about stability; no verdict then
        return None, None
    # v is over positions only; lift it into the unknowns of sys (zeros on temperatures)
    full = np.zeros(sys.size)
    full[pos[pos >= 0]] = v[pos[pos >= 0]] if sys.size == size else 0.0
    return lam / d, full


# ----------------------------------------------------------------- the outer loop
def search_margin(model: nw.Model) -> float:
    """Distance (m) within which a pair counts as a candidate contact: the Verlet skin of the solves."""
    return max(10 * model.ell, 0.01 * 2 * float(np.mean(model.R_ref)))


def minimise(model: nw.Model, x: np.ndarray, T: np.ndarray, movable: np.ndarray, gtol: float,
             max_iter: int) -> tuple[np.ndarray, int]:
    """Centres (m) minimising the elastic energy at frozen temperatures T (K); returns (x, iterations).

    The coordinates of the spheres where ``movable`` are the unknowns; the
    energy (J, scaled by F_s ell) is minimised by a trust-region Newton
    (scipy's ``trust-krylov``: the Lanczos subproblem solver of Gould et
    al., GLTR, on products with the full stiffness k_n n n^T - F/d
    (I - n n^T); 1,000 spheres: 295 iterations where Steihaug's truncated CG,
    ``trust-ncg``, takes 404, to the same minimum). Hertz's energy ~ max(gamma, 0)^(5/2) is C2
    in the positions, so contacts open and close smoothly inside the
    minimisation, and the trust region follows negative curvature out of
    saddles instead of being drawn to them (as Newton on the force balance
    is). Frictionless random packings have many soft and floppy modes: the
    trust region bounds the step along them where a line search on a
    Levenberg-Marquardt step would creep (hundreds of iterations).

    Contacts come from a Verlet list: the KD-tree search with
    ``MINIMISE_SKIN`` search margins as skin. Every evaluation at which some
    sphere has moved more than half the skin from the last search searches
    again there first, so no pair can have closed unseen and the function
    the minimiser sees is the exact energy throughout: the list is only an
    acceleration, and the minimisation is one uninterrupted trust-region
    run. (Restarting it at each new search instead, as before, cost hundreds
    of restarts at 10,000 spheres, 197 in its first three minutes: one sphere
    reaching the skin ended a run in which the packing as a whole had barely
    moved.) ``gtol``: bound on the 2-norm of the scaled force (the energy
    gradient, F_s units). Raises ConvergenceError.
    """
    from scipy.optimize import minimize

    skin = MINIMISE_SKIN * search_margin(model)
    energy_scale = model.F_s * model.ell
    reach = 0.5 * skin  # a sphere may move this far (m) from the last search before the list can miss a pair
    budget = min(MINIMISE_BUDGET * max_iter, MINIMISE_PER_SPHERE * model.n + MINIMISE_BASE)
    first = _System(model, nw.search(model, x, T, skin, movable), movable, x, T, "mechanics")
    if first.size == 0:
        return x, 0
    state = {"sys": first, "at": x, "z": None}
    moving = np.flatnonzero(movable)

    def at(z):  # residual and Hessian shared by fun and hessp at one point, on a list valid there
        if state["z"] is None or not np.array_equal(state["z"], z):
            xz, _ = first.state(z)
            if float(np.sqrt(((xz[moving] - state["at"][moving]) ** 2).sum(axis=1)).max()) > reach:
                # z stays relative to the first state: only the candidate pairs change
                state["sys"] = _System(model, nw.search(model, xz, T, skin, movable), movable, x, T, "mechanics")
                state["at"] = xz
            g, ev = state["sys"].residual(z, derivatives=True)
            state.update(z=z.copy(), g=g, ev=ev, H=None)
        return state

    def fun(z):
        if not np.all(np.isfinite(z)):  # a failed subproblem solve: reject the trial, shrink the region
            return math.inf, np.zeros_like(z)
        c = at(z)
        return c["ev"].energy / energy_scale, -c["g"]

    def hessp(z, v):
        c = at(z)
        if c["H"] is None:
            c["H"] = c["sys"].hessian(c["ev"])
        return c["H"] @ v

    # the trust region bounds the whole step's 2-norm; bounding it by one sphere's skin would make the steps
    # of N spheres moving together sqrt(N) times too short (100 times at N = 10,000)
    widest = 0.5 * reach / model.ell * math.sqrt(max(len(moving), 1))
    # the subproblem solver can overflow on a nearly singular Hessian: that trial is non-finite, ``fun``
    # rejects it and the region shrinks, so numpy's warning about it is noise
    with np.errstate(over="ignore", invalid="ignore"), linalg.one_blas_thread():
        res = minimize(fun, np.zeros(first.size), jac=True, hessp=hessp, method=MINIMISER,
                       options={"gtol": gtol, "maxiter": budget, "initial_trust_radius": min(1.0, 0.25 * widest),
                                "max_trust_radius": widest})
    x_min, _ = first.state(res.x)
    g = float(np.linalg.norm(at(res.x)["g"]))
    # the trust region ends "failing to predict improvement" once energy differences reach rounding (a
    # nearly open packing: tiny energies against F_s ell): the gradient, not the message, says whether it is
    # at a minimum, to the accuracy the coupled Newton that follows needs
    if res.success or g <= max(gtol, STALLED):
        return x_min, int(res.nit)
    raise ConvergenceError(f"energy minimisation: {res.message} (scaled force {g:.3g})", reason="max_iter",
                           iterations=int(res.nit), residual=g)


def mechanical_temperatures(model: nw.Model, T: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The temperatures (K) the mechanics sees: the solved spheres' own, the unsolved ones' at their smallest
    radius (``Model.unsolved_temperatures``: the verifier's convention for spheres that have no temperature)."""
    return model.judged_temperatures(T, active)



LOOSE = ("no closed load path: the packing is loose at this strain (with every sphere free and at its largest "
         "radius between the wall temperatures, minimising the elastic energy leaves no force on the hot wall)")


LETS_GO = ("no closed load path at the temperatures of the solve: minimising the elastic energy there lets every "
           "sphere go (at its largest radii the packing would carry load; it opens as it cools)")


def clear_unsolved(model: nw.Model, x: np.ndarray, T: np.ndarray, active: np.ndarray,
                   passes: int = CLEAR_PASSES) -> np.ndarray:
    """Centres (m) with each unsolved sphere moved out of the overlaps it still has (T: K; the unsolved
    spheres at their smallest radius).

    A sphere not joined to the walls carries nothing, and any place in its
    cage is its equilibrium; the minimisation leaves it touching a neighbour
    by the overlap its stopping tolerance allows (a random packing without
    expansion: 4e-12 m, 2.5e-8 N, but 8e-5 W of heat from a solved sphere at
    354 K into the rattler, which is held at its smallest radius). Moving it
    out along the contact normals places it where the exact minimisation
    would (a rattler touches nothing); the solved spheres are not moved. Overlaps that the
    passes do not clear are left for the verifier to judge.
    """
    if active.all():
        return x
    x = x.copy()
    axes = list(model.axes)
    for _ in range(passes):
        ev = nw.evaluate(model, nw.search(model, x, T, 0.0), x, T)
        cs = ev.cs
        closed = ev.gamma > 0
        ui, uj = closed & ~active[cs.i], closed & ~active[cs.j]
        wall = (ev.w_gamma > 0) & ~active[cs.wall_i]
        if not (ui.any() or uj.any() or wall.any()):
            break
        # past the contact by a hair: exactly the overlap would leave it touching by rounding
        step = np.zeros_like(x)
        share = np.where(ui & uj, 0.5, 1.0) * ev.gamma * CLEAR_FACTOR
        np.add.at(step, cs.i[ui], -(share[ui, None] * ev.n[ui]))
        np.add.at(step, cs.j[uj], share[uj, None] * ev.n[uj])
        np.add.at(step, cs.wall_i[wall], 0.5 * CLEAR_FACTOR * ev.w_gamma[wall, None] * ev.w_normal[wall])
        x[:, axes] += step[:, axes]
    return x


def prove_loose(model, x, tol, max_iter):
    """(relaxed centres, loose): minimise the energy with every sphere free and every radius at its largest.

    Temperatures stay between the wall temperatures, and a radius is linear
    in T, so each sphere is largest at one of them. If no chain of contacts
    above grazing (``grazing_overlap``) joins the walls even then, no
    temperature field makes it carry load: "loose" is then a fact, not a
    guess from a failed solve.
    """
    T_big = model.radius_extreme_temperatures(largest=True)
    x, _ = minimise(model, x, T_big, np.ones(model.n, bool), MINIMISED, max_iter)
    ev = nw.evaluate(model, nw.search(model, x, T_big, 0.0), x, T_big)
    # load is what the solve resolves: spheres left on the hot wall by grazing overlaps (1e-13 m, 1e-10 N on a
    # relaxed random packing that does not reach it) carry nothing, and counting them sent the solve on to a
    # load path that wall_connected, with the same bound, could not find. A loaded saddle counts as load: the
    # frictionless sc and bcc lattices carry load only on saddles, which the solver reports (with a warning),
    # and leaving it downhill here called them loose
    return x, not walls_joined(model, ev, grazing_overlap(model, tol))


def _load_path(model, x, T, tol, max_iter, method, iterations, span: bool = False) -> np.ndarray:
    """The spheres joined to the walls at (x, T); ContactLost (said why) when there are none, or with
    ``span`` when no chain of contacts joins the cold wall to the hot one (spheres left resting on one wall by
    grazing overlaps carry nothing)."""
    ev = nw.evaluate(model, nw.search(model, x, T, 0.0), x, T)
    gmin = grazing_overlap(model, tol)
    keep = wall_connected(model, ev, gmin)
    if not keep.any() or (span and not walls_joined(model, ev, gmin)):
        _, loose = prove_loose(model, x, tol, max_iter)
        if loose:
            raise ContactLost(LOOSE, method=method, iterations=iterations, loose=True)
        raise ContactLost(LETS_GO, method=method, iterations=iterations, lets_go=True)
    return keep


def lowest_mode(model: nw.Model, x: np.ndarray, T: np.ndarray, active: np.ndarray):
    """``stiffness_eigen`` at centres x (m) and frozen temperatures T (K; the unsolved spheres at their smallest
    radius) over the solved spheres ``active``, on the closed contacts only.

    The one place the stability eigenvalue is computed: ``leave_saddle`` at the end of the inner solve and
    ``stability`` after it build the same matrix and the same shift-invert (the shift counts the contacts per
    sphere, so a candidate list with open pairs would give an eigenvalue equal only to ARPACK's tolerance),
    which lets the answer carry the value and the check skip a second solve of the same eigenproblem."""
    if int(np.count_nonzero(active)) * len(model.axes) > STABILITY_MAX_DOF:
        return None, None  # too large to check (stiffness_eigen's bound), known before a search and an evaluation
    cs = nw.search(model, x, T, 0.0, active)
    sys = _System(model, cs, active, x, T, "mechanics")
    return stiffness_eigen(model, nw.evaluate(model, cs, x, T, derivatives=True), sys)


def leave_saddle(model: nw.Model, x: np.ndarray, T: np.ndarray, active: np.ndarray):
    """(centres (m) a step downhill from x along the most negative curvature of the stiffness at frozen T
    (K), or None when x is stable; the lowest eigenvalue there, ``stiffness_eigen``'s, None when too large to
    check: ``STABILITY_MAX_DOF``)."""
    lam, v = lowest_mode(model, x, T, active)
    if lam is None or lam >= UNSTABLE:
        return None, lam
    # the trial steps move spheres by up to 0.05 R: their energies need the candidate pairs as well
    cs = nw.search(model, x, T, search_margin(model), active)
    sys = _System(model, cs, active, x, T, "mechanics")
    ev = nw.evaluate(model, cs, x, T)
    # the energy falls to second order either way along v: take the lower of the two sides
    best = None
    for sign in (1.0, -1.0):
        for step in (1.0, 0.3, 0.1, 0.03):
            zt = sign * step * v * (0.05 * float(model.R_ref.min()) / model.ell)
            energy = sys.residual(zt)[1].energy
            if energy < ev.energy and (best is None or energy < best[0]):
                best = (energy, zt)
                break
    return (None if best is None else sys.state(best[1])[0]), lam


#: Saddles left by ``relaxed_newton`` before its answer goes to the stability check as it is.
MAX_ESCAPES = 3


def relaxed_newton(model, active, x, T, tol, max_iter, method="staggered"):
    """Coupled Newton with the mechanics re-minimised after every step; returns (x, T, active, iterations,
    the lowest stiffness eigenvalue at (x, T, active) as ``stability`` gives it, or None when not computed).

    At frozen temperatures the mechanical equilibrium is a minimum of the
    elastic energy (``minimise``), which finds a stable one from far away;
    but the coupling through expansion is strong (alpha dT ~ 3e-3 R against
    overlaps ~ 1e-2 R, and the heat crosses the few wall contacts of a
    random packing, whose conductance the temperatures themselves change):
    alternating minimisation and a heat solve oscillates. So this is Newton
    on the heat balance with the positions eliminated by the minimisation:

    1. minimise the energy at the current temperatures (every sphere movable,
       so that rattlers are pushed out of contact rather than frozen into
       their neighbours' way; unsolved ones at their smallest radius);
    2. take the coupled Newton step (positions and temperatures of the solved
       spheres, the full Jacobian: it carries the mechanics' response to T);
    3. re-minimise from the stepped state and accept the step if the coupled
       residual fell, else halve it;
    4. below a coupled residual of ``POLISH`` plain coupled Newton finishes
       (it converges quadratically there, and the minimum is stable).
    """
    everyone = np.ones(model.n, bool)
    margin = search_margin(model)
    x, its = minimise(model, x, mechanical_temperatures(model, T, active), everyone, MINIMISED, max_iter)
    norm, escapes = math.inf, 0
    krylov: dict = {}
    farthest = []  # each step's first (full) trial, minimised: where the coupled direction leads
    for _ in range(max_iter):
        active = _load_path(model, x, mechanical_temperatures(model, T, active), tol, max_iter, method, its)
        full = _System(model, nw.search(model, x, T, margin, active), active, x, T, "coupled", krylov)
        r, ev = full.residual(np.zeros(full.size), derivatives=True)
        norm = float(np.abs(r).max()) if len(r) else 0.0
        if norm <= POLISH:
            z, k, _ = newton(full, TIGHTER * tol, max_iter, accept=tol)
            x, T = full.state(z)
            its += k
            if escapes >= MAX_ESCAPES:  # out of escapes: the stability check reports it
                return x, T, active, its, None
            left, lam = leave_saddle(model, x, mechanical_temperatures(model, T, active), active)
            if left is None:  # stable, or no step downhill: the answer, with the eigenvalue just computed
                return x, T, active, its, lam
            # Newton landed on a saddle of the energy (a minimisation stops at any point of zero force): leave
            # it downhill along its negative curvature, minimise, and take up the coupled steps again
            escapes += 1
            x, k = minimise(model, left, mechanical_temperatures(model, T, active), everyone, MINIMISED, max_iter)
            its += k
            continue
        dz = _newton_step(full, ev, r, method, its, norm)
        t = _cap(full, dz)
        last = None  # the last trial's (stepped, minimised) centres
        for halving in range(8):
            xt, Tt = full.state(t * dz)
            stepped = xt
            if last is not None:
                # start from the last trial's minimum, moved back by the part of the step this one does not take:
                # what made that trial relax (a new solved set changes the radii of the spheres the mechanics
                # holds at their smallest radius) is the same here, and each trial at 10,000 spheres spent 350
                # iterations, 25 s, relaxing it again from the stepped centres
                xt = last[1] + (xt - last[0])
            xt, k = minimise(model, xt, mechanical_temperatures(model, Tt, active), everyone, MINIMISED, max_iter)
            last = (stepped, xt)
            if halving == 0:
                farthest.append((xt, Tt))
            its += k + 1
            trial = _System(model, nw.search(model, xt, Tt, margin, active), active, xt, Tt, "coupled")
            rt, _ = trial.residual(np.zeros(trial.size))
            if len(rt) and float(np.abs(rt).max()) < norm:
                break
            t *= 0.5
        else:
            # steps towards temperatures at which the packing lets go (cooling it below its strain) cannot
            # lower the residual: that is a lost load path, and _load_path says so (ContactLost). The full step
            # of an earlier iteration may be the one that let go, a shorter one having been accepted (an fcc
            # lattice cooled past its strain then stalls at a residual of 5e-3, the mechanics undoing each
            # step); and the minimiser may leave the let-go spheres on the cold wall by overlaps just above
            # grazing (1.8e-12 m against 1.1e-12 m, which side depending on rounding), so the test is that no
            # chain of contacts joins the walls
            for xf, Tf in reversed(farthest):
                _load_path(model, xf, mechanical_temperatures(model, Tf, active), tol, max_iter, method, its,
                           span=True)
            raise ConvergenceError(f"{method}: no step of the coupled Newton direction lowers the residual "
                                   f"(at {norm:.3g})", reason="line search", iterations=its, residual=norm)
        x, T = xt, Tt
    raise ConvergenceError(f"{method}: no convergence in {max_iter} steps (residual {norm:.3g})", reason="max_iter",
                           iterations=its, residual=norm)


def _inner(model, cs, active, x, T, method, tol, max_iter, notes):
    """One solve on the candidate contacts ``cs``; returns (x, T, active, cs, iterations, the lowest stiffness
    eigenvalue at the answer if the solve computed it, else None)."""
    if method == "staggered":
        x, T, active, k, lam = relaxed_newton(model, active, x, T, tol, max_iter, method)
        return x, T, active, nw.search(model, x, T, search_margin(model), active), k, lam
    sys = _System(model, cs, active, x, T, "coupled")
    z, k, _ = newton(sys, TIGHTER * tol, max_iter, accept=tol)
    x, T = sys.state(z)
    return x, T, active, cs, k, None


def solve_network(model: nw.Model, x: np.ndarray, T: np.ndarray, method: str, tol: float, max_iter: int,
                  notes: list) -> Answer:
    """Solve on a contact set that the KD-tree search confirms at the answer (module docstring, 1-2)."""
    margin = search_margin(model)
    iterations = 0
    gmin = grazing_overlap(model, tol)
    ev = nw.evaluate(model, nw.search(model, x, T, 0.0), x, T)
    active = wall_connected(model, ev, gmin)
    last, restarted = None, False
    for outer in range(MAX_OUTER):
        if not active.any():
            # the start joins nothing to the walls; that is a verdict only if the minimised packing agrees
            x_free, loose = prove_loose(model, x, tol, max_iter)
            if loose:
                raise ContactLost(LOOSE, method=method, iterations=iterations, loose=True)
            if restarted:
                # the solve let go of the loaded minimum once already, and the passes would only go back to it
                # (120 relaxed random spheres at dT = 0: "the contact set did not settle" in 12 such passes)
                raise ContactLost("no closed load path: from the loaded minimum of the packing at its largest radii "
                                  "the solve lets every sphere go, twice (a barely jammed packing: that minimum is "
                                  "not held at the temperatures of the solve)", method=method,
                                  iterations=iterations)
            restarted = True
            # it holds with every sphere at its largest, not at the start's temperatures: start there, loaded,
            # and let the heat balance decide whether it cools out of contact (from the start's temperatures
            # a cooled lattice has no load path to solve on: 'no sphere joined', where the answer is ContactLost)
            # not loose means a chain above grazing joins the walls at (x_free, T): some sphere is connected
            x, T = x_free, model.radius_extreme_temperatures(largest=True)
            active = wall_connected(model, nw.evaluate(model, nw.search(model, x, T, 0.0), x, T), gmin)
        cs = nw.search(model, x, T, margin, active)
        x, T, active, cs, k, lam = _inner(model, cs, active, x, T, method, tol, max_iter, notes)
        iterations += k
        # unsolved spheres at their smallest radius, as the verifier sees them: judged larger, a sphere dropped
        # for grazing contacts would grow back into them and be solved again, pass after pass
        Tv = mechanical_temperatures(model, T, active)
        ev = nw.evaluate(model, nw.search(model, x, Tv, 0.0), x, Tv)
        new_active = wall_connected(model, ev, gmin)
        missing = closed_keys(model, ev, active) - cs.keys(model)
        # a sphere held only by grazing contacts can still flip (its radius cannot: unsolved it is at its
        # smallest): solved, the minimisation moves it out of them and it is dropped; dropped, the next
        # minimisation moves it back, and the inner solve, which finds the load path afresh, solves it again.
        # The same pair of sets twice is that cycle;
        # the inner solve's answer, with the sphere solved, balances every sphere (its grazing contacts carry
        # less than the solve resolves), so it is the answer, provided that it carries load and only drops spheres
        # (a cycle through a state with no load path is the solve failing, which continuation then takes up)
        cycle = (active.tobytes(), new_active.tobytes())
        flipping = (cycle == last and not (new_active & ~active).any() and new_active.any()
                    and walls_joined(model, ev, gmin))
        if not missing and (np.array_equal(new_active, active) or flipping):
            # lam is this pass's, at this x and active; clearing moves only unsolved spheres, which the stiffness
            # leaves out (an earlier pass's value, at another state, never reaches here)
            x = clear_unsolved(model, x, Tv, active)
            return Answer(x=x, T=np.where(active, T, np.nan), active=active, iterations=iterations, method=method,
                          notes=notes, min_eigenvalue=lam)
        last, active = cycle, new_active
    raise ConvergenceError(f"{method}: the contact set did not settle in {MAX_OUTER} search-and-solve passes",
                           reason="contact set", iterations=iterations)


# ----------------------------------------------------------------- stability
def _eigenvalue(model: nw.Model, answer: Answer) -> float | None:
    """The answer's lowest stiffness eigenvalue: the inner solve's own check at that state when it made one
    (staggered: ``leave_saddle``), else ``stability``'s."""
    return answer.min_eigenvalue if answer.min_eigenvalue is not None else stability(model, answer)


def stability(model: nw.Model, answer: Answer) -> float | None:
    """Lowest eigenvalue of the stiffness at frozen temperatures over the solved spheres, relative to the
    largest diagonal entry (zero modes give ~0); None when the packing is too large to check."""
    lam, _ = lowest_mode(model, answer.x, mechanical_temperatures(model, answer.T, answer.active), answer.active)
    return lam


#: A relative eigenvalue below this is a negative stiffness, not rounding of a zero mode.
UNSTABLE = -1e-8


# ----------------------------------------------------------------- chains (auto)
def chain_columns(scene, model: nw.Model) -> list[np.ndarray] | None:
    """The columns of an sc lattice that are independent chains, bottom to top, or None.

    They are when the lattice has one material per column and a clearance
    wider than the largest thermal growth between the wall temperatures
    (temperatures stay between them), so no side contact can close.
    """
    spec = scene.spec
    if spec.get("lattice") != "sc" or not spec.get("clearance", 0) > 0:
        return None
    nx, ny, nz = spec["cells"]
    p = model.packing
    col = np.arange(p.n) % (nx * ny)
    if not np.all(p.material == p.material[col]):
        return None
    grown = max(float(np.max(model.radii(np.full(p.n, t)))) for t in (model.t_cold, model.t_hot, model.t_ref))
    lateral = 2 * spec["radius"] * (1 + spec["clearance"])
    if not 2 * grown < lateral:
        return None
    return [np.flatnonzero(col == c) for c in range(nx * ny)]


def solve_as_chains(scene, model: nw.Model, columns: list[np.ndarray], opts: dict) -> Answer:
    """Each column by the chain solver (``thermoopt.solve`` on a chain Scene); identical columns once."""
    from ..scene import Scene
    from ..solve import solve

    p = model.packing
    x = np.array(p.centres, dtype=float)
    T = np.empty(p.n)
    load = {"strain": scene.strain, "t_cold": scene.t_cold, "t_hot": scene.t_hot, "t_ref": scene.t_ref,
            "h_cold": _h(scene.h_cold), "h_hot": _h(scene.h_hot)}
    done: dict = {}
    iterations, methods = 0, set()
    for idx in columns:
        mats = [p.materials[m] for m in p.material[idx]]
        key = (tuple(p.radii[idx]), tuple(p.material[idx]))
        if key not in done:
            data = {"chain": {"n": len(idx), "radius": [float(r) for r in p.radii[idx]],
                              "materials": [{"E": m.E, "nu": m.nu, "k": m.k, "alpha": m.alpha, "name": m.name}
                                            for m in mats]},
                    "load": load, "solve": {"method": "auto", "tol": min(opts["tol"], 1e-10)},
                    "model": {"contact": scene.contact}}
            r = solve(Scene.from_dict(data))
            done[key] = r
            iterations += r.iterations
            methods.add(r.method)
        r = done[key]
        x[idx, 2] = r.quantities["x"]
        T[idx] = r.quantities["T"]
    return Answer(x=x, T=T, active=np.ones(p.n, bool), iterations=iterations,
                  method="auto:chains", model_kind="chains")


def _h(v: float):
    return "inf" if math.isinf(v) else v


# ----------------------------------------------------------------- methods, continuation
def _fill_T(model: nw.Model, x: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Temperatures with the unsolved (NaN) ones replaced by the linear profile between the walls."""
    lin = model.t_cold + model.dT * np.clip(x[:, 2] / model.H, 0, 1)
    return np.where(np.isfinite(T), T, lin)


def _attempt(scene, model, x, T, opts, order):
    """The first of the methods in ``order`` whose answer is stable (else the last answer, flagged)."""
    last_exc, unstable = None, None
    for m in order:
        try:
            a = solve_network(model, x, T, m, opts["tol"], opts["max_iter"], [])
        except NoEquilibrium as exc:
            last_exc = exc
            continue
        lam = a.min_eigenvalue = _eigenvalue(model, a)
        if lam is None or lam >= UNSTABLE:
            return a
        unstable = a
    if unstable is not None:
        return _leave_saddle(model, unstable, opts) or unstable
    raise last_exc


#: Size of the push off a saddle, relative to the smallest radius: far above the solve's resolution, a tenth
#: of the overlaps at strain 0.005 (an fcc lattice at strain 0.03 needs more than 1e-4 R to leave its saddle).
SADDLE_PUSH = 1e-3


def _leave_saddle(model: nw.Model, saddle: Answer, opts: dict) -> Answer | None:
    """A stable equilibrium next to an unstable one, or None.

    Newton on the force balance converges to saddles as readily as to
    minima. A compressed fcc lattice, solved from its affine start, ends on
    one whose in-plane contacts stay just open; pushed a thousandth of a
    radius along the negative curvature (either way) or, where that leads
    back (fcc at strain 0.01), along a fixed pseudo-random lateral direction,
    Newton finds the stable state next to it, with those contacts closed and
    the same wall force.
    Where no such state exists (the frictionless sc and bcc lattices, whose stable
    states have collapsed: docs/packings.md) the saddle is reported, with
    its warning.
    """
    T = _fill_T(model, saddle.x, saddle.T)
    cs = nw.search(model, saddle.x, T, search_margin(model), saddle.active)
    sys = _System(model, cs, saddle.active, saddle.x, T, "mechanics")
    _, v = stiffness_eigen(model, nw.evaluate(model, cs, saddle.x, T, derivatives=True), sys)
    pushes = []
    if v is not None and np.abs(v).max() > 0:
        dx = sys.state(v)[0] - saddle.x
        pushes += [dx, -dx]
    # the lowest mode alone can lead back (an fcc lattice at strain 0.01): a fixed pseudo-random lateral push too
    lateral = np.zeros(3)
    lateral[[a for a in model.axes if a != 2]] = 1.0
    pushes.append(np.random.default_rng(0).standard_normal(saddle.x.shape) * lateral)  # seeded: reproducible
    size = SADDLE_PUSH * float(model.R_ref.min())
    for push in pushes:
        x = saddle.x + push * (size / float(np.abs(push).max()))
        try:
            a = solve_network(model, x, T, "newton", opts["tol"], opts["max_iter"], [])
        except NoEquilibrium:
            continue
        lam = _eigenvalue(model, a)
        if lam is not None and lam >= UNSTABLE:
            a.min_eigenvalue = lam
            a.iterations += saddle.iterations
            return a
    return None


def run(scene, model: nw.Model, opts: dict, guess=None) -> Answer:
    """Solve a packing scene by ``opts['method']`` (auto, newton, staggered) with continuation as asked."""
    method = opts["method"]
    if method == "auto" and guess is None:
        columns = chain_columns(scene, model)
        if columns is not None:
            try:
                return solve_as_chains(scene, model, columns, opts)
            except NoEquilibrium:
                pass  # the network solver decides
    if method == "auto":
        # a lattice starts at (or next to) its equilibrium, where coupled Newton converges in a few steps;
        # a random packing compressed affinely is far from it (spheres move by many overlap scales and
        # the stiffness is indefinite there), where Newton wanders: minimise the energy first, and only
        # that (coupled Newton from the affine start of 1,000 random spheres: 25 steps of 15 s, no answer)
        order = ["newton", "staggered"] if scene.spec.get("lattice") else ["staggered"]
    else:
        order = [method]
    x, T = start_state(model) if guess is None else guess
    T = _fill_T(model, x, T)
    mode = opts["continuation"]
    path = "strain" if mode == "strain" else ("dT" if mode in ("auto", "dT") and scene.dT != 0 else None)
    proven = None  # the direct solve's proof that the packing is loose, which a path only locates
    lets_go = None  # its finding that the energy minimum at the scene's temperatures carries nothing
    try:
        return _attempt(scene, model, x, T, opts, order)
    except ContactLost as exc:
        if path is None:
            raise
        first, proven = "contact lost", (exc if exc.info.get("loose") else None)
        lets_go = exc if exc.info.get("lets_go") else None
    except ConvergenceError as exc:
        if path is None:
            raise
        first = str(exc)
    try:
        return _follow_path(scene, model, opts, order, path, first)
    except ConvergenceError as exc:
        # loose at the scene's largest radii is a verdict on the scene; the path would have located where it
        # opens, and failing to is no answer (a random packing 2 % too tall for its walls: a minimisation
        # creeping to its budget on the strain path)
        if proven is not None:
            raise proven from None
        if exc.info.get("saddle") and (lets_go is not None or exc.info.get("let_go")):
            # the stable state at the scene's temperatures (or just beyond the path's end) carries nothing, and
            # the loaded states the path followed are unstable: no equilibrium a real packing could hold carries
            # load there (a frictionless bcc lattice between side walls cooled at strain 0.002: saddles from
            # dT = 0, ending at 227.5 K). Which minimisation lets go depends on the rounding: at the scene's
            # temperatures one may end in a failed line search where the minimisations from the saddles let go
            if lets_go is None:
                lets_go = (f"minimising the elastic energy from the followed state at {exc.info['let_go']} lets "
                           f"every sphere go")
            raise ContactLost(f"no stable loaded equilibrium found: {lets_go}; the loaded equilibria followed "
                              f"from dT = 0 are unstable (saddles of the energy, lowest stiffness eigenvalue "
                              f"{exc.info['min_eigenvalue']:.3g} of its largest diagonal entry) and end at "
                              f"{exc.info['stopped_at']} (F = {exc.info['force']:.4g} N): {exc}",
                              method="continuation", iterations=exc.info.get("iterations"), unstable_path=True,
                              stopped_at=exc.info["stopped_at"]) from None
        raise


def _follow_path(scene, model: nw.Model, opts: dict, order: list[str], path: str, first: str) -> Answer:
    """The continuation ``path`` (strain or dT) after a direct solve that failed with ``first``."""
    if path == "strain":
        a = continuation_strain(scene, opts, order)
        a.notes.append(f"direct solve failed ({first}); continued in strain from a larger one")
    else:
        try:
            a = continuation_dT(scene, opts, order)
        except ContactLost as exc:
            # loose at dT = 0 is loose at the scene's largest radii too unless heating makes some sphere larger
            # (cooled scenes: their largest radii are t_cold's, and the verdict stands)
            if not exc.info.get("path_start") or np.all(model.radius_extreme_temperatures(largest=True)
                                                        == scene.t_cold):
                raise
            # loose at dT = 0, a packing that the scene's heating closes has no dT path to follow: follow the
            # strain at the scene's temperatures instead (120 relaxed random spheres at strain 0.005: loose at
            # 300 K, loaded at 500 K, where the direct solve's minimisation creeps to its budget)
            a = continuation_strain(scene, opts, order)
            a.notes.append(f"direct solve failed ({first}) and the packing is loose at dT = 0; continued in "
                           f"strain from a larger one")
            return a
        a.notes.append(f"direct solve failed ({first}); continued in dT from dT = 0")
    return a


def hot_wall_force(model: nw.Model, answer: Answer) -> float:
    """Total force (N) on the hot wall at a solved state."""
    T = _fill_T(model, answer.x, answer.T)
    cs = nw.search(model, answer.x, T, 0.0, answer.active)
    ev = nw.evaluate(model, cs, answer.x, T)
    return float(ev.w_F[np.asarray(model.walls, dtype=object)[cs.wall_kind] == "hot"].sum())


def continuation_dT(scene, opts: dict, order: list[str]) -> Answer:
    """Follow t_hot from t_cold (dT = 0) to the scene's, halving the step on failure.

    A path that stops where the hot-wall force is running out is a lost load
    path: ContactLost saying at which t_hot it opens and which contacts open
    first (``_opening``); one that stops with load to spare is the solver's
    failure (ConvergenceError).
    """
    return _follow(scene, opts, order, lambda s: build_model(scene, t_hot=scene.t_cold + s * scene.dT),
                   lambda s: scene.t_cold + s * scene.dT, ("t_hot", " K"), "dT")


def continuation_strain(scene, opts: dict, order: list[str]) -> Answer:
    """Follow the strain from a well-closed one down to the scene's (steps halved on failure, as for dT).

    The start strain is twice the scene's plus twice the largest thermal
    shrinkage below t_ref (capped at 0.5), where every contact of a lattice
    is closed; each step starts from the previous answer with its z scaled
    to the new wall gap (the affine predictor).
    """
    shrink = float(np.max(np.abs(scene.packing.per_particle("alpha")))) * max(0.0, scene.t_ref - min(
        scene.t_cold, scene.t_hot))
    start = min(0.5, 2 * scene.strain + 2 * shrink + 1e-3)
    strain = lambda s: start + s * (scene.strain - start)
    return _follow(scene, opts, order, lambda s: build_model(scene, strain=strain(s)), strain, ("strain", ""),
                   "strain")


#: Smallest continuation step (a fraction of the path) before a path is given up.
MIN_STEP = 1 / 64
#: Once the hot-wall force falls (below LOSS_NEAR of its start), the path approaches the opening that its
#: extrapolation predicts by halving the distance to it, down to OPENING_GAP (a fraction of the path); then
#: one step beyond it either fails (the load path is lost there) or not (a contact closed in time). Steps
#: past the predicted opening would only fail, and a failed attempt costs ten solved ones.
#: The approach also ends where the force is down to OPENING_FORCE of its start: below, the solver's relative
#: tolerance meets the rounding of forces 1e4 times below the scale, and the extrapolation over the
#: remaining (F/F0)^(2/3) = 2e-3 of the last step is exact to far better than the step.
LOSS_NEAR, OPENING_GAP, OPENING_FORCE = 1.0, 1e-7, 1e-4
#: A path whose solves fail once its hot-wall force is below LET_GO of its start, still falling and
#: extrapolated to zero before the path's end, is letting go: a disordered network does not open contact by
#: contact, as the per-contact extrapolation of ``_opening`` assumes, but in rearrangements that the solver
#: cannot follow into an unloaded packing (120 relaxed random spheres cooled at strain 0.002, from process to
#: process: the last solved state carried 1e-4 to 1.1e-3 of the start's force, 0.3-1 K before the extrapolated
#: opening and 4 K before the scene's t_hot).
LET_GO = 1e-2
#: Stalls of one path at which it tries the equilibrium found from the affine start (``_follow``).
MAX_BRANCHES = 2
#: The bracket (a fraction of the path) to which the path closes in on its nearest failure once minimising from
#: the followed state, continued, has let every sphere go. MIN_STEP alone gave such paths up too early: 120 relaxed
#: random spheres cooled at strain 0.002 stopped at 260.9 K with 73 N (1.6 K steps failing, a ConvergenceError);
#: closing in, the path follows the load down to 0.6 N and locates the opening at 213.4 K. A bracket that closes
#: with load on the packing is a snap-through (``_follow``: "the packing collapses between ...").
COLLAPSE_STEP = MIN_STEP / 64


def _follow(scene, opts: dict, order: list[str], model_at, value_at, label: tuple, name: str) -> Answer:
    """Continuation from model_at(0) to model_at(1) (the scene): the shared stepping of both paths.

    ``value_at(s)``: the followed parameter at s; ``label``: its (name, unit) for messages.
    """
    model0 = model_at(0.0)
    x, T = start_state(model0)
    try:
        a = _attempt(scene, model0, x, T, opts, order)
    except ContactLost as exc:
        exc.info["path_start"] = True  # a verdict on where the path starts, not on the scene
        raise
    F0 = F = hot_wall_force(model0, a)
    s, ds, m_a = 0.0, 0.25, model0
    last = None  # (s, model, answer, F) of the solved state before a
    frac = 0.5  # of the distance to an extrapolated opening, per approach step
    branched = 0  # stalls at which the path has tried an equilibrium of another branch (MAX_BRANCHES at most)
    path_notes: list[str] = []  # what the path did that its answer should say (each step's answer is new)
    fresh_failures: list = []  # (path fraction, error) of each solve from the affine start that failed
    let_go_at = None  # path fraction of the latest failure from the followed state that let every sphere go
    fail_at = None  # once it has: the nearest failure beyond the followed state, which the path closes in on
    failed_last = False  # whether the last attempt failed (then the next one bisects; after a success it retries)
    while s < 1.0:
        s_next = min(1.0, s + ds)
        near = _opening_s(last, (s, F), F0)
        approach = beyond = False
        if near is not None and near < s_next:
            # equilibria exist short of the opening: approach it, and probe just beyond once there
            approach, beyond = True, near - s < OPENING_GAP or F < OPENING_FORCE * F0
            s_next = min(1.0, near + (near - s)) if beyond else s + frac * (near - s)
        if fail_at is not None and not beyond:
            # failures are not monotone (one from a state far back may not fail from a nearer one): after a
            # success retry the nearest failure, after a failure bisect towards it
            s_next = min(s_next, 0.5 * (s + fail_at) if failed_last else fail_at)
        m = model_at(s_next)
        x = np.array(a.x)
        x[:, 2] *= m.H / m_a.H  # affine predictor when the wall gap changes (strain continuation)
        T = a.T if m_a.dT == 0 else m.t_cold + (a.T - m_a.t_cold) * (m.dT / m_a.dT)  # profile onto the new walls
        try:
            b = _attempt(scene, m, x, _fill_T(m, x, T), opts, order)
        except NoEquilibrium as exc:
            failed_last = True
            if isinstance(exc, ContactLost) and not beyond:
                # minimising from the followed state, continued, freed every sphere short of any opening the path
                # predicts: the path closes in on where (``COLLAPSE_STEP``), and the branch may end in a collapse
                let_go_at = s_next
                if fail_at is None:
                    fail_at = s_next
            if fail_at is not None and not beyond:
                fail_at = min(fail_at, s_next)
                if fail_at - s > COLLAPSE_STEP:
                    continue
            elif approach and not beyond:
                frac /= 2  # the opening comes earlier than extrapolated: shorter approach steps
                if frac >= MIN_STEP:
                    continue
            elif not approach:
                ds /= 2
                if ds >= MIN_STEP:
                    continue
            # a collapse: the followed equilibrium is not found beyond s (bracketed to COLLAPSE_STEP), and from
            # it, continued to a point beyond s (within a step, or short of the opening being approached), the
            # minimisation frees every sphere. Not from a saddle, which is no state a packing holds: run() says
            # what a path of saddles that ends means
            saddle = a.min_eigenvalue is not None and a.min_eigenvalue < UNSTABLE
            collapsing = (not beyond and not saddle and let_go_at is not None and s < let_go_at
                          and (approach or let_go_at - s <= MIN_STEP))
            if not approach or collapsing:
                # a disordered packing has many equilibria, and the one followed can end where others go on
                # (120 relaxed random spheres cooled at strain 0.002: the path from dT = 0 stalls at 292.2 K with
                # 96 N, while solves from the affine start hold 131 N at 290 K and 110 N at 280 K): before giving
                # the path up, go on from an equilibrium found from the affine start just past the stall (at most
                # MAX_BRANCHES times: each costs a direct solve)
                fresh = None
                if branched < MAX_BRANCHES:
                    branched += 1
                    fresh, failed = _fresh_attempt(scene, m, opts, order)
                    if failed is not None:
                        fresh_failures.append((s_next, failed))
                if fresh is not None:
                    path_notes.append(f"continuation in {name}: the equilibrium followed from {label[0]} = "
                                       f"{value_at(0.0):.6g}{label[1]} could not be followed past {label[0]} = "
                                       f"{value_at(s):.6g}{label[1]}; the path went on from another one, solved "
                                       f"from the affine start at {label[0]} = {value_at(s_next):.6g}{label[1]}")
                    fresh.iterations += a.iterations
                    a, s, m_a, last, F, ds = fresh, s_next, m, None, hot_wall_force(m, fresh), 2 * MIN_STEP
                    let_go_at, fail_at, frac = None, None, 0.5
                    continue
            where = f"{label[0]} = {value_at(s):.6g}{label[1]}"
            opening = _opening(last, (s, m_a, a, F), value_at, label) if last is not None else None
            explains = opening is not None and (approach or opening["s"] <= s_next + (s_next - s))
            s_zero = _opening_s(last, (s, F), math.inf)
            # the force runs out before the path's end, where the path was heading (approaching it, whose steps
            # are fractions of the distance left) or within a step of the failed one, and beyond the last state
            # either the minimisation frees every sphere (ContactLost: evidence, where the per-contact
            # extrapolation may still see a few contacts joining the walls) or the force is a vanishing fraction
            # of its start
            letting_go = (s_zero is not None and s_zero <= 1.0 and (approach or s_zero <= s_next + (s_next - s))
                          and (isinstance(exc, ContactLost) or F < LET_GO * F0))
            if explains and opening["load_path_lost"]:
                raise ContactLost(opening["message"] + f" (continuation in {name} from {label[0]} = "
                                  f"{value_at(0.0):.6g}{label[1]}, where F = {F0:.4g} N; no equilibrium found "
                                  f"beyond {where})", method="continuation", iterations=a.iterations,
                                  opening={k: v for k, v in opening.items() if k != "message"}) from None
            if letting_go:
                zero = f"{label[0]} = {value_at(s_zero):.6g}{label[1]}"
                raise ContactLost(f"the load path opens at {zero} (where the hot-wall force, {F:.4g} N at {where}, "
                                  f"{F / F0:.3g} of its start, reaches 0 by the F^(2/3) extrapolation of the last "
                                  f"two solved states): the packing lets go as a whole, not contact by contact "
                                  f"(continuation in {name} from {label[0]} = {value_at(0.0):.6g}{label[1]}, where "
                                  f"F = {F0:.4g} N; no equilibrium found beyond {where}: {exc})",
                                  method="continuation", iterations=a.iterations,
                                  opening={"s": s_zero, "parameter": label[0], "value": value_at(s_zero),
                                           "contacts": [], "load_path_lost": True}) from None
            if collapsing:
                # the followed equilibrium ends (no solve from it beyond s, bracketed to COLLAPSE_STEP), the
                # minimisation from it just beyond frees every sphere, and no equilibrium from the affine start
                # holds there either: the packing snaps loose with load still on it
                held, lost = f"{label[0]} = {value_at(s):.6g}{label[1]}", value_at(let_go_at)
                raise ContactLost(f"the packing collapses between {held} and {label[0]} = {lost:.6g}{label[1]}: "
                                  f"the loaded equilibrium followed from {label[0]} = {value_at(0.0):.6g}{label[1]} "
                                  f"(F = {F:.4g} N at {held}, {F / F0:.3g} of its start) is not found beyond it, "
                                  f"and minimising the energy from it at {label[0]} = {lost:.6g}{label[1]} lets "
                                  f"every sphere go: a snap-through of a barely jammed packing, not a gradual "
                                  f"opening (continuation in {name}; {exc})", method="continuation",
                                  iterations=a.iterations,
                                  opening={"s": let_go_at, "parameter": label[0], "value": lost, "held": value_at(s),
                                           "contacts": [], "load_path_lost": True, "collapse": True}) from None
            # where the path followed unstable equilibria, run() may know that no stable one carries load
            ended = dict(reason="continuation", iterations=a.iterations, stopped_at=where, force=F, saddle=saddle,
                         min_eigenvalue=a.min_eigenvalue,
                         let_go=None if let_go_at is None else f"{label[0]} = {value_at(let_go_at):.6g}{label[1]}")
            if explains:
                raise ConvergenceError(f"continuation in {name} stops at {where}: {opening['message']}, so the "
                                       f"solver fails to follow a rearrangement ({exc})", **ended) from None
            if isinstance(exc, ContactLost):
                raise ContactLost(f"continuation in {name} stops at {where} (F = {F:.4g} N): {exc}",
                                  method="continuation", iterations=a.iterations) from None
            # where the solve from the affine start let go too, say so: a barely jammed packing may collapse there
            other = "".join(f"; from the affine start at {label[0]} = {value_at(v):.6g}{label[1]} the solve lets "
                            f"every sphere go (a barely jammed packing may collapse there)"
                            for v, e in fresh_failures if isinstance(e, ContactLost))
            raise ConvergenceError(f"continuation in {name} stops at {where} with the hot-wall force still "
                                   f"{F:.4g} N ({F / F0:.3g} of its start) and no contact about to open: the solver "
                                   f"fails there ({exc}), which is no proof that the load path opens{other}",
                                   **ended) from None
        b.iterations += a.iterations
        last, frac, failed_last = (s, m_a, a, F), 0.5, False
        if fail_at is not None and s_next >= fail_at:  # the nearest failure solved from nearer: no bracket
            fail_at = None
        a, s, m_a = b, s_next, m
        F = hot_wall_force(m, a)
        ds = min(2 * ds, 0.5)
    a.method = "+".join(dict.fromkeys(order)) + f":continuation-{name}"
    a.notes.extend(path_notes)
    return a


def _fresh_attempt(scene, model: nw.Model, opts: dict, order: list[str]) -> tuple[Answer | None, Exception | None]:
    """(answer, None) of ``_attempt`` from the affine start (``start_state``) at ``model``'s load, or (None,
    its error)."""
    x, T = start_state(model)
    try:
        return _attempt(scene, model, x, T, opts, order), None
    except NoEquilibrium as exc:
        return None, exc


def _opening_s(last, now, F0: float) -> float | None:
    """Where the hot-wall force's F^(2/3), extrapolated linearly from the states ``last`` and ``now`` ((s,
    ..., F) and (s, F)), reaches zero, once F < LOSS_NEAR F0 and falling; else None."""
    if last is None:
        return None
    (s0, F0_), (s1, F1) = (last[0], last[3]), now
    if not (F1 < LOSS_NEAR * F0 and 0 <= F1 < F0_ and s1 > s0):
        return None
    g0, g1 = F0_ ** (2 / 3), F1 ** (2 / 3)
    return s1 + g1 * (s1 - s0) / (g0 - g1)


def _closed(model: nw.Model, answer: Answer):
    """(evaluation, {contact key: (kind, index, overlap)}) of the closed contacts of a solved state;
    kind "pair" or "wall", keys as ``ContactSet.keys``."""
    T = _fill_T(model, answer.x, answer.T)
    ev = nw.evaluate(model, nw.search(model, answer.x, T, 0.0, answer.active), answer.x, T)
    cs = ev.cs
    img = np.round(cs.shift / np.where(model.box > 0, model.box, 1)).astype(int)
    out = {}
    for c in np.flatnonzero(ev.gamma > 0):
        out[(int(cs.i[c]), int(cs.j[c]), *img[c].tolist())] = ("pair", c, float(ev.gamma[c]))
    for c in np.flatnonzero(ev.w_gamma > 0):
        out[("w", int(cs.wall_i[c]), int(cs.wall_kind[c]))] = ("wall", c, float(ev.w_gamma[c]))
    return ev, out


def _opening(before, after, value_at, label) -> dict | None:
    """Where the load path of a continuation opens, from its last two solved states, or None if the
    hot-wall force is not falling.

    The hot-wall force of a Hertzian network runs out as F^(2/3) (linear in
    the overlaps, which change almost linearly along the path), so the root
    of its linear extrapolation is the opening, to second order in the step.
    Each closed contact's overlap, extrapolated the same way, says which
    contacts open by then; with them taken out, the closed contacts either
    still join the walls (a rearrangement the solver should follow: the
    caller then reports a failure) or not (the load path is lost). Returns
    {s, parameter, value, contacts, load_path_lost, message}.
    """
    (s0, m0, a0, F0), (s1, m1, a1, F1) = before, after
    if not (0 <= F1 < F0):
        return None
    s_star = _opening_s(before, (s1, F1), math.inf)
    _, c0 = _closed(m0, a0)
    ev, c1 = _closed(m1, a1)
    when = {key: s1 + g * (s1 - s0) / (c0[key][2] - g) for key, (_, _, g) in c1.items()
            if key in c0 and c0[key][2] > g}
    if not when:
        return None
    # the contacts open by s_star (with a hundredth of the last step to spare: a column's open together)
    group = sorted((k for k, v in when.items() if v <= s_star + 1e-2 * (s1 - s0)), key=lambda k: when[k])
    gamma, w_gamma = np.array(ev.gamma), np.array(ev.w_gamma)
    for key in group:
        kind, c, _ = c1[key]
        (gamma if kind == "pair" else w_gamma)[c] = -1.0
    opened = nw.Evaluation(cs=ev.cs, x=ev.x, T=ev.T, R=ev.R, data={**ev.data, "gamma": gamma, "w_gamma": w_gamma})
    lost = not wall_connected(m1, opened, 0.0).any()
    names = [f"{k[1]}-{m1.walls[k[2]]} wall" if k[0] == "w" else
             f"{k[0]}-{k[1]}" + (f" (image {k[2]:+d},{k[3]:+d})" if any(k[2:]) else "") for k in group]
    shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
    value = value_at(s_star)
    message = (f"{'the load path opens' if lost else 'contacts open'} at {label[0]} = {value:.6g}{label[1]} (where "
               f"the hot-wall force, {F1:.4g} N at {label[0]} = {value_at(s1):.6g}{label[1]}, reaches 0 by the "
               f"F^(2/3) extrapolation of the last two solved states): {len(group)} of {len(c1)} closed contacts "
               f"open by then, first {shown}"
               + ("; with them open no chain of closed contacts joins the walls" if lost else
                  "; the others still join the walls"))
    return {"s": s_star, "parameter": label[0], "value": value, "contacts": names, "load_path_lost": lost,
            "message": message}


# ----------------------------------------------------------------- the entry point
def solve_packing(scene, **options):
    """The verified steady equilibrium of a packing scene (``thermoopt.solve`` dispatches here).

    Keyword options override [solve]: ``method`` (auto, newton, staggered),
    ``tol`` (on the verifier's relative per-sphere residual), ``max_iter``,
    ``continuation`` (auto and dT: in dT from dT = 0; strain: from a larger
    strain; none), ``validity`` (bound on a/R),
    ``on_failure`` ("raise" or "return"), and ``guess``: a warm start, a
    converged PackingResult of the same packing (its z scaled to this wall
    gap) or an (x, T) pair (m, K).
    Raises ContactLost (no load path) or ConvergenceError.
    """
    from .result import PackingResult, quantities
    from .scene import validate_packing_options
    from ..verify import Status
    from .verify import verify_packing

    t0 = time.perf_counter()
    guess = options.pop("guess", None)
    options.pop("start", None)  # chains' start choice; the packing start is the affine one
    opts = dict(scene.solve_options)
    opts.update(options)
    opts.setdefault("on_failure", "raise")
    opts = validate_packing_options(opts)
    model = build_model(scene)
    path = None
    try:
        if loadpath.needed(scene, model):
            answer, model, path = loadpath.follow(scene, opts, _guess_state(guess, scene),
                                                  lambda sc, m, g, c: run(sc, m, opts if c else
                                                                          {**opts, "continuation": "none"}, g))
        else:
            answer = run(scene, model, opts, _guess_state(guess, scene))
        verdict = verify_packing(model, answer.x, answer.T, answer.active, opts["tol"],
                                 grazing_overlap(model, opts["tol"]))
        if not verdict.ok:
            info = dict(method=answer.method, residual=verdict.residual, iterations=answer.iterations,
                        status=verdict.status.name)
            if verdict.status == Status.CONTACT_OPEN:
                raise ContactLost(f"{answer.method}: {verdict.reason}", **info)
            raise ConvergenceError(f"{answer.method} returned a state that fails verification: {verdict.reason}",
                                   reason=verdict.reason, **info)
    except NoEquilibrium as exc:
        exc.info.setdefault("method", opts["method"])
        if opts["on_failure"] == "return":
            return PackingResult.failure(scene, exc, opts["method"], time.perf_counter() - t0)
        raise
    q = quantities(model, verdict.contacts, answer.active)
    warnings = list(answer.notes) + ([verdict.reason] if verdict.reason else [])
    warnings += packing_warnings(model, q, answer, opts["validity"])
    return PackingResult(scene=scene, converged=True, method=answer.method, model=answer.model_kind,
                         iterations=answer.iterations, residual=verdict.residual,
                         wall_time=time.perf_counter() - t0, warnings=warnings, quantities=q,
                         state=(answer.x, answer.T), min_eigenvalue=answer.min_eigenvalue,
                         status=verdict.status.name, path=path)


def _guess_state(guess, scene):
    """(x, T) of a warm start: a converged PackingResult of the same packing, or an (x, T) pair (m, K; NaN
    for unsolved spheres), or None.

    A result solved at another wall gap has its z scaled to this scene's (the affine predictor of strain
    continuation), so a neighbour at another strain starts with every sphere between the walls; one solved
    at other wall temperatures has its T mapped linearly onto this scene's.
    """
    if guess is None:
        return None
    from .result import PackingResult

    walls = None
    if isinstance(guess, PackingResult) and guess.converged:
        x, T = guess.state
        H = getattr(guess.scene, "H", None)
        walls = (guess.scene.t_cold, guess.scene.t_hot)
    elif isinstance(guess, tuple) and len(guess) == 2:
        x, T = guess
        H = None
    else:
        raise InvalidScene("guess: a warm start must be a converged PackingResult of the same packing or an (x, T) "
                           "pair", key="guess")
    x, T = np.array(x, dtype=float), np.array(T, dtype=float)
    if x.shape != (scene.n, 3) or T.shape != (scene.n,):
        raise InvalidScene(f"guess holds {len(x)} spheres but the scene has {scene.n}", key="guess")
    if not np.all(np.isfinite(x)):
        raise InvalidScene("guess: the centres of a warm start must be finite", key="guess")
    if H is not None and H > 0 and H != scene.H:
        x[:, 2] *= scene.H / H
    if walls is not None and walls != (scene.t_cold, scene.t_hot) and walls[1] != walls[0]:
        # the neighbour's profile mapped onto this scene's wall temperatures (as a chain sweep's warm start):
        # left as it is, the spheres next to a wall would start off by the whole change of its temperature
        T = scene.t_cold + (T - walls[0]) * (scene.dT / (walls[1] - walls[0]))
    return x, T


def packing_warnings(model: nw.Model, q: dict, answer: Answer, bound: float) -> list[str]:
    """One line each: contacts outside the model's validity range, rattlers, an unstable equilibrium."""
    out = []
    R = q["R"]
    i, j = q["contact_i"], q["contact_j"]
    smaller = np.where(j >= 0, np.minimum(R[i], R[np.maximum(j, 0)]), R[i])
    ratio = q["contact_radius"] / smaller
    if len(ratio) and ratio.max() > bound:
        k = int(np.argmax(ratio))
        other = {-1: "cold wall", -2: "hot wall", -3: "side wall"}.get(int(j[k]), f"sphere {j[k]}")
        out.append(f"outside the model's validity range: a/R up to {ratio[k]:.3g} (contact sphere {i[k]} - {other}; "
                   f"{int((ratio > bound).sum())} of {len(ratio)} contacts above the bound {bound:g}, set by "
                   "solve.validity); small strain and low Biot number (2a/(pi R) << 1) are assumed")
    n_r = len(q["rattlers"])
    if n_r:
        out.append(f"{n_r} of {model.n} spheres are rattlers or in clusters not joined to a wall: not solved, "
                   "T reported as null (indices in 'rattlers')")
    if model.law.has(contacts.ELASTIC):
        out += beyond_yield(model, q)
    lam = answer.min_eigenvalue
    if lam is not None and lam < UNSTABLE:
        out.append(f"unstable equilibrium: the stiffness at frozen temperatures has a negative eigenvalue "
                   f"({lam:.3g} of its largest diagonal entry); a saddle of the energy, not a stable packing")
    return out


def beyond_yield(model: nw.Model, q: dict) -> list[str]:
    """One line when an elastic law's answer has contacts beyond yield (p0 > p_y, MODEL.md), else [].

    Per reported contact: Hertz's peak pressure 2 E* a / (pi R*) over the limiting pressure p_y of the
    materials (a pair the smaller of its two, a wall contact its sphere's, as the Thornton-Ning law takes
    it); contacts of a material without p_y are not judged."""
    p_y = model.p_y
    if not np.isfinite(p_y).any() or not len(q["contact_i"]):
        return []
    R, i, j = q["R"], q["contact_i"], q["contact_j"]
    pair = j >= 0
    jj = np.where(pair, j, i)
    E_star = np.where(pair, nw.pair_modulus(model, i, jj)[0], model.E_g[i])
    R_star = np.where(pair, laws.effective_radius(R[i], R[jj]), R[i] / 2)
    with np.errstate(invalid="ignore"):
        ratio = peak_pressure(E_star, R_star, q["contact_radius"]) / np.where(pair, np.minimum(p_y[i], p_y[jj]), p_y[i])
    walls = {-1: "cold wall", -2: "hot wall", -3: "side wall"}
    return yielding.beyond_yield(ratio, lambda k: f"sphere {i[k]} - {walls.get(int(j[k]), f'sphere {j[k]}')}")
