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

Each space is one static, hashable object (:class:`Position`, :class:`Planar` with its
axes, :class:`Pose`; by name in :data:`TASK_SPACES`, a trajectory's by
:func:`task_space`) that owns its dimension m, its scalar-form terms, natural coordinates
and error, and their array forms. Every loop reads the space through it (the law's inputs:
:mod:`jaxvcs.sim.law_inputs`), so no caller branches on a space's name; the position
task's terms are the loop's kinematics themselves, so its program is the paper's.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model import orientation as so3
from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.model.kinematics import (forward_kinematics, frames_sf, inverse_kinematics,
                                     jacobian, jacobian_sf)
from jaxvcs.model.robot import LOCKED, REVOLUTE, Robot
from jaxvcs.model.smallmat import from_list, mcol, mmul, mtrans, mvec, to_list, vsub

# ------------------------------------------------------------------ the space objects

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


@dataclasses.dataclass(frozen=True)
class TaskSpace:
    """A task space: what the controller tracks (static and hashable, so a jitted
    function may take one as a static argument, and every branch on it is resolved at
    trace time: a position task costs the ops it always did).

    name: the spelling of trajectories, files and records (``space = "pose"``). dim: m,
    the task coordinates (2, 3 or 6). orientation: the space reads the tip's orientation
    (its terms need the frames' rotations of the true and the nominal robot). The
    methods are the space's terms (:meth:`terms_sf`), natural coordinates
    (:meth:`point_sf`) and error X~ (:meth:`error_sf`) in scalar form, and their array
    forms at a joint position (:meth:`value`, :meth:`error`, :meth:`jacobian`,
    :meth:`inverse_kinematics`)."""

    name: str
    dim: int
    orientation: bool = False

    # -- scalar form (lists of scalars, jaxvcs.model.smallmat): the loops' hot path
    def terms_sf(self, joint_types: tuple, rots_true: list, rots_nom: list | None,
                 pos: list, j_true_lin: list, j_nom_lin: list, x_dot_lin: list, qd: list,
                 xd: list, xd_dot: list) -> TaskTerms:
        """The :class:`TaskTerms` from the kinematics of the loop at a joint reading:
        the frame rotations of the true robot (rots_true[-1] the tip's) and of the
        nominal one (None where the space does not read them: ``orientation`` False),
        the tip position pos (m), the position Jacobians (3 x n) of the true and
        the nominal robot, the true tip velocity x_dot_lin = J qdot (3,) m/s, qd, and
        the trajectory's xd, xd_dot (m,)."""
        raise NotImplementedError

    def point_sf(self, rot_tip: list, pos: list) -> list:
        """Natural task coordinates of the tip (rotation rot_tip, origin pos m), (m,):
        what a record (x, xd) holds."""
        raise NotImplementedError

    def error_sf(self, rot_tip: list, pos: list, xd: list) -> list:
        """X~ (m,) of the tip against the desired task coordinates xd; its norm is the
        running cost of Cf in any space."""
        return vsub(xd, self.point_sf(rot_tip, pos))

    # -- array form at a joint position q (concrete or traced)
    def value(self, robot: Robot, q: jax.Array) -> jax.Array:
        """Task coordinates of the tip at q, (m,)."""
        rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
        return from_list(self.point_sf(rots[-1], origins[-1]), robot.dh.dtype)

    def error(self, robot: Robot, q: jax.Array, xd: jax.Array) -> jax.Array:
        """X~ (m,) at q against the desired task coordinates xd."""
        return jnp.asarray(xd) - self.value(robot, q)

    def error_against(self, robot, q: jax.Array, reference) -> jax.Array:
        """:meth:`error` at q with the robot and xd given as functions (robot() the
        Robot, reference() xd), so that the space chooses the order they are traced in:
        every space keeps the order its program has always had (the position reads its
        tip before the reference, the others after), so each program is unchanged."""
        xd = reference()
        return self.error(robot(), q, xd)

    def jacobian(self, robot: Robot, q: jax.Array, xd: jax.Array | None = None
                 ) -> jax.Array:
        """Task Jacobian (m, n) at q (xd: the reference, where the Jacobian depends on
        the error against it)."""
        raise NotImplementedError

    def newton_functions(self, robot: Robot, xd):
        """(q -> X~, q -> task Jacobian) against xd as NumPy-in callables, for Newton
        steps on concrete values: one jitted program computes both
        (:func:`error_and_jacobian`), and the second call at the same q reads the
        first's result (a step reads both at one q)."""
        xd = jnp.asarray(xd)
        return _paired(lambda q: _error_and_jacobian_compiled(robot, jnp.asarray(q),
                                                              self.name, xd))

    def inverse_kinematics(self, robot: Robot, xd, q_guess, tol: float | None = None,
                           max_iter: int = 100) -> np.ndarray:
        """Joint position with zero task error against xd from q_guess (Newton steps,
        least squares, with :meth:`newton_functions`; concrete values). ValueError if it
        does not converge."""
        return _newton_inverse_kinematics(robot, self, xd, q_guess, tol, max_iter)

    def coordinate_names(self) -> list[str]:
        """Names of the task coordinates, in the record's order."""
        raise NotImplementedError

    def joints_needed(self) -> str:
        """What the space's n >= m joint rule says it needs (for messages)."""
        raise NotImplementedError


_XYZ = ("x", "y", "z")


@dataclasses.dataclass(frozen=True)
class Position(TaskSpace):
    """``position`` (m = 3, n >= 3): X = the tip's origin, m; J = the position Jacobian
    (the paper's task, :mod:`jaxvcs.model.kinematics`). Its terms are the loop's
    kinematics themselves: no op is added to the paper's program."""

    name: str = "position"
    dim: int = 3

    def terms_sf(self, joint_types, rots_true, rots_nom, pos, j_true_lin, j_nom_lin,
                 x_dot_lin, qd, xd, xd_dot) -> TaskTerms:
        return TaskTerms(x=pos, xd=xd, xd_dot=xd_dot, j_true=j_true_lin, j_nom=j_nom_lin,
                         x_dot=x_dot_lin, x_out=pos, xd_out=xd)

    def point_sf(self, rot_tip, pos):
        return list(pos)

    def error_sf(self, rot_tip, pos, xd):
        return vsub(xd, pos)

    def value(self, robot, q):
        return forward_kinematics(robot, q)

    def error_against(self, robot, q, reference):
        x = self.value(robot(), q)
        return jnp.asarray(reference()) - x

    def jacobian(self, robot, q, xd=None):
        return jacobian(robot, q)

    def newton_functions(self, robot, xd):
        # the functions inverse_kinematics jits, so their compiled programs are shared
        # (a 7-joint Jacobian takes ~10 s to compile on a CPU)
        xd = jnp.asarray(xd)
        fk, jac = jax.jit(forward_kinematics), jax.jit(jacobian)
        return (lambda q: xd - fk(robot, jnp.asarray(q)),
                lambda q: jac(robot, jnp.asarray(q)))

    def inverse_kinematics(self, robot, xd, q_guess, tol=None, max_iter=100):
        return inverse_kinematics(robot, xd, q_guess, tol=tol, max_iter=max_iter)

    def coordinate_names(self):
        return list(_XYZ)

    def joints_needed(self):
        return "a 3-D task position"


@dataclasses.dataclass(frozen=True)
class Planar(TaskSpace):
    """``planar`` (m = 2, n >= 2): X = two position coordinates of the tip in the base
    frame, m (axes: (0, 1) x, y; (0, 2) x, z; (1, 2) y, z, for an arm that moves in a
    vertical plane); J = those rows of the position Jacobian."""

    name: str = "planar"
    dim: int = 2
    axes: tuple = (0, 1)

    def terms_sf(self, joint_types, rots_true, rots_nom, pos, j_true_lin, j_nom_lin,
                 x_dot_lin, qd, xd, xd_dot) -> TaskTerms:
        rows = self.axes
        j_true, j_nom = [j_true_lin[i] for i in rows], [j_nom_lin[i] for i in rows]
        x = [pos[i] for i in rows]
        return TaskTerms(x=x, xd=xd, xd_dot=xd_dot, j_true=j_true, j_nom=j_nom,
                         x_dot=mvec(j_true, qd), x_out=x, xd_out=xd)

    def point_sf(self, rot_tip, pos):
        return [pos[i] for i in self.axes]

    def value(self, robot, q):
        _, origins = frames_sf(robot, to_list(jnp.asarray(q)))
        return from_list([origins[-1][i] for i in self.axes], robot.dh.dtype)

    def jacobian(self, robot, q, xd=None):
        rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
        lin = jacobian_sf(robot.joint_types, rots, origins)
        return from_list([lin[i] for i in self.axes], robot.dh.dtype)

    def coordinate_names(self):
        return [_XYZ[i] for i in self.axes]

    def joints_needed(self):
        return "a planar (2-D) task position"


@dataclasses.dataclass(frozen=True)
class Pose(TaskSpace):
    """``pose`` (m = 6, n >= 6): position and orientation. The desired pose is
    (p_d, r_d), r_d the rotation vector of R_d (rad); X~ = (p_d - p, e), e =
    log(R_d R^T)^vee (rad); the terms are the module docstring's exact ones: x = (p, -e),
    xd = (p_d, 0), J = [J_v; J_r(e)^-1 J_w], Xd_dot = (p_d_dot, J_l(e)^-1 omega_d)."""

    name: str = "pose"
    dim: int = 6
    orientation: bool = True

    def terms_sf(self, joint_types, rots_true, rots_nom, pos, j_true_lin, j_nom_lin,
                 x_dot_lin, qd, xd, xd_dot) -> TaskTerms:
        rot_tip = rots_true[-1]
        r_d = so3.exp_sf(xd[3:])
        # e is read by X, both Jacobian inverses and through them every entry of J and
        # Xd_dot: computed once (XLA's default fusion only; jaxvcs.model.fusion)
        e = materialize_for_default_fusion(so3.log_sf(mmul(r_d, mtrans(rot_tip))))
        jr_inv = so3.right_jacobian_inverse_sf(e)
        ang = mmul(jr_inv, angular_jacobian_sf(joint_types, rots_true))
        # the nominal rotations are the true ones where the robots share their joint
        # trig (link lengths do not rotate): one product, not the same one twice
        ang_nom = (ang if rots_nom is rots_true else
                   mmul(jr_inv, angular_jacobian_sf(joint_types, rots_nom)))
        j_true, j_nom = j_true_lin + ang, j_nom_lin + ang_nom
        rate = xd_dot[:3] + mvec(so3.left_jacobian_inverse_sf(e), xd_dot[3:])
        return TaskTerms(x=pos + [-v for v in e], xd=xd[:3] + [0.0, 0.0, 0.0],
                         xd_dot=rate, j_true=j_true, j_nom=j_nom, x_dot=mvec(j_true, qd),
                         x_out=pos + so3.log_sf(rot_tip), xd_out=xd)

    def point_sf(self, rot_tip, pos):
        return list(pos) + so3.log_sf(rot_tip)

    def error_sf(self, rot_tip, pos, xd):
        return vsub(xd[:3], pos) + so3.log_sf(mmul(so3.exp_sf(xd[3:]), mtrans(rot_tip)))

    def error(self, robot, q, xd):
        rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
        return from_list(self.error_sf(rots[-1], origins[-1], to_list(jnp.asarray(xd))),
                         robot.dh.dtype)

    def jacobian(self, robot, q, xd=None):
        rots, origins = frames_sf(robot, to_list(jnp.asarray(q)))
        lin = jacobian_sf(robot.joint_types, rots, origins)
        ang = angular_jacobian_sf(robot.joint_types, rots)
        if xd is not None:
            e = so3.log_sf(mmul(so3.exp_sf(to_list(jnp.asarray(xd))[3:]), mtrans(rots[-1])))
            ang = mmul(so3.right_jacobian_inverse_sf(e), ang)
        return from_list(lin + ang, robot.dh.dtype)

    def coordinate_names(self):
        return list(_XYZ) + ["rx", "ry", "rz"]

    def joints_needed(self):
        return "a 6-D pose task (position and orientation)"


# the spaces by name: the spelling of trajectories (``space``), files and records
TASK_SPACES = {"planar": Planar(), "planar_xz": Planar(name="planar_xz", axes=(0, 2)),
               "planar_yz": Planar(name="planar_yz", axes=(1, 2)), "position": Position(),
               "pose": Pose()}
SPACES = {name: s.dim for name, s in TASK_SPACES.items()}  # -> m (as before)
# the two position coordinates of a planar space (base frame): x, y / x, z / y, z
PLANE_AXES = {name: s.axes for name, s in TASK_SPACES.items() if isinstance(s, Planar)}


def resolve(space) -> TaskSpace:
    """The :class:`TaskSpace` of a name (``"pose"``) or a space object itself."""
    if isinstance(space, TaskSpace):
        return space
    try:
        return TASK_SPACES[space]
    except (KeyError, TypeError):
        raise InputError(f"task space {space!r} must be one of {list(TASK_SPACES)}"
                         ) from None


def task_space(task) -> TaskSpace:
    """The :class:`TaskSpace` a trajectory names (its class attribute ``space``, a name
    or a space object; default ``position``). Raises InputError for an unknown name."""
    space = getattr(task, "space", "position")
    if isinstance(space, TaskSpace):
        return space
    if space not in TASK_SPACES:
        raise InputError(f"task {type(task).__name__}: space = {space!r} must be one of "
                         f"{list(TASK_SPACES)}")
    return TASK_SPACES[space]


def space_of(task) -> str:
    """The name of the task space a trajectory names (:func:`task_space`'s ``name``;
    default ``position``). Raises InputError for an unknown name."""
    return task_space(task).name


def dimension(space) -> int:
    """Task dimension m of a space (2, 3 or 6; a name or a space object)."""
    return resolve(space).dim


def check_joints(space, n_dof: int, robot_name: str | None = None) -> None:
    """A space of dimension m needs n >= m joints (the task Jacobian of full row rank);
    the InputError names the robot when robot_name is given."""
    space = resolve(space)
    if n_dof < space.dim:
        who = f"robot {robot_name!r}: n_dof" if robot_name else "robot.n_dof"
        raise InputError(f"{who} = {n_dof}: {space.joints_needed()} needs at least "
                         f"{space.dim} joints")


def angular_jacobian_sf(joint_types: tuple, rots: list) -> list:
    """Angular rows of the geometric Jacobian (3 x n list): omega = J_w qdot, rad/s,
    base coordinates (z_{i-1} for a revolute joint, 0 for a prismatic one)."""
    cols = [mcol(rots[i], 2) if jt == REVOLUTE else [0.0, 0.0, 0.0]
            for i, jt in enumerate(joint_types) if jt != LOCKED]
    return mtrans(cols)


# ------------------------------------------------------------------ the functions by space
# (a name or a space object; kept for their callers: each is the space's method)

def task_terms_sf(space, joint_types: tuple, rot_tip: list, rots_true: list,
                  rots_nom: list, pos: list, j_true_lin: list, j_nom_lin: list, qd: list,
                  xd: list, xd_dot: list) -> TaskTerms:
    """The :class:`TaskTerms` of a space from the kinematics of the loop (tip rotation,
    frame rotations of the true and the nominal robot, tip position pos, position
    Jacobians) and the trajectory's xd, xd_dot (the pose's: (p_d, r_d) and
    (p_d_dot, omega_d)): :meth:`TaskSpace.terms_sf` with x_dot = J qdot."""
    return resolve(space).terms_sf(joint_types, rots_true, rots_nom, pos, j_true_lin,
                                   j_nom_lin, mvec(j_true_lin, qd), qd, xd, xd_dot)


def task_point_sf(space, rot_tip: list, pos: list) -> list:
    """Natural task coordinates of the tip (scalar form, m,): planar the plane's two
    position coordinates, m; position the tip's origin pos, m; pose (pos m, rotation
    vector of rot_tip rad). These are what a record (x, xd) holds."""
    return resolve(space).point_sf(rot_tip, pos)


def task_error_sf(space, rot_tip: list, pos: list, xd: list) -> list:
    """X~ (scalar form, m,) of the tip (rotation rot_tip, origin pos) against the desired
    task coordinates xd: planar / position xd - X, m; pose (p_d - p m, log(R_d R^T) rad),
    xd = (p_d, r_d). Its norm is the running cost of Cf in any space."""
    return resolve(space).error_sf(rot_tip, pos, xd)


def task_value(robot: Robot, q: jax.Array, space) -> jax.Array:
    """Task coordinates of the tip at q, (m,): planar (x, y) m; position X m; pose
    (X m, rotation vector of the tip's rotation rad)."""
    return resolve(space).value(robot, q)


def task_error(robot: Robot, q: jax.Array, space, xd: jax.Array) -> jax.Array:
    """X~ (m,) at q against the desired task coordinates xd (the pose: (p_d, r_d)):
    planar / position xd - X; pose (p_d - p, log(R_d R^T))."""
    return resolve(space).error(robot, q, xd)


def task_jacobian(robot: Robot, q: jax.Array, space, xd: jax.Array | None = None
                  ) -> jax.Array:
    """Task Jacobian (m, n) at q: planar rows x, y of the position Jacobian; position the
    position Jacobian; pose [J_v; J_r(e)^-1 J_w] at the error e against xd (None: e = 0,
    the geometric Jacobian)."""
    return resolve(space).jacobian(robot, q, xd)


def error_and_jacobian(robot: Robot, q: jax.Array, space, xd: jax.Array
                       ) -> tuple[jax.Array, jax.Array]:
    """(:func:`task_error`, :func:`task_jacobian`) at q against xd, as one function: the
    pair a Newton step reads. Jitted as one program (the space static), the two share
    the frames, and under the commands' multi-output fusion (jaxvcs.jobs.xla_flags) the
    pair is also the fast program: measured on the Panda's pose task, float32, the
    Jacobian alone compiled in 1.7 s and ran 8.2 ms a call (one loop fusion), the pair
    0.9 s and 0.08 ms (experiments/PERFORMANCE.md, "issue 28, thirteenth step")."""
    return task_error(robot, q, space, xd), task_jacobian(robot, q, space, xd)


_error_and_jacobian_compiled = jax.jit(error_and_jacobian, static_argnums=2)


def _paired(both):
    """(q -> X~, q -> J) from one function q -> (X~, J) on concrete values: the last q's
    pair is kept, so a Newton step's two reads at one q run the program once."""
    last = [None, None]

    def at(q):
        a = np.asarray(q)
        key = (a.dtype.str, a.shape, a.tobytes())
        if last[0] != key:
            last[0], last[1] = key, both(q)
        return last[1]
    return (lambda q: at(q)[0]), (lambda q: at(q)[1])


def task_inverse_kinematics(robot: Robot, space, xd, q_guess, tol: float | None = None,
                            max_iter: int = 100) -> np.ndarray:
    """Joint position with zero task error X~ against xd, by Newton steps on X~ with the
    task Jacobian (least squares: the smallest step for n > m), on concrete values; the
    branch is the one q_guess lies in. Raises ValueError if it does not converge."""
    return _newton_inverse_kinematics(robot, resolve(space), xd, q_guess, tol, max_iter)


def _newton_inverse_kinematics(robot: Robot, space: TaskSpace, xd, q_guess, tol, max_iter
                               ) -> np.ndarray:
    q = np.asarray(q_guess, float)
    xd = np.asarray(xd, float)
    fns = space.newton_functions(robot, xd)
    if tol is None:
        tol = 50 * float(jnp.finfo(robot.dh.dtype).eps) * max(1.0, np.abs(xd).max())
    err = np.inf
    for _ in range(max_iter):
        r = np.asarray(fns[0](q))
        err = float(np.linalg.norm(r))
        if err < tol:
            return q
        q = q + np.linalg.lstsq(np.asarray(fns[1](q)), r, rcond=None)[0]
    raise ValueError(f"inverse kinematics ({space.name} task): no solution for "
                     f"{xd.tolist()} from q_guess = {np.asarray(q_guess).tolist()} (residual "
                     f"{err:.3g}); is the target inside the workspace and away from "
                     "singularities?")
