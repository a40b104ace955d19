"""Fusion barriers that only XLA's default fusion needs.

XLA:CPU's default fusion copies an elementwise producer into every kernel that reads it
(:func:`jaxvcs.model.smallmat.materialize` says why that multiplies the work of a deep
scalar program). The loop's kinematics and the dynamics' phases are materialized for
every program; where multi-output fusion is off
(:func:`jaxvcs.core.xla_fusion.multi_output_fusion_on`, the flag the commands set with
``jaxvcs.jobs.xla_flags.use_multi_output_fusion``) these shared values are materialized
too, each where it is made:

* each frame along a chain of :data:`CHAIN_BARRIER_MIN_LINKS` links or more, R_i and o_i
  (``jaxvcs.model.kinematics.rotations_sf``, ``origins_sf``, from
  ``jaxvcs.sim.plant.kinematics_sf``), the stacked mass matrix
  before its entries are sliced out (``jaxvcs.model.dynamics_arrays.mass_matrix_stacks``),
  the links' forces before the stacked RNEA's backward sums (``rnea_stacks``), and on
  such a chain the Cholesky factor of the reflected inertia
  (``jaxvcs.model.motor.acceleration_solve_sf``);
* the law's basis xi (``basis_robust.control_sf``), mu (``common.mu_vector_sf``), its
  Gram Cholesky factor (``nominal_voltage_sf``, ``jhat_inverse_sf``) and the Gram solve
  that Jhat^T reads (``nominal_voltage_sf``);
* the task terms of a pose or planar task (``jaxvcs.sim.law_inputs.terms_sf``), and
  inside a pose task's terms the orientation error e (``jaxvcs.model.task_space.Pose``)
  and the coefficient of its Jacobian inverses
  (``jaxvcs.model.orientation.left_jacobian_inverse_sf``, ``right_...``) and J_r^-1,
  which every entry of the task Jacobian reads;
* in each ETDRK4 stage (``jaxvcs.sim.integrators.etdrk4``) the stage's row of
  coefficients, its input state and the right-hand side's value.

The module is the model's, so that the physics' own functions can call it; the setting it
reads is the core's (it was ``jaxvcs.control.fusion``, reading ``jaxvcs.jobs``, until
issue 28's tenth step).

Measured (experiments/PERFORMANCE.md, issue 28, eighth to eleventh steps):

* XLA's default flags (a user's own script, ``jax.jit(jax.jacfwd(jaxvcs.cost))``) and the
  compile-fast flags (tests, the reproduction): the Panda's pose loop's ``jax.jacfwd``
  compiled to 98173 instructions at bd3dc46 (the task terms and the factor only) and
  55912 with all of them (and the single-value fix of ``materialize``), the SCARA's to
  25512 and 18378; compile time fell with the count; the pose error's barriers took
  the Panda's from 56138 to 50780 instructions (counted with parameters and constants,
  tenth step: XLA compile 19.5 -> 16.8 s, mean of 6 pairs), the SCARA's program is
  unchanged by them; the eleventh step's (the ETDRK4 stage, the reflected-inertia
  factor, the RNEA's link forces, J_r^-1, the Gram solve) to 41820, the SCARA's to
  17675, with compile times within the spread of pairs;
* multi-output fusion (the commands): XLA shares the values itself, and a B = 128
  Monte-Carlo batch ran 9-30 % slower with the barriers, so they are left out: the
  commands' batched programs are the same StableHLO as without this module.
"""

from __future__ import annotations

from jaxvcs.core.xla_fusion import multi_output_fusion_on
from jaxvcs.model.smallmat import materialize


# The frames along a chain are materialized from this many links (the shipped 6- and
# 7-joint arms): on the SCARA's 4 the barriers made a larger program (5738 against 5400
# compiled instructions) whose forward rollout ran in 16-20 ms against 13 ms
CHAIN_BARRIER_MIN_LINKS = 5


def materialize_for_default_fusion(tree):
    """``materialize(tree)`` (exactly the values; for jvp, grad and vmap the identity)
    unless this process compiles with multi-output fusion, where the tree is returned as
    it is."""
    return tree if multi_output_fusion_on() else materialize(tree)


__all__ = ["CHAIN_BARRIER_MIN_LINKS", "materialize_for_default_fusion"]
