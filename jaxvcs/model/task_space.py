"""Task spaces: what the controller tracks, its error and its Jacobian (docs/task_spaces.md).

Three spaces, named by the trajectory (a static class attribute ``space``; a trajectory
without one is ``position``, so every 3-D path of earlier versions is unchanged):

* ``planar`` (m = 2, n >= 2): X = (x, y) of the tip in the base frame, m; J = rows x, y
  of the position Jacobian. ``planar_xz`` / ``planar_yz``: the same with (x, z) / (y, z),
  for an arm that moves in a vertical plane.
* ``position`` (m = 3, n >= 3): X = the tip's origin, m; J = the position Jacobian (the
  paper's task, :mod:`jaxvcs.model.kinematics`).
* ``pose`` (m = 6, n >= 6): position and orientation. The desired pose is (p_d, r_d), r_d
  the rotation vector of R_d (rad); the error is X~ = (p_d - p, e), e = log(R_d R^T)^vee
  (rad), the rotation that takes the tip's orientation R to R_d, in base coordinates.
  Its rate is exact (no small-angle approximation):

      de/dt = J_l(e)^-1 omega_d - J_r(e)^-1 J_w(q) qdot

  (omega_d the desired angular velocity, J_w the angular rows of the geometric Jacobian;
  :mod:`jaxvcs.model.orientation`). So the task Jacobian is J = [J_v; J_r(e)^-1 J_w] and
  the desired task rate Xd_dot = (p_d_dot, J_l(e)^-1 omega_d): with them dX~/dt =
  Xd_dot - J qdot holds exactly, as for a position, and the paper's error equation (18)
  carries over word for word (docs/task_spaces.md).

The controllers read only X~ = xd - x (through ``Model.xd`` and ``Measurement.x``), J and
Xd_dot. For the pose the loop hands them x = (p, -e) and xd = (p_d, 0): the same X~.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model import orientation as so3
from jaxvcs.model.kinematics import forward_kinematics, frames_sf, jacobian_sf
from jaxvcs.model.robot import LOCKED, REVOLUTE, Robot
from jaxvcs.model.smallmat import from_list, mcol, mmul, mtrans, mvec, to_list, vsub

SPACES = {"planar": 2, "planar_xz": 2, "planar_yz": 2, "position": 3, "pose": 6}  # -> m
# the two position coordinates of a planar space (base frame): x, y / x, z / y, z
PLANE_AXES = {"planar": (0, 1), "planar_xz": (0, 2), "planar_yz": (1, 2)}


def space_of(task) -> str:
    """The task space a trajectory names (its class attribute ``space``; default
    ``position``). Raises InputError for an unknown name."""
    space = getattr(task, "space", "position")
    if space not in SPACES:
        raise InputError(f"task {type(task).__name__}: space = {space!r} must be one of "
                         f"{list(SPACES)}")
    return space


def dimension(space: str) -> int:
    """Task dimension m of a space (2, 3 or 6)."""
    return SPACES[space]


def check_joints(space: str, n_dof: int, robot_name: str | None = None) -> None:
    """A space of dimension m needs n >= m joints (the task Jacobian of full row rank);
    the InputError names the robot when robot_name is given."""
    m = SPACES[space]
    if n_dof < m:
        what = {"position": "a 3-D task position",
                "pose": "a 6-D pose task (position and orientation)"
                }.get(space, "a planar (2-D) task position")
        who = f"robot {robot_name!r}: n_dof" if robot_name else "robot.n_dof"
        raise InputError(f"{who} = {n_dof}: {what} needs at least {m} joints")


def angular_jacobian_sf(joint_types: tuple, rots: list) -> list:
    """Angular rows of the geometric Jacobian (3 x n list): omega = J_w qdot, rad/s,
    base coordinates (z_{i-1} for a revolute joint, 0 for a prismatic one)."""
    cols = [mcol(rots[i], 2) if jt == REVOLUTE else [0.0, 0.0, 0.0]
            for i, jt in enumerate(joint_types) if jt != LOCKED]
    return mtrans(cols)


class TaskTerms(NamedTuple):
    """The task as the controller sees it (scalar form, m the space's dimension).

    x, xd (m,): the measured and desired task coordinates whose difference is X~ (for the
    pose x = (p, -e), xd = (p_d, 0)). xd_dot (m,): the desired task rate. j_true,
    j_nom (m x n): the task Jacobian of the true and the nominal robot. x_dot (m,): the
    true task rate J qdot. x_out, xd_out (m,): the natural coordinates for the record
    (the pose: (p, log R) and (p_d, r_d)).
    """

    x: list
    xd: list
    xd_dot: list
    j_true: list
    j_nom: list
    x_dot: list
    x_out: list
    xd_out: list


def task_terms_sf(space: str, joint_types: tuple, rot_tip: list, rots_true: list,
                  rots_nom: list, pos: list, j_true_lin: list, j_nom_lin: list, qd: list,
                  xd: list, xd_dot: list) -> TaskTerms:
    """The :class:`TaskTerms` of ``planar`` or ``pose`` from the kinematics of the loop
    (tip rotation, frame rotations of the true and the nominal robot, tip position pos,
    position Jacobians) and the trajectory's xd, xd_dot (the pose's: (p_d, r_d) and
    (p_d_dot, omega_d))."""
    if space in PLANE_AXES:
        rows = PLANE_AXES[space]
        j_true, j_nom = [j_true_lin[i] for i in rows], [j_nom_lin[i] for i in rows]
        x = [pos[i] for i in rows]
        return TaskTerms(x=x, xd=xd, xd_dot=xd_dot, j_true=j_true, j_nom=j_nom,
                         x_dot=mvec(j_true, qd), x_out=x, xd_out=xd)
    if space != "pose":
        raise ValueError(f"task_terms_sf: space {space!r} (position takes the 3-D path)")
    r_d = so3.exp_sf(xd[3:])
    e = so3.log_sf(mmul(r_d, mtrans(rot_tip)))
    jr_inv = so3.right_jacobian_inverse_sf(e)
    j_true = j_true_lin + mmul(jr_inv, angular_jacobian_sf(joint_types, rots_true))
    j_nom = j_nom_lin + mmul(jr_inv, angular_jacobian_sf(joint_types, rots_nom))
    rate = xd_dot[:3] + mvec(so3.left_jacobian_inverse_sf(e), xd_dot[3:])
    return TaskTerms(x=pos + [-v for v in e], xd=xd[:3] + [0.0, 0.0, 0.0], xd_dot=rate,
                     j_true=j_true, j_nom=j_nom, x_dot=mvec(j_true, qd),
                     x_out=pos + so3.log_sf(rot_tip), xd_out=xd)


def task_point_sf(space: str, rot_tip: list, pos: list) -> list:
    """Natural task coordinates of the tip (scalar form, m,): planar the plane's two
    position coordinates, m; position the tip's origin pos, m; pose (pos m, rotation
    vector of rot_tip rad). These are what a record (x, xd) holds."""
    if space == "position":
        return list(pos)
    if space in PLANE_AXES:
        return [pos[i] for i in PLANE_AXES[space]]
    return list(pos) + so3.log_sf(rot_tip)


def task_error_sf(space: str, rot_tip: list, pos: list, xd: list) -> list:
    """X~ (scalar form, m,) of the tip (rotation rot_tip, origin pos) against the desired
    task coordinates xd: planar / position xd - X, m; pose (p_d - p m, log(R_d R^T) rad),
    xd = (p_d, r_d). Its norm is the running cost of Cf in any space."""
    if space != "pose":
        return vsub(xd, task_point_sf(space, rot_tip, pos))
    return vsub(xd[:3], pos) + so3.log_sf(mmul(so3.exp_sf(xd[3:]), mtrans(rot_tip)))


# ------------------------------------------------------------------ array forms (any space)

def task_value(robot: Robot, q: jax.Array, space: str) -> jax.Array:
    """Task coordinates of the tip at q, (m,): planar (x, y) m; position X m; pose
    (X m, rotation vector of the tip's rotation rad)."""
    if space == "position":
        return forward_kinematics(robot, q)
    rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
    dtype = robot.dh.dtype
    if space in PLANE_AXES:
        return from_list([origins[-1][i] for i in PLANE_AXES[space]], dtype)
    return from_list(origins[-1] + so3.log_sf(rots[-1]), dtype)


def task_error(robot: Robot, q: jax.Array, space: str, xd: jax.Array) -> jax.Array:
    """X~ (m,) at q against the desired task coordinates xd (the pose: (p_d, r_d)):
    planar / position xd - X; pose (p_d - p, log(R_d R^T))."""
    if space != "pose":
        return jnp.asarray(xd) - task_value(robot, q, space)
    rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
    return from_list(task_error_sf(space, rots[-1], origins[-1], to_list(jnp.asarray(xd))),
                     robot.dh.dtype)


def task_jacobian(robot: Robot, q: jax.Array, space: str, xd: jax.Array | None = None
                  ) -> jax.Array:
    """Task Jacobian (m, n) at q: planar rows x, y of the position Jacobian; position the
    position Jacobian; pose [J_v; J_r(e)^-1 J_w] at the error e against xd (None: e = 0,
    the geometric Jacobian)."""
    rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
    lin = jacobian_sf(robot.joint_types, rots, origins)
    dtype = robot.dh.dtype
    if space in PLANE_AXES:
        return from_list([lin[i] for i in PLANE_AXES[space]], dtype)
    if space == "position":
        return from_list(lin, dtype)
    ang = angular_jacobian_sf(robot.joint_types, rots)
    if xd is not None:
        e = so3.log_sf(mmul(so3.exp_sf(to_list(jnp.asarray(xd))[3:]), mtrans(rots[-1])))
        ang = mmul(so3.right_jacobian_inverse_sf(e), ang)
    return from_list(lin + ang, dtype)


def task_inverse_kinematics(robot: Robot, space: str, xd, q_guess, tol: float | None = None,
                            max_iter: int = 100) -> np.ndarray:
    """Joint position with zero task error X~ against xd, by Newton steps on X~ with the
    task Jacobian (least squares: the smallest step for n > m), on concrete values; the
    branch is the one q_guess lies in. Raises ValueError if it does not converge."""
    err_fn = jax.jit(task_error, static_argnums=2)
    jac_fn = jax.jit(task_jacobian, static_argnums=2)
    q = np.asarray(q_guess, float)
    xd = np.asarray(xd, float)
    if tol is None:
        tol = 50 * float(jnp.finfo(robot.dh.dtype).eps) * max(1.0, np.abs(xd).max())
    err = np.inf
    for _ in range(max_iter):
        r = np.asarray(err_fn(robot, q, space, xd))
        err = float(np.linalg.norm(r))
        if err < tol:
            return q
        q = q + np.linalg.lstsq(np.asarray(jac_fn(robot, q, space, xd)), r, rcond=None)[0]
    raise ValueError(f"inverse kinematics ({space} task): no solution for {xd.tolist()} from "
                     f"q_guess = {np.asarray(q_guess).tolist()} (residual {err:.3g}); is the "
                     "target inside the workspace and away from singularities?")
