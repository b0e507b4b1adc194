"""Sweeps: grid tables, batched solves against point-by-point solves, streaming output, resume, Dask."""
from __future__ import annotations

import csv
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import thermoopt
from thermoopt import batch, chain, sweeps, verify
from thermoopt.errors import InvalidScene
from thermoopt.sweeps import SweepFileError, sweep

ROOT = Path(__file__).resolve().parents[1]


def base(material="SS304", n=10, h=1e7, **load):
    data = {"chain": {"n": n, "radius": 1e-3, "material": material},
            "load": {"strain": 0.025, "t_cold": 300.0, "t_hot": 600.0, "h_wall": h, **load}}
    return thermoopt.Scene.from_dict(data)


def rows(table, key):
    return np.asarray(table[key])


def point_solve(scene, values):
    return thermoopt.solve(scene.replace(values), on_failure="return")


def write_scene(path: Path, sweep_lines: str) -> Path:
    """The scene ``base()`` builds (problems/ss304.toml: N = 10 SS304, h_w = 1e7) with a [sweep] table."""
    path.write_text((ROOT / "problems" / "ss304.toml").read_text() + f"\n[sweep]\n{sweep_lines}\n")
    return path


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "thermoopt", "sweep", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120, **kw)


# ------------------------------------------------------------------ grid tables
def test_grid_lists_ranges_and_products_in_sweep_order():
    g = sweeps.parse_grid({"load.strain": {"start": 0.01, "stop": 0.1, "num": 4, "log": True},
                           "load.t_hot": [300.0, 600.0, 900.0],
                           "load.t_cold": {"start": 250.0, "stop": 300.0, "num": 2}}, base())
    assert g.shape == (4, 3, 2) and g.size == 24 and g.keys == ["load.strain", "load.t_hot", "load.t_cold"]
    assert np.allclose(g.axes[0].values, np.geomspace(0.01, 0.1, 4), rtol=0, atol=0)
    assert g.axes[2].values == (250.0, 300.0)
    plan = sweeps.Plan(base(), g)
    # the last key varies fastest
    assert plan.values_at(0) == {"load.strain": 0.01, "load.t_hot": 300.0, "load.t_cold": 250.0}
    assert plan.values_at(1)["load.t_cold"] == 300.0 and plan.values_at(2)["load.t_hot"] == 600.0
    one = sweeps.parse_grid({"load.t_hot": {"start": 700.0, "stop": 900.0, "num": 1}}, base())
    assert one.axes[0].values == (700.0,)


@pytest.mark.parametrize("table, words", [
    ({"load.t_hott": [300.0]}, ["t_hott", "did you mean 't_hot'"]),
    ({"lod.t_hot": [300.0]}, ["unknown table 'lod'"]),
    ({"load.t_hot": []}, ["empty list"]),
    ({"load.strain": {"start": 0.01, "stop": 0.1, "num": 0}}, ["num = 0", "num >= 1"]),
    ({"load.strain": {"start": 0.01, "stop": 0.1, "num": -3}}, ["num = -3", "num >= 1"]),
    ({"load.strain": {"start": 0.01, "stop": 0.1, "num": 2.5}}, ["num = 2.5", "integer"]),
    ({"load.t_hot": {"start": 0.0, "stop": 900.0, "num": 5, "log": True}}, ["log range", "zero"]),
    ({"chain.alpha": {"start": -1e-5, "stop": 1e-5, "num": 5, "log": True}}, ["log range", "zero"]),
    ({"load.strain": {"start": 0.01, "stop": 0.1}}, ["needs start, stop and num", "num"]),
    ({"load.strain": {"start": 0.01, "stop": 0.1, "num": 3, "step": 2}}, ["unknown range key 'step'"]),
    ({"load.strain": 0.02}, ["allowed: a non-empty list"]),
    ({"load.strain": [0.01, 1.5]}, ["load.strain", "1.5", "0 < strain < 1"]),
    ({"chain.material": ["SS304", "unobtainium"]}, ["unobtainium"]),
    ({}, ["empty"]),
])
def test_bad_sweep_tables_are_clear_errors(table, words):
    with pytest.raises(InvalidScene) as info:
        sweep(base(), table)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_no_sweep_table_is_an_error():
    with pytest.raises(InvalidScene, match=r"no \[sweep\] table"):
        sweep(base())


def test_bad_sweep_table_in_a_file_exits_2(tmp_path):
    scene = write_scene(tmp_path / "bad.toml", '"load.t_hot" = { start = 300.0, stop = 900.0, num = 0 }')
    r = run_cli(scene, "--out", tmp_path / "r.csv")
    assert r.returncode == 2 and "num = 0" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("r.csv*"))  # nothing written for a sweep that never started


# ------------------------------------------------------------------ batched = point by point
def test_sweep_equals_point_by_point_solves():
    scene = base(h=1e4)
    grid = {"load.strain": [0.005, 0.02, 0.08], "load.t_hot": [300.0, 450.0, 800.0, 1300.0],
            "load.h_wall": [1e4, "inf"]}
    table = sweep(scene, grid, threads=1)
    assert len(table) == 24 and rows(table, "converged").all()
    plan = sweeps.Plan(scene, sweeps.parse_grid(grid, scene))
    for i in range(24):
        values = plan.values_at(i)
        r = point_solve(scene, values)
        assert r.converged
        assert rows(table, "load.strain")[i] == values["load.strain"]
        for q in ("force", "heat", "stress", "k_eff"):
            assert math.isclose(rows(table, q)[i], getattr(r, q), rel_tol=1e-9, abs_tol=1e-14), (values, q)
        assert rows(table, "residual")[i] <= 1e-10 and rows(table, "message")[i] == ""


def test_keys_that_change_the_structure_are_batched_per_group():
    scene = base()
    grid = {"chain.material": ["SS304", "Al", "PTFE"], "chain.n": [1, 4], "load.t_hot": [400.0, 700.0]}
    table = sweep(scene, grid, threads=1)
    assert list(rows(table, "chain.material")[:4]) == ["SS304"] * 4 and list(rows(table, "chain.n")[:4]) == [1, 1, 4, 4]
    for i, (mat, n, th) in enumerate((m, n, t) for m in grid["chain.material"] for n in grid["chain.n"]
                                     for t in grid["load.t_hot"]):
        r = point_solve(scene, {"chain.material": mat, "chain.n": n, "load.t_hot": th})
        assert rows(table, "converged")[i] == r.converged
        assert math.isclose(rows(table, "force")[i], r.force, rel_tol=1e-9)
        assert math.isclose(rows(table, "heat")[i], r.heat, rel_tol=1e-9)


def test_failed_points_are_rows_with_their_reason():
    # cooling the hot wall far below t_ref = t_cold frees the chain at small strain: no equilibrium
    scene = base()
    grid = {"load.strain": [0.001, 0.03], "load.t_hot": [100.0, 600.0]}
    table = sweep(scene, grid, threads=1)
    conv = rows(table, "converged")
    assert list(conv) == [False, True, True, True]
    r = point_solve(scene, {"load.strain": 0.001, "load.t_hot": 100.0})
    assert not r.converged
    msg = rows(table, "message")[0]
    assert msg == r.message and "no equilibrium" in msg and "strain" in msg
    assert math.isnan(rows(table, "force")[0])


def test_a_combination_that_no_scene_allows_is_a_row():
    # each value alone is fine with the base scene; together the radii would change by more than half
    table = sweep(base(), {"load.t_hot": [600.0, 2000.0], "chain.alpha": [1e-5, 4e-4]}, threads=1)
    assert list(rows(table, "converged")) == [True, True, True, False]
    assert rows(table, "message")[3].startswith("invalid scene:") and "alpha" in rows(table, "message")[3]


def test_batched_parameters_match_the_scene_layout():
    scene = base()
    grid = {"load.t_cold": [280.0, 320.0], "load.h_wall": [1e3, 1e6], "load.h_hot": [5e4], "chain.k": [10.0, 20.0],
            "chain.radius": [5e-4, 1e-3], "load.strain": [0.01, 0.05]}
    plan = sweeps.Plan(scene, sweeps.parse_grid(grid, scene))
    flat = np.arange(plan.size)
    P = plan.params(scene, np.unravel_index(flat, plan.shape))
    P.update(batch.scales(P))
    for i in range(plan.size):
        s = plan.point_scene(i)
        want = chain.parameters(s, chain.scales_for(s))
        for name in chain.SCALARS:
            assert math.isclose(np.broadcast_to(P[name], (plan.size,))[i], want[name], rel_tol=1e-14), name
        for name in chain.ARRAYS:
            assert np.array_equal(np.broadcast_to(P[name], (10, plan.size))[:, i], want[name]), name
    assert np.all(P["t_ref"] == P["t_cold"])  # t_ref defaults to t_cold, point by point


def test_batched_check_agrees_with_the_single_scene_check():
    scene = base()
    P1 = chain.parameters(scene, chain.scales_for(scene))
    r = thermoopt.solve(scene)
    w, T = r.state
    states = [(w, T), (w * (1 + 1e-6), T), (w, T + 1e-3), (w + 0.1, T)]  # solved, perturbed, pulled open
    W = np.stack([s[0] for s in states], axis=1)
    TT = np.stack([s[1] for s in states], axis=1)
    Pb = {k: (np.full(4, v) if k in chain.SCALARS and np.ndim(v) == 0 and math.isfinite(v) else
              (np.asarray(v)[:, None] if k in chain.ARRAYS else v)) for k, v in P1.items()}
    vb = verify.check(W, TT, Pb, 1e-10)
    ok, res = vb.ok, vb.residual
    for j, (wj, Tj) in enumerate(states):
        v1 = verify.check(wj, Tj, P1, 1e-10)
        assert ok[j] == v1.ok and math.isclose(res[j], v1.residual, rel_tol=1e-12)
        assert vb.at(j).status == v1.status and vb.at(j).reason == v1.reason
    assert list(ok) == [True, False, False, False]


def test_floats_are_written_so_that_they_read_back_exactly():
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.random(3000) * 10.0 ** rng.integers(-300, 300, 3000), -rng.random(50),
                        10.0 ** np.arange(-30, 30), np.nextafter(10.0 ** np.arange(-30, 30), 0),
                        [0.0, -0.0, 1.0, 5e-324, 1.7976931348623157e308, math.inf, -math.inf, math.nan]])
    M, K = sweeps.float_chars(x)
    text = [bytes(r[k]).decode() for r, k in zip(M, K)]
    for v, t in zip(x.tolist(), text):
        if math.isnan(v):
            assert t == ""
        else:
            assert float(t) == v and math.copysign(1, float(t)) == math.copysign(1, v), (v, t)
    assert text[-8:-2] == ["0.0", "-0.0", "1.0e+00", "4.9406564584124654e-324", "1.7976931348623157e+308", "inf"]


# ------------------------------------------------------------------ output, table, resume
def test_csv_output_matches_the_returned_table(tmp_path):
    out = tmp_path / "r.csv"
    table = sweep(base(), {"load.strain": [0.001, 0.02], "load.t_hot": [100.0, 700.0]}, out=out, threads=1)
    assert out.exists() and not (tmp_path / "r.csv.partial").exists()
    lines = out.read_text().splitlines()
    assert lines[0] == "load.strain,load.t_hot,converged,force,heat,stress,k_eff,iterations,residual,message"
    back = sweeps.read_table(out)
    for k in ("load.strain", "load.t_hot", "force", "heat", "stress", "k_eff", "residual"):
        a, b = rows(table, k).astype(float), rows(back, k).astype(float)
        assert np.array_equal(a, b, equal_nan=True), k  # exact: floats are written to read back
    assert list(rows(back, "converged")) == list(rows(table, "converged"))
    assert list(rows(back, "message")) == list(rows(table, "message"))
    parsed = list(csv.reader(lines[1:]))
    assert parsed[0][2] == "false" and "no equilibrium" in parsed[0][-1]


def test_table_without_pandas_is_a_structured_array():
    cols = {"load.t_hot": np.array([300.0, 600.0]), "converged": np.array([True, False]),
            "force": np.array([1.0, np.nan]), "heat": np.zeros(2), "stress": np.zeros(2), "k_eff": np.zeros(2),
            "iterations": np.array([3, 0]), "residual": np.zeros(2), "message": np.array(["", "why"], dtype=object)}
    t = sweeps.make_table(cols, ["load.t_hot"], kind="numpy")
    assert isinstance(t, np.ndarray) and t.dtype.names[0] == "load.t_hot" and len(t) == 2
    assert t["converged"][0] and t["message"][1] == "why"


def _kill_scene(tmp_path):
    return write_scene(tmp_path / "kill.toml", '"load.strain" = { start = 0.005, stop = 0.1, num = 150 }\n'
                                               '"load.t_hot" = { start = 300.0, stop = 1300.0, num = 200 }')


def _wait_rows(journal: Path, at_least: int, proc, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if journal.exists() and journal.stat().st_size > 0 and journal.read_bytes().count(b"\n") > at_least:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.005)
    return False


def test_resume_after_a_kill_gives_every_row_once(tmp_path):
    scene_file = _kill_scene(tmp_path)
    scene = thermoopt.Scene.from_toml(scene_file)
    ref = tmp_path / "ref.csv"
    sweep(scene, out=ref, table=False)
    out = tmp_path / "r.csv"
    journal = tmp_path / "r.csv.partial"
    proc = subprocess.Popen([sys.executable, "-m", "thermoopt", "sweep", str(scene_file), "--out", str(out),
                             "--chunk", "64", "--threads", "1", "--quiet"], cwd=ROOT)
    try:
        assert _wait_rows(journal, 500, proc), "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    done = journal.read_bytes().count(b"\n") - 1
    assert 0 < done < 30000 and not out.exists()
    # starting again without --resume would clobber the journal: refused
    r = run_cli(scene_file, "--out", out, "--quiet")
    assert r.returncode == 2 and "--resume" in r.stderr
    r = run_cli(scene_file, "--out", out, "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert f"resumed after {done}" in r.stdout or "resumed after" in r.stdout
    assert out.read_bytes() == ref.read_bytes()  # every point once, in order, as an uninterrupted run
    grid_rows = [line.split(",")[:2] for line in out.read_text().splitlines()[1:]]
    assert len(grid_rows) == 30000 == len({tuple(g) for g in grid_rows})
    r = run_cli(scene_file, "--out", out, "--resume", "--quiet")
    assert r.returncode == 0 and "already complete" in r.stdout


def test_ctrl_c_stops_cleanly_and_resume_finishes(tmp_path):
    scene_file = _kill_scene(tmp_path)
    out, journal = tmp_path / "r.csv", tmp_path / "r.csv.partial"
    proc = subprocess.Popen([sys.executable, "-m", "thermoopt", "sweep", str(scene_file), "--out", str(out),
                             "--chunk", "64", "--threads", "1", "--quiet"], cwd=ROOT, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert _wait_rows(journal, 300, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "--resume" in err and "Traceback" not in err
    text = journal.read_bytes()
    assert text.endswith(b"\n")  # stopped between chunks: whole rows only
    r = run_cli(scene_file, "--out", out, "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert out.read_text().count("\n") == 30001


def test_resume_cuts_a_half_written_row(tmp_path):
    scene = base()
    grid = {"load.strain": [0.01, 0.02, 0.03], "load.t_hot": [400.0, 500.0, 600.0, 700.0]}
    ref = tmp_path / "ref.csv"
    sweep(scene, grid, out=ref, table=False)
    out = tmp_path / "r.csv"
    journal = tmp_path / "r.csv.partial"
    lines = ref.read_text().splitlines(keepends=True)
    # the state a kill leaves: header, some rows, a cut row, and the record of a running sweep
    journal.write_text("".join(lines[:6]) + lines[6][:17])
    plan = sweeps.Plan(scene, sweeps.parse_grid(grid, scene))
    sweeps._write_record(str(out) + ".sweep.json", plan, "csv", complete=False)
    table = sweep(scene, grid, out=out, resume=True)
    assert out.read_text() == ref.read_text()
    assert len(table) == 12 and np.array_equal(rows(table, "force"), rows(sweeps.read_table(ref), "force"))


def test_resume_refuses_a_different_sweep(tmp_path):
    scene = base()
    grid = {"load.t_hot": [400.0, 500.0]}
    out = tmp_path / "r.csv"
    sweep(scene, grid, out=out, table=False)
    with pytest.raises(SweepFileError, match="different sweep.*scene differs"):
        sweep(base(h=1e5), grid, out=out, resume=True)
    with pytest.raises(SweepFileError, match="grid differs"):
        sweep(scene, {"load.t_hot": [400.0, 600.0]}, out=out, resume=True)
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(SweepFileError, match="no sweep record"):
        sweep(scene, grid, out=other, resume=True)
    assert other.read_text() == "a,b\n1,2\n"  # left alone


def test_stdout_without_out(tmp_path):
    scene = write_scene(tmp_path / "s.toml", '"load.t_hot" = [400.0, 500.0]')
    r = run_cli(scene, "--quiet")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("load.t_hot,converged,force") and len(lines) == 3
    assert "2 converged" in r.stderr


def test_progress_bar_only_on_a_terminal(tmp_path, capsys):
    sweep(base(), {"load.t_hot": [400.0, 500.0]}, quiet=False)
    assert capsys.readouterr().err == ""  # pytest's stderr is not a terminal


# ------------------------------------------------------------------ optional formats and Dask
def test_missing_libraries_say_how_to_get_them(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def no(name, *a, **k):
        if name.split(".")[0] in ("pyarrow", "netCDF4", "distributed"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no)
    with pytest.raises(InvalidScene, match="pip install pyarrow"):
        sweep(base(), {"load.t_hot": [400.0]}, out=tmp_path / "r.parquet")
    with pytest.raises(InvalidScene, match="pip install netCDF4"):
        sweep(base(), {"load.t_hot": [400.0]}, out=tmp_path / "r.csv", format="netcdf")
    with pytest.raises(InvalidScene, match=r"thermoopt\[dask\]"):
        sweep(base(), {"load.t_hot": [400.0]}, workers=2)


@pytest.mark.parametrize("fmt, lib", [("parquet", "pyarrow"), ("netcdf", "netCDF4")])
def test_parquet_and_netcdf(tmp_path, fmt, lib):
    pytest.importorskip(lib)
    grid = {"load.strain": [0.001, 0.02], "load.t_hot": [100.0, 700.0]}
    out = tmp_path / ("r." + ("parquet" if fmt == "parquet" else "nc"))
    table = sweep(base(), grid, out=out, threads=1)
    back = sweeps.read_table(out)
    for k in ("load.strain", "force", "heat", "k_eff", "iterations"):
        assert np.array_equal(rows(back, k).astype(float), rows(table, k).astype(float), equal_nan=True), k
    assert list(rows(back, "converged")) == list(rows(table, "converged"))
    assert list(rows(back, "message")) == list(rows(table, "message"))
    assert not (tmp_path / (out.name + ".partial")).exists()


def test_local_dask_cluster_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    scene = base()
    grid = {"load.strain": {"start": 0.0005, "stop": 0.1, "num": 40}, "load.t_hot": [100.0, 300.0, 900.0, 1300.0]}
    local = tmp_path / "local.csv"
    table = sweep(scene, grid, out=local, chunk=32)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            distributed.Client(cluster) as client:
        remote = tmp_path / "dask.csv"
        table_d = sweep(scene, grid, out=remote, client=client, chunk=32)
    assert remote.read_bytes() == local.read_bytes()
    assert not rows(table, "converged").all()  # the grid has contact-lost points too
    for k in ("force", "heat", "iterations", "residual"):
        assert np.array_equal(rows(table, k), rows(table_d, k), equal_nan=True)
    assert list(rows(table, "message")) == list(rows(table_d, "message"))


def test_insulated_and_perfect_walls_in_one_sweep():
    scene = base()
    grid = {"load.h_cold": [0.0, 1e5, "inf"], "load.t_hot": [400.0, 700.0]}
    table = sweep(scene, grid, threads=1)
    assert rows(table, "converged").all()
    assert np.isinf(rows(table, "load.h_cold")[4])
    for i, (hc, th) in enumerate((h, t) for h in grid["load.h_cold"] for t in grid["load.t_hot"]):
        r = point_solve(scene, {"load.h_cold": hc, "load.t_hot": th})
        assert math.isclose(rows(table, "force")[i], r.force, rel_tol=1e-9)
        assert math.isclose(rows(table, "heat")[i], r.heat, rel_tol=1e-9, abs_tol=1e-15)
    assert np.all(rows(table, "heat")[:2] == 0.0)  # an insulated wall passes no heat


def test_mapped_newton_matches_the_single_solves():
    scene = base(material="PTFE", h=1e3)
    loads = ((0.01, 900.0), (0.03, 500.0), (0.05, 1200.0))
    scenes = [scene.replace({"load.strain": e, "load.t_hot": t}) for e, t in loads]
    Ps = [chain.parameters(s, chain.scales_for(s)) for s in scenes]
    P = {k: (np.array([p[k] for p in Ps]) if k in chain.SCALARS else np.stack([p[k] for p in Ps], axis=1))
         for k in chain.SCALARS + chain.ARRAYS}
    from thermoopt import system

    z, it, ok = batch.newton(system.system(10, (False, False)), batch.expansion_start(P), P, 1e-10, threads=2)
    assert ok.all() and np.all(it >= 1)
    w, T = batch.split(z, P)
    q = batch.quantities(w, T, P)
    for j, s in enumerate(scenes):
        r = thermoopt.solve(s)
        assert math.isclose(q["force"][j], r.force, rel_tol=1e-9) and math.isclose(q["heat"][j], r.heat, rel_tol=1e-9)
