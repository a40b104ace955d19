"""The scalar-form boundary: arrays <-> the hot path's lists of scalars, in one place.

The closed loop's hot path is written on scalars (:mod:`jaxvcs.model.smallmat`): a vector
is a Python list of scalars (:data:`SVec`), a matrix a list of rows (:data:`SMat`). Under
``jax.vmap`` every scalar is then one batch-long vector and XLA fuses whole expressions
into a few elementwise kernels (measured, experiments/PERFORMANCE.md). A Python number in
a list is a constant known at trace time (a structural zero, the identity's one), folded
by the scalar arithmetic. Arrays are built only at the public boundaries.

    to_sf(tree)            arrays -> scalar form, leaf by leaf ((n,) -> SVec)
    from_sf(tree, dtype)   scalar form -> arrays (each SVec / SMat stacked)

to_list / from_list / as_scalar are the same conversions for one value.
"""

from __future__ import annotations

from typing import Any, Union

import jax
import jax.numpy as jnp

Scalar = Union[jax.Array, float]
"""One entry of the scalar form: a 0-d JAX value, or a Python float (a trace-time constant)."""
SVec = list    # list[Scalar]: an (n,) vector in scalar form
SMat = list    # list[SVec]: an (m, n) matrix in scalar form, a list of m rows


def _is_number(x) -> bool:
    return isinstance(x, (int, float))


def _is_list(x) -> bool:
    return isinstance(x, list)


def to_list(x) -> SVec | SMat:
    """(n,) array -> list of n scalars; (m, n) -> list of m rows."""
    if x.ndim == 1:
        return [x[i] for i in range(x.shape[0])]
    if x.ndim == 2:
        return [[x[i, j] for j in range(x.shape[1])] for i in range(x.shape[0])]
    raise ValueError(f"to_list: expected a vector or a matrix, got shape {x.shape}")


def from_list(v: SVec | SMat, dtype) -> jax.Array:
    """Inverse of :func:`to_list` (Python numbers become constants of dtype)."""
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], (list, tuple)):
        return jnp.stack([from_list(row, dtype) for row in v])
    return jnp.stack([as_scalar(s, dtype) for s in v])


def as_scalar(s: Scalar, dtype) -> jax.Array:
    """A list entry as an array (a folded Python constant becomes a 0-d array of dtype)."""
    if isinstance(s, (int, float)):
        return jnp.asarray(s, dtype)
    return jnp.asarray(s)


def to_sf(tree: Any, dtype=None, *, matrices: bool = False) -> Any:
    """A pytree in scalar form, leaf by leaf.

    An (n,) array leaf becomes an :data:`SVec` (with ``matrices=True`` an (m, n) array an
    :data:`SMat` too); other array leaves (0-d, and matrices by default) stay arrays; a
    Python number stays a Python number (a trace-time constant); a list already in scalar
    form stays a list. ``dtype``: None keeps the Python-number constants; a dtype turns every
    one of them (inside lists too) into a 0-d array of that dtype (:func:`as_scalar`), which
    is what the carry of a ``lax`` loop needs. Pure; changes no arithmetic (slices only).
    """
    ranks = (1, 2) if matrices else (1,)

    def leaf(x):
        if _is_list(x):
            return x if dtype is None else [
                [as_scalar(s, dtype) for s in r] if _is_list(r) else as_scalar(r, dtype)
                for r in x]
        if _is_number(x):
            return x if dtype is None else as_scalar(x, dtype)
        x = jnp.asarray(x)
        return to_list(x) if x.ndim in ranks else x

    return jax.tree_util.tree_map(leaf, tree, is_leaf=_is_list)


def from_sf(tree: Any, dtype=None, *, like: Any = None) -> Any:
    """The arrays of a scalar-form pytree: each :data:`SVec` / :data:`SMat` leaf stacked into
    one (n,) / (m, n) array (:func:`from_list`: its Python-number entries become constants
    of ``dtype``; None: JAX's default); every other leaf unchanged. ``like``: instead of
    one dtype, an array pytree with one leaf per list of ``tree``, each list taking its
    leaf's dtype (e.g. the state the scalar form was made from)."""
    if like is not None:
        return jax.tree_util.tree_map(
            lambda ref, v: from_list(v, jnp.result_type(ref)) if _is_list(v) else v,
            like, tree)
    return jax.tree_util.tree_map(lambda v: from_list(v, dtype) if _is_list(v) else v,
                                  tree, is_leaf=_is_list)


__all__ = ["SMat", "SVec", "Scalar", "as_scalar", "from_list", "from_sf", "to_list", "to_sf"]
