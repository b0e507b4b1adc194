"""Random packings: jammed between the walls, deterministic, written as CSV that read_csv reads back."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from thermoopt.errors import InvalidScene
from thermoopt.packing.files import read, read_csv
from thermoopt.packing.pairs import near_pairs, separations
from thermoopt.packing.random import csv_box, packing_fraction, random_packing, write_csv

R = 1.0e-3
BIN = Path(sys.executable).parent


def largest_overlaps(p):
    """(pair overlap / R, cold-wall gap / R, hot-wall gap / R) by a brute-force search."""
    x, r = p.centres, p.radii
    d = x[None, :, :] - x[:, None, :]
    if p.periodic:
        d[..., 0] -= p.Lx * np.round(d[..., 0] / p.Lx)
        if p.dim == 3:
            d[..., 1] -= p.Ly * np.round(d[..., 1] / p.Ly)
    gap = np.linalg.norm(d, axis=2) - (r[:, None] + r[None, :])
    np.fill_diagonal(gap, np.inf)
    return -gap.min() / R, (x[:, 2] - r).min() / R, (p.H0 - x[:, 2] - r).min() / R


CASES = [dict(n=20), dict(n=20, dim=2), dict(n=25, dim=2, sides="walls", spread=0.3), dict(n=16, sides="walls"),
         dict(n=16, box=(4e-3, 4e-3))]


@pytest.mark.parametrize("kw", CASES)
def test_relax_packing_is_jammed_between_the_walls(kw):
    p = random_packing(radius=R, seed=3, method="relax", **kw)
    overlap, cold, hot = largest_overlaps(p)
    assert 0 < overlap < 0.01        # a contact network, far below the files' 5 % bound
    assert abs(cold) < 0.01 and abs(hot) < 0.01  # it touches both walls: the top layer carries the hot wall
    assert p.radii.mean() == pytest.approx(R)
    assert "soft-sphere" in p.source and "packing fraction" in p.source
    lo = 0.35 if p.dim == 3 else 0.65  # small boxes with side walls pack loosely
    assert lo < packing_fraction(p) < (0.75 if p.dim == 3 else 0.92)
    if "box" in kw:
        assert (p.Lx, p.Ly) == kw["box"]
    if kw.get("sides") == "walls":
        lateral = [0] if p.dim == 2 else [0, 1]
        for axis, L in zip(lateral, (p.Lx, p.Ly)):
            assert (p.centres[:, axis] - p.radii).min() > -0.01 * R
            assert (L - p.centres[:, axis] - p.radii).min() > -0.01 * R


def test_near_pairs_agree_with_brute_force():
    p = random_packing(30, R, 0.2, seed=5, method="relax")
    cutoff = 2.2 * R
    pairs = near_pairs(p.centres, cutoff, (p.Lx, p.Ly))
    d = np.linalg.norm(separations(p.centres, pairs, (p.Lx, p.Ly)), axis=1)
    found = {tuple(q) for q, dd in zip(pairs.tolist(), d) if dd < cutoff}
    x = p.centres
    delta = x[None] - x[:, None]
    for axis, L in ((0, p.Lx), (1, p.Ly)):
        delta[..., axis] -= L * np.round(delta[..., axis] / L)
    dist = np.linalg.norm(delta, axis=2)
    brute = {(i, j) for i in range(p.n) for j in range(i + 1, p.n) if dist[i, j] < cutoff}
    assert found == brute and len(brute) > p.n


def test_deterministic_for_a_seed_and_different_across_seeds():
    a, b = (random_packing(10, R, 0.2, seed=9, method="relax") for _ in range(2))
    c = random_packing(10, R, 0.2, seed=10, method="relax")
    assert np.array_equal(a.centres, b.centres) and np.array_equal(a.radii, b.radii)
    assert not np.array_equal(a.radii, c.radii)


@pytest.mark.parametrize("dim, sides", [(3, "periodic"), (2, "walls")])
def test_round_trip_through_csv(tmp_path, dim, sides):
    p = random_packing(15, R, 0.25, seed=1, sides=sides, dim=dim, material="Al", method="relax")
    path = tmp_path / "p.csv"
    write_csv(p, path)
    q = read_csv(path, csv_box(p), None, None, sides=sides)
    assert np.array_equal(q.centres, p.centres) and np.array_equal(q.radii, p.radii)
    assert (q.Lx, q.Ly, q.H0, q.dim, q.sides) == (p.Lx, p.Ly, p.H0, p.dim, p.sides)
    assert q.materials == p.materials
    r = read(path)  # the box and sides from the file's comment
    assert (r.Lx, r.Ly, r.H0, r.sides) == (p.Lx, p.Ly, p.H0, p.sides)


def test_spheropack_route_when_installed():
    pytest.importorskip("spheropack")
    for dim, sides in ((3, "periodic"), (2, "walls")):
        p = random_packing(20, R, 0.2, aspect=1.5, sides=sides, seed=2, dim=dim, method="ls")
        overlap, cold, hot = largest_overlaps(p)
        assert overlap < 1e-6 and abs(cold) < 1e-6 and abs(hot) < 1e-6  # jammed hard spheres: contacts at round-off
        assert p.H0 == pytest.approx(1.5 * p.Lx)
        assert "Lubachevsky-Stillinger" in p.source
    with pytest.raises(InvalidScene, match="relax"):
        random_packing(10, R, box=(5e-3, 5e-3), method="ls")


@pytest.mark.parametrize("kw, key", [(dict(n=0), "n"), (dict(radius=-1.0), "radius"), (dict(spread=1.0), "spread"),
                                     (dict(aspect=0.0), "aspect"), (dict(sides="open"), "sides"), (dict(dim=1), "dim"),
                                     (dict(method="fast"), "method"), (dict(box=(1e-3,)), "box"),
                                     (dict(box=(1.5e-3, 5e-3), method="relax"), "box"),
                                     (dict(seed=-1), "seed")])
def test_bad_arguments(kw, key):
    args = dict(n=10, radius=R) | kw
    with pytest.raises(InvalidScene) as info:
        random_packing(**args)
    assert info.value.key == key and "\n" not in str(info.value)


def run(*args, cwd):
    return subprocess.run([str(BIN / "thermoopt"), *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_cli_pack_writes_a_readable_file(tmp_path):
    out = run("pack", "--n", "12", "--radius", "1e-3", "--spread", "0.1", "--dim", "2", "--sides", "walls",
              "--seed", "4", "--method", "relax", "--out", "layer.csv", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "box = [" in out.stdout and 'sides = "walls"' in out.stdout and "[packing]" in out.stdout
    box = eval(next(line for line in out.stdout.splitlines() if line.startswith("box = "))[6:])
    p = read_csv(tmp_path / "layer.csv", box, None, None, sides="walls")
    assert p.n == 12 and p.dim == 2


@pytest.mark.parametrize("args", [["--n", "x", "--radius", "1e-3", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "0", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "1e-3"],
                                  ["--radius", "1e-3", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "1e-3", "--sides", "open", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "1e-3", "--spread", "2", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "1e-3", "--material", "wood", "--out", "a.csv"],
                                  ["--n", "5", "--radius", "1e-3", "--out", "missing/a.csv"]])
def test_cli_pack_bad_arguments_exit_2_with_one_line(tmp_path, monkeypatch, capsys, args):
    from thermoopt.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["pack", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert not (tmp_path / "a.csv").exists()


def test_cli_pack_bad_argument_exit_status_from_the_shell(tmp_path):
    out = run("pack", "--n", "5", "--radius", "0", "--out", "a.csv", cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.strip() == "error: --radius 0.0 is out of range; allowed: a radius > 0 (m)"
