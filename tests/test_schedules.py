"""Kp(t) schedules: the monotone spline is monotone, C1, through its knots, held after T,
differentiable in its parameters; the saturation-aware rate keeps the nominal voltage
under its cap."""

import pytest
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from jaxvcs.control.schedules import MonotoneSpline, limit_task_rate


@settings(max_examples=10, deadline=None)
@given(st.lists(st.floats(0.0, 300.0), min_size=1, max_size=8), st.floats(1.0, 20.0),
       st.floats(0.2, 4.0))
@pytest.mark.slow
def test_spline_is_monotone_through_its_knots_and_held_after_T(incs, k0, T):
    sp = MonotoneSpline(k0=jnp.asarray(k0), increments=jnp.asarray(incs), T=jnp.asarray(T))
    t = jnp.linspace(0.0, 1.5 * T, 2001)
    k = jax.vmap(sp.evaluate)(t)
    assert np.all(np.diff(np.asarray(k)) >= -1e-9 * np.max(np.asarray(k)))
    knots = np.asarray(sp.knots)
    tk = np.linspace(0.0, T, len(incs) + 1)
    np.testing.assert_allclose(np.asarray(jax.vmap(sp.evaluate)(jnp.asarray(tk))), knots,
                               rtol=1e-12)
    after = np.asarray(k)[np.asarray(t) >= T]
    np.testing.assert_allclose(after, knots[-1], rtol=1e-12)


def test_spline_is_c1_at_the_knots_and_differentiable_in_its_parameters():
    sp = MonotoneSpline.from_knots([5.0, 20.0, 90.0, 160.0, 200.0], 2.0)
    dk = jax.vmap(jax.grad(sp.evaluate))
    for tk in (0.5, 1.0, 1.5):
        left, right = dk(jnp.asarray([tk - 1e-7, tk + 1e-7]))
        assert abs(float(left) - float(right)) < 1e-4 * abs(float(left)) + 1e-6
    g = jax.grad(lambda p: p.evaluate(0.7))(sp)
    h = 1e-6
    for i in range(4):
        e = jnp.zeros(4).at[i].set(h)
        up = sp._replace(increments=sp.increments + e).evaluate(0.7)
        dn = sp._replace(increments=sp.increments - e).evaluate(0.7)
        np.testing.assert_allclose(float(g.increments[i]), float(up - dn) / (2 * h),
                                   rtol=1e-6, atol=1e-9)


def test_paper_like_spline_is_the_smoothstep_so_a_tuning_starts_on_the_paper_controller():
    # the slopes are exact for a cubic and the monotone limit does not bind on (46)'s
    # knots: the spline *is* (46) between the knots too, not only through them
    t = np.linspace(0.0, 3.0, 3001)
    s = np.clip(t / 2.0, 0, 1)
    smooth = 5.0 + 195.0 * s * s * (3 - 2 * s)
    for m in (3, 4, 6, 8, 13):
        k = np.asarray(jax.vmap(MonotoneSpline.paper_like(m).evaluate)(jnp.asarray(t)))
        np.testing.assert_allclose(k, smooth, rtol=1e-12, atol=1e-12)
    # and an arbitrary rising cubic through 7 knots is reproduced where the limit is slack
    c = np.polynomial.Polynomial([3.0, 40.0, 5.0, 1.0])       # c' > 0 on [0, 6]
    sp = MonotoneSpline.from_knots(c(np.arange(7.0)), 6.0)
    np.testing.assert_allclose(np.asarray(jax.vmap(sp.evaluate)(jnp.asarray(t * 2))),
                               c(np.minimum(t * 2, 6.0)), rtol=1e-12)


def test_limit_task_rate_keeps_the_nominal_voltage_under_the_cap():
    rng = np.random.default_rng(0)
    for _ in range(20):
        jinv = jnp.asarray(rng.normal(size=(3, 3)))
        kr = jnp.asarray(rng.uniform(10, 30, 3))
        xd_dot = jnp.asarray(rng.normal(0, 0.01, 3))
        kp_err = jnp.asarray(rng.normal(0, 1.0, 3))
        w = limit_task_rate(xd_dot, kp_err, kr, jinv, 38.0)
        v = np.abs(np.asarray(kr * (jinv @ w)))
        base = np.abs(np.asarray(kr * (jinv @ xd_dot)))
        if np.all(base <= 38.0):
            assert np.all(v <= 38.0 + 1e-9)
    # far inside the cap it changes nothing
    w = limit_task_rate(jnp.zeros(3), jnp.full(3, 1e-4), jnp.ones(3), jnp.eye(3), 38.0)
    np.testing.assert_allclose(np.asarray(w), 1e-4)


@pytest.mark.slow
def test_closed_loop_with_a_spline_and_the_nominal_cap():
    import jaxvcs
    cfg = jaxvcs.Config(controller="none", horizon=0.2, nominal_cap=38.0)
    sp = MonotoneSpline.from_knots([150.0, 160.0, 200.0], 1.0)   # far above (46) at t = 0
    params = jaxvcs.paper_params(cfg)._replace(kp=sp)
    r = jaxvcs.rollout(params, cfg)
    # u_r = 0 for "none": the commanded voltage is the nominal term, capped at 38 V
    assert float(r.stats.v_cmd_peak) <= 38.0 + 1e-9
    assert float(r.stats.v_cmd_peak) > 37.0          # and the cap is what limits it
    kp = np.asarray(jax.vmap(sp.evaluate)(r.trajectory.t))
    np.testing.assert_allclose(kp[0], 150.0)
    # without the cap the same schedule asks for far more than 40 V
    r2 = jaxvcs.rollout(params, cfg.replace(nominal_cap=None))
    assert float(r2.stats.v_cmd_peak) > 100.0
    assert float(r.cf) < float(r2.cf) * 1.5


def test_gains_file_of_a_spline_answer_is_read_by_montecarlo(tmp_path):
    import json

    import pytest

    from jaxvcs.cli.common import gains_overrides, schedule_options
    path = tmp_path / "tune.gains.json"
    path.write_text(json.dumps({"legendre": {
        "gamma": 1700.0, "kp_spline": {"knots": [13.0, 33.0, 139.0], "T": 0.9},
        "nominal_cap": 35.0}}))
    assert gains_overrides(str(path), "legendre") == {"gamma": 1700.0}
    sp, cap = schedule_options(str(path), "legendre")
    assert cap == 35.0
    np.testing.assert_allclose(np.asarray(sp.knots), [13.0, 33.0, 139.0])
    assert schedule_options(str(path), "none") == (None, None)
    path.write_text(json.dumps({"legendre": {"kp_spline": {"knots": [5.0, 3.0], "T": 1}}}))
    with pytest.raises(ValueError, match="never decrease"):
        schedule_options(str(path), "legendre")


# ------------------------------------------------------------- per-task-axis Kp(t)

def test_per_axis_spline_evaluates_each_axis_as_its_own_scalar_spline():
    rows = np.array([[5.0, 20.0, 90.0, 200.0], [8.0, 8.0, 50.0, 60.0],
                     [30.0, 300.0, 900.0, 1200.0]])
    sp = MonotoneSpline.from_knots(rows, 1.5)
    assert sp.per_axis and sp.knots.shape == (3, 4)
    t = jnp.linspace(0.0, 2.0, 41)
    k = np.asarray(jax.vmap(sp.evaluate)(t))
    assert k.shape == (41, 3)
    for a in range(3):
        one = MonotoneSpline.from_knots(rows[a], 1.5)
        np.testing.assert_array_equal(k[:, a], np.asarray(jax.vmap(one.evaluate)(t)))


def _equal_axes(sp):
    return MonotoneSpline(k0=jnp.tile(sp.k0, 3), increments=jnp.tile(sp.increments, (3, 1)),
                          T=sp.T)


@pytest.mark.slow
def test_per_axis_kp_with_equal_axes_is_the_scalar_kp_in_the_closed_loop():
    import jaxvcs
    cfg = jaxvcs.Config(controller="none", horizon=0.2, nominal_cap=38.0)
    sp = MonotoneSpline.from_knots([150.0, 160.0, 200.0], 1.0)   # as in the test above
    params = jaxvcs.paper_params(cfg)._replace(kp=sp)
    r1 = jaxvcs.rollout(params, cfg)
    r3 = jaxvcs.rollout(params._replace(kp=_equal_axes(sp)), cfg)
    np.testing.assert_allclose(float(r3.cf), float(r1.cf), rtol=1e-12)
    np.testing.assert_allclose(float(r3.stats.v_cmd_peak), float(r1.stats.v_cmd_peak),
                               rtol=1e-12)
    for a, b in zip(jax.tree_util.tree_leaves(r3.final_state),
                    jax.tree_util.tree_leaves(r1.final_state)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_cf_derivative_in_one_axis_knot_matches_finite_differences():
    import jaxvcs
    from jaxvcs.sim.closed_loop import cost
    cfg = jaxvcs.Config(controller="legendre", horizon=0.3, record="summary")
    base = jaxvcs.paper_params(cfg)
    sp = MonotoneSpline.from_knots([[10.0, 60.0, 150.0], [10.0, 40.0, 120.0],
                                    [20.0, 200.0, 400.0]], 0.3)

    @jax.jit
    def cf_and_slope(inc, tangent):
        return jax.jvp(lambda i: cost(base._replace(kp=sp._replace(increments=i)), cfg),
                       (inc,), (tangent,))

    for axis, knot in ((0, 1), (2, 0)):
        e = jnp.zeros((3, 2)).at[axis, knot].set(1.0)
        _, slope = cf_and_slope(sp.increments, e)
        h = 1e-4 * float(sp.increments[axis, knot])
        up, _ = cf_and_slope(sp.increments + h * e, e)
        dn, _ = cf_and_slope(sp.increments - h * e, e)
        fd = (float(up) - float(dn)) / (2 * h)
        assert abs(float(slope)) > 1e-7            # the knot does move Cf
        np.testing.assert_allclose(float(slope), fd, rtol=1e-5)


def test_a_kp_of_the_wrong_shape_is_a_clear_error():
    import pytest
    from typing import NamedTuple

    import jaxvcs
    from jaxvcs.core.errors import InputError

    class TwoGains(NamedTuple):
        k: jax.Array

        def evaluate(self, t):
            return self.k + jnp.zeros_like(t)

    cfg = jaxvcs.Config(controller="none", horizon=0.2, nominal_cap=38.0)
    params = jaxvcs.paper_params(cfg)._replace(kp=TwoGains(k=jnp.asarray([50.0, 60.0])))
    with pytest.raises(InputError, match=r"returned shape \(2,\).*scalar.*\(3,\)"):
        jaxvcs.rollout(params, cfg)
    with pytest.raises(ValueError, match=r"shape \(2, 3\).*\(3, m \+ 1\)"):
        MonotoneSpline.from_knots([[5.0, 6.0, 7.0], [5.0, 6.0, 7.0]], 1.0)
    with pytest.raises(ValueError, match="never decrease"):
        MonotoneSpline.from_knots([[5.0, 6.0], [5.0, 4.0], [5.0, 6.0]], 1.0)


def test_gains_file_with_a_per_axis_spline_is_read_by_montecarlo(tmp_path):
    import json

    from jaxvcs.cli.common import schedule_options
    path = tmp_path / "tune.gains.json"
    knots = [[13.0, 33.0, 139.0], [12.0, 30.0, 100.0], [40.0, 400.0, 900.0]]
    path.write_text(json.dumps({"legendre": {"gamma": 1700.0,
                                             "kp_spline": {"knots": knots, "T": 0.9}}}))
    sp, cap = schedule_options(str(path), "legendre")
    assert cap is None and sp.per_axis
    np.testing.assert_allclose(np.asarray(sp.knots), knots)
