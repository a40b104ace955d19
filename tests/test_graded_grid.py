"""A graded grid (Config.transient_time): one scan of two parts, each the scheme and step
it names; the time grid, the saturation count and the tuner's objective follow it; bad
settings get a clear error; montecarlo's auto grid."""

import argparse

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli.montecarlo import auto_steps
from jaxvcs.core.errors import InputError
from tuning.objective import scenario_metrics

# a short run that saturates in its first 0.1 s (the paper's start, Kp raised)
BASE = dict(controller="legendre", horizon=0.3)
GRADED = dict(BASE, integrator="etdrk4", dt=2e-3, transient_time=0.1,
              transient_integrator="rk4", transient_dt=5e-4)


def params(cfg):
    p = jaxvcs.paper_params(cfg)
    return p._replace(gains=jaxvcs.replace_named(p.gains, {"k0": 150.0}))


@pytest.mark.slow
def test_transient_part_is_the_transient_scheme_and_the_grid_is_graded():
    """The first 0.1 s equal RK4 at 0.5 ms on one grid (to rounding: the graded step is
    etdrk4's formulas with the motors' rate switched off); samples at t_k = k 0.5 ms,
    then 0.1 s + j 2 ms; n_steps counts both parts."""
    cfg = jaxvcs.Config(record="full", **GRADED)
    uni = jaxvcs.Config(record="full", **dict(BASE, integrator="rk4", dt=5e-4))
    assert cfg.n_steps == 200 + 100 and cfg.steps_of_dt == pytest.approx(150)
    tr = jaxvcs.rollout(params(cfg), cfg).trajectory
    ref = jaxvcs.rollout(params(uni), uni).trajectory
    t = np.asarray(tr.t)
    np.testing.assert_allclose(t, np.concatenate([np.arange(200) * 5e-4,
                                                  0.1 + np.arange(100) * 2e-3]), atol=1e-14)
    for name in ("q", "ia", "v_cmd", "cf"):
        np.testing.assert_allclose(np.asarray(getattr(tr, name))[:200],
                                   np.asarray(getattr(ref, name))[:200], rtol=1e-10,
                                   atol=1e-12, err_msg=name)


@pytest.mark.slow
def test_saturation_counts_by_step_length_and_tuner_objective_follows_the_grid():
    """Stats.saturated_steps is the saturated time in steps of dt, computed here from the
    trajectory's own samples; the tuner's scan gives the rollout's Cf and fraction."""
    full = jaxvcs.Config(record="full", **GRADED)
    p = params(full)
    r = jaxvcs.rollout(p, full)
    tr = r.trajectory
    v_max = np.asarray(p.motors.v_max)
    sat = np.any(np.abs(np.asarray(tr.v_cmd)) > v_max, axis=1)
    dts = np.diff(np.append(np.asarray(tr.t), full.horizon))
    assert sat[:200].any(), "the test needs saturation in the transient"
    np.testing.assert_allclose(float(r.stats.saturated_steps), np.sum(sat * dts) / full.dt,
                               rtol=1e-12)
    summary = full.replace(record="summary")
    m = scenario_metrics(p, summary)
    np.testing.assert_allclose(float(m.cf), float(r.cf), rtol=1e-12)
    np.testing.assert_allclose(float(m.saturated_fraction),
                               np.sum(sat * dts) / full.horizon, rtol=1e-12)


@pytest.mark.slow
def test_two_equal_parts_are_one_grid():
    """etdrk4 at 1 ms after etdrk4 at 1 ms is etdrk4 at 1 ms."""
    one = jaxvcs.Config(record="summary", **dict(BASE, integrator="etdrk4", dt=1e-3))
    two = one.replace(transient_time=0.1, transient_integrator="etdrk4", transient_dt=1e-3)
    a = jaxvcs.rollout(params(one), one)
    b = jaxvcs.rollout(params(two), two)
    np.testing.assert_allclose(float(b.cf), float(a.cf), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(b.final_state.q), np.asarray(a.final_state.q),
                               rtol=1e-12)


@pytest.mark.parametrize("fields, message", [
    (dict(transient_time=0.3, transient_dt=5e-4), "below the horizon"),
    (dict(transient_time=-0.1, transient_dt=5e-4), "must be a number of seconds > 0"),
    (dict(transient_time=0.1), "Config.transient_dt = None: must be a finite number > 0"),
    (dict(transient_dt=5e-4), "or 0 for one grid"),
    (dict(transient_time=0.1, transient_dt=3e-4), "transient_time / transient_dt"),
    (dict(transient_time=0.1, transient_dt=5e-4, dt=3e-3), "(horizon - transient_time) / dt"),
    (dict(transient_time=0.1, transient_dt=5e-4, transient_integrator="heun"),
     "a graded grid runs rk4 and etdrk4 steps"),
    (dict(transient_time=0.1, transient_dt=5e-4, control_period=2), "sampled-data control"),
])
def test_bad_graded_grids_are_refused(fields, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        jaxvcs.Config(**{**dict(BASE, integrator="etdrk4", dt=1e-3), **fields})


def auto(name, **kw):
    args = dict(integrator="auto", dt=None, control_rate=None, horizon=6.0)
    return auto_steps(argparse.Namespace(**{**args, **kw}), name)


def test_montecarlo_auto_grid():
    """The conventional controller's declared graded grid, with etdrk4's step fitted to the 5.5 s after the transient; the others' etdrk4 at
    3 ms; one grid where asked."""
    g = auto("conventional")
    assert g == dict(integrator="etdrk4", dt=5.5 / 1834, transient_time=0.5,
                     transient_integrator="rk4", transient_dt=5e-4)
    cfg = jaxvcs.Config(controller="conventional", **g)
    assert cfg.n_steps == 1000 + 1834
    assert auto("conventional", horizon=0.5) == dict(integrator="rk4", dt=5e-4)
    assert auto("conventional", dt=2.5e-4) == dict(integrator="rk4", dt=2.5e-4)
    assert auto("conventional", control_rate=1000.0) == dict(integrator="rk4")
    assert auto("legendre") == dict(integrator="etdrk4", dt=3e-3)
    assert auto("legendre", integrator="heun") == dict(integrator="heun")
    assert jnp.isclose(auto("legendre", horizon=1.0)["dt"], 1.0 / 334)


def test_stability_warning_sees_the_transients_step():
    """A graded grid's rk4 part is checked against RK4's L/R limit, though the rest is
    etdrk4 (no limit): L at a tenth of Table 3 puts 0.5 ms past 2.785 L/R = 0.22 ms."""
    from jaxvcs.studies.scenarios import sample_scenarios
    from jaxvcs.sim.stability import describe_unstable, unstable_scenarios
    sc = sample_scenarios("robustness", 4, seed=0)
    sc = sc._replace(l_scale=np.array([1.0, 0.1, 1.0, 1.0]))
    cfg = jaxvcs.Config(**GRADED)
    motors = jaxvcs.paper_params(cfg).motors
    np.testing.assert_array_equal(unstable_scenarios(motors, sc, cfg), [0, 1, 0, 0])
    assert "dt = 0.0005 s past the rk4 stability limit" in describe_unstable(motors, sc, cfg)
    one = cfg.replace(transient_time=0.0, transient_dt=None)
    assert describe_unstable(motors, sc, one) is None
