"""Inverse identification (thermoopt.inverse): recovery, calibrated uncertainty, identifiability, bad data.

Synthetic measurements come from the engine's own verified solve at known
parameters; the fit never sees those parameters. Uncertainty is checked
against its definition (coverage of 1-sigma intervals over seeded noise, and
the Monte Carlo spread of the estimates), derivatives against finite
differences of independent solves.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import thermoopt
from thermoopt import InvalidData, InvalidScene, inverse


def make_scene(n=6, h=5e4, t_hot=600.0, strain=0.01, material="SS304", **chain_extra):
    chain = {"n": n, "radius": 1e-3}
    if isinstance(material, list):
        chain["materials"] = material
    else:
        chain["material"] = material
    chain.update(chain_extra)
    return thermoopt.Scene.from_dict({"chain": chain, "load": {"strain": strain, "t_cold": 300.0, "t_hot": t_hot,
                                                               "h_wall": h}})


def synthetic(scene, sigma_u=None, sigma_T=None, seed=0, kinds=("u", "T"), give_sigma=True, particles=None):
    """Column data from the verified equilibrium of ``scene``, with optional Gaussian noise."""
    r = thermoopt.solve(scene)
    idx = np.arange(1, scene.n + 1) if particles is None else np.asarray(particles)
    rng = np.random.default_rng(seed)
    data = {"particle": [int(i) for i in idx]}
    for kind, sig, truth in (("u", sigma_u, r.u), ("T", sigma_T, r.T)):
        if kind not in kinds:
            continue
        vals = truth[idx - 1] + (rng.normal(0.0, sig, len(idx)) if sig else 0.0)
        data[kind] = [float(v) for v in vals]
        if sig and give_sigma:
            data[f"sigma_{kind}"] = [sig] * len(idx)
    return data


def rel(a, b):
    return abs(a / b - 1)


# ------------------------------------------------------------------ noise-free recovery
def test_recovers_h_wall_alone():
    data = synthetic(make_scene(h=5e4))
    f = inverse.fit(make_scene(h=2e6), data, ["h_wall"])
    assert f.converged and f.starts_agreed
    assert rel(f.params["h_wall"], 5e4) < 1e-6
    assert f.identifiable == {"h_wall": True}


def test_recovers_alpha_alone():
    data = synthetic(make_scene(), kinds=("u",))
    f = inverse.fit(make_scene(alpha=1.0e-5), data, ["alpha"])
    assert f.converged and f.starts_agreed
    assert rel(f.params["alpha"], 17.3e-6) < 1e-6


def test_recovers_h_wall_and_alpha_together():
    data = synthetic(make_scene(h=5e4))
    f = inverse.fit(make_scene(h=3e5, alpha=1.2e-5), data, ["h_wall", "alpha"])
    assert f.converged and f.starts_agreed
    assert rel(f.params["h_wall"], 5e4) < 1e-6
    assert rel(f.params["alpha"], 17.3e-6) < 1e-6
    assert all(f.identifiable.values())


def test_recovers_per_material_values_in_a_mixed_chain():
    truth = make_scene(n=6, h=2e4, material=["SS304", "Al"])
    data = synthetic(truth)
    f = inverse.fit(truth, data, ["alpha:SS304", "alpha:Al", "h_wall"],
                    starts=[{"alpha:SS304": 1.2e-5, "alpha:Al": 3e-5, "h_wall": 1e5}, {}])
    assert f.converged and f.starts_agreed
    assert rel(f.params["alpha:SS304"], 17.3e-6) < 1e-6
    assert rel(f.params["alpha:Al"], 23.6e-6) < 1e-6
    assert rel(f.params["h_wall"], 2e4) < 1e-6
    # the fitted scene carries the per-material values, and the engine reproduces the data with it
    assert list(f.scene.alpha) == pytest.approx([f.params["alpha:SS304"], f.params["alpha:Al"]] * 3, rel=1e-12)
    assert thermoopt.solve(f.scene).T == pytest.approx(np.array(data["T"]), abs=1e-7)


@pytest.mark.parametrize("name, truth, start", [
    ("k", {"chain.k": 20.0}, {"chain.k": 40.0}),
    ("h_hot", {"load.h_hot": 3e4}, {"load.h_hot": 3e5}),
    ("strain", {"load.strain": 0.012}, {"load.strain": 0.02}),
    ("t_ref", {"load.t_ref": 290.0}, {"load.t_ref": 310.0}),
])
def test_recovers_other_constants(name, truth, start):
    base = make_scene()
    f = inverse.fit(base.replace(start), synthetic(base.replace(truth)), [name], starts=2)
    assert f.converged
    assert rel(f.params[name], list(truth.values())[0]) < 1e-6


def test_recovers_a_modulus_per_material_but_flags_it_in_a_uniform_chain():
    # at a fixed strain the overlaps, hence u and T, depend on moduli only through their ratios
    mixed = [{"name": "steel", "E": 193e9, "nu": 0.29, "k": 16.2, "alpha": 17.3e-6},
             {"name": "alu", "E": 70e9, "nu": 0.33, "k": 237.0, "alpha": 23.6e-6}]
    truth = make_scene(material=mixed)
    data = synthetic(truth)
    f = inverse.fit(truth, data, ["E:alu"], starts=[{"E:alu": 2e10}])
    assert f.converged and rel(f.params["E:alu"], 70e9) < 1e-6
    g = inverse.fit(make_scene(), synthetic(make_scene()), ["E"], starts=1)
    assert g.stderr["E"] is None


def test_perfect_wall_scene_starts_at_a_finite_h():
    data = synthetic(make_scene(h=5e4))
    f = inverse.fit(make_scene(h="inf"), data, ["h_wall"], starts=1)
    assert f.starts[0]["start"]["h_wall"] == pytest.approx(inverse.crossover_h(make_scene(h="inf")))
    assert rel(f.params["h_wall"], 5e4) < 1e-6


# ------------------------------------------------------------------ the two formulations
def test_full_space_and_reduced_space_agree():
    data = synthetic(make_scene(h=5e4), sigma_u=2e-8, sigma_T=0.2, seed=3)
    start = make_scene(h=3e5, alpha=1.2e-5)
    a = inverse.fit(start, data, ["h_wall", "alpha"], formulation="reduced", starts=1)
    b = inverse.fit(start, data, ["h_wall", "alpha"], formulation="full", starts=1)
    assert a.converged and b.converged
    for k in a.params:
        assert rel(a.params[k], b.params[k]) < 1e-6
        assert rel(a.stderr[k], b.stderr[k]) < 1e-4
    assert b.cost == pytest.approx(a.cost, rel=1e-8)


def test_data_jacobian_matches_finite_differences_of_independent_solves():
    scene = make_scene(n=5, h=5e4)
    data = synthetic(scene)
    meas = inverse.as_measurements(data)
    free = inverse.parse_free(scene, ["h_wall", "alpha"])
    prob = inverse.Problem(scene, free, meas, 1e-12)
    s = np.array([math.log(5e4), 1.0])
    pt = prob.point(s)
    prob.differentiate(pt)
    for j, key in enumerate(["load.h_wall", "chain.alpha"]):
        value = free[j].to_natural(s[j])
        h = 1e-5 * value
        preds = []
        for v in (value - h, value + h):
            r = thermoopt.solve(scene.replace({key: v}), tol=1e-13)
            preds.append(np.concatenate([r.u, r.T]))
        fd = (preds[1] - preds[0]) / (2 * h) * free[j].dnatural(s[j])
        scale = np.concatenate([np.full(5, np.max(np.abs(fd[:5]))), np.full(5, np.max(np.abs(fd[5:])))])
        assert np.max(np.abs(pt.dpred[:, j] - fd) / scale) < 1e-5


# ------------------------------------------------------------------ honest uncertainty
def _coverage(n, reps, give_sigma, sigma_u=2e-8, sigma_T=0.2):
    truth = make_scene(n=n, h=5e4)
    start = make_scene(n=n, h=8e4, alpha=1.5e-5)
    true = np.array([5e4, 17.3e-6])
    r = thermoopt.solve(truth)
    hits, est, ses = np.zeros(2), [], []
    for seed in range(reps):
        rng = np.random.default_rng(seed)
        data = {"particle": list(range(1, n + 1)), "u": list(r.u + rng.normal(0, sigma_u, n)),
                "T": list(r.T + rng.normal(0, sigma_T, n))}
        if give_sigma:
            data.update(sigma_u=[sigma_u] * n, sigma_T=[sigma_T] * n)
        f = inverse.fit(start, data, ["h_wall", "alpha"], starts=1)
        assert f.converged
        v = np.array([f.params["h_wall"], f.params["alpha"]])
        se = np.array([f.stderr["h_wall"], f.stderr["alpha"]])
        hits += np.abs(v - true) <= se
        est.append(v)
        ses.append(se)
    return hits / reps, np.std(est, axis=0), np.mean(ses, axis=0)


def test_one_sigma_intervals_cover_the_truth_about_68_percent_with_given_sigmas():
    coverage, spread, mean_se = _coverage(n=6, reps=150, give_sigma=True)
    assert np.all((0.60 <= coverage) & (coverage <= 0.76)), coverage
    # and the stderr is the actual spread of the estimates over the repetitions
    assert np.all(np.abs(mean_se / spread - 1) < 0.15), (mean_se, spread)


def test_one_sigma_intervals_with_noise_estimated_from_residuals():
    # with sigma estimated per kind the interval has t-like coverage, a little below 68 % for few degrees
    # of freedom; N = 40 (78 left) keeps the expectation near 68 %
    coverage, spread, mean_se = _coverage(n=40, reps=200, give_sigma=False)
    assert np.all((0.60 <= coverage) & (coverage <= 0.76)), coverage
    assert np.all(np.abs(mean_se / spread - 1) < 0.2), (mean_se, spread)


def test_correlation_matrix_is_symmetric_with_unit_diagonal():
    data = synthetic(make_scene(h=5e4), sigma_u=2e-8, sigma_T=0.2, seed=1)
    f = inverse.fit(make_scene(h=8e4), data, ["h_wall", "alpha"], starts=1)
    c = f.correlation
    assert c["h_wall"]["h_wall"] == pytest.approx(1.0) and c["alpha"]["alpha"] == pytest.approx(1.0)
    assert c["h_wall"]["alpha"] == pytest.approx(c["alpha"]["h_wall"])
    assert -1 < c["h_wall"]["alpha"] < 1
    cov = f.covariance
    assert math.sqrt(cov[0, 0]) == pytest.approx(f.stderr["h_wall"])


def test_given_sigmas_scale_the_stderr():
    base = synthetic(make_scene(h=5e4), sigma_T=0.1, seed=2, kinds=("T",))
    doubled = dict(base, sigma_T=[0.2] * len(base["sigma_T"]))
    a = inverse.fit(make_scene(h=8e4), base, ["h_wall"], starts=1)
    b = inverse.fit(make_scene(h=8e4), doubled, ["h_wall"], starts=1)
    assert b.stderr["h_wall"] == pytest.approx(2 * a.stderr["h_wall"], rel=1e-6)
    assert b.sigma["T"]["source"] == "given"


def test_prediction_band_is_reported():
    data = synthetic(make_scene(h=5e4), sigma_u=2e-8, sigma_T=0.2, seed=4)
    f = inverse.fit(make_scene(h=8e4), data, ["h_wall", "alpha"], starts=1)
    assert f.fitted["T_stderr"] is not None and len(f.fitted["T_stderr"]) == 6
    assert np.all(np.asarray(f.fitted["T_stderr"]) > 0)
    assert np.asarray(f.fitted["T"]) == pytest.approx(thermoopt.solve(f.scene).T, abs=1e-9)


# ------------------------------------------------------------------ unidentifiable cases
def test_contact_limited_wall_gives_null_stderr():
    truth = make_scene(h=1e9)  # h pi a / (4k) ~ 5e3: the wall is contact-limited
    data = synthetic(truth, sigma_u=2e-8, sigma_T=0.05, seed=0)
    f = inverse.fit(make_scene(h=1e6), data, ["h_wall", "alpha"])
    assert f.stderr["h_wall"] is None and f.identifiable["h_wall"] is False
    assert f.stderr["alpha"] is not None and rel(f.params["alpha"], 17.3e-6) < 1e-2
    assert any("h_wall" in w and "contact-limited" in w for w in f.warnings)
    assert f.correlation["h_wall"] is None
    out = json.loads(f.to_json())
    assert out["stderr"]["h_wall"] is None


def test_alpha_at_zero_temperature_difference_is_flagged():
    truth = make_scene(t_hot=300.0)
    data = synthetic(truth, sigma_u=1e-8, seed=0, kinds=("u",))
    f = inverse.fit(make_scene(t_hot=300.0, alpha=1e-5), data, ["alpha"])
    assert f.stderr["alpha"] is None and not f.identifiable["alpha"]
    assert any("alpha" in w and "dT = 0" in w for w in f.warnings)


def test_h_wall_without_heat_flow_is_flagged_and_others_still_fitted():
    truth = make_scene(t_hot=300.0)
    data = synthetic(truth, sigma_u=1e-8, seed=1, kinds=("u",))
    f = inverse.fit(make_scene(t_hot=300.0, strain=0.02), data, ["h_wall", "strain"])
    assert f.stderr["h_wall"] is None
    assert f.stderr["strain"] is not None and rel(f.params["strain"], 0.01) < 1e-3


def test_too_uncertain_parameter_is_flagged_by_the_relative_limit():
    data = synthetic(make_scene(h=5e4), sigma_T=0.2, seed=0, kinds=("T",))
    loose = inverse.fit(make_scene(h=8e4), data, ["h_wall"], starts=1)
    strict = inverse.fit(make_scene(h=8e4), data, ["h_wall"], starts=1,
                         max_rel_stderr=0.1 * loose.stderr["h_wall"] / loose.params["h_wall"])
    assert loose.stderr["h_wall"] is not None and strict.stderr["h_wall"] is None
    assert any("above the limit" in w for w in strict.warnings)


# ------------------------------------------------------------------ starts
def test_starts_are_reported_and_agree():
    data = synthetic(make_scene(h=5e4))
    f = inverse.fit(make_scene(h=3e5), data, ["h_wall", "alpha"], starts=4)
    assert len(f.starts) == 4 and f.starts_agreed
    assert len({round(s["start"]["h_wall"]) for s in f.starts}) == 4
    assert all(s["agrees"] for s in f.starts)


def test_a_start_far_on_the_contact_limited_plateau_still_finds_the_minimum():
    data = synthetic(make_scene(h=5e4), sigma_T=0.01, seed=0, kinds=("T",))
    f = inverse.fit(make_scene(h=5e9), data, ["h_wall"], starts=1)
    assert f.converged and rel(f.params["h_wall"], 5e4) < 0.01


def test_bounds_are_respected_and_reported():
    data = synthetic(make_scene(h=5e4))
    f = inverse.fit(make_scene(h=3e5), data, ["h_wall"], bounds={"h_wall": (1e5, 1e7)}, starts=1)
    assert f.params["h_wall"] == pytest.approx(1e5)
    assert f.stderr["h_wall"] is None
    assert any("lower bound" in w for w in f.warnings)


# ------------------------------------------------------------------ bad data
def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text, match", [
    ("particle,T\n0,300\n2,310\n", r"row 2: particle 0 is outside 1\.\.6"),
    ("particle,T\n1,300\n7,310\n", r"row 3: particle 7 is outside 1\.\.6"),
    ("particle,T\n1,nan\n2,310\n", r"row 2, column T: 'nan' is not a finite number"),
    ("particle,u,sigma_u\n1,1e-5,-1e-8\n2,2e-5,1e-8\n", r"sigma_u.*must be > 0"),
    ("particle,T,sigma_T\n1,300,0\n2,310,0.1\n", r"sigma_T.*must be > 0"),
    ("index,T\n1,300\n", r"missing column 'particle'.*needed: particle and at least one of u, T"),
    ("particle,sigma\n1,0.1\n", r"unknown column 'sigma'"),
    ("particle\n1\n2\n", r"no measured column"),
    ("particle,T\n1.5,300\n", r"not an integer index"),
    ("particle,T\n", r"no data rows"),
    ("", r"the file is empty"),
    ("particle,T\n1,300,5\n", r"line 2 has 3 fields but the header has 2"),
    ("particle,T,sigma_T\n1,300,\n", r"sigma_T is empty"),
])
def test_bad_csv_raises_a_clear_error(tmp_path, text, match):
    path = _write(tmp_path / "m.csv", text)
    with pytest.raises(InvalidData, match=match):
        inverse.fit(make_scene(), path, ["h_wall"])


def test_fewer_data_than_free_parameters():
    data = {"particle": [3], "T": [400.0]}
    with pytest.raises(InvalidData, match=r"1 measured value for 2 free parameters.*need at least 2"):
        inverse.fit(make_scene(), data, ["h_wall", "alpha"])


def test_missing_data_file():
    with pytest.raises(InvalidData, match="data file not found"):
        inverse.load_data("/nonexistent/measured.csv")


@pytest.mark.parametrize("free, match", [
    (["h_wal"], r"unknown free parameter 'h_wal'; did you mean 'h_wall'"),
    (["alpha:Copper"], r"no particle of material 'Copper'.*materials present: SS304"),
    (["h_wall", "h_cold"], r"both set h_cold"),
    (["alpha", "alpha[2]"], r"both set alpha of particle 2"),
    (["alpha[9]"], r"particle 9 is outside 1\.\.6"),
    (["t_ref:SS304"], r"only alpha, E, k, nu and p_y take a material"),
    ([], r"no free parameter given"),
])
def test_bad_free_parameters(free, match):
    with pytest.raises(InvalidScene, match=match):
        inverse.fit(make_scene(), synthetic(make_scene()), free)


def test_bad_bounds():
    data = synthetic(make_scene())
    with pytest.raises(InvalidScene, match="lower bound must be > 0"):
        inverse.fit(make_scene(), data, ["h_wall"], bounds={"h_wall": (0, 1e6)})
    with pytest.raises(InvalidScene, match="lower < upper"):
        inverse.fit(make_scene(), data, ["alpha"], bounds={"alpha": (1e-5, 1e-6)})
    with pytest.raises(InvalidScene, match="not a free parameter"):
        inverse.fit(make_scene(), data, ["alpha"], bounds={"E": (1e9, 1e12)})


def test_load_data_reads_partial_rows_and_sigmas(tmp_path):
    path = _write(tmp_path / "m.csv", "# measured\nParticle,u,T,sigma_T\n1,1e-5,,\n2,2e-5,310,0.5\n3,,320,0.5\n")
    m = inverse.load_data(path)
    assert list(m.particle_u) == [1, 2] and list(m.particle_T) == [2, 3]
    assert list(m.sigma_T) == [0.5, 0.5] and m.sigma_u is None
    assert len(m) == 4


# ------------------------------------------------------------------ command line and JSON
def test_cli_fit_prints_the_interface_json(tmp_path, capsys):
    from thermoopt import cli

    scene_path = tmp_path / "scene.toml"
    scene_path.write_text('[chain]\nn = 6\nradius = 1.0e-3\nmaterial = "SS304"\n'
                          '[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 600.0\nh_wall = 3.0e5\n')
    data = synthetic(make_scene(h=5e4), sigma_T=0.1, sigma_u=2e-8, seed=0)
    rows = ["particle,u,T,sigma_u,sigma_T"] + [
        f"{p},{u!r},{T!r},2e-8,0.1" for p, u, T in zip(data["particle"], data["u"], data["T"])]
    csv_path = _write(tmp_path / "measured.csv", "\n".join(rows) + "\n")
    code = cli.main(["fit", str(scene_path), "--data", csv_path, "--free", "h_wall", "--free", "alpha", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("params", "stderr", "converged", "cost", "warnings", "correlation", "starts_agreed"):
        assert key in out
    assert set(out["params"]) == {"h_wall", "alpha"} and out["converged"] is True
    assert abs(out["params"]["h_wall"] / 5e4 - 1) < 5 * out["stderr"]["h_wall"] / 5e4


def test_cli_fit_bad_data_exits_2(tmp_path, capsys):
    from thermoopt import cli

    scene_path = tmp_path / "scene.toml"
    scene_path.write_text('[chain]\nn = 6\nradius = 1.0e-3\nmaterial = "SS304"\n'
                          '[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 600.0\nh_wall = 3.0e5\n')
    csv_path = _write(tmp_path / "measured.csv", "particle,T\n12,300\n")
    code = cli.main(["fit", str(scene_path), "--data", csv_path, "--free", "h_wall"])
    err = capsys.readouterr().err
    assert code == 2 and "particle 12 is outside 1..6" in err


def test_summary_names_every_parameter():
    data = synthetic(make_scene(h=5e4), sigma_T=0.1, seed=0, kinds=("T",))
    f = inverse.fit(make_scene(h=8e4), data, ["h_wall"], starts=1)
    text = f.summary()
    assert "h_wall" in text and "+-" in text and "W/(m^2 K)" in text
