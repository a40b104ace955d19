"""Give a loop's initial carry the dependence its later carries have, so that JAX's
transforms trace the loop's body once instead of two or three times.

``jax.jvp`` (so ``jax.jacfwd``) and ``jax.vmap`` of a ``lax.scan`` learn which carries
have a tangent / a batch axis by a fixpoint: they transform the body with the pattern of
the initial carry and again whenever an output carry gained a tangent or an axis its
input lacked. The closed loop starts at rest with zero current, so its initial plant
state does not depend on the gains: under ``jacfwd`` the whole step (kinematics,
dynamics, the law, the adaptation) was transformed three times, and the integrator's
stage loop inside it again at each pass. For the Panda's pose task that tracing took
34 s of the 94 s a ``jax.jit(jax.jacfwd(cost))`` first call cost (the rest is XLA's
compile; experiments/compile_scaling.py, PERFORMANCE.md "Compile time against the arm").

:func:`seeded` subtracts an exact zero computed from the loop's inputs from each chosen
leaf: ``c - 0.0 == c`` bit for bit for every float (signed zeros, infinities and NaN
included), so no number changes, but the leaf now depends on every input the loop
depends on. The transforms then find the final pattern on their first pass. A leaf that
truly never gains a tangent (a step counter, a failure flag, a time stamp) should not be
seeded: its tangent would then be carried as zeros (larger program, same numbers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


# Seeding on (the default). False only to measure what it saves
# (experiments/loop_seed_speed.py); read at trace time.
SEED_LOOPS = True


def _inexact(x) -> bool:
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def exact_zero(source) -> jax.Array:
    """+0.0 that depends on every inexact leaf of ``source`` (any pytree).

    A sum of the leaves, made finite (an infinite or NaN input gives 0, not NaN), then
    |.| * 0: always +0.0, never -0.0, so subtracting it changes no value.
    """
    leaves = [jnp.ravel(leaf) for leaf in jax.tree_util.tree_leaves(source) if _inexact(leaf)]
    if not leaves:
        return jnp.zeros(())
    dtype = jnp.result_type(*leaves)
    # one concatenation and one reduction: the fewest operations for any number of leaves
    total = jnp.sum(jnp.concatenate([leaf.astype(dtype) for leaf in leaves]))
    return jnp.abs(jnp.where(jnp.isfinite(total), total, 0.0)) * 0.0


def seeded(carry, source, keep=None):
    """``carry`` with ``exact_zero(source)`` subtracted from its inexact leaves.

    keep: optional pytree of bools with the structure of ``carry`` (or a prefix of it):
    False leaves are returned unchanged (the carries that never gain a tangent).
    """
    if not SEED_LOOPS:
        return carry
    zero = exact_zero(source)

    def one(c, on=True):
        if not on or not _inexact(c):
            return c
        c = jnp.asarray(c)
        return c - zero.astype(c.dtype)

    if keep is None:
        return jax.tree_util.tree_map(one, carry)
    return jax.tree_util.tree_map(lambda on, sub: jax.tree_util.tree_map(
        lambda c: one(c, on), sub), keep, carry)
