"""The optimal-control lower bound: the open-loop plant, its gradient, and the bound itself.

Short horizons (0.1-0.3 s): the paper's transient is where Cf is spent, and what is
tested (the plant reproduces the closed loop, the bound is below every controller) holds
on any horizon.
"""

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import optimal_control as oc
from open_loop_replay import assert_open_loop_replays

HORIZON = 0.3
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@functools.lru_cache(maxsize=None)
def bound():
    cfg = jaxvcs.Config(controller="none", horizon=HORIZON)
    # a few iterations suffice: the test is the ordering, which holds with a wide margin
    return oc.solve_bound(jaxvcs.paper_params(cfg), cfg, iterations=15, window=None,
                          smoothing=(1e-3, 1e-6))


def _tuned_gains(name):
    """Gains the tuner returned, as committed in results/ (k0 ... gamma), by name."""
    with open(os.path.join(ROOT, "results", name), encoding="utf-8") as f:
        return json.load(f)["tuner"]["gains_best"]


def _gains_for(controller, values):
    """The controller's own gains with the named values it has (the conventional law
    has no gamma: it ignored it before the gains were per controller, too)."""
    names = jaxvcs.leaf_names(jaxvcs.paper_gains(controller))
    return jaxvcs.paper_gains(controller, **{k: v for k, v in values.items() if k in names})


def test_open_loop_plant_fed_the_closed_loop_voltages_reproduces_it():
    cfg = jaxvcs.Config(controller="legendre", horizon=HORIZON)
    params = jaxvcs.paper_params(cfg)
    r, sim = assert_open_loop_replays(params, cfg)   # tests/open_loop_replay.py
    tr = r.trajectory
    # and the same identity in array form: the plant's derivative at the start
    x0 = oc.PlantState(q=tr.q[0], qd=tr.qd[0], ia=tr.ia[0], cf=jnp.zeros(()))
    d = oc.plant_derivatives(params, x0, 0.0, tr.v[0], jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(d.ia), np.asarray(tr.ia_dot[0]), rtol=1e-12)


@pytest.mark.slow
def test_bound_objective_gradient_matches_finite_differences():
    cfg = jaxvcs.Config(controller="none", horizon=0.1)
    f = oc.bound_objective(jaxvcs.paper_params(cfg), cfg)
    shape = (oc.n_knots(cfg, 0.005), 3)
    u = jnp.asarray(np.random.default_rng(0).normal(0.0, 5.0, shape))
    eps = jnp.asarray(1e-4)
    vg = jax.jit(jax.value_and_grad(f))
    val = jax.jit(f)
    _, g = vg(u, eps)
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = jnp.asarray(rng.standard_normal(shape))
        h = 1e-4
        fd = (float(val(u + h * d, eps)) - float(val(u - h * d, eps))) / (2 * h)
        np.testing.assert_allclose(float(jnp.sum(g * d)), fd, rtol=1e-6)


@pytest.mark.slow
def test_bound_signal_is_admissible_and_its_replay_gives_its_cf():
    b = bound()
    assert np.max(np.abs(b.v)) <= 40.0
    assert abs(b.cf - b.cf_policy) <= 1e-12 * b.cf
    assert b.cf < b.start_cf        # the optimizer improved on the exact-model controller


@pytest.mark.parametrize("controller", ["conventional", "legendre", "none", "adaptive_jacobian"])
@pytest.mark.slow
def test_bound_is_below_every_controller(controller):
    b = bound()
    cfg = jaxvcs.Config(controller=controller, horizon=HORIZON)
    gain_sets = dict(paper={}, tuned=_tuned_gains("tune.json"),
                     tuned_neighbourhood=_tuned_gains("tune_paper.json"),
                     aggressive=dict(k0=150.0))   # saturates at the start
    gain_sets = {k: _gains_for(controller, v) for k, v in gain_sets.items()}
    for name, gains in gain_sets.items():
        r = jaxvcs.rollout(jaxvcs.paper_params(cfg, gains=gains), cfg)
        assert float(r.cf) > b.cf, (name, float(r.cf), b.cf)
