"""``thermoopt solve`` on packing scenes: summary, INTERFACE.md's JSON, --vtk and --plot, exit codes 0/2/3."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import thermoopt
from thermoopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
FCC = str(ROOT / "problems" / "packing_fcc.toml")
SC = str(ROOT / "problems" / "packing_sc.toml")


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_summary_prints_the_network_statistics(capsys):
    rc, out, _ = run(["solve", FCC], capsys)
    assert rc == 0
    assert "coordination Z" in out and "rattlers" in out and "sigma_zz" in out and "heat flow / mean" in out


def test_json_has_every_key_of_the_interface(capsys, tmp_path):
    rc, out, _ = run(["solve", SC, "--json", "--vtk", tmp_path / "sc.vtu", "--plot", tmp_path / "sc.png"], capsys)
    assert rc == 0
    d = json.loads(out)
    for key in ("converged", "method", "iterations", "residual", "force", "heat", "stress", "k_eff",
                "stress_tensor", "coordination", "rattlers", "box", "particles", "contacts", "warnings"):
        assert key in d, key
    assert set(d["box"]) == {"Lx", "Ly", "H", "sides"}
    assert set(d["particles"]) >= {"x", "T", "radius", "u"}
    assert set(d["contacts"]) == {"i", "j", "overlap", "contact_radius", "force", "heat"}
    n = 90
    assert len(d["particles"]["x"]) == n and len(d["particles"]["x"][0]) == 3
    assert np.array(d["stress_tensor"]).shape == (3, 3)
    assert d["method"] == "auto:chains" and d["coordination"] == 2
    assert set(d["contacts"]["j"]) >= {-1, -2}
    assert (tmp_path / "sc.vtu").stat().st_size > 0 and (tmp_path / "sc.png").stat().st_size > 0


def test_contact_lost_exits_3_with_the_reason(capsys):
    # cooled to 150 K at the hot wall, the lattice contracts by about 1.3e-3 against a strain of 2e-4; from the
    # start's temperatures it has no load path at all, so the solve starts from its largest radii, where it
    # holds, and the heat balance cools it out of contact. (At strain 5e-4, closer to holding, the coupled
    # steps stalled at a residual of 5e-3 on a third of the runs, by rounding alone: a ConvergenceError, exit 3
    # without this reason; docs/packings.md.)
    rc, out, err = run(["solve", FCC, "--set", "load.t_hot=150", "--set", "load.strain=0.0002",
                        "--set", "solve.continuation=none"], capsys)
    assert rc == 3 and "load path" in err and err.count("\n") == 1


def test_cma_and_vtk_misuse_exit_2(capsys):
    assert run(["solve", FCC, "--model", "cma"], capsys)[0] == 2
    assert run(["solve", ROOT / "problems" / "quickstart.toml", "--vtk", "x.vtu"], capsys)[0] == 2


def test_a_csv_packing_file_solves(tmp_path):
    from thermoopt.packing import files, lattices

    p = lattices.lattice("fcc", [2, 2, 2], 1e-3, [thermoopt.LIBRARY["SS304"]], radius_spread=0.001, seed=2)
    rows = "\n".join(f"{x!r},{y!r},{z!r},{r!r}" for (x, y, z), r in zip(p.centres.tolist(), p.radii.tolist()))
    (tmp_path / "s.csv").write_text("x,y,z,radius\n" + rows + "\n")
    (tmp_path / "s.toml").write_text(f'[packing]\nfile = "s.csv"\nbox = [{p.Lx!r}, {p.Ly!r}, {p.H0!r}]\n'
                                     'material = "SS304"\n[load]\nstrain = 0.005\nt_cold = 300.0\n'
                                     't_hot = 500.0\nh_wall = 1e6\n')
    s = thermoopt.Scene.from_toml(tmp_path / "s.toml")
    assert s.n == p.n and np.allclose(s.packing.centres, p.centres, rtol=0, atol=1e-15)
    direct = thermoopt.solve(thermoopt.packing.scene.PackingScene.from_packing(p, dict(s.data["load"])))
    assert thermoopt.solve(s).force == pytest.approx(direct.force, rel=1e-9)
