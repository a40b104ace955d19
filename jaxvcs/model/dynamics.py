"""Rigid-body dynamics of a serial chain by the recursive Newton-Euler algorithm.

``D(q) qdd + C(q, qd) qd + G(q) = tau``. Everything follows from the robot's tables, for
any chain of revolute, prismatic and locked joints; nothing is typed in for one robot.
The recursions read only the frames (:func:`jaxvcs.model.kinematics.link_frames`: joint i about
/ along z_{i-1} through o_{i-1}, link i rigid with frame i), so they take DH tables and
general joint frames (a URDF robot, :mod:`jaxvcs.studies.urdf`) alike.

The recursion is written with all vectors in base-frame coordinates:

* forward: angular velocity / acceleration of each link, linear acceleration of each
  frame origin and centre of mass (gravity enters as a base acceleration ``-g``);
* backward: the force and moment each link receives from its predecessor, moments
  taken about the joint's frame origin ``o_{i-1}``; the joint torque (force) is the
  projection on the joint axis ``z_{i-1}``.

A locked joint has zero velocity and acceleration and produces no generalized force;
its link is carried by the predecessor. The mass matrix is the composite of the
links' centre-of-mass Jacobians (equivalent to RNEA with unit accelerations, which the
tests check).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxvcs.model.dynamics_arrays import (array_shape, link_stacks, mass_matrix_arrays,
                                         mass_matrix_stacks, rnea_arrays, rnea_stacks)
from jaxvcs.model.kinematics import Frames, frames_to_lists, link_frames
from jaxvcs.model.robot import LOCKED, PRISMATIC, REVOLUTE, Robot, expand_to_links
from jaxvcs.model.smallmat import (from_list, matvec, mcol, mtvec, mvec, sadd, smul, sneg,
                                   to_list, vadd, vcross, vdot, vscale, vsub)


# The forms of RNEA and the mass matrix (Config.dynamics, a static choice traced into
# the program): ``unrolled`` scalars link by link, ``stacked`` the link-stacked arrays of
# jaxvcs.model.dynamics_arrays (prefix sums over one array per quantity, a program of the
# same size for any chain; the same forces and matrix to rounding), ``auto`` stacked on
# chains of STACKED_FROM_LINKS links or more and unrolled below.
DYNAMICS_FORMS = ("auto", "unrolled", "stacked")
# auto's threshold. A 7-joint arm's gradient programs compile about twice as fast stacked
# (the Panda's pose task under multi-output fusion: forward / jacfwd / grad 8.0 / 20.5 /
# 21.9 s unrolled, 5.4 / 10.5 / 15.3 s stacked; the tune_panda benchmark's short run
# 101.7 -> 68.6 s with the same gains and held-out table, experiments/PERFORMANCE.md) but
# a batched step runs slower (B = 256: 2.05x; its per-link stacks, prefix sums and slices
# split XLA:CPU's fused elementwise kernels), which is why the Monte-Carlo study resolves
# auto to unrolled (jaxvcs.studies.montecarlo). The SCARA's 4 links stay unrolled.
STACKED_FROM_LINKS = 5


def stacked_form(dynamics: str, n_links: int) -> bool:
    """Whether a chain of n_links links is traced in the link-stacked form under the
    choice ``dynamics`` (one of :data:`DYNAMICS_FORMS`; static)."""
    if dynamics == "auto":
        return n_links >= STACKED_FROM_LINKS
    if dynamics not in ("unrolled", "stacked"):
        raise ValueError(f"dynamics = {dynamics!r}: must be one of {DYNAMICS_FORMS}")
    return dynamics == "stacked"


def inertials_sf(robot: Robot) -> list:
    """Per link (mass, com 3-list, inertia 3x3 list): scalars, built once per rollout."""
    return [(robot.mass[i], to_list(robot.com[i]), to_list(robot.inertia[i]))
            for i in range(robot.n_links)]


def rnea_sf(joint_types: tuple, inertials: list, rots: list, origins: list, qd: list,
            qdd: list, gravity: list, dynamics: str = "unrolled") -> list:
    """Generalized forces (n_dof list) in scalar form; see :func:`rnea_from_frames`.

    qdd entries (or gravity) may be literal zeros: their products fold away, which is
    what makes the bias forces (qdd = 0) cheaper than a full inverse dynamics.
    dynamics (static, :data:`DYNAMICS_FORMS`; a simulation passes Config.dynamics): where
    :func:`stacked_form` says so, :func:`jaxvcs.model.dynamics_arrays.rnea_arrays` (the
    same forces, to rounding), else :func:`rnea_unrolled_sf`.
    """
    if stacked_form(dynamics, len(joint_types)):
        return rnea_arrays(joint_types, inertials, rots, origins, qd, qdd, gravity)
    return rnea_unrolled_sf(joint_types, inertials, rots, origins, qd, qdd, gravity)


def rnea_unrolled_sf(joint_types: tuple, inertials: list, rots: list, origins: list,
                     qd: list, qdd: list, gravity: list) -> list:
    """:func:`rnea_sf` unrolled link by link into scalars, for any chain length."""
    nl = len(joint_types)
    qd_l, qdd_l = expand_to_links(joint_types, qd), expand_to_links(joint_types, qdd)
    omega = [0.0, 0.0, 0.0]
    alpha = [0.0, 0.0, 0.0]
    acc = [sneg(g) for g in gravity]  # linear acceleration of the frame origin
    a_com, om, al, r_link, r_com = [], [], [], [], []
    for i in range(nl):
        jt = joint_types[i]
        z = mcol(rots[i], 2)
        r = vsub(origins[i + 1], origins[i])
        if jt == REVOLUTE:
            z_qd = vscale(qd_l[i], z)
            alpha = vadd(vadd(alpha, vscale(qdd_l[i], z)), vcross(omega, z_qd))
            omega = vadd(omega, z_qd)
            acc = vadd(vadd(acc, vcross(alpha, r)), vcross(omega, vcross(omega, r)))
        else:
            acc = vadd(vadd(acc, vcross(alpha, r)), vcross(omega, vcross(omega, r)))
            if jt == PRISMATIC:
                acc = vadd(vadd(acc, vscale(2.0, vcross(omega, vscale(qd_l[i], z)))),
                           vscale(qdd_l[i], z))
        c = mvec(rots[i + 1], inertials[i][1])
        a_com.append(vadd(vadd(acc, vcross(alpha, c)), vcross(omega, vcross(omega, c))))
        om.append(omega)
        al.append(alpha)
        r_link.append(r)
        r_com.append(c)

    force = [0.0, 0.0, 0.0]   # from link i+1 onto link i, at o_i
    moment = [0.0, 0.0, 0.0]  # about o_i
    tau = []
    for i in reversed(range(nl)):
        rot = rots[i + 1]
        mass, _, inertia = inertials[i]
        f_com = vscale(mass, a_com[i])
        # Euler's equation in link axes (I is constant there): R (I w' + w x I w), w = R^T om
        w = mtvec(rot, om[i])
        w_dot = mtvec(rot, al[i])
        euler = mvec(rot, vadd(mvec(inertia, w_dot), vcross(w, mvec(inertia, w))))
        moment = vadd(vadd(vadd(moment, vcross(r_link[i], force)), euler),
                      vcross(vadd(r_link[i], r_com[i]), f_com))
        force = vadd(force, f_com)
        z = mcol(rots[i], 2)
        jt = joint_types[i]
        if jt == REVOLUTE:
            tau.append(vdot(z, moment))
        elif jt == PRISMATIC:
            tau.append(vdot(z, force))
    return tau[::-1]


def mass_matrix_sf(joint_types: tuple, inertials: list, rots: list, origins: list,
                   dynamics: str = "unrolled") -> list:
    """D(q) as an n_dof x n_dof list; see :func:`mass_matrix_from_frames`. dynamics
    (static, as :func:`rnea_sf`): where :func:`stacked_form` says so,
    :func:`jaxvcs.model.dynamics_arrays.mass_matrix_arrays` (composite bodies, the same
    matrix to rounding), else :func:`mass_matrix_unrolled_sf`."""
    if stacked_form(dynamics, len(joint_types)):
        return mass_matrix_arrays(joint_types, inertials, rots, origins)
    return mass_matrix_unrolled_sf(joint_types, inertials, rots, origins)


def mass_matrix_and_bias_sf(joint_types: tuple, inertials: list, rots: list, origins: list,
                            qd: list, gravity: list, dynamics: str = "unrolled",
                            barrier=None, shared_barrier=None) -> tuple:
    """(D(q), the bias forces RNEA(q, qd, 0)) as lists: what a forward-dynamics step
    needs (:func:`mass_matrix_sf` and :func:`rnea_sf` with qdd = 0, the same values). In
    the stacked form both read one set of link stacks
    (:func:`jaxvcs.model.dynamics_arrays.link_stacks`); unrolled, the two functions'
    scalars. barrier: None, or a function applied to D before the bias forces are traced
    and then to them (the plant's :func:`jaxvcs.model.smallmat.materialize`: each is
    computed once, before its users). shared_barrier: None, or the barrier the stacked
    forms apply inside (:func:`jaxvcs.model.dynamics_arrays.mass_matrix_stacks`,
    :func:`~jaxvcs.model.dynamics_arrays.rnea_stacks`)."""
    barrier = barrier or (lambda tree: tree)
    if stacked_form(dynamics, len(joint_types)):
        shape = array_shape(rots, origins, qd, gravity, inertials)
        links = link_stacks(inertials, rots, origins, shape)
        d = barrier(mass_matrix_stacks(joint_types, links, shared_barrier))
        return d, barrier(rnea_stacks(joint_types, links, qd, [0.0] * len(qd), gravity,
                                         shared_barrier))
    d = barrier(mass_matrix_unrolled_sf(joint_types, inertials, rots, origins))
    return d, barrier(rnea_unrolled_sf(joint_types, inertials, rots, origins, qd,
                                       [0.0] * len(qd), gravity))


def mass_matrix_unrolled_sf(joint_types: tuple, inertials: list, rots: list, origins: list
                            ) -> list:
    """:func:`mass_matrix_sf` unrolled into scalars (centre-of-mass Jacobians), any chain."""
    n = sum(jt != LOCKED for jt in joint_types)
    rows = [[0.0] * n for _ in range(n)]
    axes = []  # (type, axis z_{i-1}, origin o_{i-1}) of each active joint so far
    for i, jt in enumerate(joint_types):
        if jt != LOCKED:
            axes.append((jt, mcol(rots[i], 2), origins[i]))
        rot = rots[i + 1]
        mass, com, inertia = inertials[i]
        p_com = vadd(origins[i + 1], mvec(rot, com))
        jv = [vcross(z, vsub(p_com, o)) if t == REVOLUTE else z for t, z, o in axes]
        # rotational part jw_j^T (R I R^T) jw_k = u_j^T I u_k with u = R^T z (link axes)
        u = [mtvec(rot, z) if t == REVOLUTE else None for t, z, o in axes]
        iu = [mvec(inertia, v) if v is not None else None for v in u]
        for j in range(len(axes)):
            for k in range(j, len(axes)):
                term = smul(mass, vdot(jv[j], jv[k]))
                if u[j] is not None and u[k] is not None:
                    term = sadd(term, vdot(u[j], iu[k]))
                rows[j][k] = sadd(rows[j][k], term)
    for j in range(n):
        for k in range(j):
            rows[j][k] = rows[k][j]
    return rows


def rnea_from_frames(robot: Robot, frames: Frames, qd: jax.Array, qdd: jax.Array,
                     gravity: jax.Array) -> jax.Array:
    """Generalized forces tau (n_dof,) for given frames, velocities and accelerations.

    Args:
      frames: from :func:`jaxvcs.model.kinematics.link_frames` at the configuration q.
      qd, qdd: (n_dof,) joint velocities (rad/s or m/s) and accelerations.
      gravity: (3,) gravity acceleration in the base frame, m/s^2 (zeros to drop G).
    """
    rots, origins = frames_to_lists(frames)
    dtype = frames.origin.dtype
    tau = rnea_sf(robot.joint_types, inertials_sf(robot), rots, origins,
                  to_list(jnp.asarray(qd)), to_list(jnp.asarray(qdd)),
                  to_list(jnp.asarray(gravity).astype(dtype)))
    return from_list(tau, dtype)


def inverse_dynamics(robot: Robot, q, qd, qdd) -> jax.Array:
    """tau = D(q) qdd + C(q, qd) qd + G(q), (n_dof,)."""
    return rnea_from_frames(robot, link_frames(robot, q), qd, qdd, robot.gravity)


def mass_matrix_from_frames(robot: Robot, frames: Frames) -> jax.Array:
    """D(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i Jw_i from the links' centre-of-mass Jacobians.

    The same matrix RNEA gives column by column with unit accelerations (tested), but
    with no velocity or gravity terms to carry and exactly symmetric by construction.
    """
    rots, origins = frames_to_lists(frames)
    return from_list(mass_matrix_sf(robot.joint_types, inertials_sf(robot), rots, origins),
                     frames.origin.dtype)


def mass_matrix(robot: Robot, q) -> jax.Array:
    """Joint-space inertia matrix D(q), (n_dof, n_dof), kg m^2 / kg."""
    return mass_matrix_from_frames(robot, link_frames(robot, q))


def bias_forces(robot: Robot, q, qd) -> jax.Array:
    """C(q, qd) qd + G(q), (n_dof,): Coriolis, centrifugal and gravity forces."""
    frames = link_frames(robot, q)
    return rnea_from_frames(robot, frames, qd, jnp.zeros_like(qd), robot.gravity)


def gravity_forces(robot: Robot, q) -> jax.Array:
    """G(q), (n_dof,)."""
    return bias_forces(robot, q, jnp.zeros_like(q))


def kinetic_energy(robot: Robot, q, qd) -> jax.Array:
    """0.5 qd^T D(q) qd, J."""
    return 0.5 * jnp.dot(qd, mass_matrix(robot, q) @ qd)


def potential_energy(robot: Robot, q) -> jax.Array:
    """-sum_i m_i g . p_com_i, J (zero at the base origin)."""
    frames = link_frames(robot, q)
    total = 0.0
    for i in range(robot.n_links):
        p = frames.origin[i + 1] + matvec(frames.rot[i + 1], robot.com[i])
        total = total - robot.mass[i] * jnp.dot(robot.gravity, p)
    return total
