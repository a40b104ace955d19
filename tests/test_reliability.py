"""One scenario of a batch of 64 diverges: 63 results intact and equal to their single
runs, the bad one flagged and left out of the statistics, the tuner's gradient finite."""

import pytest
import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from jaxvcs.studies import montecarlo
from jaxvcs.studies.scenarios import sample_scenarios, take
from tuning.objective import ObjectiveSpec, make_value_and_grad
from tuning.params import GainSpace

CFG = jaxvcs.Config(controller="legendre", horizon=0.3, record="summary")
BAD = 17


@functools.lru_cache(maxsize=None)
def batch():
    template = jaxvcs.paper_params(CFG)
    sc = sample_scenarios("robustness", 64, seed=5)
    # L / 1000: the electrical mode is far beyond RK4's stability limit at 1 ms.
    l_scale = np.array(sc.l_scale)
    l_scale[BAD] = 1e-3
    sc = sc._replace(l_scale=l_scale)
    return template, sc


@pytest.mark.slow
def test_one_diverging_scenario_in_64_is_flagged_and_the_rest_intact():
    template, sc = batch()
    res = montecarlo.run_batch(template, sc, CFG, chunk_size=64)
    failed = np.asarray(res.failed)
    assert failed[BAD] and failed.sum() == 1
    for i in range(64):
        if i == BAD:
            continue
        single = jaxvcs.rollout(template._replace(
            scenario=jax.tree_util.tree_map(jnp.asarray, take(sc, i))), CFG)
        np.testing.assert_allclose(res.metrics["cf"][i], float(single.cf), rtol=1e-10)
        np.testing.assert_allclose(res.metrics["v_cmd_peak"][i],
                                   float(single.stats.v_cmd_peak), rtol=1e-10)
    summary = res.summary
    assert summary["n_failed"] == 1
    good = np.delete(np.asarray(res.metrics["cf"]), BAD)
    np.testing.assert_allclose(summary["cf"]["mean"], good.mean(), rtol=1e-12)
    assert np.isfinite(summary["cf"]["worst"])


@pytest.mark.slow
def test_the_tuner_gradient_stays_finite_with_a_diverging_scenario():
    template, sc = batch()
    space = GainSpace.for_controller("legendre")
    vg = make_value_and_grad(space, template, CFG, ObjectiveSpec(v_target=40.0), "forward")
    z = jnp.asarray(space.encode(template.gains))
    loss, grad, aux = vg(z, jax.tree_util.tree_map(jnp.asarray, sc))
    assert int(aux["n_failed"]) == 1
    assert np.isfinite(float(loss)) and np.all(np.isfinite(np.asarray(grad)))
    assert np.any(np.asarray(grad) != 0.0)
