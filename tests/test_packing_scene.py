"""Packing scenes: every [packing] key accepted where valid, and one-line InvalidScene naming it where not."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import thermoopt
from thermoopt import InvalidScene, Scene
from thermoopt.cli import main
from thermoopt.packing import lattices
from thermoopt.packing.keys import PACKING_KEYS
from thermoopt.packing.scene import PackingScene

GOOD = {"title": "good",
        "packing": {"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304"},
        "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}}
DELETE = object()


def with_key(key, value):
    data = copy.deepcopy(GOOD)
    table, name = key.split(".")
    if value is DELETE:
        data[table].pop(name, None)
    else:
        data.setdefault(table, {})[name] = value
    return data


def test_every_packing_key_is_accepted_somewhere():
    lattice_keys = {"lattice", "cells", "radius", "material", "clearance", "sides", "radius_spread", "seed"}
    s = Scene.from_dict({**GOOD, "packing": {"lattice": "sc", "cells": [2, 1, 3], "radius": 1e-3,
                                             "material": "Al", "clearance": 0.1, "sides": "walls",
                                             "radius_spread": 0.01, "seed": 4}})
    assert isinstance(s, PackingScene) and s.n == 6 and s.packing.sides == "walls"
    t = Scene.from_dict({**GOOD, "packing": {"lattice": "square", "cells": [3, 2], "radius": 1e-3,
                                             "materials": ["Al", "PTFE"]}})
    assert t.packing.dim == 2 and t.packing.materials[1].name == "PTFE"
    assert lattice_keys | {"materials", "file", "box"} == set(PACKING_KEYS)


BAD = [
    ("packing.lattice", "cubic", "packing.lattice"), ("packing.lattice", 3, "packing.lattice"),
    ("packing.cells", [2, 2], "packing.cells"), ("packing.cells", [2, 0, 2], "packing.cells"),
    ("packing.cells", [2, 2.5, 2], "packing.cells"), ("packing.cells", "2x2x2", "packing.cells"),
    ("packing.cells", [1000, 1000, 1000], "packing.cells"), ("packing.cells", DELETE, "packing.cells"),
    ("packing.radius", 0.0, "packing.radius"), ("packing.radius", -1e-3, "packing.radius"),
    ("packing.radius", math.nan, "packing.radius"), ("packing.radius", "big", "packing.radius"),
    ("packing.radius", DELETE, "packing.radius"),
    ("packing.material", "steel", "packing.material"), ("packing.material", {"E": 1e9}, "packing.material"),
    ("packing.material", DELETE, "packing.material"),
    ("packing.materials", [], "packing.materials"),
    ("packing.clearance", -0.1, "packing.clearance"), ("packing.clearance", 0.5, "packing.clearance"),
    ("packing.clearance", math.inf, "packing.clearance"),
    ("packing.sides", "open", "packing.sides"), ("packing.sides", 1, "packing.sides"),
    ("packing.radius_spread", 0.5, "packing.radius_spread"), ("packing.radius_spread", -0.1, "packing.radius_spread"),
    ("packing.seed", -1, "packing.seed"), ("packing.seed", 1.5, "packing.seed"),
    ("packing.file", "spheres.csv", "packing.file"), ("packing.box", [1, 1, 1], "packing.box"),
    ("packing.lattise", "fcc", "packing.lattise"),
    ("load.strain", 0.0, "load.strain"), ("load.strain", 1.5, "load.strain"), ("load.t_hot", -5.0, "load.t_hot"),
    ("load.h_wall", -1.0, "load.h_wall"), ("solve.method", "kinsol", "solve.method"),
    ("solve.tol", 1.0, "solve.tol"), ("model.contact", "jkr", "model.contact"),
]


@pytest.mark.parametrize("key, value, names", BAD, ids=[f"{k}={v!r}" for k, v, _ in BAD])
def test_bad_packing_input_is_one_line_naming_the_key(key, value, names):
    with pytest.raises(InvalidScene) as err:
        Scene.from_dict(with_key(key, value))
    text = str(err.value)
    assert "\n" not in text and names.split(".")[-1] in text, text
    assert err.value.key is not None and err.value.key.startswith(names)


def test_bad_packing_key_through_the_cli_exits_2(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('[packing]\nlattice = "fcc"\ncells = [2, 2]\nradius = 1e-3\nmaterial = "SS304"\n'
                    '[load]\nstrain = 0.005\nt_cold = 300.0\nt_hot = 500.0\n')
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "packing.cells" in err and str(path) in err


def test_chain_and_packing_together_are_rejected():
    with pytest.raises(InvalidScene, match="not both"):
        Scene.from_dict({**GOOD, "chain": {"n": 2, "radius": 1e-3, "material": "Al"}})


def test_packing_scene_is_frozen_replaceable_and_picklable():
    import pickle

    s = Scene.from_dict(GOOD)
    assert s.replace({"load.t_hot": 600.0}).t_hot == 600.0
    assert s.replace({"packing.cells": [1, 1, 2]}).n == 8
    assert pickle.loads(pickle.dumps(s)).n == s.n
    with pytest.raises(Exception):
        s.packing.centres[0, 0] = 1.0
    p = lattices.lattice("square", [2, 2], 1e-3, [thermoopt.LIBRARY["Al"]])
    q = PackingScene.from_packing(p, GOOD["load"])
    assert q.replace({"load.strain": 0.01}).strain == 0.01 and pickle.loads(pickle.dumps(q)).n == 4


def test_lattice_geometry_touches_both_walls_and_neighbours():
    from scipy.spatial.distance import pdist

    for kind, cells in [("sc", [2, 2, 3]), ("bcc", [2, 2, 2]), ("fcc", [2, 2, 2]), ("square", [3, 3]),
                        ("hex", [3, 2])]:
        p = lattices.lattice(kind, cells, 1e-3, [thermoopt.LIBRARY["SS304"]], sides="walls")
        assert pdist(p.centres).min() == pytest.approx(2e-3, rel=1e-12)
        assert p.centres[:, 2].min() == pytest.approx(1e-3) and p.centres[:, 2].max() + 1e-3 == pytest.approx(p.H0)
        order = np.lexsort((p.centres[:, 0], p.centres[:, 1], np.round(p.centres[:, 2], 12)))
        assert np.array_equal(order, np.arange(p.n))  # x fastest, then y, then z
