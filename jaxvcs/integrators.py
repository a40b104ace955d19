"""Fixed-step explicit integrators over pytrees.

``f(x, t) -> (x_dot, aux)``; each scheme returns ``(x_next, aux_at_t)`` where aux is what
the first stage (at t, on x) reported, so outputs are samples at the step's start.
Fixed steps keep a rollout a plain ``lax.scan`` (no adaptive control flow), which is
what batching and differentiating through it need. The step was chosen by the
convergence study in ``experiments/convergence.py`` (RK4 is the default).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def euler(f, x, t, dt):
    k1, aux = f(x, t)
    return _axpy(dt, k1, x), aux


def heun(f, x, t, dt):
    k1, aux = f(x, t)
    k2, _ = f(_axpy(dt, k1, x), t + dt)
    return jax.tree_util.tree_map(lambda xi, a, b: xi + 0.5 * dt * (a + b), x, k1, k2), aux


RK4_NODES = (0.0, 0.5, 0.5, 1.0)
RK4_WEIGHTS = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


def rk4(f, x, t, dt, carry: str = "packed"):
    """Classical RK4. The four stages run as a loop over one traced copy of f: the
    compiled program holds the right-hand side once, not four times (compile time; the
    unrolled form also compiled 1.5-2x slower under jacfwd / grad, PERFORMANCE.md).

    carry: how the stage loop carries the stage sum and slope.
      ``packed``: flat vectors. With a pytree of scalars (the closed loop's scalar form)
      every leaf is its own loop buffer and XLA copies each of them every stage (32 copy
      kernels per stage); one vector is one buffer: a single rollout ~2x faster.
      ``tree``: the pytree itself. Under vmap each leaf is a contiguous batch vector,
      while a packed (B, n) matrix is read with stride n: a batch ~3x faster
      (experiments/PERFORMANCE.md).
    """
    if carry == "tree":
        return _rk4_tree(f, x, t, dt)
    if carry != "packed":
        raise ValueError(f"rk4 carry = {carry!r}: must be 'packed' or 'tree'")
    flat_x, unravel_x = ravel_pytree(x)
    aux_shape = jax.eval_shape(lambda: f(x, t)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    flat_aux0, unravel_aux = ravel_pytree(aux0)
    nodes = jnp.asarray(RK4_NODES, jnp.result_type(t))
    weights = jnp.asarray(RK4_WEIGHTS, jnp.result_type(t))

    def stage(i, carry):
        acc, k_prev, aux_first = carry
        k, aux = f(unravel_x(flat_x + nodes[i] * dt * k_prev), t + nodes[i] * dt)
        k = ravel_pytree(k)[0]
        acc = acc + weights[i] * dt * k
        aux_first = jnp.where(i == 0, ravel_pytree(aux)[0], aux_first)
        return acc, k, aux_first

    acc, _, aux = jax.lax.fori_loop(0, 4, stage, (flat_x, jnp.zeros_like(flat_x), flat_aux0))
    return unravel_x(acc), unravel_aux(aux)


def _rk4_tree(f, x, t, dt):
    zeros = jax.tree_util.tree_map(jnp.zeros_like, x)
    aux_shape = jax.eval_shape(lambda: f(x, t)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    nodes = jnp.asarray(RK4_NODES, jnp.result_type(t))
    weights = jnp.asarray(RK4_WEIGHTS, jnp.result_type(t))

    def stage(i, carry):
        acc, k_prev, aux_first = carry
        k, aux = f(_axpy(nodes[i] * dt, k_prev, x), t + nodes[i] * dt)
        acc = _axpy(weights[i] * dt, k, acc)
        aux_first = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), aux, aux_first)
        return acc, k, aux_first

    x_next, _, aux = jax.lax.fori_loop(0, 4, stage, (x, zeros, aux0))
    return x_next, aux


SCHEMES = {"euler": euler, "heun": heun, "rk4": rk4}
