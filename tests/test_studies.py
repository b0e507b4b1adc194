"""The paper's studies on reduced grids: files, columns, finite values and the physics they must show."""
from __future__ import annotations

import argparse
import csv
import math

import numpy as np
import pytest

import thermoopt
from thermoopt import cma
from thermoopt.errors import InvalidScene
from thermoopt.studies import STUDIES, add_cli, run_study
from thermoopt.studies._base import PROBLEMS, grid, reduce

COLUMNS = {
    "fig2": ["strain", "dT", "force_pma", "heat_pma", "k_eff_pma", "force_cma", "heat_cma_batchelor",
             "heat_cma_chan_tien", "heat_cma_siu_lee"],
    "fig3": ["strain", "dT", "force_pma", "force_cma", "force_ratio"],
    "fig4": ["strain", "dT", "heat_pma", "heat_cma", "k_eff_pma", "k_eff_cma", "heat_ratio"],
    "fig5": ["strain", "h_wall", "heat_pma", "heat_perfect", "heat_cma", "heat_fraction"],
    "fig6": ["material", "particle", "X", "T_pma", "T_cma", "u_nd_pma", "u_nd_cma"],
    "fig7": ["h_wall", "strain", "particle", "X", "u_nd_pma", "u_nd_cma"],
    "fig8": ["strain", "dT", "max_diff_u_nd", "particle", "max_diff_u"],
    "cycling": ["material", "contact", "step", "cycle", "t_hot", "force", "heat", "converged"],
}
TEXT_COLUMNS = {"material", "contact"}


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """Every study once, quick and quiet: {name: (info, header, rows as dicts)}."""
    out = tmp_path_factory.mktemp("studies")
    found = {}
    for name in STUDIES:
        info = run_study(name, out, quick=True, quiet=True)
        with open(info["csv"], newline="") as fh:
            rows = list(csv.reader(fh))
        found[name] = (info, rows[0], [dict(zip(rows[0], r)) for r in rows[1:]])
    return found


def col(rows, name):
    return np.array([float(r[name]) for r in rows])


def test_registry_and_scene_files():
    assert list(STUDIES) == [f"fig{i}" for i in range(2, 9)] + ["cycling", "networks", "polydispersity"]
    for name, (fn, text) in STUDIES.items():
        assert callable(fn) and text and "\n" not in text
        s = thermoopt.Scene.from_toml(PROBLEMS / f"{name}.toml")
        if getattr(s, "is_packing", False):  # the packing studies (tests/test_studies_networks.py)
            assert s.packing.radii.max() == 1e-3
        else:
            assert s.n == 10 and s.radius[0] == 1e-3
        assert s.title.startswith(f"Fig. {name[3:]}" if name.startswith("fig") else name.capitalize())


@pytest.mark.parametrize("name", list(COLUMNS))
def test_files_columns_and_finite_values(outputs, name):
    info, header, rows = outputs[name]
    assert header == COLUMNS[name]
    assert rows and len(rows) == info["rows"]
    for row in rows:
        for key, value in row.items():
            if key not in TEXT_COLUMNS:
                assert math.isfinite(float(value)), (name, key, value)
    with open(info["png"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_fig2_fits_are_fixed_fractions_and_pma_is_independent(outputs):
    rows = outputs["fig2"][2]
    b = col(rows, "heat_cma_batchelor")
    assert np.allclose(col(rows, "heat_cma_chan_tien") / b, 0.9454, rtol=1e-12)
    assert np.allclose(col(rows, "heat_cma_siu_lee") / b, 0.8278, rtol=1e-12)
    assert np.all(np.diff(col(rows, "heat_pma")) > 0)  # more contact area, more heat
    one = thermoopt.solve(thermoopt.Scene.from_toml(PROBLEMS / "fig2.toml").replace(
        {"load.strain": float(rows[1]["strain"])}))
    assert float(rows[1]["heat_pma"]) == pytest.approx(one.heat, rel=1e-10)


def test_fig3_ratio_at_zero_gradient_is_the_constant(outputs):
    rows = outputs["fig3"][2]
    zero = [r for r in rows if float(r["dT"]) == 0.0]
    assert len(zero) >= 2
    const = 1 / (6 * cma.C_SIGMA["paper"] * 0.6**1.5)
    assert np.allclose(col(zero, "force_ratio"), const, rtol=1e-9)
    assert np.allclose(col(rows, "force_ratio"), col(rows, "force_pma") / col(rows, "force_cma"), rtol=1e-12)
    # the paper's trend: heating at low strain makes the CMA force exceed the PMA's
    hot_low = min((r for r in rows if float(r["dT"]) == max(col(rows, "dT"))), key=lambda r: float(r["strain"]))
    assert float(hot_low["force_ratio"]) < 1


def test_fig4_heat_ratio_is_the_conductivity_ratio(outputs):
    rows = outputs["fig4"][2]
    hot = [r for r in rows if float(r["dT"]) > 0]
    assert np.allclose(col(hot, "heat_pma") / col(hot, "heat_cma"), col(hot, "heat_ratio"), rtol=1e-9)


def test_fig5_heat_rises_with_h_to_the_perfect_wall(outputs):
    rows = outputs["fig5"][2]
    for eps in sorted({float(r["strain"]) for r in rows}):
        sel = [r for r in rows if float(r["strain"]) == eps]
        h, q, perfect = col(sel, "h_wall"), col(sel, "heat_pma"), col(sel, "heat_perfect")
        assert np.all(np.diff(h) > 0) and h[0] == 1.0 and h[-1] == 1e7
        assert np.all(np.diff(q) > 0), eps
        assert np.all(q < perfect)
        assert q[-1] / perfect[0] > 0.99  # h = 1e7 is practically the perfect wall
        assert q[0] / perfect[0] < 1e-3   # h = 1 is practically insulating
        # the perfect-wall value is the h = inf solve
        s = thermoopt.Scene.from_toml(PROBLEMS / "fig5.toml").replace({"load.strain": eps, "load.h_wall": "inf"})
        assert perfect[0] == pytest.approx(thermoopt.solve(s).heat, rel=1e-10)


@pytest.mark.parametrize("name,group", [("fig6", "material"), ("fig7", ("h_wall", "strain"))])
def test_profiles_run_from_zero_to_one(outputs, name, group):
    rows = outputs[name][2]
    keys = (group,) if isinstance(group, str) else group
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    assert len(groups) >= 2
    for members in groups.values():
        m = col(members, "particle")
        assert m.tolist() == list(range(1, 11))
        for c in ("u_nd_pma", "u_nd_cma"):
            u = col(members, c)
            assert u[0] == 0.0 and u[-1] == pytest.approx(1.0, abs=1e-12)


def test_fig7_insulating_walls_give_linear_profiles(outputs):
    rows = outputs["fig7"][2]
    near_insulating = [r for r in rows if float(r["h_wall"]) == 1.0]
    conducting = [r for r in rows if float(r["h_wall"]) == 1e7]
    assert near_insulating and conducting
    lin = lambda sel: np.abs(col(sel, "u_nd_pma") - (col(sel, "particle") - 1) / 9)
    assert lin(near_insulating).max() < 1e-4
    assert lin(conducting).max() > 1e-3  # a real gradient bends the profile (so the check above can fail)


def test_fig8_profiles_agree_without_gradient(outputs):
    rows = outputs["fig8"][2]
    zero = [r for r in rows if float(r["dT"]) == 0.0]
    assert zero and col(zero, "max_diff_u_nd").max() < 1e-9
    hot = [r for r in rows if float(r["dT"]) > 0]
    assert col(hot, "max_diff_u_nd").min() > 1e-4


# ------------------------------------------------------------ grids and the CLI
def test_grid_reads_the_sweep_table_and_refuses_strangers():
    s = thermoopt.Scene.from_toml(PROBLEMS / "fig5.toml")
    axes = grid("fig5", s, ("load.strain", "load.h_wall"), quick=False)
    assert axes["load.strain"] == [0.025, 0.05, 0.1]
    assert np.allclose(axes["load.h_wall"], np.geomspace(1, 1e7, 29))
    quick = grid("fig5", s, ("load.strain", "load.h_wall"), quick=True, keep={"load.h_wall": 5})
    assert quick["load.h_wall"][0] == 1.0 and quick["load.h_wall"][-1] == 1e7 and len(quick["load.h_wall"]) == 5
    with pytest.raises(InvalidScene, match="does not sweep"):
        grid("fig5", s, ("load.strain",), quick=False)
    bad = s.to_dict()
    bad["sweep"]["load.h_wall"] = {"start": 0.0, "stop": 1e7, "num": 5, "log": True}
    with pytest.raises(InvalidScene, match="log range cannot reach or cross zero"):
        grid("fig5", thermoopt.Scene.from_dict(bad), ("load.strain", "load.h_wall"), quick=False)
    assert reduce(list(range(10)), 3) == [0, 4, 9]
    assert reduce([1, 2], 3) == [1, 2]


def _cli():
    ap = argparse.ArgumentParser(prog="thermoopt")
    add_cli(ap.add_subparsers())
    return ap


def test_cli_list_and_errors(capsys):
    args = _cli().parse_args(["study", "--list"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in STUDIES)
    for argv, match in ([["study", "fig9"], "fig9"], [["study"], "study name"],
                        [["study", "fig2", "--set", "chain.n"], "KEY=VALUE"]):
        args = _cli().parse_args(argv)
        with pytest.raises(InvalidScene, match=match):
            args.func(args)


def test_cli_writes_both_files_with_a_changed_scene(tmp_path, capsys):
    out = tmp_path / "new" / "dir"
    args = _cli().parse_args(["study", "fig6", "--out", str(out), "--quick", "--quiet", "--set", "chain.n=5",
                              "--set", "load.strain=0.05"])
    assert args.func(args) == 0
    assert (out / "fig6.png").stat().st_size > 0
    with open(out / "fig6.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 5  # three materials, five particles each
    assert "fig6.png" in capsys.readouterr().out
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    (tmp_path / "file").write_text("x")
    args = _cli().parse_args(["study", "fig6", "--out", str(tmp_path / "file"), "--quick", "--quiet"])
    with pytest.raises(InvalidScene, match="not a directory"):
        args.func(args)


def test_cycling_plastic_set_and_elastic_return(outputs):
    rows = outputs["cycling"][2]
    for mat in ("SS304", "Al", "PTFE"):
        for law in ("thornton-ning", "hertz"):
            f = np.array([float(r["force"]) for r in rows if r["material"] == mat and r["contact"] == law])
            assert np.all(np.isfinite(f))
            if law == "hertz":
                assert f[-1] == pytest.approx(f[0], rel=1e-9)  # elastic: back where it started
            else:
                assert f[-1] < 0.9 * f[0]  # the plastic set: less force after heating and cooling back
        plastic = [float(r["force"]) for r in rows if r["material"] == mat and r["contact"] == "thornton-ning"]
        elastic = [float(r["force"]) for r in rows if r["material"] == mat and r["contact"] == "hertz"]
        assert plastic[0] < elastic[0]


def test_paper_figures_say_their_contacts_are_elastic():
    from thermoopt.studies import _style

    s = thermoopt.Scene.from_toml(PROBLEMS / "fig3.toml")
    assert "elastic Hertz contacts" in _style.caption(s)
