"""benchmarks/dem.py without LIGGGHTS: the input writer, the dump and log parsers, the conduction laws."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ is a top-level folder, not installed
from benchmarks import dem  # noqa: E402


def test_input_and_data_file(tmp_path):
    s = dem.scene((1, 1, 1))
    p = s.packing
    info = dem.write_input(p, s.H, tmp_path)
    text = info["input"].read_text()
    assert "np.float64" not in text + info["data"].read_text()
    assert f"zplane {float(s.H)!r} temperature 500.0" in text
    assert "zplane 0.0 temperature 300.0" in text
    assert "tangential no_history" in text and "coefficientFriction peratomtypepair 2 0 0 0 0" in text
    assert "jump SELF done" in text and "run 10000" in text
    rows = info["data"].read_text().split("Atoms\n\n", 1)[1].split("\n")
    atoms = np.array([r.split() for r in rows if r.strip()], dtype=float)
    assert len(atoms) == p.n
    np.testing.assert_allclose(atoms[:, 2], 2 * np.asarray(p.radii), rtol=0, atol=0)
    np.testing.assert_allclose(atoms[:, 6], np.asarray(p.centres)[:, 2] * s.H / p.H0, rtol=1e-15)
    assert info["dt"] > 0 and 0 < info["cp_scale"] < 1


def test_read_last_and_logs(tmp_path):
    dump = tmp_path / "a.dump"
    snap = ("ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 1\n"
            "ITEM: ATOMS id f_Temp[0]\n1 {t}\n2 400\n")
    dump.write_text(snap.format(step=0, t=300) + snap.format(step=10000, t=350.5))
    d = dem.read_last(dump)
    assert d["step"] == 10000 and d["f_Temp[0]"].tolist() == [350.5, 400.0]
    log = ("    Step Fc Fh\n       0       2288.7       2419.7 \n    1000 1607.3855 1607.13 \n"
           "CONV step 20000 Fc 1607.1 Fh 1607.2 rFc 7.4e-07 rFh 9.6e-07 rT 5.4e-06\nDONE step 20000\n")
    assert dem.read_thermo(log).tolist() == [[0.0, 2288.7, 2419.7], [1000.0, 1607.3855, 1607.13]]
    conv = dem.read_conv(log)
    assert conv == [{"step": 20000.0, "Fc": 1607.1, "Fh": 1607.2, "rFc": 7.4e-07, "rFh": 9.6e-07, "rT": 5.4e-06}]


def test_liggghts_law_is_sqrt_2pi_times_2ak_for_small_overlaps():
    R, gam = 1e-3, 1e-8
    a = math.sqrt(gam * R / 2)  # Hertz, equal spheres
    q = {"contact_i": np.array([0, 0]), "contact_j": np.array([1, -1]), "overlap": np.array([gam, gam]),
         "contact_radius": np.array([a, math.sqrt(gam * R / 2)]), "R": np.array([R, R])}
    g_lig, wall = dem.conductances(q, 16.2, "liggghts")
    g_own, _ = dem.conductances(q, 16.2, "thermoopt")
    np.testing.assert_allclose(g_lig / g_own, math.sqrt(2 * math.pi), rtol=1e-5)
    assert wall.tolist() == [False, True]
    # two equal spheres in series between the walls: the network solve matches the hand sum
    q = {**q, "contact_i": np.array([0, 0, 1]), "contact_j": np.array([1, -1, -2]),
         "overlap": np.full(3, gam), "contact_radius": np.full(3, a)}
    g, wall = dem.conductances(q, 16.2, "thermoopt")
    Q, T = dem.network_heat(q, g, wall, 300.0, 500.0)
    assert math.isclose(Q, 200.0 / (1 / g[0] + 1 / g[1] + 1 / g[2]), rel_tol=1e-12)
    assert 300.0 < T[0] < T[1] < 500.0  # sphere 0 on the cold wall
