"""Yield warnings under the elastic law (MODEL.md, last paragraph)."""
import math

import pytest

import thermoopt
from thermoopt import Scene
from thermoopt.materials import LIBRARY


def scene(mat="SS304", law="hertz", strain=0.01, n=4):
    return Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "material": mat},
                            "load": {"strain": strain, "t_cold": 300.0, "t_hot": 300.0}, "model": {"contact": law}})


def test_one_line_with_contact_ratio_and_count():
    r = thermoopt.solve(scene())
    lines = [w for w in r.warnings if "beyond yield" in w]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert "thornton-ning" in lines[0] and "5 of 5 contacts" in lines[0] and "contact wall-1" in lines[0]
    # p0 / p_y of the uniform chain: p0 = 2 E_g a / (pi R/2), a = R sqrt(eps)
    m = LIBRARY["SS304"]
    Eg = m.E / (2 * (1 - m.nu**2))
    ratio = 2 * Eg * 1e-3 * math.sqrt(0.01) / (math.pi * 0.5e-3) / m.p_y
    assert f"{ratio:.3g} p_y" in lines[0]


def test_no_warning_below_yield_or_under_the_plastic_law():
    assert not [w for w in thermoopt.solve(scene("PTFE", strain=1e-3)).warnings if "yield" in w]
    assert not [w for w in thermoopt.solve(scene(law="thornton-ning")).warnings if "yield" in w]
    inline = Scene.from_dict({"chain": {"n": 3, "radius": 1e-3, "material": {"E": 193e9, "nu": 0.29, "k": 16.2,
                                                                              "alpha": 0.0}},
                              "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 300.0}})
    assert not [w for w in thermoopt.solve(inline).warnings if "yield" in w]  # p_y unknown: nothing to say


@pytest.mark.parametrize("mat, eps_y", [("SS304", 6.6e-6), ("Al", 7.8e-5), ("PTFE", 2.26e-3)])
def test_onset_strain(mat, eps_y):
    below = thermoopt.solve(scene(mat, strain=0.9 * eps_y))
    above = thermoopt.solve(scene(mat, strain=1.1 * eps_y))
    assert not any("beyond yield" in w for w in below.warnings)
    assert any("beyond yield" in w for w in above.warnings)
