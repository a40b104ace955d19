"""Concrete values to JAX arrays without a compiled conversion.

``jnp.asarray(x, dtype)`` of a NumPy array (or of Python numbers with a dtype) runs a
one-op XLA program (``convert_element_type`` / ``stage``), compiled once per process for
each shape; with the compile cache on, a warm run still lowers each and reads it from the
cache: ~20 ms apiece, 15 of them ~0.3 s of a warm ``jaxvcs montecarlo`` on the Panda.
:func:`host_array` converts with NumPy and transfers the result: the same array (dtype,
bits, no weak type, uncommitted on the default device), no program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def host_array(value, dtype=None) -> jax.Array:
    """``jnp.asarray(value, dtype)``, converted on the host where value is concrete: a
    NumPy array, or with ``dtype`` any NumPy-convertible value (nested lists, numbers).
    The dtype is canonicalized as JAX does (float64 -> float32 without x64); IEEE
    round-to-nearest on both paths, so the bits are jnp.asarray's. A JAX array (traced
    or not), and a Python number without dtype (JAX makes it weakly typed), take
    jnp.asarray itself."""
    if isinstance(value, jax.Array) or (dtype is None and not isinstance(value, np.ndarray)):
        return jnp.asarray(value, dtype)
    a = np.asarray(value, dtype)
    return jax.device_put(a.astype(jax.dtypes.canonicalize_dtype(a.dtype), copy=False))


__all__ = ["host_array"]
