"""Give a loop's initial carry the dependence its later carries have, so that JAX's
transforms trace the loop's body once instead of two or three times.

``jax.jvp`` (so ``jax.jacfwd``) and ``jax.vmap`` of a ``lax.scan`` learn which carries
have a tangent / a batch axis by a fixpoint: they transform the body with the pattern of
the initial carry and again whenever an output carry gained a tangent or an axis its
input lacked. The closed loop starts at rest with zero current, so its initial plant
state does not depend on the gains: under ``jacfwd`` the whole step (kinematics,
dynamics, the law, the adaptation) was transformed three times, and the integrator's
stage loop inside it again at each pass. For the Panda's pose task that tracing took
38 s of the 102 s a ``jax.jit(jax.jacfwd(cost))`` first call cost on a quiet machine
(9 s with the seeds; the rest is XLA's compile: experiments/compile_scaling.py,
experiments/PERFORMANCE.md "Trace once").

:func:`seeded` subtracts a zero computed from the loop's inputs from each chosen leaf
(:func:`exact_zero`): ``c - 0.0 == c`` bit for bit for every float (signed zeros,
infinities and NaN included), so no number changes, but to JAX the leaf now depends on
every input the loop depends on, and XLA folds the seed away. The transforms then find
the final pattern on their first pass. A leaf that truly never gains a tangent (a step
counter, a failure flag, a time stamp) should not be seeded: its tangent would then be
carried as zeros (a larger program, the same numbers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


# Seeding on (the default). False only to measure what it saves
# (experiments/loop_seed_speed.py); read at trace time.
SEED_LOOPS = True


def _inexact(x) -> bool:
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def exact_zero(source) -> jax.Array:
    """+0.0 that depends on every inexact leaf of ``source`` (any pytree), for the
    transforms, and on nothing for XLA.

    ``select(False, sum of the leaves, 0)``: JAX's jvp and vmap see a value built from
    the leaves (its tangent and batch axis follow theirs), while XLA's simplifier folds a
    select on a constant predicate to its ``0`` and then ``c - 0`` to ``c``: the compiled
    program is the one without the seed, so no number and no run time changes (measured:
    the paper's table bit-identical).
    """
    leaves = [jnp.ravel(leaf) for leaf in jax.tree_util.tree_leaves(source) if _inexact(leaf)]
    if not leaves:
        return jnp.zeros(())
    dtype = jnp.result_type(*leaves)
    # one concatenation and one reduction: the fewest operations for any number of leaves
    total = jnp.sum(jnp.concatenate([leaf.astype(dtype) for leaf in leaves]))
    return jax.lax.select(np.False_, total, jnp.zeros((), dtype))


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
