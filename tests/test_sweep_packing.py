"""Sweeps and fits on [packing] scenes: per point through thermoopt.solve, failures as rows."""
import math

import pytest

import thermoopt
from thermoopt.sweeps import sweep

SCENE = {
    "packing": {"lattice": "fcc", "cells": [1, 1, 1], "radius": 1e-3, "material": "SS304"},
    "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0},
}


def _scene(sweep_table):
    return thermoopt.Scene.from_dict(dict(SCENE, sweep=sweep_table))


def test_sweep_on_a_lattice_packing_gives_the_solve_per_point():
    scene = _scene({"load.strain": [0.001, 0.01], "load.t_hot": [150.0, 400.0]})
    table = sweep(scene)
    rows = table.to_dict("records") if hasattr(table, "to_dict") else [dict(zip(table.dtype.names, r)) for r in table]
    assert len(rows) == 4
    by = {(r["load.strain"], r["load.t_hot"]): r for r in rows}
    # cooled below t_cold at small strain the packing opens: a failure row with its reason, not the sweep's end
    lost = by[(0.001, 150.0)]
    assert not lost["converged"] and lost["message"] and math.isnan(lost["force"])
    ok = by[(0.01, 400.0)]
    assert ok["converged"] and ok["message"] == ""
    direct = thermoopt.solve(scene.without_sweep().replace({"load.strain": 0.01, "load.t_hot": 400.0}))
    for name in ("force", "heat", "stress", "k_eff"):
        assert ok[name] == pytest.approx(getattr(direct, name), rel=1e-9)
    assert ok["iterations"] >= 1 and ok["residual"] < 1e-8


def test_sweep_over_packing_keys(tmp_path):
    scene = _scene({"packing.lattice": ["sc", "fcc"]})
    out = tmp_path / "rows.csv"
    sweep(scene, out=out, table=False)
    lines = out.read_text().splitlines()
    assert lines[0].split(",")[:3] == ["packing.lattice", "converged", "force"]
    assert [line.split(",")[1] for line in lines[1:]] == ["true", "true"]


def test_command_line_sweep_and_fit_of_a_packing(tmp_path, capsys):
    from thermoopt.cli import main

    scene = tmp_path / "p.toml"
    scene.write_text('[packing]\nlattice = "sc"\ncells = [1, 1, 2]\nradius = 1e-3\nmaterial = "SS304"\n'
                     '[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 400.0\n'
                     '[sweep]\n"load.t_hot" = [350.0, 400.0]\n')
    out = tmp_path / "rows.csv"
    assert main(["sweep", str(scene), "--out", str(out), "--quiet"]) == 0
    rows = out.read_text().splitlines()
    assert len(rows) == 3 and all(",true," in r for r in rows[1:])
    # a fit of the same packing scene (tests/test_packing_fit.py has the recoveries): one value, one parameter
    data = tmp_path / "m.csv"
    data.write_text("particle,T\n1,320\n")
    assert main(["fit", str(scene), "--data", str(data), "--free", "h_wall", "--starts", "1"]) == 0
    assert "h_wall =" in capsys.readouterr().out


def test_packing_sweep_points_start_from_their_neighbour_and_rows_do_not_depend_on_the_chunking(tmp_path):
    import thermoopt.sweeps.chunk as chunk

    grid = {"load.strain": [0.002 + 0.0005 * i for i in range(11)]}
    scene = thermoopt.Scene.from_dict(dict(SCENE, sweep=grid))
    texts = []
    for size in (8192, 3, 1):
        out = tmp_path / f"rows{size}.csv"
        sweep(scene, out=out, table=False, chunk=size)
        texts.append(out.read_bytes())
    assert texts[0] == texts[1] == texts[2]
    warm = sweep(scene)
    chunk.PACKING_WARM_STARTS = False
    try:
        cold = sweep(scene)
    finally:
        chunk.PACKING_WARM_STARTS = True
    assert list(warm["converged"]) == [True] * 11 and list(cold["converged"]) == [True] * 11
    for name in ("force", "heat"):
        assert list(warm[name]) == pytest.approx(list(cold[name]), rel=1e-8)
    # the seeds (positions 0 and 8) start cold either way; the others, from the neighbour's answer scaled to
    # their wall gap, need fewer iterations than from the affine start
    others = [i for i in range(11) if i % 8]
    assert sum(warm["iterations"][i] for i in others) < sum(cold["iterations"][i] for i in others)
