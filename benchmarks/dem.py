"""``python -m benchmarks.dem [--cells 4 4 4 | --random 100 250 500] [--timeout 600]``: thermoopt against LIGGGHTS.

The same packing (FCC of SS304 spheres, R = 1 mm, radii shrunk by a seeded
uniform fraction in [0, 0.2 %) so that the force network is uneven; periodic
sides, cold wall at z = 0, hot wall at the compressed height H = (1 - eps) H0,
eps = 0.005, 300 K / 500 K) is solved by ``thermoopt.solve`` and time-stepped
by LIGGGHTS (``liggghts`` on PATH, Debian package ``liggghts``) with
``pair gran model hertz``, ``fix wall/gran`` primitive planes with a
``temperature`` and ``fix heat/gran/conduction``, until the wall forces and
every particle temperature change by less than 1e-6 (relative; temperatures
relative to dT) over 1e4 steps.

What LIGGGHTS cannot do, and what is done instead:

- No thermal expansion: its radii do not depend on temperature. The
  like-for-like comparison uses alpha = 0 on both sides; thermoopt's answer
  with SS304's real alpha is reported beside it, to show what the DEM route
  misses.
- Its walls are not rigid ghosts: a wall is an atom type with its own
  E, nu, k. The wall type gets E and k 1e6 times the spheres' (so E* is the
  sphere-on-rigid-plane E / (1 - nu^2) of MODEL.md to 1e-6, and the wall's
  conductance is not limited by the wall's conductivity).
- Its conduction law is not 2 a k*: h = 4 k1 k2 / (k1 + k2) sqrt(A), with A
  the area of the geometric intersection circle of the two undeformed
  spheres (pairs) or of sphere and plane (walls), not Hertz's a. See
  ``conductances`` and docs/benchmarks.md.
- Frictionless: ``tangential no_history`` with friction 0 (no tangential
  force at all); the normal dashpot (restitution ``RESTITUTION``) and a
  global ``fix viscous`` settle it.

``--random N ...`` compares the two routes on the random packings of
``benchmarks.packings`` (spheropack LS, radii +-10 %, cached) instead, at each
size with alpha = 0 and with SS304's alpha, and charts the cost against N
(section ``RANDOM_SECTION`` of docs/benchmarks.md, ``docs/img/dem_random_cost.png``).
A route that fails (thermoopt's solve, or LIGGGHTS not reaching the criterion
within ``--timeout``) is recorded as such in the table, not dropped.

The DEM run lives in benchmarks/ only; the tests exercise the writer and the
parser with no LIGGGHTS.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import thermoopt
from thermoopt.materials import LIBRARY

EPS, T_COLD, T_HOT = 0.005, 300.0, 500.0
RADIUS, SPREAD, SEED = 1e-3, 0.002, 1
DENSITY, CP = 7900.0, 500.0  # SS304, kg/m^3 and J/(kg K)
WALL_FACTOR = 1e6            # the wall type's E and k over the spheres'
RESTITUTION = 0.1
TOL, CHUNK = 1e-6, 10_000
TIGHT = 1e-9  # a second criterion, to separate the DEM's convergence from the models' gap
SECTION = "## Against a DEM route (LIGGGHTS)"
ROOT = Path(__file__).resolve().parent.parent


def scene(cells=(4, 4, 4), alpha: float = 0.0) -> thermoopt.Scene:
    """The benchmark's packing scene; ``alpha`` (1/K) replaces SS304's expansion coefficient."""
    m = LIBRARY["SS304"]
    return thermoopt.Scene.from_dict({
        "packing": {"lattice": "fcc", "cells": list(cells), "radius": RADIUS, "radius_spread": SPREAD,
                    "seed": SEED, "material": {"E": m.E, "nu": m.nu, "k": m.k, "alpha": alpha}},
        "load": {"strain": EPS, "t_cold": T_COLD, "t_hot": T_HOT}})


# ------------------------------------------------------------------ LIGGGHTS input
def _g(v) -> str:
    """A float in full precision, in the plain form LIGGGHTS parses (numpy scalars repr as np.float64(...))."""
    return repr(float(v))


def time_scales(E: float, nu: float, k: float, R: float, eps: float, density: float, cp: float) -> dict:
    """Time step (s) and heat-capacity scale for explicit time-stepping of the compressed packing.

    The stiffest contact is the wall's, tangent stiffness 2 E/(1-nu^2) sqrt(R delta) with delta ~ 2 R eps
    (a bound); the time step is 0.1 / omega with omega = sqrt(12 k_max / m). The steady state depends on
    neither mass nor heat capacity, so the heat capacity is scaled (``cp_scale``) to make one particle's
    thermal time m c_p / sum(h) about 20 steps: with the real c_p it is ~1e7 steps and the heat would
    take ~1e10 steps to settle. Masses are real (density scaling would stretch dt, not cut the steps).
    """
    m = density * 4.0 / 3.0 * math.pi * R**3
    k_max = 2.0 * E / (1.0 - nu**2) * math.sqrt(R * 2.0 * R * eps)
    omega = math.sqrt(12.0 * k_max / m)
    dt = 0.1 / omega
    # pair conductance LIGGGHTS-style, 2 k sqrt(pi R gamma) with gamma ~ 2 R eps, 12 neighbours
    h_sum = 12.0 * 2.0 * k * math.sqrt(math.pi * R * 2.0 * R * eps)
    tau_real = m * cp / h_sum
    cp_scale = 20.0 * dt / tau_real
    return {"dt": dt, "mass": m, "omega": omega, "cp_scale": cp_scale, "tau_thermal_real": tau_real,
            "viscous": 2.0 * m * omega / 30.0}


def write_input(packing, H: float, workdir, *, t_cold: float = T_COLD, t_hot: float = T_HOT,
                chunk: int = CHUNK, tol: float = TOL, max_chunks: int = 300, alpha: float = 0.0,
                t_ref: float = T_COLD, updates: int = 20) -> dict:
    """Write ``data.lmp`` and ``in.thermo`` for ``packing`` (a thermoopt Packing, one material) in ``workdir``.

    ``H`` (m): the hot wall's compressed height. Particles start at the affine positions
    z * H / H0 at the mid temperature. Returns the paths and the time scales used. The input loops
    ``run chunk`` until the relative changes of both wall forces and max |dT_i| / (t_hot - t_cold)
    over one chunk are all below ``tol`` (or ``max_chunks``), printing one ``CONV`` line per chunk.

    ``alpha`` (1/K) > 0 emulates thermal expansion, which LIGGGHTS does not have: ``updates`` times
    per chunk every diameter is reset to 2 R_ref (1 + alpha (T - t_ref)) (``set ... diameter`` with
    an atom-style variable), a staggered coupling whose fixed point is MODEL.md's radius law (8).
    """
    if len(packing.materials) != 1:
        raise ValueError("the LIGGGHTS writer takes one material")
    mat = packing.materials[0]
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    R = float(np.mean(packing.radii))
    # the smallest sphere has the highest contact frequency (k ~ R, m ~ R^3) and the shortest thermal time
    ts = time_scales(mat.E, mat.nu, mat.k, float(np.min(packing.radii)), 1.0 - H / packing.H0, DENSITY, CP)
    x = np.array(packing.centres, dtype=float)
    x[:, 2] *= H / packing.H0
    rmax = float(np.max(packing.radii))
    lines = ["thermoopt packing for LIGGGHTS (atom_style granular: id type diameter density x y z)", "",
             f"{len(x)} atoms", "2 atom types", "",
             f"0 {_g(packing.Lx)} xlo xhi", f"0 {_g(packing.Ly)} ylo yhi",
             f"{_g(-0.5 * rmax)} {_g(H + 0.5 * rmax)} zlo zhi",
             "", "Atoms", ""]
    for n, (c, r) in enumerate(zip(x, packing.radii), start=1):
        lines.append(" ".join([str(n), "1"] + [_g(v) for v in (2.0 * r, DENSITY, *c)]))
    data = work / "data.lmp"
    data.write_text("\n".join(lines) + "\n")
    dT = t_hot - t_cold
    cp = CP * ts["cp_scale"]

    def advance(tag: str) -> str:
        if alpha == 0.0:
            return f"run {chunk}"
        return (f"variable g{tag} loop {updates}\nlabel grow{tag}\nrun {chunk // updates}\n"
                f"set group all diameter v_dnew\nnext g{tag}\njump SELF grow{tag}")
    sides = "p p f" if packing.sides == "periodic" else "f f f"
    text = f"""# thermoopt benchmarks/dem.py: steady state of a compressed, heated packing by time-stepping
atom_style granular
atom_modify map array
boundary {sides}
newton off
communicate single vel yes
units si
hard_particles yes
read_data {data.name}
neighbor {_g(0.1 * R)} bin
neigh_modify delay 0
# type 2 is the walls: 1e6 times stiffer and more conductive, so rigid and not limiting the heat
fix m1 all property/global youngsModulus peratomtype {_g(mat.E)} {_g(mat.E * WALL_FACTOR)}
fix m2 all property/global poissonsRatio peratomtype {_g(mat.nu)} {_g(mat.nu)}
fix m3 all property/global coefficientRestitution peratomtypepair 2 {RESTITUTION} {RESTITUTION} {RESTITUTION} {RESTITUTION}
fix m4 all property/global coefficientFriction peratomtypepair 2 0 0 0 0
fix m5 all property/global thermalConductivity peratomtype {_g(mat.k)} {_g(mat.k * WALL_FACTOR)}
fix m6 all property/global thermalCapacity peratomtype {_g(cp)} {_g(cp)}
pair_style gran model hertz tangential no_history
pair_coeff * *
timestep {_g(ts['dt'])}
fix ht all heat/gran/conduction initial_temperature {_g(0.5 * (t_cold + t_hot))}
fix cold all wall/gran model hertz tangential no_history primitive type 2 zplane 0.0 temperature {_g(t_cold)} store_force yes
fix hot all wall/gran model hertz tangential no_history primitive type 2 zplane {_g(H)} temperature {_g(t_hot)} store_force yes
fix integr all nve/sphere
fix visc all viscous {_g(ts['viscous'])}
fix dref all store/state 0 radius
variable dnew atom 2*f_dref*(1+{_g(alpha)}*(f_Temp-{_g(t_ref)}))
compute fw all reduce sum f_force_cold[3] f_force_hot[3]
compute pl all pair/gran/local id force heatFlux
variable Fc equal c_fw[1]
variable Fh equal -c_fw[2]
thermo_style custom step v_Fc v_Fh
thermo {max(chunk // 20, 1)}
thermo_modify norm no format float %.15g
dump da all custom {chunk} atoms.dump id type x y z radius fx fy fz f_Temp[0] f_force_cold[3] f_force_hot[3]
dump dl all local {chunk} pairs.dump c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6] c_pl[7]
# full precision: the default %g keeps 6 digits, 5e-4 K on 400 K
dump_modify da format "%d %d{' %.17g' * 10}"
dump_modify dl format "{' '.join(['%.17g'] * 7)}"
{advance("0")}
label loop
variable it loop {max_chunks}
variable Fc0 equal {'${Fc}'}
variable Fh0 equal {'${Fh}'}
fix st all store/state 0 f_Temp
variable dTi atom abs(f_Temp-f_st)
compute dtm all reduce max v_dTi
# in the thermo output so that it is current at the end of the run
thermo_style custom step v_Fc v_Fh c_dtm
{advance("1")}
variable rFc equal abs({'${Fc}'}-{'${Fc0}'})/abs({'${Fc}'})
variable rFh equal abs({'${Fh}'}-{'${Fh0}'})/abs({'${Fh}'})
variable rT equal c_dtm/{_g(dT)}
variable rTv equal {'${rT}'}
print "CONV step $(step) Fc {'${Fc}'} Fh {'${Fh}'} rFc {'${rFc}'} rFh {'${rFh}'} rT {'${rTv}'}"
thermo_style custom step v_Fc v_Fh
uncompute dtm
unfix st
if "{'${rFc}'} < {_g(tol)} && {'${rFh}'} < {_g(tol)} && {'${rTv}'} < {_g(tol)}" then "jump SELF done"
next it
jump SELF loop
# reached only when the loop ran out (next skips the jump): not converged
print "NOTCONVERGED step $(step)"
jump SELF end
label done
print "DONE step $(step)"
label end
"""
    inp = work / "in.thermo"
    inp.write_text(text)
    return {"input": inp, "data": data, "cp": cp, **ts}


# ------------------------------------------------------------------ LIGGGHTS output
def read_last(path) -> dict:
    """The last snapshot of a LAMMPS ``dump custom`` or ``dump local`` file: {column name: float array}."""
    text = Path(path).read_text()
    starts = [m.start() for m in re.finditer(r"^ITEM: TIMESTEP", text, re.M)]
    if not starts:
        raise ValueError(f"{path}: no 'ITEM: TIMESTEP' (not a LAMMPS dump)")
    block = text[starts[-1]:].splitlines()
    step = int(block[1])
    head = next(i for i, ln in enumerate(block) if ln.startswith(("ITEM: ATOMS", "ITEM: ENTRIES")))
    names = block[head].split()[2:]
    rows = [ln.split() for ln in block[head + 1:] if ln.strip()]
    arr = np.array(rows, dtype=float).reshape(len(rows), len(names))
    out = {name: arr[:, i] for i, name in enumerate(names)}
    out["step"] = step
    return out


def read_thermo(log: str) -> np.ndarray:
    """The thermo rows (step, cold-wall force, hot-wall force in N) of a run's screen output, in order."""
    num = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
    rows = [tuple(float(v) for v in m.groups()) for m in
            re.finditer(rf"^\s*(\d+)\s+({num})\s+({num})(?:\s+{num})?\s*$", log, re.M)]
    return np.array(sorted(set(rows)), dtype=float).reshape(-1, 3)


def read_conv(log: str) -> list[dict]:
    """The ``CONV`` lines of a run's screen output: step, wall forces (N) and their relative changes."""
    out = []
    for ln in log.splitlines():
        if ln.startswith("CONV "):
            f = ln.split()[1:]
            out.append({f[i]: float(f[i + 1]) for i in range(0, len(f) - 1, 2)})
    return out


# ------------------------------------------------------------------ conduction laws
def lens_radius_sq(Ri, Rj, d):
    """Squared radius (m^2) of the intersection circle of spheres Ri, Rj (m) at centre distance d (m)."""
    return -(d - Ri - Rj) * (d + Ri - Rj) * (d - Ri + Rj) * (d + Ri + Rj) / (4.0 * d * d)


def conductances(q: dict, k: float, law: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-contact conductances (W/K) of thermoopt's contact list ``q`` (its ``quantities``), pairs then walls.

    ``law = 'thermoopt'``: 2 a k (pairs), 4 k a_g (walls, h = inf), MODEL.md.
    ``law = 'liggghts'``: 4 k1 k2/(k1 + k2) sqrt(A) = 2 k sqrt(pi r_c^2), r_c the intersection circle of
    the undeformed spheres (pairs) and of sphere and plane (walls, r_c^2 = R^2 - d^2, the wall's k 1e6 k).
    """
    wall = q["contact_j"] < 0
    a = q["contact_radius"]
    if law == "thermoopt":
        return np.where(wall, 4.0 * k * a, 2.0 * k * a), wall
    R = q["R"]
    i, j, gam = q["contact_i"], q["contact_j"], q["overlap"]
    g = np.empty(len(i))
    p = ~wall
    Ri, Rj = R[i[p]], R[j[p]]
    g[p] = 2.0 * k * np.sqrt(math.pi * lens_radius_sq(Ri, Rj, Ri + Rj - gam[p]))
    Rw = R[i[wall]]
    d = Rw - gam[wall] / 2.0
    kw = k * WALL_FACTOR
    g[wall] = 4.0 * k * kw / (k + kw) * np.sqrt(math.pi * (Rw**2 - d**2))
    return g, wall


def network_heat(q: dict, g: np.ndarray, wall: np.ndarray, t_cold: float, t_hot: float):
    """Heat flow (W) hot to cold through thermoopt's frozen contact network with conductances ``g``,
    and the particle temperatures (K; NaN where no contact joins a particle to the network)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    n = len(q["R"])
    i, j = q["contact_i"], q["contact_j"]
    p = ~wall
    rows = np.concatenate([i[p], j[p], i[p], j[p], i[wall]])
    cols = np.concatenate([j[p], i[p], i[p], j[p], i[wall]])
    vals = np.concatenate([-g[p], -g[p], g[p], g[p], g[wall]])
    L = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    tw = np.where(j[wall] == -1, t_cold, t_hot) if wall.any() else np.zeros(0)
    b = np.bincount(i[wall], weights=g[wall] * tw, minlength=n)
    live = np.asarray(L.diagonal() > 0)
    T = np.full(n, np.nan)
    T[live] = spl.spsolve(L[live][:, live].tocsc(), b[live])
    cold = wall & (j == -1)
    return float(np.sum(g[cold] * (T[i[cold]] - t_cold))), T


# ------------------------------------------------------------------ the comparison
def run_liggghts(packing, H: float, workdir, timeout: float, alpha: float = 0.0, tol: float = TOL,
                 max_chunks: int = 300) -> dict:
    """Run LIGGGHTS on ``packing``; the converged state read back, with wall time (s) and history.

    It stops at convergence, after ``max_chunks`` chunks, or when killed at ``timeout`` (s); in the
    last two cases ``converged`` is False and the state is that of the last finished chunk."""
    info = write_input(packing, H, workdir, alpha=alpha, tol=tol, max_chunks=max_chunks)
    exe = shutil.which("liggghts")
    if exe is None:
        raise RuntimeError("liggghts is not on PATH (Debian: apt-get install liggghts)")
    t0 = time.perf_counter()
    # unbuffered, or an MPI_ABORT swallows LIGGGHTS' own ERROR line
    cmd = ([shutil.which("stdbuf"), "-o0", "-e0"] if shutil.which("stdbuf") else []) + [exe]
    try:
        proc = subprocess.run(cmd + ["-in", info["input"].name, "-log", "log.liggghts"], cwd=workdir,
                              capture_output=True, text=True, timeout=timeout)
        out, timed_out = proc.stdout, False
    except subprocess.TimeoutExpired as exc:
        # run() has killed it; the dumps hold the last finished chunk, which is reported as not converged
        raw = exc.stdout or b""
        out, timed_out, proc = raw.decode(errors="replace") if isinstance(raw, bytes) else raw, True, None
    wall = time.perf_counter() - t0
    if proc is not None and (proc.returncode != 0 or "ERROR" in out):
        tail = "\n".join((out + proc.stderr).splitlines()[-15:])
        raise RuntimeError(f"liggghts failed (rc {proc.returncode}):\n{tail}")
    hist = read_conv(out)
    thermo = read_thermo(out)
    done = None if timed_out else re.search(r"^DONE step (\d+)", out, re.M)
    ran_out = re.search(r"^NOTCONVERGED step (\d+)", out, re.M)
    atoms = read_last(Path(workdir) / "atoms.dump")
    pairs = read_last(Path(workdir) / "pairs.dump")
    return {"info": info, "wall_time": wall, "history": hist, "converged": done is not None,
            "timed_out": timed_out,
            "steps": int(done.group(1)) if done else int(ran_out.group(1)) if ran_out else
            (int(hist[-1]["step"]) if hist else 0),
            "atoms": atoms, "pairs": pairs, "thermo": thermo}


def _timed(solve, repeat: int):
    """The last result of ``repeat`` calls and their median wall time (s); a fresh scene each call."""
    times, r = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        r = solve()
        times.append(time.perf_counter() - t)
    return r, statistics.median(times)


def compare(cells=(4, 4, 4), timeout: float = 600.0, workdir=None, repeat: int = 3) -> dict:
    """Both cases (alpha = 0, and SS304's alpha with LIGGGHTS' radii reset from T): thermoopt (median
    of ``repeat`` solves) and LIGGGHTS (one run each), with every number of the report."""
    work = Path(workdir or tempfile.mkdtemp(prefix="thermoopt-dem-"))
    cases = []
    for label, alpha in (("alpha = 0", 0.0), ("SS304 alpha", LIBRARY["SS304"].alpha)):
        s = scene(cells, alpha=alpha)
        r, t_ours = _timed(lambda: thermoopt.solve(scene(cells, alpha=alpha)), repeat)
        if not r.converged:
            raise RuntimeError(f"thermoopt did not converge ({label}): {r.message}")
        lg = run_liggghts(s.packing, s.H, work / f"alpha{alpha:g}", timeout, alpha=alpha)
        cases.append(_case(label, alpha, r, t_ours, lg, s.packing))
        if alpha == 0.0:
            # the same run to a 1000 times tighter criterion: is the per-contact gap the DEM's convergence?
            tight = _case(label, alpha, r, t_ours, run_liggghts(s.packing, s.H, work / "tight", timeout,
                                                                 tol=TIGHT), s.packing)
            keep = ("steps", "t_lg", "F_hot_lg", "f_lg", "f_ours", "converged_lg")
            cases[-1]["tight"] = {key: tight[key] for key in keep}
    return {"n": s.packing.n, "cells": list(cells), "cases": cases, "load": os.getloadavg(),
            "workdir": str(work)}


def _case(label: str, alpha: float, r, t_ours: float, lg: dict, p) -> dict:
    k = p.materials[0].k
    q = r.quantities
    at, pr = lg["atoms"], lg["pairs"]
    order = np.argsort(at["id"])
    T_lg = at["f_Temp[0]"][order]
    z_lg, R_lg = at["z"][order], at["radius"][order]
    F_cold_lg = float(np.sum(at["f_force_cold[3]"]))
    F_hot_lg = float(-np.sum(at["f_force_hot[3]"]))
    # LIGGGHTS' cold-wall law (fix_wall_gran.cpp) on its own converged state
    kw = k * WALL_FACTOR
    touch = z_lg < R_lg
    hc = 4.0 * k * kw / (k + kw) * np.sqrt(math.pi * np.clip(R_lg**2 - z_lg**2, 0.0, None))
    Q_lg = float(np.sum(np.where(touch, hc * (T_lg - T_COLD), 0.0)))
    wall = q["contact_j"] < 0
    ours, theirs = pair_forces(q, pr)
    both = sorted(set(ours) & set(theirs))
    fo = np.array([ours[c] for c in both])
    ft = np.array([theirs[c] for c in both])
    w_ours = np.zeros(p.n)
    np.add.at(w_ours, q["contact_i"][wall], q["contact_force"][wall])
    w_lg = (np.abs(at["f_force_cold[3]"]) + np.abs(at["f_force_hot[3]"]))[order]
    wsel = (w_ours > 0) | (w_lg > 0)
    g_lig, wmask = conductances(q, k, "liggghts")
    g_own, _ = conductances(q, k, "thermoopt")
    T_ours = q["T"]
    live = np.isfinite(T_ours)
    Q_law, T_law = network_heat(q, g_lig, wmask, T_COLD, T_HOT)
    return {
        "label": label, "alpha": alpha, "t_ours": t_ours, "t_lg": lg["wall_time"],
        "steps": lg["steps"], "converged_lg": lg["converged"], "dt": lg["info"]["dt"],
        "cp_scale": lg["info"]["cp_scale"],
        "F_ours": r.force, "F_hot_lg": F_hot_lg, "F_cold_lg": F_cold_lg,
        "Q_ours": r.heat, "Q_lg": Q_lg, "Q_ours_their_law": Q_law,
        "T_diff_law": float(np.nanmax(np.abs(T_lg - T_law)[live])) if live.any() else float("nan"),
        "law_ratio": g_lig / g_own,
        "pairs_ours": len(ours), "pairs_lg": len(theirs), "pairs_both": len(both),
        "f_ours": fo, "f_lg": ft, "wall_ours": w_ours[wsel], "wall_lg": w_lg[wsel],
        "T_diff": float(np.max(np.abs(T_lg[live] - T_ours[live]))) if live.any() else float("nan"),
        "residual_lg": float(np.max(np.abs(np.c_[at["fx"], at["fy"], at["fz"]]))),
        "contact_residual_lg": _contact_residual(at, pr),
        "history": lg["history"], "thermo": lg["thermo"], "rattlers": len(q["rattlers"]),
    }


def _contact_residual(at: dict, pr: dict) -> float:
    """Largest net contact force on a sphere (N) in LIGGGHTS' dumps: pair forces (on the first id,
    opposite on the second) plus wall forces. Unlike ``fx`` it leaves out the viscous damping, which
    balances what the contacts leave while a slow mode still creeps."""
    idx = {int(v): n for n, v in enumerate(at["id"])}
    i = np.array([idx[int(v)] for v in pr["c_pl[1]"]], dtype=int)
    j = np.array([idx[int(v)] for v in pr["c_pl[2]"]], dtype=int)
    f = np.c_[pr["c_pl[4]"], pr["c_pl[5]"], pr["c_pl[6]"]]
    net = np.zeros((len(idx), 3))
    np.add.at(net, i, f)
    np.add.at(net, j, -f)
    net[:, 2] += at["f_force_cold[3]"] + at["f_force_hot[3]"]
    return float(np.abs(net).max())


def rel(a: float, b: float) -> float:
    return (a - b) / b


def _rows(c: dict) -> list[tuple[str, str]]:
    fo, ft = c["f_ours"], c["f_lg"]
    corr = float(np.corrcoef(fo, ft)[0, 1]) if len(fo) > 1 else float("nan")
    big = fo > 0.01 * fo.mean()
    dev = np.abs(ft - fo)[big] / fo[big]
    # relative to ours where ours touches the wall: a wall contact only LIGGGHTS has shows in the contact rows
    has = c["wall_ours"] > 0
    wdev = np.abs(c["wall_lg"] - c["wall_ours"])[has] / c["wall_ours"][has]
    lr = c["law_ratio"]
    return [
        ("thermoopt wall time (s, median)", f"{c['t_ours']:.2f}"),
        ("LIGGGHTS wall time (s, one run)", f"{c['t_lg']:.1f}"),
        ("LIGGGHTS / thermoopt wall time", f"{c['t_lg'] / c['t_ours']:.0f}"),
        ("LIGGGHTS steps to < 1e-6 per 1e4 steps",
         f"{c['steps']}" + ("" if c["converged_lg"] else " (NOT reached)")),
        ("LIGGGHTS time step (s)", f"{c['dt']:.3g}"),
        ("mass scaling (density)", "1 (real masses)"),
        ("heat-capacity scaling", f"{c['cp_scale']:.3g}"),
        ("hot-wall force F: thermoopt / LIGGGHTS (N)", f"{c['F_ours']:.7g} / {c['F_hot_lg']:.7g}"),
        ("F relative difference (LIGGGHTS - ours) / ours", f"{rel(c['F_hot_lg'], c['F_ours']):.2e}"),
        ("LIGGGHTS cold-wall force (N)", f"{c['F_cold_lg']:.7g}"),
        ("pair contacts: thermoopt / LIGGGHTS / matched", f"{c['pairs_ours']} / {c['pairs_lg']} / {c['pairs_both']}"),
        ("per-contact force correlation (matched pairs)", f"{corr:.9f}"),
        ("per-contact max abs(F_LIGGGHTS - F_ours) / mean F (pairs)", f"{np.abs(ft - fo).max() / fo.mean():.2e}"),
        ("  max relative difference, pairs above 1 % of mean F", f"{dev.max():.2e} ({big.sum()} pairs)"),
        ("per-particle wall force max relative difference", f"{wdev.max():.2e}" if has.any() else ""),
        ("spheres on a wall: thermoopt / LIGGGHTS", f"{int(has.sum())} / {int((c['wall_lg'] > 0).sum())}"),
        ("LIGGGHTS max net contact force on a sphere / mean pair force", f"{c['contact_residual_lg'] / fo.mean():.1e}"),
        ("  the same with its viscous damping force (dump fx, fy, fz)", f"{c['residual_lg'] / fo.mean():.1e}"),
        ("heat flow Q: thermoopt (2ak) / LIGGGHTS (W)", f"{c['Q_ours']:.6g} / {c['Q_lg']:.6g}"),
        ("Q ratio LIGGGHTS / thermoopt", f"{c['Q_lg'] / c['Q_ours']:.5f}"),
        ("conductance ratio, their law / 2ak, per contact (min..max)", f"{lr.min():.5f}..{lr.max():.5f}"),
        ("thermoopt's network with LIGGGHTS' law: Q (W)", f"{c['Q_ours_their_law']:.6g}"),
        ("  LIGGGHTS' Q relative to it", f"{rel(c['Q_lg'], c['Q_ours_their_law']):.2e}"),
        (f"criterion {TIGHT:g} per 1e4 steps: steps, LIGGGHTS wall time (s)",
         f"{c['tight']['steps']}, {c['tight']['t_lg']:.1f}" if "tight" in c else "not run"),
        (f"  then F relative difference, per-contact max abs(dF) / mean F",
         f"{rel(c['tight']['F_hot_lg'], c['F_ours']):.2e}, "
         f"{np.abs(c['tight']['f_lg'] - c['tight']['f_ours']).max() / c['tight']['f_ours'].mean():.2e}"
         if "tight" in c else ""),
        ("max abs(T_LIGGGHTS - T_thermoopt) (K)", f"{c['T_diff']:.2e}"),
        ("  the same, T of thermoopt's network with LIGGGHTS' law (K)", f"{c['T_diff_law']:.2e}"),
    ]


def table(c: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows: one column per case."""
    per = [_rows(case) for case in c["cases"]]
    head = ["quantity"] + [case["label"] for case in c["cases"]]
    rows = [[per[0][i][0]] + [p[i][1] for p in per] for i in range(len(per[0]))]
    a, b = c["cases"][0], c["cases"][1]
    rows.append(["expansion's effect on thermoopt's F, Q (vs alpha = 0)", "",
                 f"{rel(b['F_ours'], a['F_ours']):+.1%}, {rel(b['Q_ours'], a['Q_ours']):+.1%}"])
    rows.append(["load average (1, 5, 15 min) at the end", ", ".join(f"{v:.2f}" for v in c["load"]), ""])
    return head, rows


def chart(c: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    hi = 0.0
    for case, col in zip(c["cases"], ("C0", "C3")):
        fo, ft = case["f_ours"], case["f_lg"]
        ax1.scatter(fo, ft, s=8, color=col, label=f"{case['label']}: pair contacts ({len(fo)})")
        ax1.scatter(case["wall_ours"], case["wall_lg"], s=16, marker="x", color=col,
                    label=f"{case['label']}: wall contacts ({len(case['wall_ours'])})")
        hi = max(hi, fo.max(), case["wall_ours"].max())
        th = case["thermo"]
        dev = np.abs(th[:, 2] - case["F_ours"]) / case["F_ours"]
        ax2.semilogy(th[:, 0], np.maximum(dev, 1e-17), color=col,
                     label=f"{case['label']}: abs(F_hot - F_thermoopt) / F_thermoopt")
        h = case["history"]
        ax2.semilogy([e["step"] for e in h], [max(e["rT"], 1e-17) for e in h], "s--", color=col,
                     label=f"{case['label']}: max abs(dT_i) / dT over {CHUNK} steps")
    ax1.plot([0, 1.05 * hi], [0, 1.05 * hi], "k-", lw=0.6)
    ax1.set_xlabel("thermoopt contact force (N)")
    ax1.set_ylabel("LIGGGHTS contact force (N)")
    ax1.set_title(f"N = {c['n']} SS304 spheres, eps = {EPS}, dT = {T_HOT - T_COLD:g} K")
    ax1.legend(fontsize=8)
    ax2.axhline(TOL, color="k", lw=0.6, ls=":")
    ax2.set_xlabel("LIGGGHTS step")
    ax2.set_ylabel("relative")
    t = ", ".join(f"{x['t_lg']:.0f} s vs {x['t_ours']:.2f} s" for x in c["cases"])
    ax2.set_title(f"LIGGGHTS convergence (LIGGGHTS vs thermoopt: {t})", fontsize=9)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(c: dict) -> str:
    head, rows = table(c)
    a = c["cases"][0]
    gap = lambda d: np.abs(d["f_lg"] - d["f_ours"]).max()
    shrink, more = gap(a) / gap(a["tight"]), a["tight"]["steps"] / a["steps"]
    out = [SECTION, "",
           "Generated by `python -m benchmarks.dem` (LIGGGHTS 3.8.0 from Debian, 1 MPI rank; one LIGGGHTS "
           "run per case, thermoopt the median of 3). The same packing (FCC, 4 x 4 x 4 cells, "
           f"{c['n']} SS304 spheres, R = 1 mm, radii shrunk by 0..0.2 % (seed 1), periodic sides, "
           f"eps = {EPS}, {T_COLD:g} K / {T_HOT:g} K, perfect walls) solved by thermoopt directly and by "
           "LIGGGHTS time-stepped until the relative changes of both wall forces and of every "
           f"temperature (over dT) are below {TOL:g} over {CHUNK} steps. Wall times on a shared 2-core "
           "machine: read the ratio, not the digits. `python -m benchmarks` rewrites this file without "
           "this section (it needs LIGGGHTS): run `python -m benchmarks.dem` after it.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    out += ["", "![per-contact forces and LIGGGHTS convergence](img/dem_vs_thermoopt.png)", "",
            "Reading the numbers:", "",
            "- The force networks are the same network: every contact of one is a contact of the other. "
            "The per-contact gap left at the issue's criterion is the DEM run's: with a "
            f"{TOL / TIGHT:g} times tighter criterion it shrinks {shrink:.0f} times (rows under "
            f"\"criterion {TIGHT:g}\"), at {more:.1f} times the steps; the wall forces agree better "
            "still (the F row; the wall type's 1e6 E leaves a 1e-6 compliance in wall contacts). The "
            "largest relative differences are on the weak contacts.",
            "- The temperatures differ by up to the max abs(T) difference in the table because LIGGGHTS' "
            "conductance is sqrt(2 pi) times 2ak only to first order in gamma/R: the factor runs over "
            "the range in the table, so its temperature field is slightly different. Re-solving the "
            "heat on thermoopt's network with LIGGGHTS' exact conductances (\"network with LIGGGHTS' "
            "law\") takes that out; what is left (the row under it) is the DEM run's distance from its "
            "own steady state when the stopping criterion fired, the same for Q.",
            "- The DEM time is short here only because the heat capacity is scaled by about 2e-6 and "
            "the packing is small and already affinely compressed at the start; the step count grows "
            "with the packing's height (the slowest mode), and with real heat capacities the "
            "temperatures would need some 1e9 to 1e10 steps.", "",
            "What differs, and how the comparison is made honest:", "",
            "- **Thermal expansion**: LIGGGHTS-PUBLIC's radii do not depend on temperature. Case "
            "\"alpha = 0\" compares like with like; in case \"SS304 alpha\" the LIGGGHTS input emulates "
            "MODEL.md's law (8): 20 times per 1e4 steps every diameter is reset to 2 R_ref (1 + alpha "
            "(T - T_ref)) with `set group all diameter v_dnew` (an atom-style variable of `f_Temp`), a "
            "staggered coupling whose fixed point is thermoopt's. This is not a LIGGGHTS feature: a user "
            "would have to know to write it.",
            "- **Conduction law**: `fix heat/gran/conduction` (doc page and `fix_heat_gran_conduction.cpp`, "
            "`fix_wall_gran.cpp`) uses h = 4 k1 k2 / (k1 + k2) sqrt(A), A = pi r_c^2 with r_c the radius "
            "of the geometric intersection circle of the undeformed spheres (sphere and plane at the "
            "walls: r_c^2 = R^2 - d^2), not Hertz's a. For equal spheres r_c^2 = R gamma - gamma^2/4 = "
            "2 a^2 (1 - gamma / 4R), so h = 2 sqrt(2 pi) k a (1 - gamma/4R)^(1/2) against MODEL.md's 2 a k*: "
            "a factor sqrt(2 pi) = 2.5066 less O(gamma/R), the same at the walls (4 k a_g against "
            "LIGGGHTS' 4 k sqrt(2 pi R delta), with the wall type's k at 1e6 k). One constant factor on "
            "every conductance leaves the temperatures unchanged and multiplies Q by it; the row "
            "\"thermoopt's network with their law\" re-solves the heat on thermoopt's contacts with "
            "LIGGGHTS' exact conductances.",
            "- **Walls**: a LIGGGHTS wall is an atom type with its own E and k; type 2 has 1e6 times the "
            "spheres' E and k, making it the rigid, perfectly conducting plane of MODEL.md (h_wall = inf).",
            "- **Friction and damping**: `tangential no_history` with friction 0 (no tangential force); "
            f"normal dashpots (restitution {RESTITUTION}) and a global `fix viscous` settle the packing. "
            "They change the path, not the static state; but while a slow mode still creeps the viscous force "
            "balances part of the contacts' imbalance, so the net contact force (from the pair and wall "
            "dumps) is the honest residual, not the dumped fx, fy, fz.",
            "- **Scaling**: masses are real (density scaling would lengthen dt by sqrt(factor), not cut "
            "the step count, which the stiffness-to-mass ratio sets). The heat capacity is scaled (factor "
            "in the table) to make a sphere's thermal time about 20 steps; with the real c_p it is of "
            "order 1e7 steps, so the temperatures would need about 1e9 to 1e10 steps to settle.", ""]
    return "\n".join(out)

# ------------------------------------------------------------------ random packings
RANDOM_SECTION = "## Against a DEM route on random packings (LIGGGHTS)"
RANDOM_SIZES = (100, 250, 500)
RANDOM_CHART = "dem_random_cost.png"


def random_scene(n: int, alpha: float = 0.0):
    """The issue's random packing of ``n`` spheres (``benchmarks.packings``: LS, radii +-10 %, periodic
    sides, cached) as a scene at eps = ``EPS``, ``T_COLD`` / ``T_HOT`` (K), perfect walls; ``alpha``
    (1/K) replaces SS304's expansion coefficient. Returns the scene and the packing's cache record."""
    import dataclasses

    from thermoopt.materials import Material
    from thermoopt.packing.scene import PackingScene

    from .packings import random_packing_cached

    p, record = random_packing_cached(n, log=lambda *_: None)
    m = LIBRARY["SS304"]
    mat = Material(E=m.E, nu=m.nu, k=m.k, alpha=alpha, name="SS304" if alpha == m.alpha else "SS304, alpha 0")
    p = dataclasses.replace(p, materials=(mat,), names=(mat.name,))
    return PackingScene.from_packing(p, {"strain": EPS, "t_cold": T_COLD, "t_hot": T_HOT}), record


class _OutOfTime(Exception):
    pass


def _alarm(signum, frame):
    raise _OutOfTime


def _solve_timed(n: int, alpha: float, repeat: int, budget: float = 20.0, limit: float = 300.0):
    """thermoopt on the random packing: (result or None, median wall time s, runs, failure text or '').

    Solves ``repeat`` times, or once when the first solve takes longer than ``budget`` (s): the
    machine is shared, and a slow solve's median says little more than one run. A solve still
    running after ``limit`` (s) is stopped (SIGALRM, main thread) and recorded as a failure."""
    import signal

    times, r = [], None
    for _ in range(repeat):
        if times and times[0] > budget:
            break
        s, _ = random_scene(n, alpha)
        t = time.perf_counter()
        old = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, limit)
        try:
            r = thermoopt.solve(s)
        except _OutOfTime:
            return None, time.perf_counter() - t, 1, f"no answer within {limit:.0f} s (stopped)"
        except Exception as exc:  # a failure is a result of the benchmark: recorded, not hidden
            return None, time.perf_counter() - t, 1, f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        times.append(time.perf_counter() - t)
        if not r.converged:
            return None, times[-1], 1, f"not converged: {r.message}"
    return r, statistics.median(times), len(times), ""


def compare_random(sizes=RANDOM_SIZES, timeout: float = 300.0, workdir=None, repeat: int = 3,
                   alphas=(0.0, LIBRARY["SS304"].alpha), log=print, solve_limit: float = 300.0) -> dict:
    """thermoopt (median of ``repeat`` solves, each stopped after ``solve_limit`` s) and LIGGGHTS (one
    run, at most ``timeout`` s) on the cached random packing at each size, for each ``alphas`` (1/K);
    a failure of either route is recorded."""
    work = Path(workdir or tempfile.mkdtemp(prefix="thermoopt-dem-random-"))
    cases = []
    for n in sizes:
        for alpha in alphas:
            label = f"N = {n}" + ("" if alpha == 0.0 else ", SS304 alpha")
            s, record = random_scene(n, alpha)
            r, t_ours, runs, failure = _solve_timed(n, alpha, repeat, limit=solve_limit)
            log(f"{label}: thermoopt {t_ours:.2f} s {failure or 'ok'}; LIGGGHTS ...")
            try:
                lg = run_liggghts(s.packing, s.H, work / f"n{n}-alpha{alpha:g}", timeout, alpha=alpha,
                                  max_chunks=1_000_000)  # the time bound stops it
            except RuntimeError as exc:
                lg, lg_failure = None, str(exc).splitlines()[0]
            else:
                lg_failure = ""
            load = os.getloadavg()
            case = {"label": label, "n": n, "alpha": alpha, "t_ours": t_ours, "runs": runs, "failure": failure,
                    "lg_failure": lg_failure, "load": load, "generation_s": record["seconds"]}
            if lg is not None:
                case.update(t_lg=lg["wall_time"], steps=lg["steps"], converged_lg=lg["converged"],
                            dt=lg["info"]["dt"], cp_scale=lg["info"]["cp_scale"])
            if r is not None and lg is not None:
                case.update(_case(label, alpha, r, t_ours, lg, s.packing), n=n, load=load, failure="", runs=runs,
                            lg_failure="", generation_s=record["seconds"], contact_sets=_contact_sets(r, lg))
            log(f"{label}: LIGGGHTS {case.get('t_lg', float('nan')):.1f} s, {case.get('steps')} steps "
                f"{lg_failure or ''}")
            cases.append(case)
    return {"cases": cases, "workdir": str(work), "timeout": timeout, "solve_limit": solve_limit}


def pair_forces(q: dict, pr: dict) -> tuple[dict, dict]:
    """Pair contact forces (N) by sorted particle pair: thermoopt's (``q``, its ``quantities``) and
    LIGGGHTS' (``pr``, its ``pair/gran/local`` dump; ids are thermoopt's index + 1; nonzero forces)."""
    wall = q["contact_j"] < 0
    ours = {(min(a, b), max(a, b)): f for a, b, f in zip(q["contact_i"][~wall], q["contact_j"][~wall],
                                                        q["contact_force"][~wall])}
    fl = np.sqrt(pr["c_pl[4]"]**2 + pr["c_pl[5]"]**2 + pr["c_pl[6]"]**2)
    theirs = {(min(a, b), max(a, b)): f for a, b, f in
              zip(pr["c_pl[1]"].astype(int) - 1, pr["c_pl[2]"].astype(int) - 1, fl) if f > 0}
    return ours, theirs


def _contact_sets(r, lg: dict) -> dict:
    """Pair contacts in one route's set only (LIGGGHTS' with a nonzero force), and the largest force
    (N) such a contact carries in the route that has it."""
    ours, theirs = pair_forces(r.quantities, lg["pairs"])
    only_ours, only_theirs = set(ours) - set(theirs), set(theirs) - set(ours)
    return {"only_ours": len(only_ours), "only_theirs": len(only_theirs),
            "max_only_ours": max((ours[c] for c in only_ours), default=0.0),
            "max_only_theirs": max((theirs[c] for c in only_theirs), default=0.0)}


def random_table(c: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows, one column per case; a route that failed says so in its rows."""
    per = []
    for case in c["cases"]:
        rows = [("spheres (LS packing, generated once in s)", f"{case['n']} ({case['generation_s']:.1f})"),
                ("thermoopt solves timed (median)", f"{case['runs']}"),
                ("thermoopt", "converged" if not case["failure"] else f"FAILED after {case['t_ours']:.1f} s: "
                 f"{case['failure']}"),
                ("LIGGGHTS", "ran" if not case["lg_failure"] else f"FAILED: {case['lg_failure']}")]
        if "F_ours" in case:
            # the FCC table's tighter-criterion rows: that second run is not made on random packings
            rows += [row for row in _rows(case) if f"criterion {TIGHT:g}" not in row[0] and "then F" not in row[0]]
            cs, fo = case["contact_sets"], case["f_ours"]
            rows += [("pair contacts only in thermoopt's / only in LIGGGHTS' set",
                      f"{cs['only_ours']} / {cs['only_theirs']}"),
                     ("  the largest force such a contact carries / mean F",
                      f"{cs['max_only_ours'] / fo.mean():.1e} / {cs['max_only_theirs'] / fo.mean():.1e}"),
                     ("rattlers (thermoopt)", f"{case['rattlers']}")]
        elif "t_lg" in case:
            rows += [("LIGGGHTS wall time (s, one run)", f"{case['t_lg']:.1f}"),
                     ("LIGGGHTS steps to < 1e-6 per 1e4 steps",
                      f"{case['steps']}" + ("" if case["converged_lg"] else " (NOT reached)")),
                     ("LIGGGHTS time step (s)", f"{case['dt']:.3g}"),
                     ("mass scaling (density)", "1 (real masses)"),
                     ("heat-capacity scaling", f"{case['cp_scale']:.3g}")]
        if "t_lg" in case:
            rows.append(("LIGGGHTS steps per second", f"{case['steps'] / case['t_lg']:.0f}"))
        rows.append(("load average (1, 5, 15 min) after the case", ", ".join(f"{v:.2f}" for v in case["load"])))
        per.append(dict(rows))
    labels = []
    for d in per:
        labels += [k for k in d if k not in labels]
    head = ["quantity"] + [case["label"] for case in c["cases"]]
    return head, [[k] + [d.get(k, "") for d in per] for k in labels]


def random_chart(c: dict, path) -> None:
    """Cost against N for both routes, LIGGGHTS' step count, and the per-contact forces of the largest N."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.6))
    for alpha, mark in ((0.0, "o"), (LIBRARY["SS304"].alpha, "s")):
        cs = [x for x in c["cases"] if x["alpha"] == alpha]
        if not cs:
            continue
        tag = "alpha = 0" if alpha == 0.0 else "SS304 alpha"
        ok = [x for x in cs if not x["failure"]]
        bad = [x for x in cs if x["failure"]]
        if ok:
            ax1.loglog([x["n"] for x in ok], [x["t_ours"] for x in ok], mark + "-", color="C0",
                       label=f"thermoopt, median solve ({tag})")
        if bad:
            ax1.loglog([x["n"] for x in bad], [x["t_ours"] for x in bad], "x", color="C0", ms=10,
                       label=f"thermoopt FAILED, time to failure ({tag})")
        lg = [x for x in cs if "t_lg" in x]
        ax1.loglog([x["n"] for x in lg], [x["t_lg"] for x in lg], "--", color="C3")
        ax2.loglog([x["n"] for x in lg], [x["steps"] for x in lg], "--", color="C3")
        for done, face, what in ((True, "C3", "to 1e-6 per 1e4 steps"), (False, "none", "stopped by the time bound")):
            sel = [x for x in lg if x["converged_lg"] == done]
            if sel:
                ax1.loglog([x["n"] for x in sel], [x["t_lg"] for x in sel], mark, color="C3", mfc=face,
                           label=f"LIGGGHTS {what} ({tag})")
                ax2.loglog([x["n"] for x in sel], [x["steps"] for x in sel], mark, color="C3", mfc=face,
                           label=f"{what} ({tag})")
    ax1.set_xlabel("spheres N")
    ax1.set_ylabel("wall time (s)")
    ax1.set_title("cost against N (shared 2-core machine)", fontsize=10)
    ax1.legend(fontsize=7)
    ax2.set_xlabel("spheres N")
    ax2.set_ylabel("LIGGGHTS steps")
    ax2.set_title("LIGGGHTS steps (to the criterion or the time bound)", fontsize=10)
    ax2.legend(fontsize=7)
    done = [x for x in c["cases"] if "f_ours" in x]
    # the largest case that settled on thermoopt's contact set, and the largest of all
    same = [x for x in done if x["converged_lg"] and not (x["contact_sets"]["only_ours"] or
                                                            x["contact_sets"]["only_theirs"])]
    shown = {id(x): x for x in ([max(same, key=lambda d: d["n"])] if same else []) +
             ([max(done, key=lambda d: d["n"])] if done else [])}
    hi = 0.0
    for x, col in zip(shown.values(), ("C0", "C1")):
        ax3.scatter(x["f_ours"], x["f_lg"], s=6, color=col, label=f"{x['label']}: pairs ({len(x['f_ours'])})")
        ax3.scatter(x["wall_ours"], x["wall_lg"], s=14, marker="x", color=col,
                    label=f"{x['label']}: walls ({len(x['wall_ours'])})")
        hi = max(hi, 1.05 * max(x["f_ours"].max(), x["wall_ours"].max()))
    if shown:
        ax3.plot([0, hi], [0, hi], "k-", lw=0.6)
        ax3.set_title("per-contact force (matched pairs; spheres on a wall)", fontsize=10)
        ax3.legend(fontsize=7)
    ax3.set_xlabel("thermoopt contact force (N)")
    ax3.set_ylabel("LIGGGHTS contact force (N)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _slope(ns, ts) -> float:
    """Least-squares exponent b of t ~ N^b (NaN with fewer than two sizes)."""
    if len(ns) < 2:
        return float("nan")
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


#: Force (over the mean contact force) below which a contact in one contact set only is a grazing one.
GRAZING = 1e-6


def random_notes(c: dict) -> list[str]:
    """The reading of a random-packing run, every number taken from ``c``."""
    cases = c["cases"]
    both = [x for x in cases if "F_ours" in x]
    notes = ["Reading the numbers:", ""]
    for alpha in sorted({x["alpha"] for x in cases}):
        group = [x for x in cases if x["alpha"] == alpha]
        ok = [x for x in group if not x["failure"]]
        lg = [x for x in group if "t_lg" in x]
        if not lg:
            continue
        tag = "alpha = 0" if alpha == 0.0 else "SS304 alpha"
        ratio = ", ".join(f"{x['t_lg'] / x['t_ours']:.0f} at N = {x['n']}" +
                          ("" if x["converged_lg"] else " (LIGGGHTS not converged)")
                          for x in lg if not x["failure"])
        conv = [x for x in lg if x["converged_lg"]]
        fits = ([f"thermoopt b = {_slope([x['n'] for x in ok], [x['t_ours'] for x in ok]):.2f}"] if len(ok) > 1 else []) \
            + ([f"LIGGGHTS b = {_slope([x['n'] for x in conv], [x['t_lg'] for x in conv]):.2f}"] if len(conv) > 1 else [])
        notes.append(f"- **Cost, {tag}**: LIGGGHTS over thermoopt wall time: {ratio or 'no size where both ran'}"
                     + (" (where LIGGGHTS was stopped by the time bound the ratio is a lower bound)" if ratio and
                        len(conv) < len(lg) else "") + ". "
                     + (f"Growth t ~ N^b fitted over these sizes: {', '.join(fits)}. " if fits else "")
                     + f"LIGGGHTS reached the criterion at {len(conv)} of {len(lg)} sizes.")
    failed = [x for x in cases if x["failure"]]
    if failed:
        notes.append("- **thermoopt failures** (main's packing solver; a faster one is being written on "
                     "another branch and this benchmark runs unchanged with it): " +
                     "; ".join(f"{x['label']}: {x['failure']}" for x in failed) + ".")
    slow = [x for x in cases if "t_lg" in x and not x["converged_lg"]]
    if slow:
        def last(x):
            h = x.get("history")
            if not h:
                return f"{x['steps']} steps"
            return (f"{x['steps']} steps; over its last {CHUNK} steps the hot-wall force still changed by "
                    f"{h[-1]['rFh']:.1e} and a temperature by {h[-1]['rT']:.1e} of dT")
        notes.append("- **LIGGGHTS did not reach the criterion** within the time bound at: " +
                     ", ".join(f"{x['label']} ({last(x)})" for x in slow) +
                     "; its numbers there are those of the last finished chunk. A random packing "
                     "rearranges while it settles (contacts open and close, the wall force jumps), its "
                     "soft, overdamped modes creep for millions of steps, and a sphere held by weak contacts "
                     "has a thermal time m c_p / sum(h) far above the typical one the heat-capacity scaling "
                     "was sized for, so its temperature creeps after the forces have settled.")
    if both:
        only = sum(x["contact_sets"]["only_ours"] + x["contact_sets"]["only_theirs"] for x in both)
        pairs = sum(x["pairs_ours"] for x in both)
        worst = max(max(x["contact_sets"]["max_only_ours"], x["contact_sets"]["max_only_theirs"]) /
                    x["f_ours"].mean() for x in both)
        corr = min(float(np.corrcoef(x["f_ours"], x["f_lg"])[0, 1]) for x in both)
        dF = max(abs(rel(x["F_hot_lg"], x["F_ours"])) for x in both)
        notes.append(f"- **Force network**: {only} of {pairs} thermoopt pair contacts (all sizes) are in one "
                     f"contact set only, the largest of them carrying {worst:.1e} of the mean contact force; "
                     f"the matched contacts' forces correlate to at least {corr:.6f} and the hot-wall forces "
                     f"differ by at most {dF:.1e} (relative).")
        for x in both:
            cs = x["contact_sets"]
            largest = max(cs["max_only_ours"], cs["max_only_theirs"]) / x["f_ours"].mean()
            if (cs["only_ours"] or cs["only_theirs"]) and largest <= GRAZING:
                # a pair that one code closes by rounding carries nothing: the same state, not another one
                notes.append(f"- **{x['label']}: the same state.** The {cs['only_ours'] + cs['only_theirs']} "
                             f"pair contacts in one set only are grazing (the largest carries {largest:.1e} of "
                             f"the mean force), and the hot-wall forces differ by "
                             f"{rel(x['F_hot_lg'], x['F_ours']):+.1e}.")
            elif cs["only_ours"] or cs["only_theirs"]:
                notes.append(
                    f"- **{x['label']}: two different states.** {cs['only_ours']} pair contacts are only in "
                    f"thermoopt's set and {cs['only_theirs']} only in LIGGGHTS' (the largest carrying "
                    f"{max(cs['max_only_ours'], cs['max_only_theirs']) / x['f_ours'].mean():.1f} times the mean "
                    f"force), and the hot-wall forces differ by {rel(x['F_hot_lg'], x['F_ours']):+.1e}. "
                    "thermoopt's answer passed its verifier (per-sphere force and heat balance, a complete "
                    "contact set); LIGGGHTS' largest net contact force on a sphere is "
                    f"{x['contact_residual_lg'] / x['f_ours'].mean():.1e} of the mean pair force"
                    + ("" if x["converged_lg"] else " and it had not met the criterion") +
                    ". A compressed random packing has more than one stable state, and a damped dynamics "
                    "from the affinely compressed start need not end in the one a static solve finds.")
        lo = min(float(x["law_ratio"].min()) for x in both)
        hi = max(float(x["law_ratio"].max()) for x in both)
        text = (f"- **Conduction law**: LIGGGHTS' conductance over MODEL.md's 2 a k* runs from {lo:.4f} "
                f"to {hi:.4f} per contact (sqrt(2 pi) = {math.sqrt(2 * math.pi):.4f} less O(gamma/R), the "
                "intersection circle of the undeformed spheres against Hertz's a; see the FCC section).")
        # the temperatures say something about the law only where LIGGGHTS settled on the same network
        settled = [x for x in both if x["converged_lg"] and not (x["contact_sets"]["only_ours"] or
                                                                 x["contact_sets"]["only_theirs"])]
        if settled:
            qr = [x["Q_lg"] / x["Q_ours"] for x in settled]
            text += (f" Where LIGGGHTS settled on thermoopt's contact set ({', '.join(x['label'] for x in settled)}) "
                     f"its heat flow is {min(qr):.4f} to {max(qr):.4f} times ours and its temperatures differ by up "
                     f"to {max(x['T_diff'] for x in settled):.2e} K; re-solving the heat on thermoopt's network with "
                     "LIGGGHTS' exact conductances brings that to "
                     f"{max(x['T_diff_law'] for x in settled):.2e} K: that gap is the law, not the network.")
        unsettled = [x for x in both if x not in settled]
        if unsettled:
            text += (" Elsewhere (" + ", ".join(f"{x['label']}: {x['T_diff']:.2g} K" for x in unsettled) +
                     ") the temperature gap is that of a DEM run not settled, or settled in another state.")
        notes.append(text)
    return notes


def random_markdown(c: dict, notes: list[str]) -> str:
    """The section RANDOM_SECTION: the table, the chart and ``notes`` (the reading of this run's numbers)."""
    head, rows = random_table(c)
    out = [RANDOM_SECTION, "",
           "Generated by `python -m benchmarks.dem --random " + " ".join(str(x["n"]) for x in c["cases"]
                                                                   if x["alpha"] == 0.0) +
           "` (LIGGGHTS 3.8.0 from Debian, 1 MPI rank, one run per case, at most "
           f"{c['timeout']:.0f} s; thermoopt the median of up to 3 solves, one when a solve takes over 20 s). The packings are the random ones of "
           "\"Random packings for the benchmarks\" (spheropack LS, SS304, R = 1 mm, radii +-10 %, periodic "
           f"sides), at eps = {EPS}, {T_COLD:g} K / {T_HOT:g} K, perfect walls; LIGGGHTS starts from the "
           "affinely compressed packing and is time-stepped until the relative changes of both wall forces "
           f"and of every temperature (over dT) are below {TOL:g} over {CHUNK} steps. The input, the "
           "walls, the damping and the conduction laws are those of the FCC comparison above; the time "
           "step is set by the smallest sphere, and with SS304's alpha LIGGGHTS' diameters are reset from "
           "its temperatures 20 times per 1e4 steps (the emulation described there). Masses are real (no "
           "density scaling); the heat capacity is scaled as in the table. Wall times on a "
           "shared 2-core machine, with the load beside them: read the ratios, not the digits.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    out += ["", f"![cost against N, LIGGGHTS steps, per-contact forces](img/{RANDOM_CHART})", ""]
    out += notes + [""]
    return "\n".join(out)



def write_section(md: str, path, section: str = SECTION) -> None:
    """Replace (or append) only the section titled ``section`` of ``path``; other sections are not touched."""
    p = Path(path)
    text = p.read_text() if p.exists() else "# Benchmarks\n"
    start = text.find(section + "\n")
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + md
    else:
        nxt = text.find("\n## ", start + len(section))
        text = text[:start] + md + (text[nxt + 1:] if nxt >= 0 else "")
    p.write_text(text.rstrip("\n") + "\n")


def _print_table(head: list[str], rows: list[list[str]], label: int, column: int) -> None:
    print(f"{head[0]:{label}s} " + " ".join(f"{h:>{column}s}" for h in head[1:]))
    for r in rows:
        print(f"{r[0]:{label}s} " + " ".join(f"{v:>{column}s}" for v in r[1:]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, nargs=3, default=[4, 4, 4], help="FCC cells (4 spheres each)")
    ap.add_argument("--timeout", type=float, default=600.0, help="LIGGGHTS wall-time bound per run (s)")
    ap.add_argument("--workdir", default=None, help="where LIGGGHTS writes (default: a temporary directory)")
    ap.add_argument("--no-docs", action="store_true", help="print only; do not write docs/")
    ap.add_argument("--solve-limit", type=float, default=300.0,
                    help="with --random: stop a thermoopt solve after this many s and record it as failed")
    ap.add_argument("--replot", metavar="FILE.pkl", help="with --random: rewrite the docs from a run's record")
    ap.add_argument("--random", type=int, nargs="*", metavar="N",
                    help=f"random packings of these sizes instead of the FCC one (default {RANDOM_SIZES})")
    args = ap.parse_args(argv)
    if args.random is not None:
        return main_random(args)
    c = compare(tuple(args.cells), args.timeout, args.workdir)
    _print_table(*table(c), 64, 26)
    print(f"LIGGGHTS files in {c['workdir']}")
    if not args.no_docs:
        chart(c, ROOT / "docs" / "img" / "dem_vs_thermoopt.png")
        write_section(markdown(c), ROOT / "docs" / "benchmarks.md")
    return 0


def main_random(args) -> int:
    import pickle

    if args.replot:  # the docs again from a finished run's record, without running anything
        c = pickle.loads(Path(args.replot).read_bytes())
    else:
        sizes = tuple(args.random) or RANDOM_SIZES
        c = compare_random(sizes, args.timeout, args.workdir, solve_limit=args.solve_limit)
        record = Path(c["workdir"]) / "compare.pkl"
        record.write_bytes(pickle.dumps(c))
        print(f"record of the run: {record} (--replot it)")
    _print_table(*random_table(c), 60, 24)
    print(f"LIGGGHTS files in {c['workdir']}")
    if not args.no_docs:
        random_chart(c, ROOT / "docs" / "img" / RANDOM_CHART)
        write_section(random_markdown(c, random_notes(c)), ROOT / "docs" / "benchmarks.md", RANDOM_SECTION)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
