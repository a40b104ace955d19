"""The sampled-data loop (jaxvcs.sim.sampled) in the planar and the pose task spaces
(issue 22 item 3): convergence to the continuous loop at first order in the period,
Cf and the singularity measure against the recorded path recomputed in array form, the
law's input after a K-sample delay against a reading built by hand, and `jaxvcs
montecarlo --control-rate` on a planar task.

Runs: the 2-link planar arm (planar x-z task, Legendre controller) and the UR5e (pose
task, the nominal law), 0.1 s at dt = 0.5 ms. Each distinct Config is one compile, so
the rollouts are cached and shared between the tests.
"""

from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli import main
from jaxvcs.model import orientation as so3
from jaxvcs.model import task_space as ts
from jaxvcs.sim.params import Config
from jaxvcs.sim.prepare import noise_samples, true_plant
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.paper import paper_params, paper_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")
DT, HORIZON = 5e-4, 0.1
CASES = {"planar2": ("planar2_circle.toml", "legendre"),
         "ur5e": ("ur5e_pose_circle.toml", "none")}


def _params(name: str, controller: str | None = None):
    return _loaded(name, controller or CASES[name][1])


@functools.lru_cache(maxsize=None)
def _loaded(name: str, controller: str):
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, f"{name}.urdf"))
    config = Config(controller=controller, dt=DT, horizon=HORIZON, integrator="rk4")
    params = paper_params(config, robot=robot, motors=motors,
                          task=load_task(os.path.join(TASKS, CASES[name][0])),
                          q_guess=q_guess, scenario=paper_scenario(robot.n_links, robot.n_dof))
    return params, config


# The pose runs share one compiled program per period (Config is static, the scenario
# traced): the convergence runs and the delay test's run differ only in the scenario's
# noise levels and encoder counts, zero in the convergence runs (paper_scenario's). So
# the pose's sampled runs carry a one-sample delay and Config.noise, and its
# convergence is that of sample, hold and delay together (all O(T)); the planar arm's
# is the sampled loop alone.
SAMPLED = {"planar2": dict(periods=(2, 1), delay=0, noise=False),
           "ur5e": dict(periods=(2, 1), delay=1, noise=True)}
DELAYED = {"planar2": dict(period=2, delay=2), "ur5e": dict(period=2, delay=1)}
task_error = jax.jit(ts.task_error, static_argnums=2)
task_jacobian = jax.jit(ts.task_jacobian, static_argnums=2)
task_value = jax.jit(ts.task_value, static_argnums=2)


def _config(name: str, period: int, delay: int = 0, noise: bool = False,
            controller: str | None = None):
    config = _params(name, controller)[1]
    if not period:
        return config.replace(record="summary")
    return config.replace(control_period=period, control_delay=delay, noise=noise,
                          record="full")


@functools.lru_cache(maxsize=None)
def _run(name: str, period: int):
    params = _params(name)[0]
    cfg = _config(name, period, SAMPLED[name]["delay"] if period else 0,
                  SAMPLED[name]["noise"] and bool(period))
    jaxvcs.validate(params, cfg)   # the sampled loop is no longer refused off position
    return jaxvcs.rollout(params, cfg)


@pytest.mark.parametrize("name", ["planar2", "ur5e"])
@pytest.mark.slow
def test_sampled_cf_converges_to_continuous_at_first_order(name):
    """|Cf(T) - Cf(continuous)| halves with the period T = N dt, in the planar and the
    pose space (the hold, the Euler step of the law's state, the one-sample-old dIa/dt
    and a delay of K periods are each O(T))."""
    assert ts.space_of(_params(name)[0].task) == {"planar2": "planar_xz", "ur5e": "pose"}[name]
    periods = SAMPLED[name]["periods"]
    cont = _run(name, 0)
    cf_cont = float(cont.cf)
    d = {n: abs(float(_run(name, n).cf) - cf_cont) for n in periods}
    assert all(float(_run(name, n).stats.failed) == 0.0 for n in periods)
    for coarse, fine in zip(periods, periods[1:]):
        assert d[fine] > 0 and 1.6 < d[coarse] / d[fine] < 2.5, d
    assert d[1] / cf_cont < 2e-3
    # the singularity measure is the task Jacobian's in both loops
    np.testing.assert_allclose(float(_run(name, 1).stats.det_min),
                               float(cont.stats.det_min), rtol=1e-3)


def _simpson(f, h):
    return h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


@pytest.mark.parametrize("name", ["planar2", "ur5e"])
@pytest.mark.slow
def test_sampled_cf_and_record_match_the_recorded_path(name):
    """Cf = int ||X~|| dt from the recorded q, X~ by the array form ``task_error`` on the
    true robot: Simpson's rule on the step grid agrees with the loop's Cf within the
    quadrature's own error estimate |S_h - S_2h|. The record holds the task's natural
    coordinates (``task_value``, the trajectory's xd) and the loop's smallest singularity
    measure is sqrt(det(J J^T)) of the true task Jacobian along that path."""
    params, _ = _params(name)
    out = _run(name, 1)
    space, true = ts.space_of(params.task), true_plant(params)[0]
    q = jnp.concatenate([out.trajectory.q, out.final_state.q[None]])
    t = jnp.arange(q.shape[0]) * DT
    xd = jax.vmap(lambda s: params.task.evaluate(s)[0])(t)
    err = np.linalg.norm(np.asarray(jax.vmap(
        lambda a, b: task_error(true, a, space, b))(q, xd)), axis=1)
    s_h, s_2h = _simpson(err, DT), _simpson(err[::2], 2 * DT)
    cf = float(out.cf)
    assert abs(s_h - s_2h) < 1e-6 * cf          # the estimate is a tight bound
    assert abs(s_h - cf) < abs(s_h - s_2h), (s_h - cf, s_h - s_2h)
    x = jax.vmap(lambda a: task_value(true, a, space))(q[:-1])
    np.testing.assert_allclose(np.asarray(out.trajectory.x), np.asarray(x), rtol=0,
                               atol=1e-14)
    np.testing.assert_array_equal(np.asarray(out.trajectory.xd), np.asarray(xd[:-1]))
    jac = jax.vmap(lambda a, b: task_jacobian(true, a, space, b))(q[:-1], xd[:-1])
    det = np.sqrt(np.linalg.det(np.einsum("kij,klj->kil", jac, jac)))
    np.testing.assert_allclose(float(out.stats.det_min), det.min(), rtol=1e-10)


# ------------------------------------------------------------------ the delay line

COUNTS = 4096.0


def _delayed(name: str):
    """The nominal law sampled every ``period`` steps, the reading ``delay`` samples old,
    with quantized encoders and measurement noise on X and its rate."""
    params = _params(name, "none")[0]
    sc = params.scenario
    # the same dtypes (not weakly typed) as the convergence runs: the same compiled loop
    sc = sc._replace(encoder_counts=jnp.full_like(sc.encoder_counts, COUNTS),
                     noise_x=jnp.full_like(sc.noise_x, 2e-4),
                     noise_xd=jnp.full_like(sc.noise_xd, 1e-3))
    params = params._replace(scenario=sc)
    cfg = _config(name, noise=True, controller="none", **DELAYED[name])
    jaxvcs.validate(params, cfg)
    return params, cfg, jaxvcs.rollout(params, cfg)


def _law_by_hand(params, cfg, q_true, step_seen: int, t):
    """v_cmd = Krhat Jhat^-1 (Xd_dot + Kp X~) of the reading taken at step step_seen (its
    encoders quantized, its noise sample on X), against the reference at t, in array
    form: for the pose J_r(e)^-1 in Jhat and J_l(e)^-1 omega_d in Xd_dot at the error e
    of that old reading against the current Xd(t)."""
    space, true = ts.space_of(params.task), true_plant(params)[0]
    m = params.motors
    r = np.asarray(m.r, float)
    res = 2 * np.pi * r / COUNTS
    q = jnp.asarray(np.round(np.asarray(q_true[step_seen]) / res) * res)
    noise_x = noise_samples(cfg, params, step_seen, len(r), params.q0.dtype)[0]
    xd, xd_dot, _ = params.task.evaluate(jnp.asarray(t))
    x_err = np.asarray(task_error(true, q, space, xd)) - np.asarray(noise_x, float)
    rate = np.array(xd_dot, float)
    if space == "pose":
        e = np.asarray(task_error(true, q, space, xd))[3:]
        rate[3:] = np.asarray(so3.left_jacobian_inverse_sf(list(jnp.asarray(e))),
                              float) @ rate[3:]
    jhat = float(params.scenario.jhat_scale) * np.asarray(
        task_jacobian(params.robot, q, space, xd))
    krhat = float(params.scenario.krhat_scale) * np.asarray(m.Kb, float) / r
    kp = float(params.gains.kp.evaluate(jnp.asarray(t)))
    return krhat * np.linalg.solve(jhat, rate + kp * x_err)


@pytest.mark.parametrize("name", ["planar2", "ur5e"])
@pytest.mark.slow
def test_the_law_sees_the_reading_of_k_samples_ago_with_the_current_reference(name):
    params, cfg, out = _delayed(name)
    assert float(out.stats.failed) == 0.0
    q_true, v_cmd = np.asarray(out.trajectory.q), np.asarray(out.trajectory.v_cmd)
    period, delay = cfg.control_period, cfg.control_delay
    samples = np.arange(0, cfg.n_steps, period)
    tol = 1e-9 * np.abs(v_cmd).max()
    for j in range(0, len(samples), 3):
        seen = samples[j - delay] if j >= delay else 0   # the first sample fills the line
        expect = _law_by_hand(params, cfg, q_true, seen, samples[j] * DT)
        np.testing.assert_allclose(v_cmd[samples[j]], expect, rtol=0, atol=tol)
        np.testing.assert_array_equal(v_cmd[samples[j] + 1], v_cmd[samples[j]])   # held
    # the delay is visible: the current reading would have given another command
    j = len(samples) - 1
    now = _law_by_hand(params, cfg, q_true, samples[j], samples[j] * DT)
    assert np.abs(now - v_cmd[samples[j]]).max() > 1e3 * tol


@pytest.mark.slow
def test_montecarlo_with_a_control_rate_on_a_planar_task(tmp_path, capsys):
    """`jaxvcs montecarlo` on the planar arm's task, sampled at 1 kHz with a one-sample
    delay and quantized encoders: runs, no scenario fails, finite Cf."""
    out = tmp_path / "mc.json"
    code = main(["montecarlo", "--robot", os.path.join(ROBOTS, "planar2.urdf"),
                 "--task", os.path.join(TASKS, "planar2_circle.toml"), "--scenarios",
                 os.path.join(ROOT, "examples", "scenarios", "planar2_robustness.toml"),
                 "--n", "2", "--chunk", "2", "--horizon", "0.1", "--dt", "5e-4",
                 "--control-rate", "1000",
                 "--control-delay", "1", "--encoder-counts", "4096", "--no-figure",
                 "--quiet", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    result = json.load(open(out))["controllers"]["legendre"]
    assert (result["config"]["control_period"], result["config"]["control_delay"]) == (2, 1)
    assert result["summary"]["n_failed"] == 0 and not any(result["failed"])
    cf = np.asarray(result["metrics"]["cf"])
    assert cf.shape == (2,) and np.all(np.isfinite(cf)) and np.all(cf > 0)
