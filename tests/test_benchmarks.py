"""The benchmarks: the independent reference against MODEL.md's closed forms, and the --quick smoke run."""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import thermoopt

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ is a top-level folder, not installed
from benchmarks import reference as ref  # noqa: E402
from benchmarks import stability  # noqa: E402
from benchmarks.common import PTFE, STEEL, finite_numbers, scene  # noqa: E402


def _closed_form(material: str, n: int, R: float, eps: float, dT: float, h: float):
    """MODEL.md, 'Closed forms': F, Q and the overlap for one material without expansion."""
    m = thermoopt.LIBRARY[material]
    F = 4 / 3 * m.E / (2 * (1 - m.nu**2)) * math.sqrt(R / 2) * (2 * R * eps) ** 1.5
    a = R * math.sqrt(eps)
    wall = 1 / (4 * m.k * a) + (0.0 if math.isinf(h) else 1 / (h * math.pi * a * a))
    Q = dT / ((n - 1) / (2 * m.k * a) + 2 * wall)
    return F, Q, 2 * R * eps


@pytest.mark.parametrize("material,h,n", [("SS304", 1e7, 10), ("PTFE", 1.0, 7), ("Al", math.inf, 12)])
def test_reference_matches_closed_forms_without_expansion(material, h, n):
    sc = thermoopt.Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "material": material, "alpha": 0.0},
                                    "load": {"strain": 0.02, "t_cold": 300.0, "t_hot": 650.0,
                                             "h_wall": "inf" if math.isinf(h) else h}})
    r = ref.reference(sc)
    F, Q, gamma = _closed_form(material, n, 1e-3, 0.02, 350.0, h)
    assert abs(r.F / F - 1) <= 1e-14
    assert abs(r.Q / Q - 1) <= 1e-14
    assert max(abs(float(g) / gamma - 1) for g in r.overlap) <= 1e-14
    u = np.array([float(v) for v in r.u])
    assert np.max(np.abs(np.diff(u, 2))) <= 1e-14 * np.max(np.abs(u))  # linear in the particle index


def test_reference_closed_form_at_zero_gradient_with_expansion():
    sc = scene(9, "PTFE", strain=0.004, dT=0.0, h=1e7)
    r = ref.reference(sc)
    F, _, _ = _closed_form("PTFE", 9, 1e-3, 0.004, 0.0, 1e7)
    assert abs(r.F / F - 1) <= 1e-14
    assert r.Q == 0.0


def test_double_precision_batch_agrees_with_extended_precision():
    scenes = [scene(10, **PTFE), scene(10, "SS304", 0.001, 800.0, 1.0), scene(10, "Al", 0.2, 500.0, 1e7)]
    batch = ref.equilibria([ref.ChainData.from_scene(s) for s in scenes])
    assert batch.exists.all()
    for i, s in enumerate(scenes):
        r = ref.reference(s)
        assert abs(batch.force[i] / r.F - 1) <= 1e-12
        assert abs(batch.heat[i] / r.Q - 1) <= 1e-12


def test_reference_state_satisfies_the_engine_residual():
    # two independent implementations of MODEL.md must agree: the engine's residual vanishes at the reference
    from thermoopt import chain

    sc = scene(10, **PTFE)
    r = ref.reference(sc)
    P = chain.parameters(sc, chain.scales_for(sc))
    T = np.array([float(t) for t in r.T])
    w = np.array([float(v) for v in r.u]) - P["strain"] * chain.reference_centres(P["radius"])
    assert chain.residual_norm(w, T, P) <= 1e-12


def test_reference_finds_no_equilibrium_where_the_chain_opens():
    # cooled from t_ref = 1300 K by 800 K at a tiny strain: contraction frees the chain
    sc = scene(10, "PTFE", strain=1e-4, dT=800.0, h=1e7, t_cold=500.0, t_ref=1300.0)
    assert not ref.equilibria([ref.ChainData.from_scene(sc)]).exists[0]
    with pytest.raises(ref.ReferenceError):
        ref.reference(sc)
    with pytest.raises(thermoopt.ContactLost):
        thermoopt.solve(sc)


def test_stability_classifier():
    from thermoopt import chain

    sc = scene(10, **PTFE)
    P = chain.parameters(sc, chain.scales_for(sc))
    eq = ref.equilibria([ref.ChainData.from_scene(sc)])
    truth = {"exists": True, "F": float(eq.force[0]), "Q": float(eq.heat[0]), "G": float(eq.conductance[0])}
    # the open-chain false root: every radius shrunk by 20 %, every contact open, every residual ~ 0
    T = np.full(10, sc.t_ref - 0.2 / sc.alpha[0])
    assert stability.classify_state(np.zeros(10), T, P, 1e-10, truth)[0] == stability.FALSE_ROOT
    r = thermoopt.solve(sc)
    assert stability.classify_state(*r.state, r.params, 1e-10, truth)[0] == stability.TRUE
    wrong = dict(truth, F=truth["F"] * 1.01)
    assert stability.classify_state(*r.state, r.params, 1e-10, wrong)[0] == stability.OTHER
    lost = thermoopt.ContactLost("no equilibrium")
    assert stability.classify_error(lost, truth)[0] == stability.FALSE_LOST
    assert stability.classify_error(lost, dict(truth, exists=False))[0] == stability.NOEQ


def test_banded_prototype_reaches_the_reference():
    from benchmarks.scaling import banded_newton
    from thermoopt import chain

    sc = scene(20, **STEEL)
    w, T, it, ok, res = banded_newton(sc)
    assert ok
    q = chain.chain_quantities(w, T, chain.parameters(sc, chain.scales_for(sc)))
    assert ref.reference(sc).error(float(q["force"]), float(q["heat"])) <= 1e-12


def test_quick_run_produces_every_artefact(tmp_path):
    from benchmarks.__main__ import run

    # the optional sections other modules contribute are theirs to test
    out = run(quick=True, out=tmp_path, jobs=2, log=lambda msg: None, optional=False)
    page = out["page"].read_text()
    titles = [s.title for s in out["sections"]]
    for needed in ("Engine performance", "Peer table", "Work-precision", "Stability maps", "Scaling"):
        assert any(t.startswith(needed) for t in titles), needed
    for s in out["sections"]:
        assert s.data, s.title  # every section measured something
        assert finite_numbers(s.data) == [], s.title
    assert out["images"]
    for img in out["images"]:
        assert img.exists() and img.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    linked = re.findall(r"\]\((img/bench_[^)]+\.png)\)", page)
    assert sorted(set(linked)) == sorted(f"img/{p.name}" for p in out["images"])
    assert "CPU:" in page and "numpy" in page
    tables = "\n".join(line for line in page.splitlines() if line.startswith("|"))
    assert not re.search(r"\b(nan|inf)\b", tables, re.IGNORECASE)


def test_plastic_stability_classifier():
    """A heat-cool cycle of a plastic chain: solved where nothing opens, ContactLost where the set chain
    comes loose on the way back (with the last t_hot solved), failed for anything else."""
    from benchmarks import stability_plastic as sp

    fam = dict(material="SS304", n=3, properties="constant", dT_max=400.0)
    cls, detail = sp.classify({"family": fam, "strain": 0.01, "dT": 0.0})
    assert cls == sp.SOLVED and detail["ratio"] == pytest.approx(1.0, rel=1e-9)
    cls, detail = sp.classify({"family": fam, "strain": 0.01, "dT": 400.0})
    assert cls == sp.LOST and 300.0 < detail["t_hot"] < 700.0 and "path entry 2" in detail["message"]
    sc = sp.cycle_scene(fam, 0.01, 400.0)
    assert sc.contact == "thornton-ning" and [dict(e) for e in sc.load_path] == [{"t_hot": 700.0}, {"t_hot": 300.0}]
