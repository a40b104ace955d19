"""Sampled-data control (jaxvcs.sim.sampled): zero-order hold, measurement delay, encoder
quantization in the loop, convergence to the continuous loop, the plant it drives is
plant_step, batched == looped, and derivatives through it."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import montecarlo
from jaxvcs.sim.params import tree_astype
from jaxvcs.sim.plant import PlantState, plant_step
from jaxvcs.sim.sampled import period_steps
from jaxvcs.studies.scenarios import sample_scenarios, take

DT = 5e-4   # one integration step for every test here: periods of 1, 2, 4 steps
BASE = jaxvcs.Config(controller="legendre", dt=DT, horizon=0.2)


@functools.lru_cache(maxsize=None)
def params():
    return jaxvcs.paper_params(BASE)


@functools.lru_cache(maxsize=None)
def run(period: int, delay: int = 0):
    cfg = BASE.replace(control_period=period, control_delay=delay)
    return jaxvcs.rollout(params(), cfg)


@pytest.mark.slow
def test_zero_order_hold_keeps_v_constant_inside_a_period():
    n = 4
    v = np.asarray(run(n).trajectory.v)
    start = (np.arange(len(v)) // n) * n
    np.testing.assert_array_equal(v, v[start])
    # and it does change at the samples (the hold is not a frozen command)
    jumps = np.abs(np.diff(v[::n], axis=0)).max(axis=1)
    assert np.all(jumps[:10] > 0)
    v_cmd = np.asarray(run(n).trajectory.v_cmd)
    np.testing.assert_array_equal(v_cmd, v_cmd[start])


@pytest.mark.slow
def test_sampled_cf_converges_to_continuous_as_the_period_shrinks():
    """|Cf(T) - Cf(continuous)| falls at first order in the period T = N dt."""
    cf_cont = float(jaxvcs.rollout(params(), BASE.replace(record="summary")).cf)
    d = {n: abs(float(run(n).cf) - cf_cont) for n in (4, 2, 1)}
    assert d[4] > d[2] > d[1] > 0
    for coarse, fine in ((4, 2), (2, 1)):
        assert 1.6 < d[coarse] / d[fine] < 2.5, d
    assert d[1] / cf_cont < 2e-3


@pytest.mark.slow
def test_the_sampled_loops_plant_is_plant_step_fed_its_voltages():
    """A user's lax.scan of plant_step with the loop's recorded (held) voltages
    reproduces the loop's trajectory: the plant under a ZOH is plant_step."""
    r = run(2)
    p = params()
    cfg = BASE.replace(control_period=2)
    v = r.trajectory.v

    @jax.jit
    def replay(v):
        def body(ps, kv):
            k, vk = kv
            return plant_step(p, ps, vk, k * DT, cfg), ps.q
        ps0 = PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3))
        return jax.lax.scan(body, ps0, (jnp.arange(cfg.n_steps), v))

    end, qs = replay(v)
    np.testing.assert_allclose(qs, r.trajectory.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(end.q, r.final_state.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(end.ia, r.final_state.ia, rtol=0, atol=1e-10)


def test_delay_of_k_samples_shifts_the_measurement_by_k_periods():
    n, k_delay = 2, 3
    cfg = BASE.replace(control_period=n, control_delay=k_delay, horizon=0.05)
    p = params()

    @jax.jit
    def scan():
        def body(state, k):
            new, out = jaxvcs.step(p, state, k * DT, cfg)
            return new, (out.q, new.sampled.line[-1].q, new.sampled.line[0].q)
        return jax.lax.scan(body, jaxvcs.initial_state(p, cfg), jnp.arange(cfg.n_steps))[1]

    q_true, q_seen, q_newest = (np.asarray(a) for a in scan())
    samples = np.arange(0, cfg.n_steps, n)           # steps with a sample
    np.testing.assert_array_equal(q_newest[samples], q_true[samples])   # read at t_j
    for j, k in enumerate(samples):
        expected = q_true[samples[j - k_delay]] if j >= k_delay else q_true[0]
        np.testing.assert_array_equal(q_seen[k], expected)
    assert not np.array_equal(q_true[samples[5]], q_true[samples[5 - k_delay]])


@pytest.mark.slow
def test_batched_equals_looped_with_encoder_counts_varied():
    cfg = BASE.replace(control_period=2)
    p = params()
    sc = sample_scenarios("robustness", 3, seed=4)
    sc = sc._replace(encoder_counts=np.array([0.0, 4000.0, 300.0]))
    res = montecarlo.run_batch(p, sc, cfg, chunk_size=3)
    looped = [float(jaxvcs.rollout(p._replace(scenario=tree_astype(take(sc, i),
                                                                         jnp.float64)),
                                   cfg).cf) for i in range(3)]
    np.testing.assert_allclose(res.metrics["cf"], looped, rtol=1e-12)
    # quantization does change the result (the leaf is live, and traced)
    assert len(set(np.round(res.metrics["cf"], 12))) == 3


@pytest.mark.slow
def test_forward_derivative_through_the_sampled_loop_matches_finite_differences():
    cfg = BASE.replace(control_period=4, horizon=0.1, record="summary")
    p = params()

    def cf(gamma):
        g = jaxvcs.replace_named(p.gains, {"gamma": gamma})
        return jaxvcs.cost(p._replace(gains=g), cfg)

    g0 = jnp.asarray(float(jaxvcs.named_leaves(p.gains)["gamma"]))
    f = jax.jit(lambda g: jax.jvp(cf, (g,), (jnp.ones_like(g),)))
    val, der = f(g0)
    h = 1e-3 * float(g0)
    fd = (float(f(g0 + h)[0]) - float(f(g0 - h)[0])) / (2 * h)
    assert np.isfinite(der) and abs(float(der)) > 0
    np.testing.assert_allclose(float(der), fd, rtol=1e-5)


def test_bad_sampling_settings_are_refused():
    with pytest.raises(ValueError, match="control_delay"):
        jaxvcs.Config(control_delay=2)
    with pytest.raises(ValueError, match="control_period"):
        jaxvcs.Config(control_period=-1)
    with pytest.raises(ValueError, match="whole number"):
        period_steps(300.0, 1e-3)
    assert period_steps(500.0, 1e-3) == 2 and period_steps(200.0, 5e-4) == 10
    p = params()
    pq = p._replace(scenario=p.scenario._replace(encoder_counts=jnp.asarray(1000.0)))
    with pytest.raises(ValueError, match="encoder_counts"):
        jaxvcs.validate(pq, BASE, check_path=False)
    jaxvcs.validate(pq, BASE.replace(control_period=2), check_path=False)
