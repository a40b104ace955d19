"""jaxvcs.core.loop_seed: seeding a loop's carry changes no number, in value or derivative,
and gives every seeded leaf the dependence the transforms look for."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.loop_seed import exact_zero, seeded


def _bits(x):
    return np.asarray(x, np.float64).view(np.int64)


def test_seeded_leaves_keep_their_bits_signed_zeros_and_non_finite_included():
    carry = dict(a=jnp.array([-0.0, 0.0, 1.5, -2.25, jnp.inf, -jnp.inf], jnp.float64),
                 b=jnp.array(jnp.nan, jnp.float64), k=jnp.array(3, jnp.int32))
    # an infinite / NaN source must not turn the seed into NaN
    source = dict(g=jnp.array([1.0, jnp.inf]), h=jnp.array(jnp.nan), i=jnp.array(-7.0))
    out = seeded(carry, source)
    np.testing.assert_array_equal(_bits(out["a"]), _bits(carry["a"]))
    assert np.isnan(out["b"])
    assert out["k"].dtype == jnp.int32 and int(out["k"]) == 3
    z = exact_zero(source)
    assert float(z) == 0.0 and not np.signbit(float(z))


def test_keep_false_leaves_are_returned_unchanged_and_get_no_tangent():
    def f(g):
        c = seeded(dict(x=jnp.zeros(()), flag=jnp.zeros(())), g,
                   keep=dict(x=True, flag=False))
        return c

    _, tangents = jax.jvp(f, (jnp.array(2.0),), (jnp.array(1.0),))
    # both tangents are zero in value; the seeded one exists, the kept one is symbolic
    assert float(tangents["x"]) == 0.0 and float(tangents["flag"]) == 0.0
    jaxpr = jax.make_jaxpr(lambda g, t: jax.jvp(f, (g,), (t,)))(2.0, 1.0)
    assert "sub" in str(jaxpr)


def _scan_sum(g, seed):
    """x_{k+1} = x_k + g sin(x_k + g) from x_0 = 0 (x_0 does not depend on g)."""
    x0 = jnp.zeros((), g.dtype)
    if seed:
        x0 = seeded(x0, g)

    def body(x, _):
        return x + g * jnp.sin(x + g), None

    return jax.lax.scan(body, x0, None, length=20)[0]


def test_a_seeded_scan_has_the_same_value_and_derivatives():
    g = jnp.array(0.3, jnp.float64)
    for seed in (False, True):
        assert _bits(_scan_sum(g, seed)) == _bits(_scan_sum(g, False))
    d_plain = jax.jacfwd(lambda v: _scan_sum(v, False))(g)
    d_seed = jax.jacfwd(lambda v: _scan_sum(v, True))(g)
    assert _bits(d_seed) == _bits(d_plain)
    r_seed = jax.grad(lambda v: _scan_sum(v, True))(g)
    np.testing.assert_allclose(r_seed, d_plain, rtol=1e-14)
    # and the derivative is the finite difference's
    h = 1e-6
    fd = (_scan_sum(g + h, False) - _scan_sum(g - h, False)) / (2 * h)
    np.testing.assert_allclose(d_seed, fd, rtol=1e-7)


def test_a_batched_seeded_scan_equals_the_loop_over_its_members():
    gs = jnp.linspace(0.1, 0.9, 5)
    batched = jax.vmap(lambda v: _scan_sum(v, True))(gs)
    looped = jnp.stack([_scan_sum(v, False) for v in gs])
    np.testing.assert_array_equal(_bits(batched), _bits(looped))
