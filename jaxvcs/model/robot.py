"""Serial-chain robot described by tables: joint frames, inertial table, joint types.

A :class:`Robot` is a pytree. Its joint types are static (they decide the structure of
the computation); every number (DH table, masses, centres of mass, inertia tensors,
gravity) is an array leaf, so it can be traced, batched and differentiated, e.g. a
payload mass or a link-length error of an uncertainty scenario.

Conventions (SI units):

* Standard (distal) DH: ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` maps frame i
  to frame i-1; joint i moves about / along ``z_{i-1}``; link i is rigid with frame i.
* ``dh[i] = (theta, d, a, alpha)``: for a revolute joint ``theta`` is an offset added to
  the joint variable, for a prismatic joint ``d`` is the offset; for a locked joint the
  row is used as it stands (the joint is held at that value, the link rides rigidly on
  its predecessor).
* General joint frames (a robot from URDF, :mod:`jaxvcs.studies.urdf`): with ``fixed_rot`` /
  ``fixed_xyz`` given, ``T_i = Rz(theta_i) Tz(d_i) F_i`` with a general rigid transform
  ``F_i = (fixed_rot[i], fixed_xyz[i])`` in place of DH's ``Tx(a_i) Rx(alpha_i)`` (DH is the
  case ``F_i = (Rx(alpha_i), (a_i, 0, 0))``: one way to write the same frames), and frame 0
  is ``(base_rot, base_xyz)`` in the base (world) frame instead of the identity. Columns
  ``a`` and ``alpha`` of ``dh`` are then unused and must be 0; theta and d stay the joint
  offsets. Joint i still moves about / along ``z_{i-1}`` through ``o_{i-1}`` and link i is
  rigid with frame i, so every recursion of :mod:`jaxvcs.model.kinematics` and
  :mod:`jaxvcs.model.dynamics` takes either form unchanged.
* ``com[i]`` is the centre of mass of link i in frame i (m); ``inertia[i]`` the 3x3
  inertia tensor about that centre of mass, in frame-i axes (kg m^2).
* ``gravity`` is the gravity acceleration vector in the base frame (m/s^2).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.core.host_arrays import host_array

REVOLUTE = "revolute"
PRISMATIC = "prismatic"
LOCKED = "locked"
JOINT_TYPES = (REVOLUTE, PRISMATIC, LOCKED)
# Most links a robot may have: the closed loop's scalar form unrolls the kinematics and
# dynamics per joint (trace size ~ n^3), so a table of 100 links would trace for hours.
MAX_LINKS = 16


class JointLimits(NamedTuple):
    """Per generalized coordinate (n_dof,) limits, as a URDF's <limit> gives them.

    lower, upper: position, rad or m (+-inf where none, e.g. a continuous joint);
    velocity: rad/s or m/s; effort: N m or N (inf where none). Kept for the user and for
    the motor sizing rule (:mod:`jaxvcs.studies.urdf_motors`); the simulation does not clip q.
    """

    lower: jax.Array
    upper: jax.Array
    velocity: jax.Array
    effort: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Robot:
    """A serial chain of rigid links.

    Attributes:
      dh: (nl, 4) rows ``(theta, d, a, alpha)`` in rad and m.
      mass: (nl,) link masses, kg.
      com: (nl, 3) centre of mass of each link in its own frame, m.
      inertia: (nl, 3, 3) inertia tensor about the centre of mass, frame axes, kg m^2.
      gravity: (3,) gravity acceleration in the base frame, m/s^2.
      fixed_rot, fixed_xyz: (nl, 3, 3), (nl, 3) general fixed parts F_i (None: DH).
      base_rot, base_xyz: (3, 3), (3,) pose of frame 0 in the base frame (None: identity).
      limits: :class:`JointLimits` or None (kept, not enforced).
      joint_types: static tuple of ``"revolute" | "prismatic" | "locked"``.
      name: static label.
      joint_names: static tuple of the n_dof joint names (a URDF's; may be empty).
    """

    dh: jax.Array
    mass: jax.Array
    com: jax.Array
    inertia: jax.Array
    gravity: jax.Array
    fixed_rot: Optional[jax.Array] = None
    fixed_xyz: Optional[jax.Array] = None
    base_rot: Optional[jax.Array] = None
    base_xyz: Optional[jax.Array] = None
    limits: Optional[JointLimits] = None
    joint_types: tuple = dataclasses.field(metadata=dict(static=True), default=())
    name: str = dataclasses.field(metadata=dict(static=True), default="robot")
    joint_names: tuple = dataclasses.field(metadata=dict(static=True), default=())

    @property
    def is_dh(self) -> bool:
        """True when the frames are standard DH rows (no general fixed parts)."""
        return self.fixed_rot is None

    @property
    def n_links(self) -> int:
        return len(self.joint_types)

    @property
    def active(self) -> tuple:
        """Indices of the links whose joints are generalized coordinates."""
        return tuple(i for i, j in enumerate(self.joint_types) if j != LOCKED)

    @property
    def n_dof(self) -> int:
        return len(self.active)

    def replace(self, **changes) -> "Robot":
        return dataclasses.replace(self, **changes)


def make_robot(dh, mass, com, inertia, joint_types, gravity=(0.0, 0.0, -9.81),
               name="robot", dtype=None, fixed_rot=None, fixed_xyz=None, base_rot=None,
               base_xyz=None, limits=None, joint_names=()) -> Robot:
    """Build a :class:`Robot` from tables, checking shapes and physical validity.

    Args:
      dh: (nl, 4) DH rows ``(theta, d, a, alpha)``.
      mass: (nl,) kg, each > 0 (a massless link may use a tiny mass only if its
        inertia is zero too; we accept 0 only for all-zero inertia).
      com: (nl, 3) m.
      inertia: (nl, 3, 3) kg m^2, symmetric positive semi-definite, obeying the
        triangle inequality of principal moments.
      joint_types: sequence of ``"revolute" | "prismatic" | "locked"``.
      gravity: (3,) m/s^2.
      fixed_rot, fixed_xyz, base_rot, base_xyz: general joint frames (all four or none;
        see the module docstring); fixed_rot[i] and base_rot must be rotations.
      limits: optional :class:`JointLimits` of (n_dof,) arrays.

    Raises:
      ValueError: naming the field, the offending value and the rule.
    """
    joint_types = tuple(joint_types)
    nl = len(joint_types)
    if nl > MAX_LINKS:
        raise InputError(f"joint_types: {nl} joints; a robot may have at most {MAX_LINKS} "
                         "(the closed loop is unrolled per joint)")
    for i, jt in enumerate(joint_types):
        if jt not in JOINT_TYPES:
            raise InputError(f"joint_types[{i}] = {jt!r}: must be one of {JOINT_TYPES}")
    arrays = dict(dh=np.asarray(dh, float), mass=np.asarray(mass, float),
                  com=np.asarray(com, float), inertia=np.asarray(inertia, float),
                  gravity=np.asarray(gravity, float))
    shapes = dict(dh=(nl, 4), mass=(nl,), com=(nl, 3), inertia=(nl, 3, 3), gravity=(3,))
    for key, shape in shapes.items():
        if arrays[key].shape != shape:
            raise InputError(f"{key} has shape {arrays[key].shape}: expected {shape} "
                             f"for {nl} links (one row per entry of joint_types)")
        if not np.all(np.isfinite(arrays[key])):
            raise InputError(f"{key} contains non-finite values: {arrays[key]}")
    if all(jt == LOCKED for jt in joint_types):
        raise InputError("joint_types: at least one joint must be revolute or prismatic")
    for i in range(nl):
        check_link_inertia(i, arrays["mass"][i], arrays["inertia"][i])
    general = dict(fixed_rot=fixed_rot, fixed_xyz=fixed_xyz, base_rot=base_rot,
                   base_xyz=base_xyz)
    given = [k for k, v in general.items() if v is not None]
    if given and len(given) != 4:
        raise InputError(f"general joint frames: {sorted(given)} given; fixed_rot, "
                         "fixed_xyz, base_rot and base_xyz go together")
    if given:
        gshapes = dict(fixed_rot=(nl, 3, 3), fixed_xyz=(nl, 3), base_rot=(3, 3),
                       base_xyz=(3,))
        for key, shape in gshapes.items():
            arr = np.asarray(general[key], float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise InputError(f"{key} has shape {arr.shape}: expected finite {shape}")
            arrays[key] = arr
        for key, rot in [("base_rot", arrays["base_rot"])] + [
                (f"fixed_rot[{i}]", arrays["fixed_rot"][i]) for i in range(nl)]:
            if (not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9)
                    or np.linalg.det(rot) < 0):
                raise InputError(f"{key} = {rot.tolist()}: must be a rotation matrix")
        if np.any(arrays["dh"][:, 2:] != 0):
            raise InputError("dh columns a and alpha must be 0 with general joint frames "
                             "(the fixed parts F_i replace Tx(a) Rx(alpha))")
    dt = dtype or jnp.result_type(float)
    out = {k: host_array(v, dt) for k, v in arrays.items()}   # no compiled conversions
    if limits is not None:
        n_dof = sum(jt != LOCKED for jt in joint_types)
        vals = [np.asarray(v, float) for v in limits]
        if any(v.shape != (n_dof,) for v in vals):
            raise InputError(f"limits: each of lower, upper, velocity, effort must have "
                             f"shape ({n_dof},)")
        out["limits"] = JointLimits(*(host_array(v, dt) for v in vals))
    return Robot(**out, joint_types=joint_types, name=name,
                 joint_names=tuple(joint_names))


def check_link_inertia(i: int, m: float, inertia: np.ndarray, tol: float = 1e-9) -> None:
    if m < 0 or (m == 0 and np.any(inertia != 0)):
        raise InputError(f"mass[{i}] = {m}: a link mass must be > 0 "
                         "(0 is accepted only with an all-zero inertia tensor)")
    if not np.allclose(inertia, inertia.T, atol=tol):
        raise InputError(f"inertia[{i}] = {inertia.tolist()}: an inertia tensor must be "
                         "symmetric")
    principal = np.linalg.eigvalsh(inertia)
    scale = max(1.0, float(np.abs(principal).max()))
    if principal.min() < -tol * scale:
        raise InputError(f"inertia[{i}] has principal moments {principal.tolist()}: an "
                         "inertia tensor must be positive semi-definite")
    a, b, c = principal
    if a + b < c - tol * scale:
        raise InputError(f"inertia[{i}] has principal moments {principal.tolist()}: they "
                         "violate the triangle inequality I1 + I2 >= I3")


def with_payload(robot: Robot, payload_mass) -> Robot:
    """Add a point mass (kg) at the origin of the last frame (the end effector).

    The last link's mass, centre of mass and inertia about its new centre of mass
    follow from the parallel-axis theorem, so the payload can be a traced scenario
    parameter.
    """
    m0 = robot.mass[-1]
    c0 = robot.com[-1]
    m = m0 + payload_mass
    c = (m0 * c0) / jnp.where(m > 0, m, 1.0)  # payload sits at the frame origin (0,0,0)

    def shift(mass, r):  # parallel-axis term of a point mass at offset r from the COM
        return mass * (jnp.dot(r, r) * jnp.eye(3, dtype=r.dtype) - jnp.outer(r, r))

    inertia = robot.inertia[-1] + shift(m0, c0 - c) + shift(payload_mass, -c)
    return robot.replace(mass=robot.mass.at[-1].set(m), com=robot.com.at[-1].set(c),
                         inertia=robot.inertia.at[-1].set(inertia))


def _rot_x(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def as_joint_frames(robot: Robot) -> Robot:
    """A DH robot written with general joint frames: ``F_i = (Rx(alpha_i), (a_i, 0, 0))``
    and frame 0 at the base. The same frames, so the same kinematics and dynamics (to
    rounding: tested to 1e-12); a robot with general frames is returned as it is."""
    if not isinstance(robot, Robot):
        raise InputError(f"as_joint_frames: robot is a {type(robot).__name__}: it must be a "
                         "jaxvcs.Robot (jaxvcs.make_robot)")
    dh = np.asarray(robot.dh, float)
    nl = len(robot.joint_types)
    if dh.shape != (nl, 4):
        raise InputError(f"as_joint_frames: robot.dh has shape {dh.shape}; it must have shape "
                         f"({nl}, 4), one row (theta, d, a, alpha) per joint")
    if not robot.is_dh:
        return robot
    rows = np.zeros((nl, 4))
    rows[:, :2] = dh[:, :2]
    return make_robot(rows, robot.mass, robot.com, robot.inertia, robot.joint_types,
                      robot.gravity, name=robot.name, dtype=robot.dh.dtype,
                      fixed_rot=np.stack([_rot_x(a) for a in dh[:, 3]]),
                      fixed_xyz=np.stack([[a, 0.0, 0.0] for a in dh[:, 2]]),
                      base_rot=np.eye(3), base_xyz=np.zeros(3), limits=robot.limits,
                      joint_names=robot.joint_names)


def expand_to_links(joint_types: tuple, v: list) -> list:
    """Generalized n_dof list -> per-link list, a literal 0.0 on locked links (its
    products then fold away in the scalar-form recursions; jaxvcs.model.dynamics and
    jaxvcs.model.dynamics_arrays)."""
    out, k = [], 0
    for jt in joint_types:
        if jt == LOCKED:
            out.append(0.0)
        else:
            out.append(v[k])
            k += 1
    return out
