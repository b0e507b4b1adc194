"""Fits on packing scenes: free parameters -> verified packing equilibrium -> predicted data, with derivatives.

``fitting.fit`` runs the same Levenberg-Marquardt, multi-start, noise and
identifiability code on a ``PackingProblem`` as on a chain's ``Problem``;
only the forward model differs:

- **Data** (``packing_measurements``): per sphere (1-based, in the packing's
  order) ``u``, the displacement along z (m, reference minus current, as
  ``particles.u[i][2]`` of ``thermoopt solve --json``), and ``T`` (K); on
  rows whose ``particle`` is ``wall``, the hot wall's totals: ``u`` its
  displacement strain H0 (m), ``force`` (N) and ``heat`` (W, hot to cold),
  each with an optional ``sigma_*`` column.
- **Free parameters** (``parse_packing_free``): h_wall, h_cold, h_hot,
  t_ref, strain, and the material constants alpha, E, k, nu of every sphere
  or, per material, ``alpha:NAME``. Materials are the "particles" of the
  shared parser, so its names, bounds and messages are those of chain fits.
- **Trial points**: ``solve_packing`` (continuation, contact search, the
  verifier) warm-started from the first-order prediction x + dx/ds ds of the
  last point, then from its state, then cold.
- **Derivatives** by implicit differentiation on the packing network's
  analytic sparse Jacobian: dz/ds = -(dr/dz)^-1 dr/ds, with dr/ds (one
  residual evaluation per side and parameter) and the data's total
  derivative along (dz/ds, e_s) (the wall force and heat depend on the state
  and on s) by central differences of step 1e-6 in the internal units. They
  hold on the contact set of the point; where a contact opens or closes
  between trial points the next point is solved afresh and differentiated
  on its own set.
"""
from __future__ import annotations

import dataclasses
import math
import os
import types
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import scipy.sparse as sp

from .. import scene as chain_scene
from ..model import COLD_WALL, HOT_WALL
from ..errors import ConvergenceError, ContactLost, InvalidData, InvalidScene, NoEquilibrium
from ..packing import linalg
from ..packing import network as nw
from ..packing.result import quantities
from ..packing.solver import build_model, search_margin, solve_packing
from .data import Measurements, enough_data, measurements_from_columns, read_columns
from .parameters import FreeParameter, entry_of, parse_free, start_value
from .problem import Point

#: The ``particle`` value of a row that holds the hot wall's totals.
WALL_ROW = "wall"
#: Columns that only a wall row may fill: the hot wall's force (N) and heat flow (W), and their sigmas.
WALL_COLUMNS = ("force", "heat", "sigma_force", "sigma_heat")
#: Central-difference step of dr/ds, in the internal (log or scaled) units of the free parameters.
STEP = 1e-6
#: Step of the data's total derivative along (dz/ds, e_s). Larger: the wall force rests on overlaps that
#: change 1e4 times less than the centres and radii they are differences of (1e-5 R of 1e-3 R in a 2-D hex
#: cell), so a step of 1e-6 would leave them to rounding; the force is smooth, and its central-difference
#: error at 1e-3 is 1e-6 relative.
PRED_STEP = 1e-3
_EMPTY = Measurements(particle_u=np.zeros(0, int), u=np.zeros(0), sigma_u=None, particle_T=np.zeros(0, int),
                      T=np.zeros(0), sigma_T=None)


# ------------------------------------------------------------------ data
@dataclass(frozen=True)
class PackingMeasurements:
    """Measured u (m, along z) and T (K) at 1-based spheres, and the hot wall's totals.

    ``wall``: {kind: (values, sigmas or None)} for kinds ``wall_u`` (m),
    ``force`` (N) and ``heat`` (W).
    """

    spheres: Measurements
    wall: dict
    source: str | None = None

    def __len__(self) -> int:
        return len(self.spheres) + sum(len(v) for v, _ in self.wall.values())

    def kinds(self) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
        """(kind, values, given sigmas or None) in the order of the data vector: u, T, wall_u, force, heat."""
        return self.spheres.kinds() + [(k, *self.wall[k]) for k in ("wall_u", "force", "heat") if k in self.wall]

    def check_particles(self, n: int) -> None:
        self.spheres.check_particles(n)


def packing_measurements(data) -> PackingMeasurements:
    """``PackingMeasurements`` from a CSV path, a column mapping, ``Measurements`` or itself.

    InvalidData names the file, the row and the column of anything wrong.
    """
    if isinstance(data, PackingMeasurements):
        return data
    if isinstance(data, Measurements):
        return PackingMeasurements(data, {}, data.source)
    if isinstance(data, (str, os.PathLike)):
        source = os.fspath(data)
        columns, rows = read_columns(source)
        strings = True
    elif isinstance(data, Mapping):
        source, columns, strings = None, {k: (list(v) if not np.isscalar(v) else [v]) for k, v in data.items()}, False
        rows = None
    else:
        raise InvalidData(f"data must be a CSV path, a mapping of columns or Measurements, not {type(data).__name__}")
    src = f"{source}: " if source else ""
    pkey = next((k for k in columns if str(k).strip().lower() == "particle"), None)
    if pkey is None:
        raise InvalidData(f"{src}missing column 'particle' (columns found: {', '.join(map(str, columns)) or 'none'}; "
                          f"needed: particle (1-based sphere, or '{WALL_ROW}') and at least one of u, T, force, heat)")
    n_rows = len(columns[pkey])
    rows = list(rows) if rows is not None else list(range(1, n_rows + 1))
    label = "row" if source else "entry"
    is_wall = np.array([isinstance(c, str) and c.strip().lower() == WALL_ROW for c in columns[pkey]], bool)
    wall_cols = {c: k for k in columns for c in WALL_COLUMNS if str(k).strip().lower() == c}
    canon = {k: str(k).strip().lower() for k in columns}
    for k, name in wall_cols.items():
        for i in np.flatnonzero(~is_wall):
            if columns[k][i] is not None:
                raise InvalidData(f"{src}{label} {rows[i]}, column {name}: {name} is a total of the hot wall; give it "
                                  f"on a row with particle = {WALL_ROW}")
    wall: dict = {}
    for kind, col, sig in (("wall_u", "u", "sigma_u"), ("force", "force", "sigma_force"),
                           ("heat", "heat", "sigma_heat")):
        vk = next((k for k in columns if canon[k] == col), None)
        sk = next((k for k in columns if canon[k] == sig), None)
        vals, sigs = [], []
        for i in np.flatnonzero(is_wall):
            where = f"{src}{label} {rows[i]} (particle = {WALL_ROW}), column"
            v = _wall_number(columns, vk, i, f"{where} {col}", strings)
            s = _wall_number(columns, sk, i, f"{where} {sig}", strings)
            if v is None and s is not None:
                raise InvalidData(f"{where} {sig}: given but {col} is empty")
            if v is None:
                continue
            if sk is not None and s is None:
                raise InvalidData(f"{where} {sig}: empty, though the column is present (give it wherever {col} is)")
            if s is not None and not s > 0:
                raise InvalidData(f"{where} {sig}: {s!r}: a standard deviation must be > 0")
            vals.append(v)
            sigs.append(s)
        if vals:
            wall[kind] = (np.array(vals, float), np.array(sigs, float) if sk is not None else None)
    for i in np.flatnonzero(is_wall):
        tk = next((k for k in columns if canon[k] in ("t", "sigma_t")), None)
        if tk is not None and columns[tk][i] is not None:
            raise InvalidData(f"{src}{label} {rows[i]} (particle = {WALL_ROW}), column {tk}: the walls' temperatures "
                              "are the scene's; T is measured at spheres")
        if not any(columns[k][i] is not None for k in columns if k != pkey):
            raise InvalidData(f"{src}{label} {rows[i]}: the {WALL_ROW} row has none of u, force, heat")
    spheres = _EMPTY
    keep = np.flatnonzero(~is_wall)
    if len(keep):
        sub = {k: [columns[k][i] for i in keep] for k in columns if k not in wall_cols}
        spheres = measurements_from_columns(sub, source=source, rows=[rows[i] for i in keep], strings=strings)
    if not len(spheres) and not wall:
        raise InvalidData(f"{src}no data rows under the header")
    return PackingMeasurements(spheres, wall, source)


def _wall_number(columns, key, i, where, strings):
    """The number in column ``key`` of row i (None when the column is absent or the cell empty)."""
    if key is None or columns[key][i] is None:
        return None
    v = columns[key][i]
    try:
        x = float(v)
        if isinstance(v, bool) or not (strings or isinstance(v, (int, float, np.floating, np.integer))):
            raise TypeError
    except (TypeError, ValueError):
        raise InvalidData(f"{where}: {v!r} is not a number") from None
    if not math.isfinite(x):
        raise InvalidData(f"{where}: {v!r} is not a finite number (leave the cell empty for 'not measured')")
    return x


# ------------------------------------------------------------------ free parameters
def _material_view(scene) -> types.SimpleNamespace:
    """The packing seen by the chain fit's parameter parser: one 'particle' per material.

    Per-material constants are what a packing's spheres share, so the
    parser's ``alpha:NAME`` selects the materials of that name and ``alpha``
    every material; the load keys are the scene's own.
    """
    p = scene.packing
    mats = p.materials
    radius = np.array([float(np.mean(p.radii[p.material == m])) if np.any(p.material == m) else float(p.radii.mean())
                       for m in range(len(mats))])
    arrays = {f: np.array([getattr(m, f) for m in mats], float) for f in ("E", "nu", "k", "alpha")}
    return types.SimpleNamespace(n=len(mats), material_names=[m.name for m in mats], contact=scene.contact,
                                 radius=radius, strain=scene.strain, t_cold=scene.t_cold, t_hot=scene.t_hot,
                                 t_ref=scene.t_ref, h_cold=scene.h_cold, h_hot=scene.h_hot, load_path=(), **arrays)


def parse_packing_free(scene, names: Sequence[str], bounds: Mapping[str, Sequence[float]] | None = None
                       ) -> list[FreeParameter]:
    """Free parameters of a packing fit; a material parameter's ``targets`` are indices into
    ``scene.packing.materials``. InvalidScene names the culprit."""
    names = [names] if isinstance(names, str) else list(names or [])
    for raw in names:
        text = str(raw).strip()
        if "[" in text:
            raise InvalidScene(f"free parameter {raw!r}: a packing's constants belong to its materials; fit "
                               "'NAME' (every sphere) or 'NAME:MATERIAL', not one sphere", key="free")
        if "@" in text:
            raise InvalidScene(f"free parameter {raw!r}: a packing's material constants are constants (tables of "
                               "[T, value] pairs are for chain scenes), so they have no table entries to fit",
                               key="free")
        if text.split(":")[0].split(".")[-1] == "p_y":
            raise InvalidScene(f"free parameter {raw!r}: p_y (the thornton-ning law's) does not enter the packing "
                               "model", key="free")
    return parse_free(_material_view(scene), names, bounds)


# ------------------------------------------------------------------ the forward model
class PackingProblem:
    """The forward model of a packing fit: internal parameters -> verified packing equilibrium -> data.

    A ``Point``'s ``P`` is the packing scene at its parameters, ``w`` the
    centres (N, 3) m, ``T`` (N,) K (NaN at rattlers), ``jac`` the verified
    ``PackingResult``; ``dw`` (N, 3, k), ``dT`` (N, k), ``du`` (N, k, along
    z) their derivatives in the internal parameters.
    """

    def __init__(self, scene, free: list[FreeParameter], meas: PackingMeasurements, tol: float):
        self.scene, self.free, self.meas, self.tol = scene, free, meas, tol
        self.view = _material_view(scene)
        self.n = scene.n
        self.d = np.concatenate([v for _, v, _ in meas.kinds()])
        self.iu = meas.spheres.particle_u - 1
        self.iT = meas.spheres.particle_T - 1
        self.walls = [(k, len(meas.wall[k][0])) for k in ("wall_u", "force", "heat") if k in meas.wall]
        self.X = np.array(scene.packing.centres[:, 2])
        self.lo = np.array([p.to_internal(p.lo) for p in free])
        self.hi = np.array([p.to_internal(p.hi) for p in free])
        self._scenes: dict = {}
        self._last: Point | None = None

    @classmethod
    def create(cls, scene, data, free, bounds, tol: float | None) -> "PackingProblem":
        """Validate data and names against ``scene`` (InvalidData / InvalidScene) and build the problem."""
        meas = packing_measurements(data)
        meas.check_particles(scene.n)
        params = parse_packing_free(scene, free, bounds)
        enough_data(params, len(meas))
        return cls(scene, params, meas, tol or scene.solve_options["tol"])

    # -------------------------------------------------------------- mapping
    def natural(self, s) -> np.ndarray:
        return np.array([p.to_natural(v) for p, v in zip(self.free, s)])

    def start_values(self) -> list[float]:
        return [start_value(self.view, entry_of(p.name), p.field, p.targets) for p in self.free]

    def scene_at(self, s):
        """The packing scene at internal values ``s`` (InvalidScene where they make no valid scene)."""
        key = np.asarray(s, float).tobytes()
        hit = self._scenes.get(key)
        if hit is None:
            if len(self._scenes) > 64:
                self._scenes.clear()
            hit = self._scenes[key] = self._build(self.natural(s))
        return hit

    def _build(self, values):
        load, mats = {}, list(self.scene.packing.materials)
        for p, v in zip(self.free, values):
            if p.field is None:
                load.update({f"load.{t}": float(v) for t in p.targets})
            else:
                for m in p.targets:
                    mats[m] = dataclasses.replace(mats[m], **{p.field: float(v)})
        sc = self.scene.replace(load) if load else self.scene
        if any(p.field for p in self.free):
            packing = dataclasses.replace(sc.packing, materials=tuple(mats))
            chain_scene.check_thermal_change(packing.per_particle("alpha"), sc.t_cold, sc.t_hot, sc.t_ref, False)
            sc = dataclasses.replace(sc, packing=packing)
        return sc

    def _predict(self, strain: float, x, T, force: float, heat: float) -> np.ndarray:
        totals = {"wall_u": strain * self.scene.packing.H0, "force": force, "heat": heat}
        return np.concatenate([self.X[self.iu] - x[self.iu, 2], T[self.iT]]
                              + [np.full(m, totals[k]) for k, m in self.walls])

    # -------------------------------------------------------------- forward
    def point(self, s, guess: Point | None = None) -> Point:
        """The verified packing equilibrium at ``s``; raises NoEquilibrium where none is found.

        Warm starts, in order: the first-order prediction from ``guess`` and
        its state; without a guess, the last point solved (a far point such as
        a search bound is still nearer to it than to the affine start), then
        the solver's own start (with its continuation).
        """
        s = np.array(s, dtype=float)
        sc = self.scene_at(s)
        starts = []
        if guess is not None and guess.dw is not None:
            ds = s - guess.s
            starts.append((guess.w + guess.dw @ ds, guess.T + np.nan_to_num(guess.dT) @ ds))
        near = guess if guess is not None else self._last
        if near is not None:
            starts.append((near.w, near.T))
        if guess is None:
            # a trial point next to a guess that neither warm start reaches is rejected (Levenberg-Marquardt
            # then shortens its step); only a point without one is worth the solver's own start and continuation
            starts.append(None)
        last = None
        for st in starts:
            try:
                # a warm start is near its equilibrium or of no use: no continuation from it (that restarts
                # from dT = 0 and costs a hundred warm solves), and a packing it proves loose is loose
                res = solve_packing(sc, guess=st, tol=self.tol, **({} if st is None else {"continuation": "none"}))
                break
            except ContactLost:
                raise
            except NoEquilibrium as exc:
                last = exc
        else:
            raise last
        T = res.quantities["T"]
        lost = [int(i) for i in np.concatenate([self.iu, self.iT]) if not np.isfinite(T[i])]
        if lost:
            raise ContactLost(f"measured sphere {lost[0] + 1} is a rattler at {self._describe(s)}: its position and "
                              "temperature are not determined there", method=res.method)
        x = res.quantities["x"]
        pred = self._predict(sc.strain, x, T, res.quantities["force"], res.quantities["heat"])
        self._last = Point(s=s, P=sc, w=np.array(x), T=np.array(T), pred=pred, jac=res)
        return self._last

    def _describe(self, s) -> str:
        return ", ".join(f"{p.name} = {v:.6g}" for p, v in zip(self.free, self.natural(s)))

    # -------------------------------------------------------------- derivatives
    def differentiate(self, pt: Point) -> None:
        """d(state)/ds and d(pred)/ds at an equilibrium, by the implicit function theorem on the network's
        Jacobian (module docstring); ConvergenceError where that Jacobian is singular."""
        res = pt.jac
        model = build_model(pt.P)
        active = np.ones(self.n, bool)
        active[np.asarray(res.quantities["rattlers"], int)] = False
        x, T = pt.w, np.where(active, pt.T, model.t_cold)
        cs = nw.search(model, x, T, search_margin(model), active)
        pos, tem = nw.dof_layout(model, active)
        size = int(max(pos.max(), tem.max())) + 1
        ev = nw.evaluate(model, cs, x, T, derivatives=True)
        col, row = nw.unknown_scales(model, pos, tem, size)
        A = -(nw.jacobian(model, ev, pos, tem, size).multiply(row[:, None]).multiply(col[None, :])).tocsc()
        # the solver's proximal shift pins the zero modes (sliding sc columns, periodic translation: they have no
        # right-hand side), but it also shrinks the response of the softest real modes by mu/lambda (5e-8 in a
        # 2-D hex cell), and the wall force is a 1e-4 difference of displacements and thermal growth: iterative
        # refinement on the unshifted matrix takes that error out
        mu = 1e-9 * max(float(np.abs(A.diagonal()).max()), 1e-300)
        shifted = A + mu * sp.identity(size, format="csc")
        k = len(self.free)
        B = np.empty((size, k))
        residual = lambda s_: nw.gather(model, nw.evaluate(build_model(self.scene_at(s_)), cs, x, T), pos, tem, size)
        for j in range(k):
            e = np.zeros(k)
            e[j] = STEP
            B[:, j] = row * (residual(pt.s + e) - residual(pt.s - e)) / (2 * STEP)
        try:
            if size <= linalg.DIRECT_MAX:
                lu = linalg.factorize(shifted)
                inv = lambda b: lu.solve(b)
            else:
                inv = lambda b: np.column_stack([linalg.solve(shifted, b[:, j]) for j in range(b.shape[1])])
            Y = inv(B)
            for _ in range(3):
                Y = Y + inv(B - A @ Y)
        except linalg.SingularMatrix as exc:
            raise ConvergenceError(f"packing fit: singular Jacobian at {self._describe(pt.s)} ({exc})",
                                   reason="singular") from None
        dz = col[:, None] * Y.reshape(size, k)
        dx = np.zeros((self.n, 3, k))
        dT = np.zeros((self.n, k))
        m = pos >= 0
        dx[m] = dz[pos[m]]
        dT[tem >= 0] = dz[tem[tem >= 0]]
        dpred = np.empty((len(self.d), k))
        for j in range(k):
            e = np.zeros(k)
            e[j] = t = PRED_STEP
            side = [self._predict_at(pt.s + sg * e, cs, x + sg * t * dx[:, :, j], T + sg * t * dT[:, j], active)
                    for sg in (1.0, -1.0)]
            dpred[:, j] = (side[0] - side[1]) / (2 * t)
        pt.dw, pt.dT, pt.dpred = dx, np.where(active[:, None], dT, np.nan), dpred
        pt.du = np.where(active[:, None], -dx[:, 2, :], np.nan)

    def _predict_at(self, s, cs, x, T, active) -> np.ndarray:
        """The predicted data at state (x, T) and parameters s, on the candidate contacts ``cs``."""
        model = build_model(self.scene_at(s))
        q = quantities(model, nw.evaluate(model, cs, x, T), active)
        return self._predict(model.strain, x, T, q["force"], q["heat"])

    # -------------------------------------------------------------- what fitting.fit asks of a problem
    def fitted_scene(self, values):
        """The scene with the fitted ``values`` written in: into its [load] and [packing] tables where
        they say where the materials come from, else a scene of the fitted packing (``from_packing``)."""
        sc = self._build(values)
        if not any(p.field for p in self.free):
            return sc
        data = sc.to_dict()
        pk = data.get("packing", {})
        fitted = {m.name.lower(): _inline(m) for m in sc.packing.materials}
        if "material" in pk or "materials" in pk:
            given = chain_scene.materials_of(pk, "packing", "materials", "material")
            if "material" in pk:
                pk["material"] = fitted.get(given[0].name.lower(), pk["material"])
            else:
                pk["materials"] = [fitted.get(m.name.lower(), e) for m, e in zip(given, pk["materials"])]
        try:
            out = chain_scene.Scene.from_dict(data, source=sc.source) if pk else None
        except InvalidScene:
            out = None
        if out is not None and all(np.array_equal(out.packing.per_particle(f), sc.packing.per_particle(f))
                                   for f in ("E", "nu", "k", "alpha")):
            return out
        from ..packing.scene import PackingScene

        return PackingScene.from_packing(sc.packing, data["load"], data.get("solve"), data.get("model"),
                                         title=sc.title)

    def engine_result(self, scene, pt: Point):
        """(PackingResult, note): the packing solver's verified solve of the fitted scene, from the fit's
        state (the same branch of equilibria), else from its own start."""
        try:
            return solve_packing(scene, guess=pt.jac), ""
        except NoEquilibrium:
            return solve_packing(scene), ("the fitted packing was solved from the solver's own start (the warm start "
                                          "from the fit's state failed)")

    def profiles(self, result) -> tuple[np.ndarray, np.ndarray]:
        """(u along z (m), T (K)) per sphere, NaN at rattlers (null in the JSON)."""
        rattler = np.zeros(self.n, bool)
        rattler[np.asarray(result.rattlers, int)] = True
        return np.where(rattler, np.nan, result.u[:, 2]), result.T

    def physics_warnings(self, pt: Point, ident: dict) -> list[str]:
        """Contact-limited walls (h pi a/(4k) >> 1 at the mean wall contact) and alpha without expansion."""
        from .uncertainty import contact_limited, no_expansion

        out = []
        q = pt.jac.quantities
        j, a = np.asarray(q["contact_j"]), np.asarray(q["contact_radius"])
        k = self.scene.packing.per_particle("k")[np.asarray(q["contact_i"])]
        for p in self.free:
            if p.kind == "h":
                for wall in p.targets:
                    sel = j == (COLD_WALL if wall == "h_cold" else HOT_WALL)
                    if sel.any():
                        msg = contact_limited(p.name, wall, getattr(pt.P, wall), float(a[sel].mean()),
                                              float(k[sel].mean()))
                        out += [msg] if msg else []
            if p.kind == "alpha" and not ident[p.name] and pt.P.dT == 0 and pt.P.t_ref == pt.P.t_cold:
                out.append(no_expansion(p.name))
        return out


def _inline(m) -> dict:
    """A material as the inline table of a scene."""
    out = {"name": m.name, "E": m.E, "nu": m.nu, "k": m.k, "alpha": m.alpha}
    if m.p_y is not None:
        out["p_y"] = m.p_y
    return out
