"""Regression tests of issue 13 (threads, writers, signals, bounds, exit 2, temp files, BOM, chatter).

Each test pins one reproducer of the issue. Tests that could crash the
interpreter (threads) or need real signals run a child process.
"""
from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import thermoopt
from thermoopt import InvalidScene, Scene
from thermoopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
QUICK = str(ROOT / "problems" / "quickstart.toml")


def run_cli(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *words):
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def child(code: str, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, **kw)


# ---------------------------------------------------------------- 4. threads
THREADS = """
import sys, threading, thermoopt
method = sys.argv[1]
def scene(i):  # one structure (N = 10, finite walls): the threads share its CasADi objects
    return thermoopt.Scene.from_dict({"chain": {"n": 10, "radius": 1e-3, "material": "SS304"},
        "load": {"strain": 0.01 + 0.002 * i, "t_cold": 300.0, "t_hot": 600.0 + 50 * i, "h_wall": 1e7}})
scenes = [scene(i) for i in range(4)]
serial = [thermoopt.solve(s, method=method) for s in scenes]
out = [[] for _ in scenes]
def work(i):
    for _ in range(8):
        out[i].append(thermoopt.solve(scenes[i], method=method))
ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
[t.start() for t in ts]
[t.join() for t in ts]
worst = max(abs(r.force / serial[i].force - 1) + abs(r.heat / serial[i].heat - 1)
            for i, rs in enumerate(out) for r in rs)
print(len([r for rs in out for r in rs]), worst)
"""


@pytest.mark.parametrize("method", ["auto", "newton", "kinsol", "ipopt", "staggered"])
def test_threads_solving_different_scenes_agree_with_serial_solves(method):
    p = subprocess.run([sys.executable, "-c", THREADS, method], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, f"exit {p.returncode}: {p.stderr[-500:]}"
    count, worst = p.stdout.split()
    assert int(count) == 32
    assert float(worst) < 1e-9


# ---------------------------------------------------------------- 13. backend chatter
def _kinsol_chatter_scene() -> Scene:
    # an SS304 chain of 3 where KINSOL's line search stalls near the answer (it prints a warning block)
    return Scene.from_dict({"chain": {"n": 3, "radius": 1e-3, "material": "SS304"},
                            "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 900.0, "h_wall": 1e7}})


def test_backend_warnings_are_captured_one_line_each(capfd):
    from thermoopt.backend import summarise

    text = ('CasADi - 2026-12-15 00:25:02 WARNING("Module "KINSol" returned flag "KIN_LINESEARCH_NONCONV".\n'
            'The description of this flag is: \n"The line search ..."\nConsult KINSOL documentation.") '
            '[.../kinsol_interface.cpp:707]\n') * 2 + "other text\n"
    lines, rest = summarise(text)
    assert lines == ["backend: KINSOL returned KIN_LINESEARCH_NONCONV (2 times)"]
    assert rest == "other text\n"


def test_kinsol_warnings_go_to_the_result_not_stderr(capfd):
    from thermoopt import backend

    # CasADi prints from C++: write to fd 2 the way it does, inside a solve's capture
    with backend.casadi_lock(), backend.captured_stderr() as lines:
        os.write(2, b'CasADi - 2026 WARNING("Module "KINSol" returned flag "KIN_MXNEWT_5X_EXCEEDED".\n'
                    b'Five consecutive steps ...") [.../kinsol_interface.cpp:707]\n')
    assert lines == ["backend: KINSOL returned KIN_MXNEWT_5X_EXCEEDED"]
    assert capfd.readouterr().err == ""


def test_real_kinsol_solve_prints_nothing_on_stderr(capfd):
    found = False
    for strain in (0.002, 0.005, 0.01, 0.03):
        for t_hot in (150.0, 600.0, 900.0):
            sc = Scene.from_dict({"chain": {"n": 10, "radius": 1e-3, "material": "PTFE"},
                                  "load": {"strain": strain, "t_cold": 300.0, "t_hot": t_hot, "h_wall": 1.0}})
            r = thermoopt.solve(sc, method="kinsol", start="cold", max_iter=3, on_failure="return")
            found = found or any(w.startswith("backend: KINSOL") for w in r.warnings)
    assert capfd.readouterr().err == ""
    assert found, "no KINSOL warning was provoked; pick another scene"


def test_cli_failure_prints_one_line(tmp_path, capsys):
    code, out, err = run_cli(["solve", QUICK, "--method", "kinsol", "--set", "load.t_hot=150",
                              "--set", "load.strain=0.0005"], capsys)
    assert code == 3
    assert len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------- 14. solve(None), solve(path)
def test_solve_accepts_a_path():
    assert thermoopt.solve(QUICK).force == pytest.approx(thermoopt.solve(Scene.from_toml(QUICK)).force)
    assert thermoopt.solve(Path(QUICK)).converged


@pytest.mark.parametrize("bad", [None, 5, {"chain": {}}])
def test_solve_of_a_non_scene_is_a_type_error(bad):
    with pytest.raises(TypeError, match="Scene or the path of a scene file"):
        thermoopt.solve(bad)


# ---------------------------------------------------------------- 12. sweep points, not values
ALPHA_SWEEP = {"chain": {"n": 5, "radius": 1e-3, "material": "SS304"},
               "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0, "h_wall": 1e7},
               "sweep": {"chain.alpha": [1e-5, 1e-3, 2e-3], "load.t_hot": [400.0, 900.0]}}


def test_a_combination_invalid_at_some_points_gives_failure_rows():
    table = thermoopt.sweep(Scene.from_dict(ALPHA_SWEEP))
    assert list(table["converged"]) == [True, True, True, False, True, False]
    assert all("invalid scene" in m and "alpha (T - t_ref)" in m for m in np.asarray(table["message"])[[3, 5]])


def test_a_grid_without_a_valid_point_is_refused(tmp_path, capsys):
    data = dict(ALPHA_SWEEP, sweep={"chain.alpha": [2e-3, 3e-3], "load.t_hot": [900.0, 1000.0]})
    with pytest.raises(InvalidScene, match="no point of the grid is a valid scene"):
        thermoopt.sweep(Scene.from_dict(data))


def test_a_value_out_of_its_own_range_still_stops_the_sweep():
    data = dict(ALPHA_SWEEP, sweep={"load.strain": [0.01, 1.5]})
    with pytest.raises(InvalidScene, match="load.strain"):
        thermoopt.sweep(Scene.from_dict(data))


# ---------------------------------------------------------------- 8. bounded work
def _scene_file(tmp_path, sweep: str = "", name: str = "s.toml") -> str:
    p = tmp_path / name
    p.write_text('[chain]\nn = 5\nradius = 1e-3\nmaterial = "SS304"\n[load]\nstrain = 0.01\n'
                 't_cold = 300.0\nt_hot = 600.0\n' + sweep)
    return str(p)


def test_a_huge_range_is_refused_before_it_is_built(tmp_path, capsys):
    f = _scene_file(tmp_path, '[sweep]\n"load.strain" = { start = 0.001, stop = 0.1, num = 1e9 }\n')
    code, out, err = run_cli(["sweep", f, "--out", str(tmp_path / "r.csv")], capsys)
    one_line_error(code, err, "1,000,000,000", "--max-points")
    assert not list(tmp_path.glob("r.csv*"))


def test_a_huge_product_is_refused_and_the_bound_can_be_raised(tmp_path, capsys):
    f = _scene_file(tmp_path, '[sweep]\n"load.strain" = { start = 0.001, stop = 0.01, num = 30 }\n'
                              '"load.t_hot" = { start = 400.0, stop = 900.0, num = 20 }\n')
    code, out, err = run_cli(["sweep", f, "--max-points", "500"], capsys)
    one_line_error(code, err, "30 x 20 = 600", "500")
    code, out, err = run_cli(["sweep", f, "--max-points", "600", "--quiet"], capsys)
    assert code == 0 and out.count("\n") == 601


# ---------------------------------------------------------------- 6. Ctrl-C on sweeps
# an explicit method solves every point on its own: the staggered method takes tens of ms a point, so the
# first chunk (num points that converge) is written after a few seconds and one chunk of the next num
# points (no equilibrium) takes far longer than the "few seconds" a Ctrl-C may take
SLOW_SWEEP = ('[solve]\nmethod = "staggered"\n[sweep]\n"load.strain" = [0.01, 0.0001]\n'
              '"load.t_hot" = { start = 150.0, stop = 160.0, num = 1000 }\n')
NUM = 120


def _slow_sweep(tmp_path, num: int = NUM, chunk: int | None = None):
    f = tmp_path / "slow.toml"
    f.write_text('[chain]\nn = 10\nradius = 1e-3\nmaterial = "SS304"\n[load]\nstrain = 0.001\nt_cold = 300.0\n'
                 't_hot = 150.0\nh_wall = 1e3\n' + SLOW_SWEEP.replace("num = 1000", f"num = {num}"))
    out = tmp_path / "s.csv"
    # one thread: the chunks run one after the other, so the slow one is still under way at the Ctrl-C
    chunk = num if chunk is None else chunk
    p = subprocess.Popen([sys.executable, "-m", "thermoopt", "sweep", str(f), "--out", str(out), "--chunk", str(chunk),
                          "--threads", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    journal = tmp_path / "s.csv.partial"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until the fast chunk is written and the slow one is under way
        if journal.exists() and journal.read_bytes().count(b"\n") > chunk:
            break
        time.sleep(0.05)
    else:
        p.kill()
        pytest.fail("the sweep wrote no rows")
    time.sleep(1.5)  # some tens of the slow points are done (they are written only when the chunk ends)
    return p, journal


def _rows_are_the_grid_in_order(journal, num: int = NUM):
    lines = journal.read_text().splitlines()[1:]
    t_hot = np.linspace(150.0, 160.0, num)
    for k, line in enumerate(lines):
        strain, t, *_ = line.split(",")
        assert float(strain) == [0.01, 0.0001][k // num] and float(t) == t_hot[k % num]
    return len(lines)


def _interrupt(p, times: int) -> str:
    """Send ``times`` SIGINTs at once; the sweep's stderr. The timeout only guards against a hang: the
    rows written, not the clock, show where it stopped."""
    for _ in range(times):
        p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f"{times} Ctrl-C did not stop the sweep")
    assert p.returncode == 130, err
    assert "Traceback" not in err and "continue with --resume" in err
    return err


def test_first_ctrl_c_stops_a_slow_sweep_mid_chunk_keeping_finished_rows(tmp_path):
    p, journal = _slow_sweep(tmp_path)
    before = journal.read_bytes().count(b"\n") - 1
    err = _interrupt(p, 1)
    rows = _rows_are_the_grid_in_order(journal)
    # stopped inside the slow chunk (before: only after all of it, 2 NUM rows), its finished rows kept
    assert before <= rows < 2 * NUM and rows > NUM
    assert f"after {rows} of {2 * NUM} points" in err


def test_a_sweep_cut_by_ctrl_c_resumes_to_the_uninterrupted_file(tmp_path):
    p, journal = _slow_sweep(tmp_path, num=150)
    _interrupt(p, 1)
    assert 150 < journal.read_bytes().count(b"\n") - 1 < 300  # cut inside the slow chunk
    args = [sys.executable, "-m", "thermoopt", "sweep", str(tmp_path / "slow.toml"), "--chunk", "150", "--quiet"]
    resumed = subprocess.run(args + ["--out", str(tmp_path / "s.csv"), "--resume"], capture_output=True, timeout=300)
    whole = subprocess.run(args + ["--out", str(tmp_path / "w.csv")], capture_output=True, timeout=300)
    assert resumed.returncode == whole.returncode == 0
    assert (tmp_path / "s.csv").read_bytes() == (tmp_path / "w.csv").read_bytes()


def test_second_ctrl_c_interrupts_at_once(tmp_path):
    p, journal = _slow_sweep(tmp_path)
    _interrupt(p, 2)
    assert NUM <= _rows_are_the_grid_in_order(journal) < 2 * NUM


# ---------------------------------------------------------------- 5. two writers
def test_a_second_writer_on_a_running_sweep_is_refused(tmp_path):
    import fcntl

    # a grid far longer than the test (2 x 3,000 points, about a minute) in chunks of NUM: the first writer is
    # still under way when the second ones try, however slow they are to start on a loaded machine (with the
    # 2 x 120 grid of the Ctrl-C tests it finished first, on CI's two cores, and the second writer succeeded)
    num = 3000
    p, journal = _slow_sweep(tmp_path, num=num, chunk=NUM)
    try:
        for extra in (["--resume"], []):
            q = subprocess.run([sys.executable, "-m", "thermoopt", "sweep", str(tmp_path / "slow.toml"),
                                "--out", str(tmp_path / "s.csv"), "--chunk", "1000", *extra],
                               capture_output=True, text=True, timeout=60, cwd=ROOT)
            assert q.returncode == 2, q.stderr
            assert len(q.stderr.strip().splitlines()) == 1 and "another thermoopt sweep" in q.stderr
    finally:
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert _rows_are_the_grid_in_order(journal, num) > NUM  # nothing duplicated or interleaved
    with open(journal, "rb") as fh:  # the lock went with the first writer
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


# ---------------------------------------------------------------- 8. scene file size, solve --quiet
def test_a_device_or_fifo_is_not_read_as_a_scene(tmp_path, capsys):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)  # no writer: reading it would block forever
    for path in ("/dev/zero", str(fifo)):
        code, out, err = run_cli(["solve", path], capsys)
        one_line_error(code, err, path, "not a regular file")


def test_a_scene_file_above_the_bound_is_refused_unread(tmp_path, capsys, monkeypatch):
    from thermoopt import scene as scene_mod

    monkeypatch.setattr(scene_mod, "MAX_SCENE_BYTES", 1000)
    big = tmp_path / "big.toml"
    big.write_text(Path(QUICK).read_text() + "#" * 2000 + "\n")
    code, out, err = run_cli(["solve", str(big)], capsys)
    one_line_error(code, err, "big.toml", "at most 1,000 bytes")


def test_solve_quiet_builds_no_json(capsys, monkeypatch):
    from thermoopt.result import Result

    def no_json(self):
        raise AssertionError("to_dict called although nothing prints or writes the JSON")

    monkeypatch.setattr(Result, "to_dict", no_json)
    code, out, err = run_cli(["solve", QUICK, "--quiet"], capsys)
    assert code == 0 and out == ""


# ---------------------------------------------------------------- 9. tracebacks instead of exit 2
DEEP = "[" * 500 + "]" * 500


def test_deeply_nested_toml_is_exit_2(tmp_path, capsys):
    f = tmp_path / "deep.toml"
    f.write_text(Path(QUICK).read_text() + f"\n[cma]\nc_sigma = {DEEP}\n")
    code, out, err = run_cli(["solve", str(f)], capsys)
    one_line_error(code, err, "deep.toml", "nested")
    code, out, err = run_cli(["solve", QUICK, "--set", f"cma.c_sigma={DEEP}"], capsys)
    one_line_error(code, err, "--set", "nested")
    deep: list = []
    for _ in range(500):
        deep = [deep]
    with pytest.raises(InvalidScene, match="nested more than"):
        Scene.from_dict({"chain": {"n": 3, "radius": deep, "material": "SS304"},
                         "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0}})


@pytest.mark.parametrize("target", ["DIR", "", "FIFO", "x.xlsx", "missing/x.csv"])
def test_bad_sweep_outputs_are_refused_before_the_work(target, tmp_path, capsys, monkeypatch):
    from thermoopt.sweeps import runner

    if target == "DIR":
        target = str(tmp_path)
    elif target == "FIFO":
        target = str(tmp_path / "f.csv")
        os.mkfifo(target)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runner, "Plan", None)  # any work at all would fail on this
    f = _scene_file(tmp_path, '[sweep]\n"load.t_hot" = [400.0, 500.0]\n')
    code, out, err = run_cli(["sweep", f, "--out", target], capsys)
    one_line_error(code, err, "--out")
    if target.endswith("f.csv"):
        assert Path(target).is_fifo()  # never replaced


def test_atomic_write_never_replaces_a_device_node(tmp_path):
    from thermoopt.io import atomic_write

    fifo = tmp_path / "node"
    os.mkfifo(fifo)
    with pytest.raises(OSError):
        with atomic_write(fifo) as fh:
            fh.write("x")
    assert fifo.is_fifo() and os.listdir(tmp_path) == ["node"]


def test_an_unknown_extension_is_refused_for_solve_and_fit(tmp_path, capsys):
    code, out, err = run_cli(["solve", QUICK, "--out", str(tmp_path / "x.xlsx")], capsys)
    one_line_error(code, err, "x.xlsx", "extension")
    assert not list(tmp_path.iterdir())


def test_a_garbage_scheduler_address_is_exit_2(tmp_path, capsys):
    pytest.importorskip("distributed")
    f = _scene_file(tmp_path, '[sweep]\n"load.t_hot" = [400.0, 500.0]\n')
    code, out, err = run_cli(["sweep", f, "--scheduler", "garbage"], capsys)
    one_line_error(code, err, "--scheduler")


def test_study_out_under_a_file_is_exit_2(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    code, out, err = run_cli(["study", "fig2", "--quick", "--quiet", "--out", str(tmp_path / "afile" / "sub")], capsys)
    one_line_error(code, err, "afile")


def test_study_out_in_a_read_only_directory_is_exit_2(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("this user (root) can write a read-only directory")
        code, out, err = run_cli(["study", "fig2", "--quick", "--quiet", "--out", str(ro)], capsys)
        one_line_error(code, err, "not writable")
    finally:
        ro.chmod(0o755)


def test_a_failed_study_write_is_exit_2(tmp_path, capsys, monkeypatch):
    from thermoopt.studies import _base

    def denied(self, path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(_base.Study, "write_csv", denied)
    code, out, err = run_cli(["study", "fig2", "--quick", "--quiet", "--out", str(tmp_path)], capsys)
    one_line_error(code, err, "fig2.csv", "Permission denied")


FIT_SCENE = str(ROOT / "problems" / "fit_example.toml")


@pytest.mark.parametrize("rows, words", [
    ("particle,T\n1,1e300\n5,500\n", ("column T", "1e300")),
    ("particle,T,sigma_T\n1,400,1e-300\n5,500,1\n", ("column sigma_T", "1e-300")),
    ("particle,u\n1,1e300\n5,1e-6\n", ("column u", "1e300")),
    ("particle,u,sigma_u\n1,1e99,1e-99\n5,1e-6,1e-9\n", ("u / sigma_u",)),
    ("particle,T\n1e23,400\n5,500\n", ("particle '1e23'",)),
])
def test_absurd_fit_data_is_exit_2(rows, words, tmp_path, capsys):
    data = tmp_path / "d.csv"
    data.write_text(rows)
    code, out, err = run_cli(["fit", FIT_SCENE, "--data", str(data), "--free", "h_wall", "--json"], capsys)
    one_line_error(code, err, "d.csv", *words)


# ---------------------------------------------------------------- 10. temporary files
def test_sigterm_while_writing_removes_the_temporary_file(tmp_path):
    target = tmp_path / "out.json"
    p = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from thermoopt.io import atomic_write
        with atomic_write({str(target)!r}) as fh:
            fh.write("half")
            fh.flush()
            print("writing", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stdout.readline().strip() == "writing"
    assert [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=30) == -signal.SIGTERM
    assert os.listdir(tmp_path) == []


def test_stale_temporary_files_are_removed_by_the_next_write(tmp_path):
    from thermoopt.io import STALE_AFTER, atomic_write

    old, fresh = tmp_path / ".out.json.abcd1234.tmp", tmp_path / ".out.json.efgh5678.tmp"
    old.write_text("left by a SIGKILL")
    fresh.write_text("a live writer's")
    then = time.time() - 2 * STALE_AFTER
    os.utime(old, (then, then))
    with atomic_write(tmp_path / "out.json") as fh:
        fh.write("{}")
    assert sorted(os.listdir(tmp_path)) == [fresh.name, "out.json"]


# ---------------------------------------------------------------- 11. BOM
def test_a_fit_csv_with_a_bom_is_accepted(tmp_path):
    from thermoopt.inverse.data import load_data

    f = tmp_path / "excel.csv"
    f.write_bytes(b"\xef\xbb\xbfparticle,T\r\n1,400\r\n5,500\r\n")
    m = load_data(f)
    assert list(m.particle_T) == [1, 5] and list(m.T) == [400.0, 500.0]


# ---------------------------------------------------------------- 14. frozen arrays, progress
def test_a_frozen_scenes_arrays_cannot_be_made_writable_again():
    scene = Scene.from_toml(QUICK)
    for name in ("radius", "E", "nu", "k", "alpha"):
        with pytest.raises(ValueError):
            getattr(scene, name).setflags(write=True)


def test_no_stale_answer_after_arrays_are_unfrozen_by_hand():
    scene = Scene.from_toml(QUICK)
    before = thermoopt.solve(scene).force
    owner = scene.radius.base  # the private copy: only reachable on purpose
    owner.setflags(write=True)
    owner *= 2
    assert thermoopt.solve(scene).force != pytest.approx(before)


def test_progress_is_tqdm():
    from tqdm import tqdm

    from thermoopt.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    with Progress(10, "fig3", stream=term) as bar:
        bar.update(3)
    assert isinstance(bar, tqdm) and bar.n == 3 and "fig3" in term.getvalue()
    quiet = Terminal()
    with Progress(10, "fig3", quiet=True, stream=quiet) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""
