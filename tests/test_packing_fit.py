"""Fits on packing scenes (issue 12, "Sweeps and fits work on packing scenes"): known constants recovered
from synthetic data made by the packing solver, the implicit derivatives against re-solved differences, the
data format's wall rows and its errors, and the command line."""
import json

import numpy as np
import pytest

import thermoopt
from thermoopt.errors import InvalidData, InvalidScene
from thermoopt.inverse import fit
from thermoopt.inverse.packing import PackingProblem, packing_measurements

HEX = {"packing": {"lattice": "hex", "cells": [2, 3], "radius": 1e-3, "material": "SS304"},
       "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 5e4}}
FCC = {"packing": {"lattice": "fcc", "cells": [1, 1, 2], "radius": 1e-3, "material": "SS304"},
       "load": {"strain": 0.004, "t_cold": 300.0, "t_hot": 600.0, "h_wall": 2e4}}
SS304 = {"name": "SS304", "E": 193e9, "nu": 0.29, "k": 16.2}


def _truth(base, alpha):
    scene = thermoopt.Scene.from_dict(base)
    return scene, thermoopt.solve(scene.replace({"packing.material": dict(SS304, alpha=alpha)}))


def test_hex_packing_fit_recovers_h_wall_and_alpha_from_temperatures_and_the_wall_force():
    scene, r = _truth(HEX, 1.6e-5)
    # sigmas of a measurement (exact data would weigh the residuals at the solver's tolerance, whose
    # rounding noise is no quadratic cost)
    data = {"particle": list(range(1, scene.n + 1)) + ["wall"], "T": [float(t) for t in r.T] + [None],
            "sigma_T": [0.01] * scene.n + [None], "force": [None] * scene.n + [r.force],
            "sigma_force": [None] * scene.n + [1e-4 * r.force]}
    f = fit(scene.replace({"load.h_wall": 3e5}), data, ["h_wall", "alpha"], starts=1)
    assert f.converged
    assert f.params["h_wall"] == pytest.approx(5e4, rel=1e-5)
    assert f.params["alpha"] == pytest.approx(1.6e-5, rel=1e-5)
    assert all(f.identifiable.values()) and all(v is not None for v in f.stderr.values())
    assert set(f.rms) == {"T", "force"} and f.rms["force"] < 1e-6 * r.force and f.cost < 1e-6
    # the fitted scene is a packing scene with the value written in, and it solves to the data
    mat = f.scene.to_dict()["packing"]["material"]
    assert mat["alpha"] == pytest.approx(1.6e-5, rel=1e-5) and f.scene.h_cold == f.scene.h_hot
    assert f.result.force == pytest.approx(r.force, rel=1e-6)
    out = json.loads(f.to_json())
    assert out["params"]["alpha"] == pytest.approx(1.6e-5, rel=1e-5) and len(out["fitted"]["T"]) == scene.n


def test_fcc_fit_of_the_cold_wall_to_the_walls_heat_and_displacements():
    scene, r = _truth(FCC, float(thermoopt.Scene.from_dict(FCC).packing.materials[0].alpha))
    truth = thermoopt.solve(scene.replace({"load.h_cold": 8e3}))
    rows = {"particle": [i + 1 for i in range(scene.n)] + ["wall"],
            "u": [float(truth.u[i, 2]) for i in range(scene.n)] + [None],
            "heat": [None] * scene.n + [truth.heat], "sigma_heat": [None] * scene.n + [1e-3 * truth.heat]}
    f = fit(scene, rows, ["h_cold"], starts=1)
    assert f.converged and f.params["h_cold"] == pytest.approx(8e3, rel=1e-5)
    assert f.sigma["heat"]["source"] == "given" and f.sigma["u"]["source"] == "estimated"


def test_implicit_derivatives_match_differences_of_solved_packings():
    scene = thermoopt.Scene.from_dict(HEX)
    n = scene.n
    data = {"particle": list(range(1, n + 1)) + ["wall", "wall"], "T": [400.0] * n + [None, None],
            "u": [1e-6] * n + [None, 5e-6], "force": [None] * n + [300.0, None], "heat": [None] * n + [0.1, None]}
    prob = PackingProblem.create(scene, data, ["h_wall", "alpha", "strain"], None, 1e-11)
    s0 = np.array([p.to_internal(v) for p, v in zip(prob.free, prob.start_values())])
    pt = prob.point(s0)
    prob.differentiate(pt)
    for j in range(len(s0)):
        e = np.zeros(len(s0))
        e[j] = 1e-4
        fd = (prob.point(s0 + e, pt).pred - prob.point(s0 - e, pt).pred) / 2e-4
        scale = np.maximum(np.abs(fd), 1e-12 * np.abs(pt.pred).max())
        assert np.max(np.abs(pt.dpred[:, j] - fd) / np.maximum(scale, np.abs(fd).max() * 1e-6)) < 1e-3, prob.free[j]
    # data order: u, T, then the wall's u (strain H0: its derivative in ln(strain) is itself), force, heat
    k = [p.name for p in prob.free].index("strain")
    assert pt.dpred[2 * n, k] == pytest.approx(scene.strain * scene.packing.H0, rel=1e-6)


def test_packing_data_errors_name_the_row_and_column(tmp_path):
    bad = tmp_path / "m.csv"
    bad.write_text("particle,T,force\n1,400,\n2,410,3.0\n")
    with pytest.raises(InvalidData, match=r"m.csv: row 3, column force: .*particle = wall"):
        packing_measurements(bad)
    bad.write_text("particle,T\n1,400\nwall,350\n")
    with pytest.raises(InvalidData, match=r"row 3 \(particle = wall\), column T"):
        packing_measurements(bad)
    bad.write_text("particle,u,force,sigma_force\nwall,,12.0,\n")
    with pytest.raises(InvalidData, match="sigma_force: empty"):
        packing_measurements(bad)
    bad.write_text("particle,heat\nwall,nan\n")
    with pytest.raises(InvalidData, match="not a finite number"):
        packing_measurements(bad)
    scene = thermoopt.Scene.from_dict(HEX)
    good = {"particle": [1, 2], "T": [400.0, 410.0]}
    with pytest.raises(InvalidScene, match="not one sphere"):
        fit(scene, good, ["alpha[2]"])
    with pytest.raises(InvalidScene, match="no table entries"):
        fit(scene, good, ["k@500"])
    with pytest.raises(InvalidScene, match="formulation = 'full'"):
        fit(scene, good, ["h_wall"], formulation="full")
    with pytest.raises(InvalidScene, match="no particle of material 'Al'"):
        fit(scene, good, ["alpha:Al"])
    with pytest.raises(InvalidData, match="outside 1..12"):
        fit(scene, {"particle": [13], "T": [400.0]}, ["h_wall"])
    with pytest.raises(InvalidData, match="1 measured value for 2 free parameters"):
        fit(scene, {"particle": ["wall"], "force": [300.0]}, ["h_wall", "alpha"])


def test_command_line_fit_of_a_packing(tmp_path, capsys):
    from thermoopt.cli import main

    scene = thermoopt.Scene.from_dict(HEX)
    truth = thermoopt.solve(scene.replace({"load.h_wall": 2e4}))
    path = tmp_path / "p.toml"
    path.write_text('[packing]\nlattice = "hex"\ncells = [2, 3]\nradius = 1e-3\nmaterial = "SS304"\n'
                    '[load]\nstrain = 0.005\nt_cold = 300.0\nt_hot = 500.0\nh_wall = 5e4\n')
    data = tmp_path / "m.csv"
    data.write_text("particle,T,heat\n" + "".join(f"{i + 1},{float(t)!r},\n" for i, t in enumerate(truth.T))
                    + f"wall,,{float(truth.heat)!r}\n")
    assert main(["fit", str(path), "--data", str(data), "--free", "h_wall", "--starts", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["converged"] and out["params"]["h_wall"] == pytest.approx(2e4, rel=1e-5)
    data.write_text("particle,T\nwall,400\n")
    assert main(["fit", str(path), "--data", str(data), "--free", "h_wall"]) == 2
    assert "particle = wall" in capsys.readouterr().err
