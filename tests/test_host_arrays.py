"""jaxvcs.core.host_arrays.host_array: the array jnp.asarray gives (dtype, weak type, bits),
converted on the host without a compiled conversion program."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvcs.core.host_arrays import host_array

CASES = [
    (np.array([0.1, 1 / 3, -np.pi, 1e-30, 3e38]), jnp.float32),
    (np.array([0.1, 1 / 3, -np.pi]), float),
    (np.arange(12.0).reshape(3, 4) / 7, None),
    (np.array(2.5), float),
    (2.5, float),
    ([[1, 2], [3, 4]], float),
    (np.array([1, 2, 3]), None),
    (np.array([True, False]), None),
]


@pytest.mark.parametrize("value, dtype", CASES)
def test_host_array_is_jnp_asarray(value, dtype):
    want = jnp.asarray(value, dtype)
    got = host_array(value, dtype)
    assert isinstance(got, jax.Array)
    assert got.dtype == want.dtype and got.shape == want.shape
    assert got.weak_type == want.weak_type
    assert got.committed == want.committed
    assert np.asarray(got).tobytes() == np.asarray(want).tobytes()


def test_host_array_leaves_weak_numbers_and_traced_values_to_jnp():
    assert host_array(2.5).weak_type and jnp.asarray(2.5).weak_type
    out = jax.jit(lambda x: host_array(x, jnp.float32) * 2)(np.float32(3.0))
    assert float(out) == 6.0


def test_host_array_compiles_nothing():
    from jax._src.interpreters import pxla
    calls = []
    lower = pxla.lower_sharding_computation

    def counted(*args, **kwargs):
        calls.append(args)
        return lower(*args, **kwargs)
    pxla.lower_sharding_computation = counted
    try:
        host_array(np.linspace(0.0, 1.0, 13).reshape(13, 1), jnp.float32)
        assert not calls
        jnp.asarray(np.linspace(0.0, 1.0, 17).reshape(17, 1), jnp.float32)
        assert calls, "the check must see jnp.asarray's conversion program"
    finally:
        pxla.lower_sharding_computation = lower
