"""Forward kinematics and the task-space Jacobian of a serial chain.

Frames follow ``T_i = Rz(theta_i) Tz(d_i) F_i`` (:mod:`jaxvcs.model.robot`): standard DH rows
(``F_i = Tx(a_i) Rx(alpha_i)``) or general joint frames (a robot from URDF, ``F_i`` any
rigid transform and frame 0 a base pose). The task position X is the origin of the last
frame in the base frame (for the SCARA that is frame 4, so X includes d4; for a URDF robot
the origin of its tip link). All functions take a :class:`~jaxvcs.model.robot.Robot`
and generalized coordinates ``q`` (n_dof,), in rad for revolute and m for prismatic
joints, and are pure: jit, vmap and grad apply.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.robot import LOCKED, PRISMATIC, REVOLUTE, Robot
from jaxvcs.model.smallmat import (from_list, mcol, mmul, mtrans, mvec, sadd, smul, ssub,
                                   to_list, vadd, vcross, vsub)


class Frames(NamedTuple):
    """Poses of the frames 0..nl in the base frame.

    rot: (nl+1, 3, 3) rotation of frame i; origin: (nl+1, 3) its origin, m.
    """

    rot: jax.Array
    origin: jax.Array


# ---------------------------------------------------------------------------------------
# Scalar form (see jaxvcs.model.smallmat): the closed loop's hot path. Frames are lists: rots[i]
# a 3x3 list of rows, origins[i] a 3-list; the base frame is the literal identity, so its
# products fold away at trace time.
# ---------------------------------------------------------------------------------------

def dh_table(robot: Robot, a=None, xyz=None) -> list:
    """Per link the configuration-independent part of the transform, as scalars.

    DH robot, keys: theta0, d0, a, ca, sa (cos / sin of alpha). General joint frames,
    keys: theta0, d0, frot (3x3 list: F_i's rotation), fxyz (3-list: its translation);
    row 0 also base_rot, base_xyz. Both: for a joint whose theta does not move
    (prismatic, locked), ct, st. Build it once per rollout: nothing in it depends on q.
    a (DH) / xyz (general): optional per-link lengths / translations replacing the
    robot's (lists), e.g. a scenario's scaled link lengths.
    """
    rows = []
    for i, jt in enumerate(robot.joint_types):
        theta0, d0 = robot.dh[i, 0], robot.dh[i, 1]
        if robot.is_dh:
            alpha = robot.dh[i, 3]
            row = dict(theta0=theta0, d0=d0, a=robot.dh[i, 2] if a is None else a[i],
                       ca=jnp.cos(alpha), sa=jnp.sin(alpha))
        else:
            row = dict(theta0=theta0, d0=d0, frot=to_list(robot.fixed_rot[i]),
                       fxyz=to_list(robot.fixed_xyz[i]) if xyz is None else xyz[i])
            if i == 0:
                row.update(base_rot=to_list(robot.base_rot),
                           base_xyz=to_list(robot.base_xyz))
        if jt != REVOLUTE:
            row.update(ct=jnp.cos(theta0), st=jnp.sin(theta0))
        rows.append(row)
    return rows


def true_table(nominal: Robot, true: Robot) -> list:
    """dh_table of ``true``, a copy of ``nominal`` whose link lengths (DH column a, or the
    translations fixed_xyz) alone differ: the rotation part is the nominal's, so both
    robots share one set of joint sines and cosines."""
    if nominal.is_dh:
        return dh_table(nominal, a=[true.dh[i, 2] for i in range(true.n_links)])
    return dh_table(nominal, xyz=[to_list(true.fixed_xyz[i]) for i in range(true.n_links)])


def scale_links(robot: Robot, link_scale) -> Robot:
    """The robot with link i's length scaled by link_scale[i] (nl,): DH column a, or the
    translation fixed_xyz[i] of F_i (from joint i to joint i+1, or to the tip)."""
    if robot.is_dh:
        return robot.replace(dh=robot.dh.at[:, 2].multiply(link_scale))
    return robot.replace(fixed_xyz=robot.fixed_xyz * jnp.asarray(link_scale)[:, None])


def joint_trig(joint_types: tuple, table: list, q: list) -> list:
    """Per link (cos theta, sin theta, d) at the generalized coordinates q (a list)."""
    out, k = [], 0
    for jt, row in zip(joint_types, table):
        if jt == REVOLUTE:
            theta = row["theta0"] + q[k]
            out.append((jnp.cos(theta), jnp.sin(theta), row["d0"]))
        elif jt == PRISMATIC:
            out.append((row["ct"], row["st"], row["d0"] + q[k]))
        else:
            out.append((row["ct"], row["st"], row["d0"]))
        k += jt != LOCKED
    return out


def rotations_sf(table: list, trig: list, barrier=None) -> list:
    """Rotations R_0 (identity, or the base's) .. R_nl of the frames (lists). They do not
    depend on the link lengths. barrier: None, or a function applied to each R_i before
    the next is traced (the closed loop's
    :func:`jaxvcs.model.fusion.materialize_for_default_fusion`: XLA's default fusion
    would copy the whole chain R_1 .. R_i into every kernel that reads R_i)."""
    rot = table[0].get("base_rot", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    rots = [rot]
    for i, (row, (ct, st, _)) in enumerate(zip(table, trig)):
        if barrier is not None and i > 0:
            rot = rots[-1] = barrier(rot)
        if "frot" in row:   # Rz(theta) F_rot
            f = row["frot"]
            local = [[ssub(smul(ct, f[0][j]), smul(st, f[1][j])) for j in range(3)],
                     [sadd(smul(st, f[0][j]), smul(ct, f[1][j])) for j in range(3)],
                     list(f[2])]
        else:               # DH: Rz(theta) Rx(alpha)
            ca, sa = row["ca"], row["sa"]
            local = [[ct, smul(-st, ca), smul(st, sa)],
                     [st, smul(ct, ca), smul(-ct, sa)],
                     [0.0, sa, ca]]
        rot = mmul(rot, local)
        rots.append(rot)
    return rots


def origins_sf(table: list, trig: list, rots: list, barrier=None) -> list:
    """Origins o_0 (zero, or the base's) .. o_nl of the frames (lists), m. barrier: as
    :func:`rotations_sf`'s, applied to each o_i before the next is traced."""
    origin = table[0].get("base_xyz", [0.0, 0.0, 0.0])
    origins = [origin]
    for i, (row, (ct, st, d)) in enumerate(zip(table, trig)):
        if barrier is not None and i > 0:
            origin = origins[-1] = barrier(origin)
        if "fxyz" in row:   # Rz(theta) (F_xyz) + (0, 0, d)
            px, py, pz = row["fxyz"]
            step = [ssub(smul(ct, px), smul(st, py)), sadd(smul(st, px), smul(ct, py)),
                    sadd(pz, d)]
        else:               # DH: Rz(theta) (a, 0, 0) + (0, 0, d)
            a = row["a"]
            step = [smul(a, ct), smul(a, st), d]
        origin = vadd(origin, mvec(rots[i], step))
        origins.append(origin)
    return origins


def jacobian_sf(joint_types: tuple, rots: list, origins: list) -> list:
    """Translational Jacobian dX/dq as a 3 x n_dof list of rows."""
    tip = origins[-1]
    cols = []
    for i, jt in enumerate(joint_types):
        z = mcol(rots[i], 2)  # joint i moves about / along z_{i-1}
        if jt == REVOLUTE:
            cols.append(vcross(z, vsub(tip, origins[i])))
        elif jt == PRISMATIC:
            cols.append(z)
    return mtrans(cols)


def frames_sf(robot: Robot, q: list):
    """(rots, origins) of :func:`link_frames` as lists, q a list."""
    table = dh_table(robot)
    trig = joint_trig(robot.joint_types, table, q)
    rots = rotations_sf(table, trig)
    return rots, origins_sf(table, trig, rots)


def frames_to_lists(frames: Frames):
    """Frames arrays -> (rots, origins) lists."""
    nf = frames.origin.shape[0]
    return ([to_list(frames.rot[i]) for i in range(nf)],
            [to_list(frames.origin[i]) for i in range(nf)])


def joint_list(robot: Robot, q, fn: str) -> list:
    """q as a list of n_dof scalars, or InputError naming fn, q's shape and the one
    expected (a static check: it holds under jit and vmap)."""
    q = jnp.asarray(q)
    if q.shape != (robot.n_dof,):
        raise InputError(f"jaxvcs.{fn}: q has shape {q.shape}; it must have shape "
                         f"({robot.n_dof},), one coordinate per joint of robot "
                         f"{robot.name!r} (rad or m)")
    if not jnp.issubdtype(q.dtype, jnp.floating) and not jnp.issubdtype(q.dtype,
                                                                        jnp.integer):
        raise InputError(f"jaxvcs.{fn}: q has dtype {q.dtype}; it must be real numbers")
    return to_list(q)


def link_frames(robot: Robot, q: jax.Array) -> Frames:
    """Compose the transforms ``T_i = Rz(theta) Tz(d) F_i`` (DH: ``F_i = Tx(a) Rx(alpha)``)."""
    dtype = robot.dh.dtype
    rots, origins = frames_sf(robot, joint_list(robot, q, "link_frames"))
    return Frames(jnp.stack([from_list(r, dtype) for r in rots]),
                  jnp.stack([from_list(o, dtype) for o in origins]))


def forward_kinematics(robot: Robot, q: jax.Array) -> jax.Array:
    """Task position X (3,), m: origin of the last frame in the base frame."""
    dtype = robot.dh.dtype
    table = dh_table(robot)
    trig = joint_trig(robot.joint_types, table, joint_list(robot, q, "forward_kinematics"))
    return from_list(origins_sf(table, trig, rotations_sf(table, trig))[-1], dtype)


def jacobian(robot: Robot, q: jax.Array) -> jax.Array:
    """Task Jacobian J(q) (3, n_dof) with Xdot = J(q) qdot."""
    dtype = robot.dh.dtype
    rots, origins = frames_sf(robot, joint_list(robot, q, "jacobian"))
    return from_list(jacobian_sf(robot.joint_types, rots, origins), dtype)


def geometric_jacobian(robot: Robot, q: jax.Array) -> jax.Array:
    """Geometric Jacobian (6, n_dof) of the tip: rows 0-2 the linear velocity of the task
    point (= :func:`jacobian`), rows 3-5 the angular velocity of the last frame, both in
    base-frame coordinates (Pinocchio's LOCAL_WORLD_ALIGNED)."""
    dtype = robot.dh.dtype
    rots, origins = frames_sf(robot, joint_list(robot, q, "geometric_jacobian"))
    lin = jacobian_sf(robot.joint_types, rots, origins)
    cols = [mcol(rots[i], 2) if jt == REVOLUTE else [0.0, 0.0, 0.0]
            for i, jt in enumerate(robot.joint_types) if jt != LOCKED]
    return jnp.concatenate([from_list(lin, dtype), from_list(mtrans(cols), dtype)])


def tip_rotation(robot: Robot, q: jax.Array) -> jax.Array:
    """Rotation (3, 3) of the last frame (the tip's) in the base frame."""
    rots, _ = frames_sf(robot, joint_list(robot, q, "tip_rotation"))
    return from_list(rots[-1], robot.dh.dtype)


def inverse_kinematics(robot: Robot, x_target, q_guess, tol: float | None = None,
                       max_iter: int = 100) -> np.ndarray:
    """Newton / damped least-squares IK for the task position, on concrete values.

    The branch (e.g. elbow up or down) is the one ``q_guess`` lies in. Used at
    set-up time to place the robot at a given initial task position.

    Raises:
      ValueError: if it does not converge (target outside the workspace or singular).
    """
    fk = jax.jit(forward_kinematics)
    jac = jax.jit(jacobian)
    q = np.asarray(q_guess, float)
    x_target = np.asarray(x_target, float)
    if tol is None:  # a few ulps of the working precision, relative to the target size
        tol = 50 * float(jnp.finfo(robot.dh.dtype).eps) * max(1.0, np.abs(x_target).max())
    err = np.inf
    for _ in range(max_iter):
        r = x_target - np.asarray(fk(robot, q))
        err = float(np.linalg.norm(r))
        if err < tol:
            return q
        jq = np.asarray(jac(robot, q))
        q = q + np.linalg.lstsq(jq, r, rcond=None)[0]
    raise ValueError(f"inverse_kinematics: no solution for X = {x_target.tolist()} from "
                     f"q_guess = {np.asarray(q_guess).tolist()} (residual {err:.3g} m); "
                     "is the target inside the workspace and away from singularities?")
