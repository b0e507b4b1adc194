"""benchmarks/packing_scaling.py: one size measured, the exponents, the table, CSV, chart and section."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ is a top-level folder, not installed
from benchmarks import packing_scaling as ps  # noqa: E402


def _row(kind, n, t, status="ok"):
    return {"kind": kind, "n": n, "status": status, "cold_s": t, "cold_runs": 3, "iterations": 10,
            "warm_s": t / 4, "warm_iterations": 4, "residual": 1e-12, "rattlers": 0, "F_hot": 1.0,
            "peak_mb": 100.0 * n / 1000, "load": 0.5}


def test_one_fcc_size_is_solved_cold_and_warm_and_verified():
    r = ps.measure("fcc", 108, 1)
    assert r["status"] == "ok" and r["n"] == 108 and r["cold_runs"] == 1
    assert r["residual"] < 1e-9 and r["F_hot"] > 0 and r["peak_mb"] > 0
    # the warm start at t_hot + 10 K begins next to its answer: fewer Newton steps than the cold one
    assert 0 < r["warm_iterations"] <= r["iterations"]


def test_unknown_kind_and_size_are_refused():
    with pytest.raises(ValueError, match="kind"):
        ps.scene("bcc", 108)
    with pytest.raises(ValueError, match="fcc: n must be one of"):
        ps.scene("fcc", 107)


def test_exponent_of_a_power_law_and_failed_rows_left_out():
    rows = [_row("random", n, 2e-6 * n ** 1.7) for n in (100, 500, 1000, 10000)]
    rows.append(_row("random", 100000, 0.0, status="not solved in 1800 s"))
    assert ps.slopes(rows, "random", "cold_s") == pytest.approx(1.7, abs=1e-9)
    assert ps.slopes(rows, "random", "peak_mb") == pytest.approx(1.0, abs=1e-9)
    assert ps.slopes(rows, "fcc", "cold_s") != ps.slopes(rows, "fcc", "cold_s")  # NaN: no fcc rows


def test_table_csv_chart_and_section(tmp_path):
    rows = [_row("fcc", 1008, 0.3), _row("fcc", 10192, 4.0), _row("random", 1000, 3.0),
            _row("random", 10000, 450.0), {"kind": "random", "n": 100000, "status": "not solved in 60 s",
                                           "load": 1.0}]
    head, body = ps.table(rows)
    assert len(body) == 5 and all(len(b) == len(head) for b in body)
    by_n = {b[1]: b for b in body}
    assert by_n["1,000"][head.index("target s")] == "1 (not met)"
    assert by_n["1,008"][head.index("target s")] == "1 (met)"  # within 5 % of a target's size
    assert by_n["100,000"][2] == "not solved in 60 s"
    path = tmp_path / "s.csv"
    ps.write_csv(rows, path)
    back = ps.read_csv(path)
    assert [r["n"] for r in back] == [r["n"] for r in rows] and back[-1]["status"] == "not solved in 60 s"
    assert ps.table(back) == (head, body)  # the CSV redraws the same table
    png = tmp_path / "c.png"
    ps.chart(back, png)
    assert png.stat().st_size > 10_000
    md = ps.markdown(back, {"cpu": "cpu", "cores_usable": 2, "memory_gb": 8, "commit": "abc", "date": "today"},
                     "python -m benchmarks.packing_scaling")
    assert md.startswith(ps.SECTION) and "random cold ~ N^2.18" in md and "| random (LS) | 100,000 |" in md


def test_a_size_over_its_time_is_reported_not_waited_for():
    row = ps.run_size("fcc", 108, 1, timeout=0.01, memory_gb=0)
    assert row["status"] == "not solved in 0.01 s" and row["n"] == 108


def test_a_size_over_its_memory_is_stopped():
    row = ps.run_size("fcc", 108, 1, timeout=60, memory_gb=0.005)  # any Python process holds more than 5 MB
    assert row["status"].startswith("over 0.005 GB resident")
