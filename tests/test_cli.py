"""The command line: summary, JSON, overrides, plots, exit codes, atomic output, plugins."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import thermoopt
from thermoopt import cli
from thermoopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
QUICK = str(ROOT / "problems" / "quickstart.toml")
SS304 = str(ROOT / "problems" / "ss304.toml")
BIN = Path(sys.executable).parent


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def solve_json(argv, capsys) -> dict:
    rc, out, err = run([*argv, "--json"], capsys)
    assert rc == 0, err
    return json.loads(out)


# ------------------------------------------------------------------ basics
def test_version(capsys):
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and out.strip() == f"thermoopt {thermoopt.__version__}"


def test_help_has_examples(capsys):
    rc, out, _ = run(["solve", "--help"], capsys)
    assert rc == 0
    assert "examples:" in out and "thermoopt solve problems/quickstart.toml" in out
    for flag in ("--json", "--set", "--plot", "--model", "--method", "--tol", "--max-iter", "--continuation",
                 "--validity", "--quiet", "--out"):
        assert flag in out


def test_no_command_is_a_usage_error(capsys):
    rc, _, err = run([], capsys)
    assert rc == 2 and "give a command" in err


def test_summary_reports_the_solved_numbers(capsys):
    rc, out, err = run(["solve", QUICK], capsys)
    assert rc == 0 and err == ""
    result = thermoopt.solve(thermoopt.Scene.from_toml(QUICK))
    for label, value in (("force  F", result.force), ("heat   Q", result.heat), ("stress sigma", result.stress),
                         ("k_eff", result.k_eff)):
        m = re.search(re.escape(label) + r"\s*=\s*([-+0-9.eE]+)", out)
        assert m, f"{label} missing from the summary"
        assert math.isclose(float(m.group(1)), value, rel_tol=1e-5)
    rows = re.findall(r"^\s+(\d+)\s+([0-9.]+)\s+([-0-9.]+)$", out, flags=re.M)
    assert [int(r[0]) for r in rows] == list(range(1, 11))
    assert np.allclose([float(r[1]) for r in rows], result.T, atol=1e-4)
    assert np.allclose([float(r[2]) for r in rows], result.u_nd, atol=1e-5)


def test_summary_shows_warnings(capsys):
    rc, out, _ = run(["solve", SS304], capsys)
    assert rc == 0 and "warning: outside the model's validity range" in out


def test_quiet_prints_no_summary_but_warnings(capsys):
    rc, out, err = run(["solve", SS304, "--quiet"], capsys)
    assert rc == 0 and out == "" and err.startswith("warning: outside the model's validity range")


# ------------------------------------------------------------------ JSON
def test_json_has_the_interface_keys(capsys):
    d = solve_json(["solve", QUICK], capsys)
    for key in ("converged", "method", "iterations", "residual", "force", "heat", "stress", "k_eff",
                "particles", "contacts", "warnings"):
        assert key in d
    assert set(d["particles"]) >= {"x", "T", "radius", "u", "u_nd"}
    assert set(d["contacts"]) >= {"overlap", "contact_radius", "force", "heat"}
    assert all(len(v) == 10 for v in d["particles"].values())
    assert all(len(v) == 11 for v in d["contacts"].values())
    assert d["converged"] is True and d["residual"] <= 1e-10
    # equilibrium: every contact carries the chain's force and heat
    assert np.allclose(d["contacts"]["force"], d["force"], rtol=1e-9)
    assert np.allclose(d["contacts"]["heat"], d["heat"], rtol=1e-9)
    assert d["particles"]["u_nd"][0] == 0.0 and math.isclose(d["particles"]["u_nd"][-1], 1.0)


def test_json_matches_the_closed_form_without_expansion(capsys):
    """alpha = 0: F = 4/3 E/(2(1-nu^2)) sqrt(R/2) (2 R eps)^(3/2) (MODEL.md), through the CLI."""
    d = solve_json(["solve", QUICK, "--set", "chain.alpha=0", "--set", "load.h_wall=inf"], capsys)
    m = thermoopt.LIBRARY["SS304"]
    R, eps, k = 1e-3, 0.005, m.k
    F = 4 / 3 * m.E / (2 * (1 - m.nu**2)) * math.sqrt(R / 2) * (2 * R * eps) ** 1.5
    a = R * math.sqrt(eps)
    Q = 300.0 / (9 / (2 * k * a) + 2 / (4 * k * a))  # 9 pair contacts and 2 perfect walls in series
    assert math.isclose(d["force"], F, rel_tol=1e-9)
    assert math.isclose(d["heat"], Q, rel_tol=1e-9)
    assert np.allclose(d["contacts"]["contact_radius"], a, rtol=1e-9)
    assert d["method"] == "auto:decoupled"


def test_set_is_scene_replace(capsys):
    d = solve_json(["solve", QUICK, "--set", "load.t_hot=900", "--set", "chain.material=Al"], capsys)
    scene = thermoopt.Scene.from_toml(QUICK).replace({"load.t_hot": 900.0, "chain.material": "Al"})
    r = thermoopt.solve(scene)
    assert math.isclose(d["force"], r.force, rel_tol=1e-12) and math.isclose(d["heat"], r.heat, rel_tol=1e-12)
    assert np.allclose(d["particles"]["T"], r.T, rtol=1e-12)


def test_set_accepts_inline_tables_and_strings(capsys):
    d = solve_json(["solve", QUICK, "--set", "chain.material={E=2e11, nu=0.3, k=20, alpha=1e-5}",
                    "--set", "title=my chain"], capsys)
    ref = thermoopt.solve(thermoopt.Scene.from_toml(QUICK).replace(
        {"chain.material": {"E": 2e11, "nu": 0.3, "k": 20.0, "alpha": 1e-5}}))
    assert math.isclose(d["force"], ref.force, rel_tol=1e-12)


def test_solve_flags(capsys):
    d = solve_json(["solve", QUICK, "--method", "kinsol", "--tol", "1e-12", "--max-iter", "50"], capsys)
    assert d["method"].startswith("kinsol") and d["residual"] <= 1e-12
    ref = thermoopt.solve(thermoopt.Scene.from_toml(QUICK))
    assert math.isclose(d["force"], ref.force, rel_tol=1e-9)
    d = solve_json(["solve", SS304, "--validity", "0.5"], capsys)
    assert [w for w in d["warnings"] if "beyond yield" not in w] == []  # the paper's elastic law yields


def test_model_cma(capsys):
    cma = pytest.importorskip("thermoopt.cma")
    d = solve_json(["solve", SS304, "--model", "cma"], capsys)
    for key in ("force", "heat", "stress", "k_eff"):
        assert math.isfinite(d[key])
    assert len(d["particles"]["u"]) == len(d["particles"]["u_nd"]) == 10
    # MODEL.md (28) with the paper's constant, written out independently here
    m = thermoopt.LIBRARY["SS304"]
    C_n = 2 * m.E / (1 - m.nu**2)
    sigma = math.sqrt(3 / 32) * C_n * (0.6 * 0.025 + m.alpha * (450.0 - 300.0)) ** 1.5
    assert math.isclose(d["stress"], sigma, rel_tol=1e-9)
    assert math.isclose(d["force"], sigma * (2e-3) ** 2, rel_tol=1e-9)
    assert d == json.loads(json.dumps(cma.solve_cma(thermoopt.Scene.from_toml(SS304)).to_dict()))


def test_model_cma_rejects_a_mixed_chain(capsys):
    pytest.importorskip("thermoopt.cma")
    rc, out, err = run(["solve", ROOT / "problems" / "mixed.toml", "--model", "cma"], capsys)
    assert rc == 2 and out == "" and err.count("\n") == 1 and "mixed.toml" in err


# ------------------------------------------------------------------ no equilibrium
NO_EQ = ["--set", "load.t_hot=150", "--set", "load.strain=0.001"]


def test_no_equilibrium_exits_3(capsys):
    rc, out, err = run(["solve", SS304, *NO_EQ], capsys)
    assert rc == 3 and out == ""
    assert err.startswith("no equilibrium: ") and err.count("\n") == 1
    assert "falls short" in err and "no equilibrium: no equilibrium" not in err


def test_no_equilibrium_json_says_so(capsys, tmp_path):
    plot = tmp_path / "x.png"
    rc, out, err = run(["solve", SS304, *NO_EQ, "--json", "--plot", plot], capsys)
    assert rc == 3
    d = json.loads(out)
    assert d["converged"] is False and "falls short" in d["message"] and d["force"] is None
    assert not plot.exists()


# ------------------------------------------------------------------ files
def test_plot_and_out_files(capsys, tmp_path):
    png, js = tmp_path / "chain.png", tmp_path / "r.json"
    rc, out, err = run(["solve", QUICK, "--plot", png, "--out", js, "--quiet"], capsys)
    assert rc == 0 and out == "" and all("beyond yield" in line for line in err.splitlines())
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert d["converged"] and math.isclose(d["force"], thermoopt.solve(thermoopt.Scene.from_toml(QUICK)).force)
    assert sorted(os.listdir(tmp_path)) == ["chain.png", "r.json"]  # no temporary files left
    assert oct(png.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize("target, phrase", [("missing_dir/x.png", "does not exist"), (".", "is a directory")])
def test_unwritable_output_is_rejected_before_solving(target, phrase, capsys, tmp_path):
    rc, out, err = run(["solve", QUICK, "--plot", tmp_path / target], capsys)
    assert rc == 2 and out == "" and phrase in err and err.count("\n") == 1


def test_unknown_image_format(capsys, tmp_path):
    rc, _, err = run(["solve", QUICK, "--plot", tmp_path / "x.notaformat"], capsys)
    assert rc == 2 and "cannot write" in err and not (tmp_path / "x.notaformat").exists()
    assert os.listdir(tmp_path) == []


def test_interrupted_plot_leaves_the_old_file(capsys, tmp_path, monkeypatch):
    target = tmp_path / "chain.png"
    target.write_bytes(b"old picture")
    from matplotlib.figure import Figure

    def half_then_interrupt(self, fh, **kwargs):
        fh.write(b"\x89PNG half")
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", half_then_interrupt)
    rc, _, err = run(["solve", QUICK, "--plot", target, "--quiet"], capsys)
    assert rc == 130 and "interrupted" in err
    assert target.read_bytes() == b"old picture"
    assert os.listdir(tmp_path) == ["chain.png"]


def test_interrupted_json_leaves_nothing(capsys, tmp_path, monkeypatch):
    import thermoopt.io

    def interrupt(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(thermoopt.io.os, "fsync", interrupt)
    rc, _, _ = run(["solve", QUICK, "--out", tmp_path / "r.json", "--quiet"], capsys)
    assert rc == 130 and os.listdir(tmp_path) == []


# ------------------------------------------------------------------ plots
def test_plot_result_draws_spheres_and_contact_radii():
    from matplotlib.collections import LineCollection, PatchCollection

    from thermoopt.plots import plot_result

    result = thermoopt.solve(thermoopt.Scene.from_toml(SS304))
    fig = plot_result(result)
    chain_ax = fig.axes[0]
    spheres = [c for c in chain_ax.collections if isinstance(c, PatchCollection)]
    bars = [c for c in chain_ax.collections if isinstance(c, LineCollection)]
    assert len(spheres) == 1 and len(spheres[0].get_paths()) == 10
    assert np.allclose(spheres[0].get_array(), result.T)  # coloured by temperature
    segs = bars[0].get_segments()
    half = np.array([abs(s[1][1] - s[0][1]) / 2 for s in segs])
    assert len(segs) == 11 and np.allclose(half, result.contact_radius * 1e3)  # mm
    assert len(fig.axes) >= 3  # chain, T profile, u_nd profile (+ colour bar)


def test_plot_of_a_cma_result_has_no_contacts():
    pytest.importorskip("thermoopt.cma")
    from matplotlib.collections import LineCollection

    from thermoopt.plots import plot_result

    fig = plot_result(thermoopt.solve_cma(thermoopt.Scene.from_toml(SS304)))
    assert not [c for c in fig.axes[0].collections if isinstance(c, LineCollection)]


def test_plot_path():
    from thermoopt.plots import plot_path

    path = thermoopt.ContinuationPath(key="load.t_hot", values=[300.0, 400.0, 600.0], force=[1.0, 2.0, 3.0],
                                      heat=[0.0, 0.1, 0.3])
    fig = plot_path(path)
    lines = [ln for ax in fig.axes for ln in ax.get_lines()]
    assert len(lines) == 2 and list(lines[0].get_xdata()) == [300.0, 400.0, 600.0]
    assert fig.axes[0].get_xlabel() == "load.t_hot"


# ------------------------------------------------------------------ plugins
def test_missing_plugins_are_skipped_but_broken_ones_are_not(monkeypatch):
    real = cli.importlib.import_module

    def absent(name, *a, **k):
        if name in cli.PLUGINS:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", absent)
    parser = cli.build_parser()
    assert "solve" in parser.format_help()

    def broken(name, *a, **k):
        if name == "thermoopt.sweeps":
            raise ModuleNotFoundError("No module named 'dask'", name="dask")
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", broken)
    with pytest.raises(ModuleNotFoundError, match="dask"):
        cli.build_parser()


def test_plugin_subcommands_are_registered(capsys):
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0
    for name, command in (("thermoopt.sweeps", "sweep"), ("thermoopt.inverse", "fit"), ("thermoopt.studies", "study")):
        if cli._plugin(name) is not None:
            assert command in out


# ------------------------------------------------------------------ the real executable
def test_console_script_exit_codes(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[chain]\nn = 10\nradius = 1e-3\nmaterial = 'SS304'\n[load]\nstrian = 0.01\n")
    exe = BIN / "thermoopt"
    assert exe.exists(), "the thermoopt console script is not installed in this environment"
    p = subprocess.run([str(exe), "solve", str(bad)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert p.stderr.startswith(f"error: {bad}: unknown key 'strian' in [load]; did you mean 'strain'?")
    p = subprocess.run([sys.executable, "-m", "thermoopt", "solve", SS304, *NO_EQ], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 3 and "Traceback" not in p.stderr and p.stderr.startswith("no equilibrium: ")


def test_version_is_the_packages():
    import tomllib
    from importlib import metadata

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert declared == thermoopt.__version__
    try:
        assert metadata.version("thermoopt") == declared
    except metadata.PackageNotFoundError:  # running from a checkout without installing
        pass


def test_long_chains_are_drawn_broken():
    from matplotlib.collections import LineCollection, PatchCollection

    from thermoopt.plots import MAX_DRAWN, SHOWN, plot_result

    n = MAX_DRAWN + 10
    result = thermoopt.solve(thermoopt.Scene.from_toml(QUICK).replace({"chain.n": n}))
    ax = plot_result(result).axes[0]
    spheres = [c for c in ax.collections if isinstance(c, PatchCollection)][0]
    bars = [c for c in ax.collections if isinstance(c, LineCollection)][0]
    assert len(spheres.get_paths()) == 2 * SHOWN
    assert np.allclose(spheres.get_array(), np.r_[result.T[:SHOWN], result.T[-SHOWN:]])
    assert len(bars.get_segments()) == 2 * SHOWN  # each wall contact and those between shown spheres
    assert any(f"{n - 2 * SHOWN} more" in t.get_text() for t in ax.texts)
