"""The packing studies: networks (SC, BCC, FCC, random against the CMA) and polydispersity, quick."""
import csv
import math

import numpy as np
import pytest

import thermoopt
from thermoopt.studies import run_study
from thermoopt.studies._networks import COLUMNS, PHI_Z_SC


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    out = tmp_path_factory.mktemp("netstudies")
    found = {}
    for name in ("networks", "polydispersity"):
        info = run_study(name, out, quick=True, quiet=True)
        with open(info["csv"], newline="") as fh:
            rows = list(csv.DictReader(fh))
        found[name] = (info, rows)
    return found


def _by(rows):
    return {(r["packing"], float(r["spread"])): r for r in rows}


def test_columns_rows_and_png(studies):
    for name, (info, rows) in studies.items():
        with open(info["csv"], newline="") as fh:
            assert next(csv.reader(fh)) == COLUMNS
        assert len(rows) == info["rows"] and rows
        with open(info["png"], "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
        for r in rows:  # a row is solved with finite numbers, or failed with its reason
            if r["converged"] == "1":
                assert all(math.isfinite(float(r[k])) for k in ("stress", "k_eff", "Z", "force_cv", "heat_cv"))
                assert r["message"] == ""
            else:
                assert r["message"]
    packings = [r["packing"] for r in studies["networks"][1]]
    assert packings == ["sc", "bcc", "fcc", "random"]


def test_coordination_of_the_lattices_counted_by_hand(studies):
    rows = _by(studies["networks"][1])
    # quick: 2 x 2 x 2 cells. sc: 4 lateral + 2 vertical neighbours, a wall standing in for the missing one.
    assert float(rows[("sc", 0.0)]["Z"]) == 6.0
    # fcc along [001], 4 layers: 12 neighbours inside, 4 in-layer + 4 across + the wall in the end layers
    assert float(rows[("fcc", 0.0)]["Z"]) == pytest.approx((2 * 9 + 2 * 12) / 4)
    assert int(rows[("fcc", 0.0)]["N"]) == 32 and int(rows[("sc", 0.0)]["N"]) == 8


def test_sc_lattice_is_the_chain_and_fcc_conducts_more(studies):
    rows = _by(studies["networks"][1])
    sc, fcc = rows[("sc", 0.0)], rows[("fcc", 0.0)]
    scene = thermoopt.Scene.from_toml(thermoopt.studies.PROBLEMS / "networks.toml")
    # by symmetry the lateral contacts of a periodic sc lattice carry no heat and no net vertical force:
    # each column is the chain of as many spheres (2 layers in quick mode)
    chain = thermoopt.solve(thermoopt.Scene.from_dict({
        "chain": {"n": 2, "radius": 1e-3, "material": "SS304"},
        "load": {"strain": scene.strain, "t_cold": scene.t_cold, "t_hot": scene.t_hot}}))
    assert float(sc["stress"]) == pytest.approx(chain.force / (2e-3) ** 2, rel=1e-6)
    L = (1 - scene.strain) * 2 * 2e-3
    assert float(sc["k_eff"]) == pytest.approx(chain.heat * L / ((2e-3) ** 2 * scene.dT), rel=1e-6)
    assert float(fcc["k_eff"]) > 1.3 * float(sc["k_eff"])  # twice the spheres per area, 12 neighbours
    assert sc["saddle"] in ("0", "1")


def test_cma_columns(studies):
    for r in studies["networks"][1] + studies["polydispersity"][1]:
        if r["converged"] != "1":
            continue
        scale = float(r["phi"]) * float(r["Z"]) / PHI_Z_SC
        assert float(r["stress_cma_phiz"]) == pytest.approx(scale * float(r["stress_cma"]), rel=1e-9)
        assert float(r["k_eff_cma_phiz"]) == pytest.approx(scale ** (1 / 3) * float(r["k_eff_cma"]), rel=1e-9)
    sc = _by(studies["networks"][1])[("sc", 0.0)]
    assert float(sc["phi"]) == pytest.approx(math.pi / 6)  # simple cubic: the CMA's own phi Z
    assert float(sc["stress_cma_phiz"]) == pytest.approx(float(sc["stress_cma"]), rel=1e-12)


def test_polydispersity_opens_contacts(studies):
    rows = studies["polydispersity"][1]
    assert [r["packing"] for r in rows] == ["fcc"] * len(rows)  # quick: the perturbed lattice only
    ok = [r for r in rows if r["converged"] == "1"]
    spreads = [float(r["spread"]) for r in ok]
    assert spreads[0] == 0.0 and len(ok) >= 2
    Z = [float(r["Z"]) for r in ok]
    assert Z == sorted(Z, reverse=True) and Z[-1] < Z[0]  # shrunk radii open contacts
    net = _by(studies["networks"][1])[("fcc", 0.0)]
    assert float(ok[0]["k_eff"]) == pytest.approx(float(net["k_eff"]), rel=1e-9)  # the same fcc scene
