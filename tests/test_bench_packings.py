"""benchmarks/packings.py and the random-packing side of benchmarks/dem.py, with no LIGGGHTS."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ is a top-level folder, not installed
from benchmarks import dem, packings  # noqa: E402


def test_cached_packing_is_generated_once_and_read_back(tmp_path, monkeypatch):
    pytest.importorskip("spheropack")
    monkeypatch.setenv("THERMOOPT_BENCH_CACHE", str(tmp_path))
    said = []
    p, rec = packings.random_packing_cached(30, log=said.append)
    assert not rec["cached"] and rec["seconds"] > 0 and len(said) == 1
    assert Path(rec["file"]).parent == tmp_path and Path(rec["file"]).with_suffix(".json").exists()
    q, again = packings.random_packing_cached(30, log=said.append)
    assert again["cached"] and len(said) == 1 and again["seconds"] == rec["seconds"]
    assert np.array_equal(p.centres, q.centres) and np.array_equal(p.radii, q.radii)
    assert (q.Lx, q.Ly, q.H0, q.sides) == (p.Lx, p.Ly, p.H0, "periodic")
    r = p.radii / p.radii.mean()
    assert 0.9 - 1e-12 <= r.min() and r.max() <= 1.1 + 1e-12
    j = packings.jamming(p)
    assert j["cold"] > 0 and j["hot"] > 0 and j["rattlers"] < p.n and j["max_overlap"] < 1e-6
    other, _ = packings.random_packing_cached(30, seed=2, log=said.append)
    assert len(said) == 2 and not np.array_equal(other.centres, p.centres)  # a new key, a new file


def test_jamming_of_an_fcc_lattice_counts_its_twelve_neighbours():
    p = dem.scene((2, 2, 2)).packing  # radii shrunk by up to 0.2 %: contacts open by up to 4e-3 R
    j = packings.jamming(p, gap_tol=1e-2)
    # 4 layers of 8: the inner ones have 12 pair contacts, the outer ones 8 and a wall; no rattler
    assert j["rattlers"] == 0 and j["z"] == pytest.approx((16 * 12 + 16 * 9) / 32) and j["cold"] == j["hot"] == 8
    assert 0.998 <= j["radius_range"][0] < j["radius_range"][1] <= 1.002
    assert j["phi"] == pytest.approx(packings.packing_fraction(p))


def test_jamming_removes_rattlers_iteratively():
    from thermoopt.materials import LIBRARY
    from thermoopt.packing.geometry import Packing

    # a vertical column of three touching spheres: each has at most 2 contacts (< 4), all rattlers
    R = 1e-3
    c = np.array([[5e-3, 5e-3, R], [5e-3, 5e-3, 3 * R], [5e-3, 5e-3, 5 * R]])
    p = Packing(centres=c, radii=np.full(3, R), material=np.zeros(3, dtype=int), materials=(LIBRARY["SS304"],),
                Lx=1e-2, Ly=1e-2, H0=6 * R, sides="periodic", dim=3, source="column")
    j = packings.jamming(p)
    assert j["rattlers"] == 3 and j["cold"] == 1 and j["hot"] == 1 and j["z"] == 0.0


def _case(n, failure=""):
    base = {"label": f"N = {n}", "n": n, "alpha": 0.0, "t_ours": 1.5, "runs": 1, "failure": failure, "lg_failure": "",
            "load": (1.0, 2.0, 3.0), "generation_s": 0.5, "t_lg": 30.0, "steps": 40000, "converged_lg": True,
            "dt": 2e-8, "cp_scale": 1e-6}
    return base


def test_random_table_records_a_thermoopt_failure_and_the_liggghts_numbers():
    c = {"cases": [_case(100, "ConvergenceError: heat residual"), _case(250)], "timeout": 300.0}
    head, rows = dem.random_table(c)
    assert head == ["quantity", "N = 100", "N = 250"]
    by = {r[0]: r[1:] for r in rows}
    assert by["thermoopt"][0].startswith("FAILED after 1.5 s: ConvergenceError")
    assert by["thermoopt"][1] == "converged"
    assert by["LIGGGHTS steps to < 1e-6 per 1e4 steps"] == ["40000", "40000"]
    assert by["LIGGGHTS steps per second"] == ["1333", "1333"]
    notes = dem.random_notes(c)
    assert any("thermoopt failures" in line and "ConvergenceError" in line for line in notes)
    md = dem.random_markdown(c, notes)
    assert md.startswith(dem.RANDOM_SECTION) and "FAILED" in md and dem.RANDOM_CHART in md


def test_write_section_replaces_only_its_own_section(tmp_path):
    page = tmp_path / "b.md"
    page.write_text("# Benchmarks\n\n## A\n\na\n\n" + dem.SECTION + "\n\nfcc\n\n## Z\n\nz\n")
    dem.write_section(dem.RANDOM_SECTION + "\n\nfirst\n", page, dem.RANDOM_SECTION)
    dem.write_section(dem.RANDOM_SECTION + "\n\nsecond\n", page, dem.RANDOM_SECTION)
    text = page.read_text()
    assert text.count(dem.RANDOM_SECTION) == 1 and "second" in text and "first" not in text
    assert "fcc" in text and "## Z\n\nz" in text and "## A\n\na" in text
    assert dem._slope([10, 100], [1.0, 100.0]) == pytest.approx(2.0)


def test_pair_forces_match_liggghts_ids_to_thermoopt_indices():
    q = {"contact_i": np.array([0, 2, 1]), "contact_j": np.array([1, 0, -1]),
         "contact_force": np.array([3.0, 4.0, 5.0])}
    pr = {"c_pl[1]": np.array([2.0, 1.0, 2.0]), "c_pl[2]": np.array([1.0, 3.0, 3.0]),
          "c_pl[4]": np.array([0.0, 0.0, 0.0]), "c_pl[5]": np.array([3.0, 0.0, 0.0]),
          "c_pl[6]": np.array([4.0, 2.0, 0.0])}
    ours, theirs = dem.pair_forces(q, pr)
    assert ours == {(0, 1): 3.0, (0, 2): 4.0}  # the wall contact is left out
    assert theirs == {(0, 1): 5.0, (0, 2): 2.0}  # a zero force (ids 2-3) is not a contact


def test_random_chart_draws_failed_and_unconverged_points(tmp_path):
    cases = [_case(100, "ConvergenceError: heat residual"), _case(250) | {"converged_lg": False}]
    dem.random_chart({"cases": cases}, tmp_path / "cost.png")
    assert (tmp_path / "cost.png").stat().st_size > 10_000
