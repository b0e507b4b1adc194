"""The keys of a scene's ``[packing]`` table (INTERFACE.md, "Packings"), with their allowed ranges.

Kept apart from the parser so that ``thermoopt.scene`` can list them (unknown-key
hints, ``--set packing.KEY=...``) without importing the packing solver.
"""
from __future__ import annotations

LATTICES = ("sc", "bcc", "fcc", "square", "hex")
LATTICES_2D = ("square", "hex")

PACKING_KEYS: dict[str, str] = {
    "lattice": "one of " + ", ".join(LATTICES) + " (square and hex are 2-D monolayers in x-z)",
    "cells": "cells along x, y, z: a list of 3 integers >= 1 (2-D lattices: [nx, nz])",
    "radius": "reference radius at t_ref (m), > 0",
    "material": "a library name (SS304, Al, PTFE) or an inline table {E, nu, k, alpha}",
    "materials": "per-particle names or inline tables, repeated to the number of spheres",
    "clearance": "lateral gap between lattice neighbours, a fraction of the diameter, 0 <= clearance < the "
                 "lattice's bound (sc, square: 1; fcc: 0.41; bcc: 0.22; hex: 1)",
    "sides": "periodic or walls",
    "radius_spread": "relative spread of lattice radii, each shrunk by a uniform fraction in [0, spread), "
                     "0 <= radius_spread < 0.5",
    "seed": "seed of the radius spread, an integer >= 0",
    "file": "a CSV file of spheres (columns x, y, z, radius[, material], m, at t_ref) or a LAMMPS/LIGGGHTS dump",
    "box": "with file: [Lx, Ly, H0] in m, each > 0 (Ly = 0 declares a 2-D packing)",
}
