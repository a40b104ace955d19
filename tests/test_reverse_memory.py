"""jaxvcs.core.reverse_memory: the residual bytes of reverse mode from a trace, and the
warning past a budget (issue 28 item 4)."""

import warnings

import jax
import jax.numpy as jnp
import pytest

from jaxvcs.core.reverse_memory import check_reverse_memory, reverse_mode_bytes


def _loop(n_steps, checkpoint=False):
    def body(c, _):
        return c + jnp.sin(c) * jnp.exp(-c * c), None   # several residuals per step

    step = jax.checkpoint(body) if checkpoint else body

    def f(x):
        return jax.lax.scan(step, x, None, length=n_steps)[0].sum()
    return f


def test_bytes_grow_with_the_horizon_and_checkpoints_store_less():
    x = jnp.ones(100)
    a, b = reverse_mode_bytes(_loop(500), x), reverse_mode_bytes(_loop(1000), x)
    # per step at least one (100,) float64 residual; twice the steps, twice the bytes
    assert a >= 500 * 100 * 8
    assert b == pytest.approx(2 * a, rel=0.01)
    # a checkpointed step keeps only its input carry: one (100,) vector per step
    c = reverse_mode_bytes(_loop(1000, checkpoint=True), x)
    assert c < b and c == pytest.approx(1000 * 100 * 8, rel=0.01)


def test_warning_only_past_the_budget():
    x = jnp.ones(100)
    f = _loop(1000)
    n = reverse_mode_bytes(f, x)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_reverse_memory(f, x, budget_bytes=2 * n) == n
    with pytest.warns(UserWarning, match="jax.jacfwd.*checkpoint"):
        check_reverse_memory(f, x, budget_bytes=n / 2)
