"""Scenes: reading, the material library, inline and per-particle materials, freezing, overrides."""
from __future__ import annotations

import copy
import math
import pickle
import tomllib
from pathlib import Path

import numpy as np
import pytest

from thermoopt import LIBRARY, InvalidScene, Scene
from thermoopt.scene import SCHEMA, parse_value, set_dotted, validate_solve_options

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def base(**tables) -> dict:
    """A valid scene dict; each keyword updates one table (``materials`` replaces ``material``)."""
    data = {"chain": {"n": 4, "radius": 1e-3, "material": "SS304"},
            "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0}}
    for name, table in tables.items():
        if "materials" in table:
            data["chain"].pop("material")
        data.setdefault(name, {}).update(table)
    return data


# ------------------------------------------------------------------ reading
def test_from_toml_reads_the_interface_example(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text('title = "SS304 chain"\n[chain]\nn = 10\nradius = 1.0e-3\nmaterial = "SS304"\n'
                    "[load]\nstrain = 0.025\nt_cold = 300.0\nt_hot = 600.0\nh_wall = 1.0e7\n"
                    '[solve]\nmethod = "newton"\ntol = 1e-10\n')
    s = Scene.from_toml(path)
    assert (s.title, s.n, s.strain, s.t_cold, s.t_hot) == ("SS304 chain", 10, 0.025, 300.0, 600.0)
    assert s.t_ref == 300.0  # default: t_cold
    assert s.h_cold == s.h_hot == 1e7
    assert np.all(s.radius == 1e-3) and s.radius.shape == (10,)
    assert s.solve_options["method"] == "newton"
    assert s.source == str(path)
    assert math.isclose(s.L0, 0.02) and s.dT == 300.0


def test_defaults():
    s = Scene.from_dict(base())
    assert math.isinf(s.h_cold) and math.isinf(s.h_hot)
    assert s.solve_options["method"] == "auto" and s.solve_options["tol"] == 1e-10
    assert s.solve_options["validity"] == 0.1
    assert s.cma_options == {"c_sigma": "paper", "conductivity": "batchelor"}
    assert s.title == ""


@pytest.mark.parametrize("name, canonical", [("SS304", "SS304"), ("ss304", "SS304"), ("Al", "Al"),
                                             ("aluminium", "Al"), ("ALUMINUM", "Al"), ("PTFE", "PTFE"),
                                             ("teflon", "PTFE")])
def test_library_names_and_aliases(name, canonical):
    s = Scene.from_dict(base(chain={"material": name}))
    m = LIBRARY[canonical]
    assert s.material_names == (canonical,) * 4
    for f in ("E", "nu", "k", "alpha"):
        assert np.all(getattr(s, f) == getattr(m, f))


def test_library_values_are_those_of_the_interface():
    table = {"SS304": (193e9, 0.29, 16.2, 17.3e-6), "Al": (70e9, 0.33, 237.0, 23.6e-6),
             "PTFE": (0.5e9, 0.46, 0.25, 250e-6)}
    for name, values in table.items():
        m = LIBRARY[name]
        assert (m.E, m.nu, m.k, m.alpha) == values


def test_inline_material():
    s = Scene.from_dict(base(chain={"material": {"E": 117e9, "nu": 0.34, "k": 401.0, "alpha": 16.5e-6,
                                                 "name": "copper"}}))
    assert s.material_names == ("copper",) * 4
    assert np.all(s.k == 401.0) and np.all(s.E == 117e9)


def test_per_particle_materials_repeat_to_length_n():
    s = Scene.from_dict(base(chain={"n": 5, "materials": ["SS304", {"E": 1e9, "nu": 0.3, "k": 1.0, "alpha": 0.0}]}))
    assert s.material_names == ("SS304", "custom", "SS304", "custom", "SS304")
    assert list(s.k) == [16.2, 1.0, 16.2, 1.0, 16.2]
    assert not s.uniform
    assert Scene.from_dict(base()).uniform


def test_constant_override_and_radius_list():
    s = Scene.from_dict(base(chain={"k": 5.0, "radius": [1e-3, 2e-3, 1e-3, 2e-3]}))
    assert np.all(s.k == 5.0) and np.all(s.E == LIBRARY["SS304"].E)
    assert list(s.radius) == [1e-3, 2e-3, 1e-3, 2e-3]
    assert math.isclose(s.L0, 0.012)


def test_wall_coefficients():
    s = Scene.from_dict(base(load={"h_wall": 100.0, "h_hot": "inf"}))
    assert s.h_cold == 100.0 and math.isinf(s.h_hot)
    s = Scene.from_dict(base(load={"h_cold": 0.0, "h_hot": 5.0}))
    assert (s.h_cold, s.h_hot) == (0.0, 5.0)
    assert math.isinf(Scene.from_dict(base(load={"h_wall": "Inf"})).h_cold)
    assert math.isinf(Scene.from_dict(base(load={"h_wall": math.inf})).h_cold)


def test_numpy_values_are_accepted():
    s = Scene.from_dict(base(chain={"n": np.int64(3), "radius": np.array([1e-3, 1e-3, 2e-3])},
                             load={"strain": np.float64(0.02)}))
    assert s.n == 3 and s.strain == 0.02 and s.radius[2] == 2e-3


def test_case_insensitive_choices_are_stored_canonically():
    s = Scene.from_dict(base(solve={"method": "Newton", "continuation": "DT"}, cma={"conductivity": "Siu-Lee"}))
    assert s.solve_options["method"] == "newton" and s.solve_options["continuation"] == "dT"
    assert s.cma_options["conductivity"] == "siu-lee"


def test_cma_constant_may_be_a_number():
    assert Scene.from_dict(base(cma={"c_sigma": 0.2})).cma_options["c_sigma"] == 0.2
    assert Scene.from_dict(base(cma={"c_sigma": "derived"})).cma_options["c_sigma"] == "derived"


# ------------------------------------------------------------------ frozen
def test_scene_is_frozen():
    s = Scene.from_dict(base())
    with pytest.raises(AttributeError):
        s.strain = 0.5
    with pytest.raises(ValueError):
        s.radius[0] = 5.0
    with pytest.raises(TypeError, match="frozen"):
        s.data["load"]["strain"] = 0.5
    with pytest.raises(TypeError, match="frozen"):
        s.solve_options["tol"] = 1e-3
    with pytest.raises(TypeError):
        s.data["chain"].update(n=3)
    assert s.data["load"]["strain"] == 0.01


def test_frozen_scene_round_trips_and_copies():
    s = Scene.from_dict(base(chain={"materials": ["SS304", "Al"]}))
    d = s.to_dict()
    d["load"]["strain"] = 0.02  # a plain, mutable copy
    d["chain"]["materials"].append("PTFE")
    assert s.data["load"]["strain"] == 0.01 and len(s.data["chain"]["materials"]) == 2
    deep = copy.deepcopy(s.data)
    deep["load"]["t_hot"] = 1.0
    assert s.t_hot == 600.0
    assert copy.deepcopy(s) is s
    again = pickle.loads(pickle.dumps(s))
    assert again.material_names == s.material_names and again.t_hot == s.t_hot
    with pytest.raises(TypeError):
        again.data["load"]["strain"] = 1.0
    assert Scene.from_dict(s.data).material_names == s.material_names


def test_replace_makes_a_new_validated_scene():
    s = Scene.from_dict(base(load={"h_cold": 10.0, "h_hot": 20.0}))
    t = s.replace({"load.t_hot": 900.0, "chain.material": "Al"})
    assert (t.t_hot, t.material_names[0], s.t_hot, s.material_names[0]) == (900.0, "Al", 600.0, "SS304")
    assert s.replace(load__strain=0.05).strain == 0.05
    # h_wall replaces both wall coefficients; material replaces materials
    u = s.replace({"load.h_wall": 7.0})
    assert (u.h_cold, u.h_hot) == (7.0, 7.0)
    v = Scene.from_dict(base(chain={"n": 2, "materials": ["SS304", "Al"]}))
    assert v.replace({"chain.material": "PTFE"}).material_names == ("PTFE", "PTFE")
    with pytest.raises(InvalidScene, match="out of range"):
        s.replace({"load.strain": 1.5})


def test_set_dotted_and_parse_value():
    d = {"load": {}}
    set_dotted(d, "load.t_hot", 900)
    set_dotted(d, "title", "x")
    assert d == {"load": {"t_hot": 900}, "title": "x"}
    with pytest.raises(InvalidScene, match="did you mean 'strain'"):
        set_dotted(d, "load.strian", 1)
    with pytest.raises(InvalidScene, match="did you mean 'load'"):
        set_dotted(d, "laod.strain", 1)
    with pytest.raises(InvalidScene, match="dotted key"):
        set_dotted(d, "strain", 1)
    assert parse_value("900") == 900 and parse_value("1e-3") == 1e-3
    assert math.isinf(parse_value("inf")) and math.isnan(parse_value("nan"))
    assert parse_value("SS304") == "SS304" and parse_value('"SS304"') == "SS304"
    assert parse_value("[1, 2]") == [1, 2]
    assert parse_value("{E = 1e9, nu = 0.3}") == {"E": 1e9, "nu": 0.3}
    assert parse_value("1\nx = 2") == "1\nx = 2"  # no TOML injection through a newline


def test_validate_solve_options_fills_defaults():
    out = validate_solve_options({"method": "kinsol"})
    assert out["method"] == "kinsol" and out["tol"] == 1e-10 and out["max_iter"] == 100
    with pytest.raises(InvalidScene, match="did you mean 'method'"):
        validate_solve_options({"metod": "newton"})


def test_every_schema_key_is_accepted_somewhere():
    """Guard against a key listed in SCHEMA that the validator then rejects."""
    values = {"chain": {"n": 2, "radius": 1e-3, "material": "Al", "E": 1e9, "nu": 0.3, "k": 1.0, "alpha": 0.0,
                        "p_y": 1e8},
              "load": {"strain": 0.1, "t_cold": 300, "t_hot": 310, "t_ref": 300, "h_wall": 1.0, "h_cold": 2.0,
                       "h_hot": "inf", "path": [{"t_hot": 320}]},
              "solve": {"method": "newton", "tol": 1e-9, "max_iter": 5, "continuation": "none", "validity": 0.2},
              "cma": {"c_sigma": "derived", "conductivity": "chan-tien"},
              "model": {"contact": "Hertz"}}
    for table, keys in SCHEMA.items():
        if keys is None or table == "packing":  # packing scenes: tests/test_packing_scene.py
            continue
        assert set(values[table]) | ({"materials"} if table == "chain" else set()) == set(keys)
    s = Scene.from_dict(values)
    assert s.n == 2 and s.h_cold == 2.0 and s.solve_options["max_iter"] == 5 and s.contact == "hertz"
    t = Scene.from_dict({**values, "chain": {"n": 2, "radius": 1e-3, "materials": ["Al", "PTFE"]}})
    assert t.material_names == ("Al", "PTFE")


# ------------------------------------------------------------------ bundled scenes
SCENES = sorted(PROBLEMS.glob("*.toml"))


def test_the_required_scenes_exist():
    names = {p.stem for p in SCENES}
    assert {"quickstart", "ss304", "aluminium", "ptfe", "mixed"} <= names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.name)
def test_bundled_scene_is_valid_titled_and_sourced(path):
    s = Scene.from_toml(path)
    assert s.title, f"{path.name} has no title"
    text = path.read_text()
    comments = " ".join(line for line in text.splitlines() if line.lstrip().startswith("#")).lower()
    assert "paper" in comments, f"{path.name} does not say where its numbers come from"


@pytest.mark.parametrize("name, material", [("ss304", "SS304"), ("aluminium", "Al"), ("ptfe", "PTFE")])
def test_material_scenes_use_the_paper_load_and_stated_defaults(name, material):
    path = PROBLEMS / f"{name}.toml"
    s = Scene.from_toml(path)
    assert s.material_names == (material,) * 10
    assert (s.n, s.radius[0], s.strain, s.dT) == (10, 1e-3, 0.025, 300.0)
    assert "not given by the paper" in path.read_text().lower()
    raw = tomllib.loads(path.read_text())
    assert raw["chain"]["material"] == material
