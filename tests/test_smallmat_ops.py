"""The scalar form's arithmetic (jaxvcs.model.smallmat smul / sadd / ssub / sneg) traces
the same equations as Python's operators on JAX values, and folds Python constants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvcs.model.smallmat import sadd, smul, sneg, ssub

OPS = [(smul, lambda a, b: a * b), (sadd, lambda a, b: a + b), (ssub, lambda a, b: a - b)]


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("ours,python", OPS)
def test_same_jaxpr_as_the_operators(ours, python, dtype):
    x = jnp.asarray([0.5, -2.0], dtype)
    for args in [(x, x), (x[0], x[1]), (x, 3.0), (2.5, x), (x, np.float64(1.5))]:
        mine = jax.make_jaxpr(ours)(*args) if not isinstance(args[0], float) else \
            jax.make_jaxpr(lambda b: ours(args[0], b))(args[1])
        theirs = jax.make_jaxpr(python)(*args) if not isinstance(args[0], float) else \
            jax.make_jaxpr(lambda b: python(args[0], b))(args[1])
        assert str(mine) == str(theirs), args
        np.testing.assert_array_equal(np.asarray(ours(*args)), np.asarray(python(*args)))


def test_neg_and_folding():
    x = jnp.asarray([0.5, -2.0])
    assert str(jax.make_jaxpr(sneg)(x)) == str(jax.make_jaxpr(lambda a: -a)(x))
    assert smul(0.0, x) == 0.0 and smul(x, 1.0) is x and sadd(0.0, x) is x
    assert ssub(x, 0.0) is x and sneg(0.0) == 0.0
    np.testing.assert_array_equal(np.asarray(smul(x, -1.0)), -np.asarray(x))
    # mixed precision falls back to the operators' promotion
    y = jnp.asarray([1.0, 2.0], jnp.float32)
    assert smul(x, y).dtype == (x * y).dtype
