"""jaxvcs.plant_step's stage layout (jaxvcs.sim.vmap_layout): with the default
Config.stage_carry = 'auto' it takes the packed layout alone and the tree layout under
vmap, also inside a scanned loop; the results equal both explicit layouts' and the
looped ones, and grad through the vmapped loop and jacfwd match finite differences."""

import pytest
import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from jaxvcs.studies.scenarios import sample_scenarios

CFG = jaxvcs.Config(horizon=0.02)
CFGS = {c.stage_carry: c for c in (CFG, CFG.replace(stage_carry="packed"),
                                   CFG.replace(stage_carry="tree"))}
P = jaxvcs.paper_params(CFG)
SC = jax.tree_util.tree_map(jnp.asarray, sample_scenarios("robustness", 3, seed=0))


def roll(p, cfg, gain):
    s0 = jaxvcs.PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3))
    v = gain * jnp.asarray([2.0, -1.0, 0.5])
    body = lambda s, k: (jaxvcs.plant_step(p, s, v, k * cfg.dt, cfg), None)
    return jax.lax.scan(body, s0, jnp.arange(cfg.n_steps))[0].q


def batch(cfg, gain):
    return jax.vmap(lambda s: roll(P._replace(scenario=s), cfg, gain))(SC)


# one compiled program each, shared by the tests
ONE = {k: jax.jit(lambda p, a, c=c: roll(p, c, a)) for k, c in CFGS.items()}
MANY = {k: jax.jit(lambda a, c=c: batch(c, a)) for k, c in CFGS.items()}


@pytest.mark.slow
def test_auto_equals_both_layouts_alone_and_batched():
    one = {k: f(P, 1.0) for k, f in ONE.items()}
    np.testing.assert_allclose(one["auto"], one["packed"], rtol=1e-13, atol=0)
    np.testing.assert_allclose(one["auto"], one["tree"], rtol=1e-13, atol=0)
    many = {k: f(1.0) for k, f in MANY.items()}
    np.testing.assert_allclose(many["auto"], many["tree"], rtol=1e-13, atol=0)
    np.testing.assert_allclose(many["auto"], many["packed"], rtol=1e-13, atol=0)
    looped = np.stack([np.asarray(ONE["auto"](P._replace(scenario=jax.tree_util.tree_map(
        lambda x: x[i], SC)), 1.0)) for i in range(3)])
    np.testing.assert_allclose(many["auto"], looped, rtol=1e-13, atol=0)


@pytest.mark.slow
def test_auto_takes_the_tree_layout_under_vmap():
    """The batched program of 'auto' is the explicit tree layout's, not the packed one's
    (the packed carry is one (B, n) buffer: it concatenates the state scalars)."""
    text = {k: f.lower(1.0).as_text() for k, f in MANY.items()}
    count = lambda t: t.count("stablehlo.concatenate")
    assert count(text["auto"]) == count(text["tree"]) < count(text["packed"])


@pytest.mark.slow
def test_derivatives_through_auto_match_finite_differences():
    h = 1e-4
    g = jax.jit(jax.grad(lambda a: batch(CFG, a).sum()))(1.0)
    fd = (MANY["auto"](1.0 + h).sum() - MANY["auto"](1.0 - h).sum()) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    jf = jax.jit(jax.jacfwd(lambda a: roll(P, CFG, a)))(1.0)
    fd = (ONE["auto"](P, 1.0 + h) - ONE["auto"](P, 1.0 - h)) / (2 * h)
    np.testing.assert_allclose(jf, fd, rtol=1e-6, atol=1e-12)
