"""Fusion barriers that only XLA's default fusion needs.

XLA:CPU's default fusion copies an elementwise producer into every kernel that reads it
(:func:`jaxvcs.model.smallmat.materialize` says why that multiplies the work of a deep
scalar program). The loop's kinematics are materialized for every program; the task
terms of a pose or planar task and the law's Gram factor are materialized here only
where multi-output fusion is off (``jaxvcs.jobs.xla_flags.multi_output_fusion_on``):

* XLA's default flags (a user's own script, ``jax.jit(jax.jacfwd(jaxvcs.cost))``) and the
  compile-fast flags (tests, the reproduction): the Panda's pose loop compiled its
  ``jax.jacfwd`` in 24.0-28.5 s against 37.6-39.9 s with the default flags (15.0 against
  21.4 s with the compile-fast ones) and ran faster (experiments/PERFORMANCE.md, issue 28,
  eighth step);
* multi-output fusion (the commands): the same compile either way, and a B = 128
  Monte-Carlo batch ran 9-30 % slower with the barriers, so they are left out.

A position task (m = 3) never passes through here: the SCARA's and every position
program are unchanged.
"""

from __future__ import annotations

from jaxvcs.jobs.xla_flags import multi_output_fusion_on
from jaxvcs.model.smallmat import materialize


def materialize_for_default_fusion(tree):
    """``materialize(tree)`` (exactly the values; for jvp, grad and vmap the identity)
    unless this process compiles with multi-output fusion, where the tree is returned as
    it is."""
    return tree if multi_output_fusion_on() else materialize(tree)


__all__ = ["materialize_for_default_fusion"]
