"""Sweeps and fits on [packing] scenes: per point through thermoopt.solve, failures as rows."""
import math

import pytest

import thermoopt
from thermoopt.errors import InvalidScene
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


def test_fit_refuses_a_packing_scene(tmp_path):
    data = tmp_path / "m.csv"
    data.write_text("particle,T\n1,300\n")
    from thermoopt.inverse.fitting import fit

    with pytest.raises(InvalidScene, match="fits take chain scenes"):
        fit(thermoopt.Scene.from_dict(SCENE), str(data), ["h_wall"])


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
    data = tmp_path / "m.csv"
    data.write_text("particle,T\n1,300\n")
    assert main(["fit", str(scene), "--data", str(data), "--free", "h_wall"]) != 0
    assert "fits take chain scenes" in capsys.readouterr().err
