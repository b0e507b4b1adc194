"""Independent references for the packing tests: Hertz, conductances and a brute-force residual.

Written apart from the engine (no thermoopt.laws, contacts or packing.network):
MODEL.md's equations typed in again, and an O(N^2) contact search over the
periodic images.
"""
from __future__ import annotations

import itertools
import math

import numpy as np


def e_star(E1, nu1, E2, nu2):
    return 1.0 / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)


def hertz(Es, Rs, g):
    return 4.0 / 3.0 * Es * math.sqrt(Rs) * max(g, 0.0) ** 1.5


def wall_G(a, k, h):
    if math.isinf(h):
        return 4 * k * a
    return 1.0 / (1.0 / (4 * k * a) + 1.0 / (h * math.pi * a * a))


def brute_force_residual(scene, x, T, active):
    """(max |net force| / mean contact force, max |net heat| / mean |heat flow|, set of overlapping pairs)
    over the solved spheres, with every pair and every periodic image checked."""
    p = scene.packing
    N = p.n
    mats = p.materials
    E = np.array([mats[m].E for m in p.material])
    nu = np.array([mats[m].nu for m in p.material])
    k = np.array([mats[m].k for m in p.material])
    al = np.array([mats[m].alpha for m in p.material])
    # an unsolved sphere (a rattler) at its smallest radius between the wall temperatures
    lo, hi = min(scene.t_cold, scene.t_hot), max(scene.t_cold, scene.t_hot)
    Tn = np.where(active, T, np.where(al >= 0, lo, hi))
    R = p.radii * (1 + al * (Tn - scene.t_ref))
    H = (1 - scene.strain) * p.H0
    force = np.zeros((N, 3))
    heat = np.zeros(N)
    Fs, Qs, pairs = [], [], set()
    if p.sides == "periodic":
        ny = 0 if p.dim == 2 else 1
        shifts = [np.array([ix * p.Lx, iy * p.Ly, 0.0]) for ix in (-1, 0, 1) for iy in range(-ny, ny + 1)]
    else:
        shifts = [np.zeros(3)]
    for i, j in itertools.product(range(N), range(N)):
        for s in shifts:
            if i == j and not s.any():
                continue
            d = x[j] + s - x[i]
            dist = math.sqrt(d @ d)
            g = R[i] + R[j] - dist
            if g <= 0:
                continue
            n = d / dist
            Rs = R[i] * R[j] / (R[i] + R[j])
            F = hertz(e_star(E[i], nu[i], E[j], nu[j]), Rs, g)
            a = math.sqrt(g * Rs)
            Q = 2 * a * (2 * k[i] * k[j] / (k[i] + k[j])) * (Tn[i] - Tn[j])
            force[i] -= F * n  # j's push on i (each ordered pair once: i's own side)
            heat[i] -= Q
            if i < j or (i == j):
                Fs.append(F), Qs.append(abs(Q))
            pairs.add((min(i, j), max(i, j)))
    walls = [(2, +1, 0.0, scene.t_cold, scene.h_cold), (2, -1, H, scene.t_hot, scene.h_hot)]
    if p.sides == "walls":
        walls += [(0, +1, 0.0, None, None), (0, -1, p.Lx, None, None)]
        if p.dim == 3:
            walls += [(1, +1, 0.0, None, None), (1, -1, p.Ly, None, None)]
    for i in range(N):
        for axis, sign, pos, Tw, h in walls:
            dist = (x[i, axis] - pos) * sign
            g = 2 * (R[i] - dist)
            if g <= 0:
                continue
            Eg = E[i] / (2 * (1 - nu[i] ** 2))
            F = hertz(Eg, R[i] / 2, g)
            force[i, axis] += sign * F
            Fs.append(F)
            if Tw is not None:
                a = math.sqrt(g * R[i] / 2)
                Q = wall_G(a, k[i], h) * (Tn[i] - Tw)
                heat[i] -= Q
                Qs.append(abs(Q))
    axes = [0, 2] if p.dim == 2 else [0, 1, 2]
    rF = np.linalg.norm(force[active][:, axes], axis=1).max() / np.mean(Fs)
    rQ = np.abs(heat[active]).max() / max(np.mean(Qs), 1e-300)
    return rF, rQ, pairs
