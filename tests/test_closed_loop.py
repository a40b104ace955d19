"""The closed loop: one pure step, a jitted scan, Cf, gradients, no retrace, precision."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.sim import closed_loop
from jaxvcs.sim.closed_loop import _rollout
from jaxvcs.control.reference import kp_schedule

SHORT = dict(horizon=0.3)  # the default step of each controller


@functools.lru_cache(maxsize=None)
def setup(controller="legendre", **kw):
    cfg = jaxvcs.Config(controller=controller, **{**SHORT, **kw})
    return cfg, jaxvcs.paper_params(cfg)


def with_gains(params, **g):
    return params._replace(gains=jaxvcs.replace_named(params.gains, g))


def test_initial_state_is_at_rest_at_circle_centre():
    cfg, p = setup()
    x0 = jaxvcs.forward_kinematics(p.robot, p.q0)
    np.testing.assert_allclose(x0, [0.75, 0.75, 0.0], atol=1e-12)
    assert p.q0[1] > 0  # elbow branch of docs/model.md section 3
    np.testing.assert_allclose(p.q0, [-0.4939, 1.8725, -0.05], atol=1e-4)


def test_kp_schedule_is_the_paper_polynomial():
    t = np.linspace(0, 6, 61)
    paper = np.where(t <= 2, 5 + 146.25 * t ** 2 - 48.75 * t ** 3, 200.0)
    np.testing.assert_allclose(kp_schedule(5.0, 200.0, 2.0, t), paper, rtol=1e-12)


@pytest.mark.slow
def test_step_loop_equals_rollout():
    cfg, p = setup()
    res = jaxvcs.rollout(p, cfg)
    step = jax.jit(functools.partial(jaxvcs.step, config=cfg))
    state = jaxvcs.initial_state(p, cfg)
    for k in range(25):
        state, out = step(p, state, k * cfg.dt)
        np.testing.assert_allclose(out.x, res.trajectory.x[k], rtol=0, atol=1e-13)
        np.testing.assert_allclose(out.v_cmd, res.trajectory.v_cmd[k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(state.cf, res.trajectory.cf[25], rtol=1e-12)


@pytest.mark.slow
def test_cf_is_the_integral_of_the_error_norm():
    cfg, p = setup()
    res = jaxvcs.rollout(p, cfg)
    tr = res.trajectory
    err = np.linalg.norm(np.asarray(tr.xd) - np.asarray(tr.x), axis=1)
    t = np.asarray(tr.t)
    err = np.append(err, float(res.final_error))
    t = np.append(t, cfg.horizon)
    trapezoid = np.trapezoid(err, t)
    # RK4-integrated Cf against the trapezoid rule on the same samples: O(dt^2) apart.
    assert abs(float(res.cf) / trapezoid - 1) < 1e-5


def test_applied_voltage_respects_the_limit_and_saturation_is_counted():
    cfg, p = setup()
    p = with_gains(p, k0=400.0)  # a large initial Kp saturates the motors at the start
    res = jaxvcs.rollout(p, cfg)
    v, v_cmd = np.asarray(res.trajectory.v), np.asarray(res.trajectory.v_cmd)
    assert np.abs(v).max() <= 40.0 + 1e-12
    assert np.abs(v_cmd).max() > 40.0
    sat = np.any(np.abs(v_cmd) > 40.0, axis=1).sum()
    assert float(res.stats.saturated_steps) == sat > 0


def test_new_gain_value_does_not_retrace():
    cfg, p = setup()
    jaxvcs.rollout(p, cfg)
    size = jaxvcs.rollout._cache_size()
    for gamma, k1 in [(2000.0, 150.0), (8000.0, 250.0)]:
        cf_new = jaxvcs.rollout(with_gains(p, gamma=gamma, k1=k1), cfg).cf
        assert np.isfinite(float(cf_new))
    assert jaxvcs.rollout._cache_size() == size


def _fd_check(controller, names):
    """Forward-mode derivative along each gain against central differences."""
    cfg, p = setup(controller)
    base = jnp.array([float(jaxvcs.core.named.get_named(p.gains, n)) for n in names])

    def cf_of(theta):
        return _rollout(with_gains(p, **dict(zip(names, theta))), cfg).cf

    # One compiled jvp, evaluated along each axis; the differences reuse the already
    # compiled rollout of this config (no extra compilation).
    jvp = jax.jit(lambda theta, v: jax.jvp(cf_of, (theta,), (v,))[1])
    grad, fd = [], []
    for i, name in enumerate(names):
        e = np.zeros(len(names))
        e[i] = 1.0
        grad.append(float(jvp(base, jnp.asarray(e))))
        h = 1e-5 * max(1.0, abs(float(base[i])))
        up = jaxvcs.rollout(with_gains(p, **{name: float(base[i]) + h}), cfg).cf
        down = jaxvcs.rollout(with_gains(p, **{name: float(base[i]) - h}), cfg).cf
        fd.append((float(up) - float(down)) / (2 * h))
    grad, fd = np.array(grad), np.array(fd)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    assert np.all(np.abs(grad) > 0)  # every gain moves Cf: the test can fail


@pytest.mark.slow
def test_gradient_matches_finite_differences_legendre():
    _fd_check("legendre", ("lam", "beta", "k0", "k1", "T", "gamma"))


@pytest.mark.slow
def test_gradient_matches_finite_differences_conventional():
    _fd_check("conventional", ("lam", "beta", "k0", "k1", "T", "r_bound"))


def test_adaptation_law_one_evaluation():
    """dP/dt = gamma ||mu|| xi with mu = X~^T Jhat Krhat^-1, at the initial state."""
    cfg, p = setup()
    state = jaxvcs.initial_state(p, cfg)
    x = jaxvcs.sim.closed_loop.Continuous(state.q, state.qd, state.ia, state.ctrl, state.cf)
    t = 0.37
    noise = (jnp.zeros(3),) * 2 + (jnp.zeros(3),) * 2
    xdot, _ = closed_loop.derivatives(cfg, p, x, t, state.ia_dot_meas, noise)
    xd, _ = jaxvcs.control.reference.desired(p.task, t)
    err = np.asarray(xd) - np.asarray(jaxvcs.forward_kinematics(p.robot, p.q0))
    jhat = 0.8 * np.asarray(jaxvcs.jacobian(p.robot, p.q0))
    mu = err @ jhat / (0.9 * 26.0)
    s = np.sin(2.0 * t)
    xi = np.polynomial.legendre.legvander(np.array([s]), 10)[0]
    np.testing.assert_allclose(xdot.ctrl, 1000.0 * np.linalg.norm(mu) * xi, rtol=1e-12)


def test_non_finite_state_is_frozen_and_flagged():
    cfg, p = setup()
    bad = with_gains(p, k1=np.nan)
    res = jaxvcs.rollout(bad, cfg)
    assert float(res.stats.failed) == 1.0
    # the frozen partial Cf (0.0 here: it froze at the first step) is not returned as a
    # result that looks like perfect tracking: Cf is NaN, the flag says why
    assert np.isnan(float(res.cf)) and float(res.final_state.cf) == 0.0
    assert float(res.stats.fail_time) >= 0.0
    assert np.all(np.isfinite(np.asarray(res.final_state.q)))


@pytest.mark.slow
def test_float32_runs_and_its_error_is_small():
    cfg, p64 = setup()
    p32 = jaxvcs.sim.params.tree_astype(p64, jnp.float32)
    r32 = jaxvcs.rollout(p32, cfg)
    assert r32.cf.dtype == jnp.float32 and r32.trajectory.x.dtype == jnp.float32
    r64 = jaxvcs.rollout(p64, cfg)
    assert abs(float(r32.cf) / float(r64.cf) - 1) < 1e-4


@pytest.mark.parametrize("controller", ["legendre", "conventional"])
@pytest.mark.slow
def test_step_converges_at_the_default(controller):
    """Cf at the default step is within 0.1 % of a 4x finer step (the full-horizon
    study is experiments/convergence.py)."""
    cfg, p = setup(controller)
    cf = float(jaxvcs.rollout(p, cfg).cf)
    cf_ref = float(jaxvcs.rollout(p, cfg.replace(dt=cfg.dt / 4, record="summary")).cf)
    assert abs(cf / cf_ref - 1) < 1e-3
