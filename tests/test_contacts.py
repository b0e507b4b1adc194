"""Contact laws as objects: each law's methods agree with each other, on numbers and CasADi symbols."""
import casadi as ca
import numpy as np
import pytest

from thermoopt import InvalidScene, Scene, contacts

GAMMA = np.array([3e-6, 7e-7])


def constants(law, history: float = 0.0) -> dict:
    """E*, R* of two contacts, plus the law's own fields (p_y) and history (gamma_max = history * GAMMA)."""
    c = {"E_star": np.array([1.1e11, 5e10]), "R_star": np.array([5e-4, 2.5e-4])}
    c.update({f: np.array([3e8, 5e7]) for f in law.material_fields})
    c.update({h: history * GAMMA for h in law.history})
    return c


@pytest.mark.parametrize("history", [0.0, 1.02])  # first loading; unloading just below gamma_max
@pytest.mark.parametrize("name", sorted(contacts.LAWS))
def test_law_is_self_consistent(name, history):
    law = contacts.get(name)
    C = constants(law, history)
    gamma = GAMMA.copy()
    F = law.force(gamma, C)
    assert np.all(F > 0)
    h = gamma * 1e-6
    dF = (law.force(gamma + h, C) - law.force(gamma - h, C)) / (2 * h)
    np.testing.assert_allclose(law.stiffness(gamma, C), dF, rtol=1e-6)
    dE = (law.energy(gamma + h, C) - law.energy(gamma - h, C)) / (2 * h)
    np.testing.assert_allclose(dE, F, rtol=1e-6)  # energy is the integral of the force
    if law.has(contacts.INVERTIBLE):
        np.testing.assert_allclose(law.overlap(F, C), gamma, rtol=1e-12)
        np.testing.assert_allclose(law.radius_from_force(F, C), law.radius(gamma, C), rtol=1e-12)
    if law.has(contacts.POWER_LAW):
        np.testing.assert_allclose(law.force(2 * gamma, C) / F, 2 ** law.power, rtol=1e-12)
    # open contacts carry nothing
    assert np.all(law.force(-gamma, C) == 0) and np.all(law.stiffness(-gamma, C) == 0)
    # the same physics on CasADi symbols
    g = ca.SX.sym("g", 2)
    f = ca.Function("f", [g], [law.force(g, {k: ca.DM(v) for k, v in C.items()})])
    np.testing.assert_allclose(np.array(f(gamma)).ravel(), F, rtol=1e-14)


def test_hertz_is_the_paper_law():
    law = contacts.get("HERTZ ")
    assert law.has(contacts.ELASTIC, contacts.INVERTIBLE, contacts.POWER_LAW) and law.power == 1.5
    F = law.force(1e-6, {"E_star": 1e11, "R_star": 1e-3})
    assert F == pytest.approx(4 / 3 * 1e11 * np.sqrt(1e-3) * 1e-9, rel=1e-14)


def test_unknown_law_names_the_key():
    with pytest.raises(InvalidScene, match="model.contact"):
        contacts.get("mindlin")
    base = {"chain": {"n": 2, "radius": 1e-3, "material": "Al"},
            "load": {"strain": 0.01, "t_cold": 300, "t_hot": 310}}
    with pytest.raises(InvalidScene, match="model.contact"):
        Scene.from_dict({**base, "model": {"contact": "mindlin"}})
    with pytest.raises(InvalidScene, match="model"):
        Scene.from_dict({**base, "model": {"law": "hertz"}})
