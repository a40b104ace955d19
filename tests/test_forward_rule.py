"""jaxvcs.core.forward_rule: reverse mode of a few inputs by forward mode.

Every derivative of the wrapped function equals the plain function's (a toy with known
derivatives, then jaxvcs.cost of the SCARA's gains against its own directional
derivative); the forward Jacobian is taken only under linearization and up to the stated
number of live scalars; and what reverse mode keeps for the backward pass no longer
grows with the horizon (jaxvcs.core.reverse_memory counts it from a trace)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.core import forward_rule
from jaxvcs.core.forward_rule import forward_jacobian_rule
from jaxvcs.core.named import leaf_names, named_leaves, replace_named
from jaxvcs.core.reverse_memory import reverse_mode_bytes


def toy(a, b):
    """a: (3,), b: {"s": scalar, "n": int}; two outputs."""
    return {"y": jnp.sum(a ** 3) * b["s"] + jnp.sin(b["s"]), "z": a * b["s"] ** 2 + b["n"]}


A = jnp.asarray([0.3, -1.2, 2.0])
B = {"s": jnp.asarray(0.7), "n": jnp.asarray(2)}


@pytest.mark.parametrize("limit", [32, 2])   # 2: a's 3 scalars take the plain path
@pytest.mark.slow
def test_every_mode_equals_the_plain_functions(limit):
    f = forward_jacobian_rule(toy, limit)

    def y(fun):
        return lambda a, s: fun(a, {"s": s, "n": B["n"]})["y"]

    for mode in (jax.grad, jax.jacrev, jax.jacfwd, jax.hessian):
        for argnums in (0, 1, (0, 1)):
            got = mode(y(f), argnums=argnums)(A, B["s"])
            want = mode(y(toy), argnums=argnums)(A, B["s"])
            jax.tree_util.tree_map(lambda g, w: np.testing.assert_allclose(
                g, w, rtol=1e-13, atol=1e-15), got, want)
    # analytic: d y / d a = 3 a^2 s
    np.testing.assert_allclose(jax.grad(y(f))(A, B["s"]), 3 * A ** 2 * B["s"], rtol=1e-14)
    # a vector output through vjp, jvp, linearize, vmap(grad), jit(grad)
    ct = {"y": jnp.asarray(1.5), "z": jnp.asarray([1.0, -2.0, 0.5])}
    (_, vf), (_, vt) = jax.vjp(f, A, B), jax.vjp(toy, A, B)
    np.testing.assert_allclose(vf(ct)[0], vt(ct)[0], rtol=1e-13)
    np.testing.assert_allclose(vf(ct)[1]["s"], vt(ct)[1]["s"], rtol=1e-13)
    tan = (A * 0.1, {"s": jnp.asarray(0.2), "n": np.zeros((), jax.dtypes.float0)})
    for got, want in zip(jax.jvp(f, (A, B), tan), jax.jvp(toy, (A, B), tan)):
        jax.tree_util.tree_map(lambda g, w: np.testing.assert_allclose(g, w, rtol=1e-13),
                               got, want)
    batch = jnp.stack([A, 2 * A])
    np.testing.assert_allclose(jax.vmap(jax.grad(y(f)), (0, None))(batch, B["s"]),
                               jax.vmap(jax.grad(y(toy)), (0, None))(batch, B["s"]),
                               rtol=1e-13)
    np.testing.assert_allclose(jax.jit(jax.grad(y(f)))(A, B["s"]),
                               jax.grad(y(toy))(A, B["s"]), rtol=1e-13)


def test_the_forward_jacobian_is_taken_only_under_linearization(monkeypatch):
    calls = []
    real = jax.jacfwd
    monkeypatch.setattr(forward_rule.jax, "jacfwd",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    f = forward_jacobian_rule(lambda a: jnp.sum(jnp.cos(a)))
    jax.jvp(f, (A,), (A,))
    assert calls == []            # one direction: one tangent pass
    jax.grad(f)(A)
    assert calls == [1]
    calls.clear()
    forward_jacobian_rule(lambda a: jnp.sum(jnp.cos(a)), 2)   # 3 scalars > 2: plain
    jax.grad(forward_jacobian_rule(lambda a: jnp.sum(jnp.cos(a)), 2))(A)
    assert calls == []
    assert forward_jacobian_rule(toy, 0) is toy
    with pytest.raises(ValueError, match="max_scalars"):
        forward_jacobian_rule(toy, -1)


def _scara(horizon):
    """Cf of the SCARA's Legendre loop (RK4, 1 ms) as a function of every gain."""
    cfg = jaxvcs.Config(controller="legendre", horizon=horizon, record="summary")
    tpl = jaxvcs.paper_params(cfg, dtype=jnp.float64)
    names = leaf_names(tpl.gains)
    g0 = jnp.stack([jnp.asarray(named_leaves(tpl.gains)[n], jnp.float64) for n in names])

    def cf(gv, **kw):
        p = tpl._replace(gains=replace_named(tpl.gains, dict(zip(names, gv))))
        return jaxvcs.cost(p, cfg, **kw)
    return cfg, g0, cf


@pytest.mark.slow
def test_cost_gradient_equals_the_directional_derivative_and_stores_no_horizon():
    """<jax.grad(cost), v> equals the cost's own forward-mode derivative along a random
    direction v over every gain (one jvp, the rule's plain branch, not its forward
    Jacobian): an identity that fails for any wrong component. Checkpointed reverse mode
    itself meets the same identity in tests/test_performance_options.py; compiling it
    here too cost ~20 s of the suite."""
    cfg, g0, cf = _scara(0.05)
    grad = np.asarray(jax.jit(jax.grad(cf))(g0))
    v = jnp.asarray(np.random.default_rng(1).normal(size=g0.shape)) * g0
    _, directional = jax.jit(lambda g: jax.jvp(cf, (g,), (v,)))(g0)
    assert np.count_nonzero(grad) >= 5   # the gains move Cf: the comparison can fail
    np.testing.assert_allclose(grad @ np.asarray(v), float(directional), rtol=1e-10)
    # what jax.grad keeps for its backward pass: the Jacobian, at any horizon; plain
    # reverse mode keeps every step's intermediates
    kept = [reverse_mode_bytes(_scara(h)[2], g0) for h in (0.05, 0.1)]
    plain = reverse_mode_bytes(lambda g: cf(g, forward_max=0), g0)
    assert kept[0] == kept[1] <= 8 * g0.size * 4
    assert plain > 100 * kept[0]
