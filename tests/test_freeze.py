"""A failing scenario freezes at a divergence bound: its Cf is NaN with the flag, and the
gradient of a batch objective that contains it is finite and equal to the gradient over
the others, in reverse and in forward mode (issue 15, finding 6).

Euler steps and a 0.1 s horizon keep compilation small; one jitted gradient per mode
serves both batches (same shapes: the failing scenario is replaced, not removed).
"""

import pytest
import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from jaxvcs.sim.freeze import FAILED_DIVERGED
from jaxvcs.studies.scenarios import sample_scenarios

CFG = jaxvcs.Config(controller="legendre", horizon=0.1, integrator="euler",
                    record="summary", stage_carry="tree")
N, BAD, DUP = 100, 37, 0   # 1 % failing: scenario BAD has L 20x too small
NAMES = ("gamma", "k1", "lam")


TEMPLATE = jaxvcs.paper_params(CFG)


def template():
    return TEMPLATE


def batches():
    sc = sample_scenarios("robustness", N, seed=11)
    l_scale = np.array(sc.l_scale)
    l_scale[BAD] = 0.05          # Euler's limit 2 L/R is then 0.08 ms < dt = 1 ms
    failing = sc._replace(l_scale=l_scale)
    # the same batch with BAD replaced by a copy of scenario DUP, weighted 0 below
    clean = jax.tree_util.tree_map(lambda x: np.array(x), sc)
    for f in clean._fields:
        getattr(clean, f)[BAD] = getattr(clean, f)[DUP]
    to_dev = functools.partial(jax.tree_util.tree_map, jnp.asarray)
    return to_dev(failing), to_dev(clean)


def batch_loss(theta, scenarios, weights):
    """(1/N) sum_i w_i Cf_i over the scenarios that did not freeze (a frozen one: 0)."""
    p = template()
    gains = jaxvcs.replace_named(p.gains, {n: theta[i] for i, n in enumerate(NAMES)})
    r = jax.vmap(lambda s: jaxvcs.rollout(p._replace(gains=gains, scenario=s), CFG,
                                          checkpoint_segment=10))(scenarios)
    cf = jnp.where(r.stats.failed > 0, 0.0, r.cf)
    return jnp.sum(weights * cf) / N, r.stats.failed


@pytest.mark.slow
def test_gradient_with_one_percent_failing_is_finite_and_that_of_the_others():
    failing, clean = batches()
    theta = jnp.asarray([float(jaxvcs.named_leaves(template().gains)[n]) for n in NAMES])
    ones = jnp.ones(N)
    w_clean = ones.at[BAD].set(0.0)      # the copy of DUP does not count
    reverse = jax.jit(jax.grad(batch_loss, has_aux=True))
    forward = jax.jit(jax.jacfwd(batch_loss, has_aux=True))

    g_rev, failed = reverse(theta, failing, ones)
    assert np.flatnonzero(np.asarray(failed)).tolist() == [BAD]
    assert float(failed[BAD]) == FAILED_DIVERGED
    g_rev_ref, failed_ref = reverse(theta, clean, w_clean)
    assert not np.any(np.asarray(failed_ref))
    assert np.all(np.isfinite(np.asarray(g_rev))) and np.any(np.asarray(g_rev) != 0)
    # the gradient of (1/N) sum over the 99 others, computed without any failure
    np.testing.assert_allclose(g_rev, g_rev_ref, rtol=1e-10, atol=0)

    g_fwd, _ = forward(theta, failing, ones)
    assert np.all(np.isfinite(np.asarray(g_fwd)))
    np.testing.assert_allclose(g_fwd, g_rev_ref, rtol=1e-8, atol=0)
    # as the gradient of the mean over the others: scaled by N / (N - 1)
    mean_others = np.asarray(g_rev) * N / (N - 1)
    assert np.all(np.isfinite(mean_others))


def test_the_frozen_scenario_reports_nan_cf_and_stops_early():
    failing, _ = batches()
    p = template()
    s = jax.tree_util.tree_map(lambda x: x[BAD], failing)
    r = jaxvcs.rollout(p._replace(scenario=s), CFG)
    assert float(r.stats.failed) == FAILED_DIVERGED and np.isnan(float(r.cf))
    # frozen inside the bound: the kept state is finite and the current bounded
    limit = CFG.divergence_current * float(p.motors.v_max[0]) / (
        float(p.motors.R[0]) * float(s.r_scale))
    assert np.all(np.abs(np.asarray(r.final_state.ia)) <= limit)
    assert np.isfinite(float(r.final_state.cf)) and float(r.stats.fail_time) < CFG.horizon
