"""The scalar-form boundary (jaxvcs.model.scalar_form): to_sf / from_sf are inverse, keep
trace-time constants, make lax-carry values with a dtype, and change no value."""
import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.model.scalar_form import as_scalar, from_list, from_sf, to_list, to_sf


def test_vectors_become_lists_and_back():
    tree = dict(v=jnp.arange(3.0), s=jnp.asarray(2.0), m=jnp.ones((2, 3)), none=None)
    sf = to_sf(tree)
    assert isinstance(sf["v"], list) and len(sf["v"]) == 3
    assert sf["s"].shape == () and sf["m"].shape == (2, 3)   # 0-d and matrices stay
    back = from_sf(sf)
    for k in ("v", "s", "m"):
        np.testing.assert_array_equal(back[k], tree[k])
    assert back["none"] is None


def test_matrices_become_rows():
    m = jnp.arange(6.0).reshape(2, 3)
    sf = to_sf((m, jnp.arange(2.0)), matrices=True)
    assert isinstance(sf[0], list) and isinstance(sf[0][0], list) and len(sf[0][0]) == 3
    back = from_sf(sf, jnp.float32)
    np.testing.assert_array_equal(back[0], m)
    assert back[0].dtype == m.dtype   # traced entries keep their dtype (only constants take it)


def test_python_constants_kept_or_made_values():
    sf = ([0.0, jnp.asarray(1.5)], 1.0)
    assert isinstance(to_sf(sf)[0][0], float) and isinstance(to_sf(sf)[1], float)
    typed = to_sf(sf, jnp.float32)
    assert isinstance(typed[0][0], jax.Array) and typed[0][0].dtype == jnp.float32
    assert typed[0][1] is sf[0][1]   # a traced value is not cast
    assert typed[1].dtype == jnp.float32 and typed[1].shape == ()
    # the folded zero becomes a constant of the dtype when stacked
    np.testing.assert_array_equal(from_sf(([0.0, 1.5],), jnp.float32)[0], [0.0, 1.5])
    assert from_sf(([0.0, 1.5],), jnp.float32)[0].dtype == jnp.float32


def test_like_gives_each_list_its_dtype():
    like = (jnp.zeros(2, jnp.float32), jnp.zeros(2, jnp.int32))
    out = from_sf(([1.0, 2.0], [3, 4]), like=like)
    assert out[0].dtype == jnp.float32 and out[1].dtype == jnp.int32


def test_leaf_converters_and_jit():
    x = jnp.asarray([1.0, -2.0, 3.0])
    assert from_list(to_list(x), x.dtype).tolist() == x.tolist()
    assert as_scalar(2, jnp.float32).dtype == jnp.float32
    f = jax.jit(lambda t: from_sf(jax.tree_util.tree_map(lambda a: a * 2, to_sf(t))))
    np.testing.assert_array_equal(f((x, x[0]))[0], 2 * x)
