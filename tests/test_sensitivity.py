"""`jaxvcs montecarlo --sensitivity` (jaxvcs.studies.sensitivity): dCf/dtheta per scenario
against central finite differences of Cf, the ranking's order against the one the finite
differences give, the table's arithmetic against a hand computation, and the command as a
user runs it writing the results file's `sensitivity` key and figure.

One distribution (DIST: Jacobian and gain knowledge, payload, inductance, initial
offsets, disturbance amplitude and onset), float64, Euler 1 ms over 0.2 s, N = 3
scenarios in chunks of 3: the command's programs (the plain study, reverse mode) are the
fixture's and the reverse-mode test's (same Config and shapes), so each is compiled once
in this module.
"""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli import main
from jaxvcs.core.errors import InputError
from jaxvcs.studies import montecarlo as mc
from jaxvcs.studies import sensitivity as sens
from jaxvcs.studies.paper import paper_params
from jaxvcs.studies.scenarios import sample_scenarios

N = 3
DIST = {"seed": 1,
        "jhat_scale": {"uniform": [0.6, 1.0]},
        "krhat_scale": {"uniform": [0.7, 1.1]},
        "payload": {"uniform": [0.0, 5.0]},
        "l_scale": {"uniform": [0.8, 1.2]},
        "dist_amp": {"uniform": [0.5, 2.0]},
        "dist_onset": {"uniform": [0.05, 0.15]},
        "q0_offset": {"normal": [0.0, [0.005, 0.005, 0.002]]}}
CONFIG = jaxvcs.Config(controller="legendre", horizon=0.2, dt=1e-3, integrator="euler",
                       record="summary")
FD_STEP = 1e-4   # of each parameter's spread (std): h^2 truncation and eps / h round-off
                 # are both far below the tolerance at this size in float64


@pytest.fixture(scope="module")
def study():
    template = paper_params(CONFIG, dtype=jnp.float64)
    scenarios = sample_scenarios(DIST, N)
    res = sens.run_sensitivity(template, scenarios, CONFIG, N)
    return template, scenarios, res


@pytest.fixture(scope="module")
def finite_differences(study):
    """(steps (k,), dCf/dtheta (N, k)) by central differences of the plain study's Cf:
    2 N k rollouts through run_batch (its program, chunks of N)."""
    template, scenarios, res = study
    spread = res.theta.std(axis=0, ddof=1)
    steps = FD_STEP * spread
    cols = {f: np.asarray(getattr(scenarios, f)) for f in scenarios._fields}
    shifted = {f: [] for f in cols}
    for j, p in enumerate(res.parameters):
        for sign in (1.0, -1.0):
            for f, v in cols.items():
                v = v.copy()
                if f == p.field:
                    if p.index is None:
                        v = v + sign * steps[j]
                    else:
                        v[:, p.index] += sign * steps[j]
                shifted[f].append(v)
    batch = scenarios._replace(**{f: np.concatenate(v) for f, v in shifted.items()})
    cf = mc.run_batch(template, batch, CONFIG, N).metrics["cf"]
    cf = np.asarray(cf, float).reshape(len(res.parameters), 2, N)
    return steps, ((cf[:, 0] - cf[:, 1]) / (2 * steps[:, None])).T


@pytest.mark.slow
def test_drawn_parameters_are_the_distributions_draws(study):
    _, _, res = study
    names = [p.name for p in res.parameters]
    assert names == ["jhat_scale", "krhat_scale", "l_scale", "payload", "dist_amp",
                     "q0_offset[0]", "q0_offset[1]", "q0_offset[2]"]
    assert res.not_differentiated == {"dist_onset": sens.NOT_DIFFERENTIABLE["dist_onset"]}
    assert "link_scale" in res.not_drawn and "r_scale" in res.not_drawn
    assert res.dcf.shape == res.theta.shape == (N, len(names))
    # theta is what the scenarios hold
    np.testing.assert_array_equal(res.theta[:, 3], np.asarray(sample_scenarios(DIST, N).payload))


@pytest.mark.slow
def test_metrics_equal_the_plain_study(study):
    template, scenarios, res = study
    plain = mc.run_batch(template, scenarios, CONFIG, N)
    np.testing.assert_allclose(res.metrics["cf"], plain.metrics["cf"], rtol=1e-12)
    np.testing.assert_array_equal(res.failed, plain.failed)
    assert not res.failed.any()


@pytest.mark.slow
def test_derivative_matches_central_finite_differences(study, finite_differences):
    _, _, res = study
    _, fd = finite_differences
    scale = np.max(np.abs(fd), axis=0)          # per parameter
    assert np.all(scale > 0)                    # every drawn parameter moves Cf here
    err = np.abs(res.dcf - fd) / scale
    assert err.max() < 1e-5, (err.max(axis=0), res.dcf, fd)


@pytest.mark.slow
def test_reverse_mode_equals_forward_mode(study, finite_differences):
    template, scenarios, res = study
    rev = sens.run_sensitivity(template, scenarios, CONFIG, N, mode="reverse")
    assert rev.parameters == res.parameters and rev.timing["mode"] == "reverse"
    np.testing.assert_allclose(rev.metrics["cf"], res.metrics["cf"], rtol=1e-12)
    scale = np.max(np.abs(res.dcf), axis=0)
    assert np.max(np.abs(rev.dcf - res.dcf) / scale) < 1e-10
    with pytest.raises(InputError, match="sensitivity mode 'sideways'"):
        sens.run_sensitivity(template, scenarios, CONFIG, N, mode="sideways")


def test_ranking_order_is_the_finite_differences_order(study, finite_differences):
    _, _, res = study
    _, fd = finite_differences
    names = [p.name for p in res.parameters]
    ad_rows = sens.result_ranking(res)
    fd_rows = sens.ranking(names, res.theta, fd, res.failed)
    assert [r["parameter"] for r in ad_rows] == [r["parameter"] for r in fd_rows]
    np.testing.assert_allclose([r["effect"] for r in ad_rows],
                               [r["effect"] for r in fd_rows], rtol=1e-5)
    effects = [r["effect"] for r in ad_rows]
    assert effects == sorted(effects, reverse=True)


# The drive train and noise: Coulomb friction, a driver current limit that acts (the
# approach draws more than 3-8 A) and position noise (its derivative along the fixed
# noise sequence of each scenario's key).
DRIVE = {"seed": 2,
         "fric_coulomb": {"uniform": [0.05, 0.25]}, "fric_static": 0.3,
         "current_limit": {"uniform": [3.0, 8.0]},
         "noise_x": {"uniform": [0.0, 1e-4]}}
DRIVE_CONFIG = CONFIG.replace(drive_train=("stribeck", "current_limit"), noise=True)


@pytest.mark.slow
def test_drive_train_and_noise_derivatives_match_finite_differences():
    template = paper_params(DRIVE_CONFIG, dtype=jnp.float64)
    scenarios = sample_scenarios(DRIVE, N)
    res = sens.run_sensitivity(template, scenarios, DRIVE_CONFIG, N)
    names = [p.name for p in res.parameters]
    assert names == ["noise_x"] + [f"{f}[{i}]" for f in ("fric_coulomb", "current_limit")
                                   for i in range(3)]
    assert "fric_static" in res.not_drawn and not res.failed.any()
    steps = FD_STEP * res.theta.std(axis=0, ddof=1)
    cols = {f: np.asarray(getattr(scenarios, f)) for f in scenarios._fields}
    blocks = []
    for j, p in enumerate(res.parameters):
        for sign in (1.0, -1.0):
            v = cols[p.field].copy()
            if p.index is None:
                v = v + sign * steps[j]
            else:
                v[:, p.index] += sign * steps[j]
            blocks.append(scenarios._replace(**{p.field: v}))
    batch = scenarios._replace(**{f: np.concatenate([np.asarray(getattr(b, f)) for b in blocks])
                                  for f in scenarios._fields})
    cf = np.asarray(mc.run_batch(template, batch, DRIVE_CONFIG, N).metrics["cf"], float)
    cf = cf.reshape(len(names), 2, N)
    fd = ((cf[:, 0] - cf[:, 1]) / (2 * steps[:, None])).T
    scale = np.max(np.abs(fd), axis=0)
    assert np.all(scale > 0), dict(zip(names, scale))   # the current limit acts
    err = np.abs(res.dcf - fd) / scale
    assert err.max() < 1e-5, (dict(zip(names, err.max(axis=0))), res.dcf, fd)


def test_ranking_arithmetic_against_a_hand_computation():
    theta = np.array([[1.0, 10.0], [2.0, 10.5], [4.0, 9.0], [3.0, 0.0]])
    dcf = np.array([[0.1, -2.0], [-0.3, -1.0], [0.2, -3.0], [np.nan, 99.0]])
    failed = np.array([False, False, False, True])
    rows = sens.ranking(["a", "b"], theta, dcf, failed)
    std_a, std_b = np.std([1, 2, 4, 3], ddof=1), np.std([10, 10.5, 9, 0], ddof=1)
    want = {"a": (std_a, 0.2, 0.2 * std_a), "b": (std_b, 2.0, 2.0 * std_b)}
    assert [r["parameter"] for r in rows] == ["b", "a"]
    for r in rows:
        s, m, e = want[r["parameter"]]
        assert r["spread"] == pytest.approx(s) and r["mean_dcf"] == pytest.approx(m)
        assert r["effect"] == pytest.approx(e) and r["n_used"] == 3
    b = rows[0]
    assert b["mean_signed_dcf"] == pytest.approx(-2.0)
    assert b["linear_std"] == pytest.approx(np.sqrt((4 + 1 + 9) / 3) * std_b)
    assert sens.linear_cf_std(rows) == pytest.approx(
        np.hypot(rows[0]["linear_std"], rows[1]["linear_std"]))
    with pytest.raises(InputError, match="do not match"):
        sens.ranking(["a"], theta, dcf)


def test_nothing_drawn_is_refused_before_compiling():
    template = paper_params(CONFIG, dtype=jnp.float64)
    with pytest.raises(InputError, match="draw no parameter that can be differentiated"):
        sens.run_sensitivity(template, sample_scenarios("paper", 4), CONFIG, 4)


@pytest.mark.slow
def test_command_writes_the_sensitivity_key_and_figure(capsys, tmp_path, study):
    _, _, res = study
    dist = tmp_path / "dist.json"
    dist.write_text(json.dumps(DIST))
    out = str(tmp_path / "mc.json")
    code = main(["montecarlo", "--sensitivity", "--n", str(N), "--chunk", str(N),
                 "--horizon", "0.2", "--dt", "1e-3", "--integrator", "euler",
                 "--dtype", "float64", "--scenarios", str(dist), "--paths", "0",
                 "--quiet", "--no-resume", "--out", out])
    printed, err = capsys.readouterr()
    assert code == 0, err
    body = json.load(open(out))
    rows = body["sensitivity"]["legendre"]
    assert rows == sorted(rows, key=lambda r: r["effect"], reverse=True)
    assert {"parameter", "spread", "mean_dcf", "effect"} <= set(rows[0])
    # the command's table (reverse mode, its default) is the library's forward-mode one
    want = sens.result_ranking(res)
    assert [r["parameter"] for r in rows] == [r["parameter"] for r in want]
    np.testing.assert_allclose([r["effect"] for r in rows], [r["effect"] for r in want],
                               rtol=1e-10)
    info = body["sensitivity_info"]["legendre"]
    assert info["not_differentiated"] == {"dist_onset": sens.NOT_DIFFERENTIABLE["dist_onset"]}
    assert info["cf_max_rel_diff_vs_study"] < 1e-12
    assert "sensitivity on 3 scenarios (8 parameters, reverse mode" in printed
    assert "not differentiated: dist_onset" in printed
    figure = str(tmp_path / "mc.sensitivity.png")
    assert os.path.getsize(figure) > 0 and os.path.exists(figure[:-4] + ".pdf")


def test_command_refuses_sensitivity_with_nothing_drawn(capsys, tmp_path):
    code = main(["montecarlo", "--sensitivity", "--scenarios", "paper", "--n", "4",
                 "--out", str(tmp_path / "x.json"), "--no-figure"])
    _, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--sensitivity: the first 4 scenario(s) draw no parameter" \
        in lines[0], err


def test_figure_from_a_results_dict_and_refusal_without_the_key():
    from jaxvcs.studies.sensitivity_figure import sensitivity_figure
    rows = sens.ranking(["a", "b", "c"], np.array([[1.0, 2, 3], [2, 1, 5], [0, 0, 1]]),
                        np.array([[1.0, -1, 0], [2, -3, 0], [1, -1, 0]]))
    fig = sensitivity_figure({"sensitivity": {"x": rows, "y": rows[:2]}})
    (ax_x, ax_y) = fig.axes[:2]
    # bars bottom-up: smallest shown effect first, largest on top
    widths = [b.get_width() for b in ax_x.patches]
    assert widths == pytest.approx([r["effect"] for r in rows][::-1])
    assert [t.get_text() for t in ax_x.get_yticklabels()] == [r["parameter"]
                                                              for r in rows][::-1]
    with pytest.raises(InputError, match="no 'sensitivity' key"):
        sensitivity_figure({"controllers": {}})
