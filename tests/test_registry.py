"""The parameter registry is the one table of model numbers: every feature's list comes from it."""
import pytest

from thermoopt import InvalidScene, Scene, registry, sensitivity
from thermoopt.inverse.parameters import FREE_NAMES, parse_free
from thermoopt.scene import SCHEMA
from thermoopt.sweeps.grid import VECTOR_KEYS

SCENE = Scene.from_dict({"chain": {"n": 3, "radius": 1e-3, "material": "SS304"},
                         "load": {"strain": 0.01, "t_cold": 300, "t_hot": 400, "h_wall": 1e6}})


def test_every_entry_is_a_scene_key_with_its_text():
    for p in registry.PARAMETERS:
        assert SCHEMA[p.table][p.name] == p.allowed
        assert all(s in registry.SCALAR_SLOTS + registry.ARRAY_SLOTS + registry.LAW_SLOTS for s in p.slots)
        assert p.per_particle == (p.slots[0] in registry.ARRAY_SLOTS + registry.LAW_SLOTS)


def test_features_take_their_lists_from_the_registry():
    assert VECTOR_KEYS == registry.batch_keys()
    assert set(sensitivity.PARAMETERS) == {p.key for p in registry.PARAMETERS if p.sensitivity}
    assert set(FREE_NAMES) == {p.fit for p in registry.PARAMETERS if p.fit}
    assert registry.BY_KEY["load.h_wall"].slots == ("h_cold", "h_hot")


@pytest.mark.parametrize("name", FREE_NAMES)
def test_fit_defaults_come_from_the_entry(name):
    scene = SCENE.replace({"model.contact": "thornton-ning"}) if name == "p_y" else SCENE  # p_y is that law's
    (p,) = parse_free(scene, [name])
    entry = registry.BY_FIT_NAME[name]
    assert (p.lo, p.hi) == entry.bounds and p.log == entry.log and p.unit == entry.unit


def test_h_wall_moves_both_walls_in_a_sensitivity():
    cols = sensitivity.parameter_columns("load.h_wall", 3, (False, False))
    assert cols == sensitivity.parameter_columns("load.h_cold", 3, (False, False)) + \
        sensitivity.parameter_columns("load.h_hot", 3, (False, False))
    assert sensitivity.parameter_columns("load.h_wall", 3, (True, False)) == \
        sensitivity.parameter_columns("load.h_hot", 3, (True, False))
    with pytest.raises(InvalidScene, match="out of range 1..3"):
        sensitivity.parameter_columns("chain.E[4]", 3, (False, False))
    with pytest.raises(InvalidScene, match="unknown sensitivity parameter"):
        sensitivity.parameter_columns("load.strain[1]", 3, (False, False))
