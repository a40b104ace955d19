"""Trajectories: one interface evaluate(t) -> (xd, xd_dot, xd_ddot), derivatives exact,
traced leaves (vmap / grad over them), used by the closed loop and validate."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.control.reference import (FromFunction, Polyline, Spline,
                                      as_trajectory, figure_eight, line)
from jaxvcs.sim.validation import InputError, validate

WAYPOINTS = np.array([[0.75, 0.70, 0.0], [0.80, 0.75, -0.02], [0.75, 0.80, 0.0],
                      [0.70, 0.75, 0.01]])
TIMES = np.array([0.0, 0.4, 1.1, 1.5])

TRAJECTORIES = {
    "circle": jaxvcs.paper_circle(),
    "polyline": Polyline(points=jnp.asarray(WAYPOINTS), times=jnp.asarray(TIMES)),
    "line": line([0.7, 0.7, 0.0], [0.8, 0.75, 0.0], 1.2, start_time=0.1),
    "figure_eight": figure_eight([0.75, 0.75, 0.0], 0.2, 3.0),
    "spline": Spline(points=jnp.asarray(WAYPOINTS), times=jnp.asarray(TIMES)),
    "function": FromFunction(lambda t: jnp.stack([0.75 + 0.05 * jnp.sin(t),
                                                  0.75 + 0.02 * t ** 2, 0.0 * t])),
}


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
@pytest.mark.slow
def test_derivatives_are_the_time_derivatives(name):
    """xd_dot and xd_ddot equal forward-mode derivatives of xd (and of xd_dot) in t,
    inside segments and across waypoints (where the laws are C1/C2)."""
    traj = TRAJECTORIES[name]
    pos = lambda t: traj.evaluate(t)[0]
    vel = lambda t: traj.evaluate(t)[1]
    for t in np.linspace(0.05, 1.45, 15):
        t = jnp.asarray(t)
        xd, xd_dot, xd_ddot = traj.evaluate(t)
        assert xd.shape == xd_dot.shape == xd_ddot.shape == (3,)
        np.testing.assert_allclose(xd_dot, jax.jacfwd(pos)(t), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(xd_ddot, jax.jacfwd(vel)(t), rtol=1e-9, atol=1e-10)


def test_circle_is_the_paper_path():
    c = jaxvcs.paper_circle()
    for t in (0.0, 1.3, 4.5):
        w = np.pi / 3
        expect = np.array([0.75 - 0.1 * np.cos(w * t), 0.75 - 0.1 * np.sin(w * t), 0.0])
        np.testing.assert_allclose(c.evaluate(t)[0], expect, rtol=0, atol=1e-15)
        np.testing.assert_allclose(c.evaluate(t)[2], -w * w * (expect - [0.75, 0.75, 0.0]),
                                   atol=1e-15)


def test_polyline_and_spline_pass_their_waypoints_at_rest_at_the_ends():
    for traj in (TRAJECTORIES["polyline"], TRAJECTORIES["spline"]):
        for t, p in zip(TIMES, WAYPOINTS):
            np.testing.assert_allclose(traj.evaluate(jnp.asarray(t))[0], p, atol=1e-12)
        for t in (TIMES[0], TIMES[-1], TIMES[-1] + 1.0):
            np.testing.assert_allclose(traj.evaluate(jnp.asarray(t))[1], 0.0, atol=1e-12)
    poly = TRAJECTORIES["polyline"]
    for t in TIMES:   # the quintic law stops at every waypoint
        np.testing.assert_allclose(poly.evaluate(jnp.asarray(t))[1], 0.0, atol=1e-12)


def test_spline_equals_scipy_clamped_cubic_spline():
    from scipy.interpolate import CubicSpline
    ref = CubicSpline(TIMES, WAYPOINTS, bc_type="clamped")
    spl = TRAJECTORIES["spline"]
    for t in np.linspace(0.0, 1.5, 23):
        xd, xd_dot, xd_ddot = spl.evaluate(jnp.asarray(t))
        np.testing.assert_allclose(xd, ref(t), atol=1e-13)
        np.testing.assert_allclose(xd_dot, ref(t, 1), atol=1e-12)
        np.testing.assert_allclose(xd_ddot, ref(t, 2), atol=1e-10)


def test_figure_eight_crosses_its_centre_twice_per_period():
    f8 = TRAJECTORIES["figure_eight"]
    for t in (0.0, 1.5, 3.0):
        np.testing.assert_allclose(f8.evaluate(jnp.asarray(t))[0], [0.75, 0.75, 0.0],
                                   atol=1e-12)
    xs = np.array([f8.evaluate(jnp.asarray(t))[0] for t in np.linspace(0, 3, 1201)])  # holds t = T/8
    np.testing.assert_allclose(xs[:, 0].max() - xs[:, 0].min(), 0.2, rtol=1e-6)
    np.testing.assert_allclose(xs[:, 1].max() - xs[:, 1].min(), 0.1, rtol=1e-9)


def test_vmap_and_grad_over_trajectory_leaves():
    """A batch over the line's duration equals a loop; d xd / d duration by grad equals
    the central difference."""
    def xd_at(duration, t=0.5):
        return line([0.7, 0.7, 0.0], [0.8, 0.75, 0.0], duration).evaluate(t)[0][0]
    durations = jnp.asarray([0.8, 1.0, 1.3])
    batched = jax.vmap(xd_at)(durations)
    np.testing.assert_allclose(batched, [xd_at(d) for d in durations], rtol=1e-14)
    g = jax.grad(xd_at)(1.0)
    h = 1e-6
    np.testing.assert_allclose(g, (xd_at(1.0 + h) - xd_at(1.0 - h)) / (2 * h), rtol=1e-6)
    assert abs(float(g)) > 0


SHORT = dict(horizon=0.3, record="summary")


@functools.lru_cache(maxsize=None)
def _eight():
    cfg = jaxvcs.Config(controller="legendre", **SHORT)
    return cfg, jaxvcs.paper_params(cfg, task=figure_eight([0.75, 0.75, 0.0], 0.1, 3.0))


@pytest.mark.slow
def test_closed_loop_tracks_a_figure_eight_and_vmaps_over_its_size():
    """The rollout reads the task only through evaluate: a figure-eight of varying
    width, vmapped, equals the single rollouts, and Cf depends on the width."""
    cfg, p = _eight()
    validate(p, cfg)
    # the robot starts at rest at Xd(0)
    np.testing.assert_allclose(jaxvcs.forward_kinematics(p.robot, p.q0), [0.75, 0.75, 0.0],
                               atol=1e-9)
    widths = jnp.asarray([0.05, 0.1, 0.15])

    def cf_of(width):
        task = p.task._replace(amplitude=p.task.amplitude * (width / 0.1))
        return jaxvcs.cost(p._replace(task=task), jaxvcs.sim.closed_loop.batched(cfg))

    batch = jax.jit(jax.vmap(cf_of))(widths)
    single = [float(jaxvcs.rollout(p._replace(task=p.task._replace(
        amplitude=p.task.amplitude * (w / 0.1))), cfg).cf) for w in np.asarray(widths)]
    np.testing.assert_allclose(batch, single, rtol=1e-10)
    assert np.all(np.diff(np.asarray(batch)) > 0)   # a larger, faster eight costs more


def test_a_plain_function_is_a_trajectory_and_bad_tasks_are_refused():
    fn = lambda t: jnp.stack([0.75 + 0.0 * t, 0.75 + 0.03 * t, 0.0 * t])
    assert isinstance(as_trajectory(fn), FromFunction)
    cfg = jaxvcs.Config(controller="legendre", **SHORT)
    p = jaxvcs.paper_params(cfg, task=fn)
    validate(p, cfg)
    assert np.isfinite(float(jaxvcs.rollout(p, cfg).cf))
    with pytest.raises(InputError, match="a trajectory needs a method evaluate"):
        validate(p._replace(task=(0.75, 0.75, 0.0)), cfg)
    bad = FromFunction(lambda t: jnp.stack([0.75 + 0.0 * t, jnp.nan * t]))
    with pytest.raises(InputError, match=r"must return \(xd, xd_dot, xd_ddot\)"):
        validate(p._replace(task=bad), cfg)
