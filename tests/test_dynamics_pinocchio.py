"""Independent oracle: Pinocchio's CRBA / RNEA / kinematics against jaxvcs.

The Pinocchio model is rebuilt here from a Robot's tables by a generic function (no
robot-specific code): joint i (moving about / along z_{i-1}) is placed at the previous
link's constant DH transform; its link (frame i) sits at that joint's constant DH
transform; a locked link is appended as a rigid body to the joint that carries its
predecessor, with the placements composed.
"""

import jax
import numpy as np
import pinocchio as pin
import pytest

import jaxvcs
from jaxvcs.model.robot import LOCKED, PRISMATIC, REVOLUTE

N_SAMPLES = 20
TOL = 1e-9


# The compile-fast XLA settings come from tests/conftest.py (process-wide), so these
# jitted functions compile the same programs as test_dynamics_identities.py's.
mass_matrix = jax.jit(jaxvcs.mass_matrix)
bias_forces = jax.jit(jaxvcs.bias_forces)
inverse_dynamics = jax.jit(jaxvcs.inverse_dynamics)
forward_kinematics = jax.jit(jaxvcs.forward_kinematics)
jacobian = jax.jit(jaxvcs.jacobian)


def dh_se3(theta, d, a, alpha):
    """Rz(theta) Tz(d) Tx(a) Rx(alpha) as a pin.SE3."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    rot = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([a * ct, a * st, d]))


def pinocchio_model(robot):
    """A pin.Model of the Robot's tables and the id of its tip frame (origin of the last frame)."""
    dh = np.asarray(robot.dh, float)
    mass = np.asarray(robot.mass, float)
    com = np.asarray(robot.com, float)
    inertia = np.asarray(robot.inertia, float)
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(robot.gravity, float), np.zeros(3))
    parent = 0                    # joint carrying frame i-1
    frame_in_parent = pin.SE3.Identity()  # pose of frame i-1 in that joint's frame
    for i, jt in enumerate(robot.joint_types):
        theta, d, a, alpha = dh[i]
        body = pin.Inertia(mass[i], com[i], inertia[i])
        if jt == LOCKED:
            frame_in_parent = frame_in_parent * dh_se3(theta, d, a, alpha)
            model.appendBodyToJoint(parent, body, frame_in_parent)
            continue
        joint = pin.JointModelRZ() if jt == REVOLUTE else pin.JointModelPZ()
        assert jt in (REVOLUTE, PRISMATIC)
        parent = model.addJoint(parent, joint, frame_in_parent, f"joint{i + 1}")
        frame_in_parent = dh_se3(theta, d, a, alpha)  # joint value 0, offsets in the row
        model.appendBodyToJoint(parent, body, frame_in_parent)
    tip = model.addFrame(pin.Frame("tip", parent, frame_in_parent, pin.FrameType.OP_FRAME))
    return model, tip


def random_states(robot, rng, n):
    nd = robot.n_dof
    prismatic = np.array([robot.joint_types[i] == PRISMATIC for i in robot.active])
    q = rng.uniform(-np.pi, np.pi, (n, nd))
    q[:, prismatic] = rng.uniform(-0.5, 0.5, (n, int(prismatic.sum())))
    qd = rng.uniform(-2.0, 2.0, (n, nd))
    qdd = rng.uniform(-5.0, 5.0, (n, nd))
    return q, qd, qdd


def rel_err(value, reference):
    value, reference = np.asarray(value), np.asarray(reference)
    return np.linalg.norm(value - reference) / max(np.linalg.norm(reference), 1e-300)


ROBOTS = {"scara": jaxvcs.scara, "puma560": jaxvcs.puma560}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def case(request):
    robot = ROBOTS[request.param]()
    model, tip = pinocchio_model(robot)
    return robot, model, tip


def test_model_matches_tables(case):
    robot, model, _ = case
    assert model.nq == model.nv == robot.n_dof
    # the locked link's mass is carried by the last joint; total mass preserved
    total = sum(model.inertias[j].mass for j in range(model.njoints))
    np.testing.assert_allclose(total, float(np.sum(robot.mass)), rtol=1e-14)


@pytest.mark.parametrize("check", ["mass_matrix", "bias_forces", "inverse_dynamics",
                                   "forward_kinematics", "jacobian"])
@pytest.mark.slow
def test_against_pinocchio(case, check):
    robot, model, tip = case
    data = model.createData()
    rng = np.random.default_rng(20150 + len(robot.joint_types))
    errs = []
    for q, qd, qdd in zip(*random_states(robot, rng, N_SAMPLES)):
        if check == "mass_matrix":
            ref = pin.crba(model, data, q)
            ref = np.triu(ref) + np.triu(ref, 1).T
            val = mass_matrix(robot, q)
        elif check == "bias_forces":
            ref = pin.nonLinearEffects(model, data, q, qd)
            val = bias_forces(robot, q, qd)
        elif check == "inverse_dynamics":
            ref = pin.rnea(model, data, q, qd, qdd)
            val = inverse_dynamics(robot, q, qd, qdd)
        elif check == "forward_kinematics":
            pin.framesForwardKinematics(model, data, q)
            ref = data.oMf[tip].translation
            val = forward_kinematics(robot, q)
        else:
            ref = pin.computeFrameJacobian(model, data, q, tip,
                                           pin.LOCAL_WORLD_ALIGNED)[:3]
            val = jacobian(robot, q)
        errs.append(rel_err(val, ref))
    worst = max(errs)
    print(f"{robot.name} {check}: max relative error {worst:.2e}")
    assert worst < TOL, f"{robot.name} {check}: relative error {worst:.3e} >= {TOL}"


def test_payload_against_pinocchio_point_mass(case):
    """with_payload(robot, m) == the robot's own tables plus a point mass m appended at
    the last frame origin in Pinocchio (D, and the full inverse dynamics with gravity)."""
    robot, model, tip = case
    m = 2.5
    loaded = jaxvcs.with_payload(robot, m)
    model = model.copy()
    frame = model.frames[tip]
    model.appendBodyToJoint(frame.parentJoint, pin.Inertia(m, np.zeros(3), np.zeros((3, 3))),
                            frame.placement)
    data = model.createData()
    rng = np.random.default_rng(7)
    worst_d = worst_tau = 0.0
    for q, qd, qdd in zip(*random_states(robot, rng, N_SAMPLES)):
        ref = pin.crba(model, data, q)
        ref = np.triu(ref) + np.triu(ref, 1).T
        worst_d = max(worst_d, rel_err(mass_matrix(loaded, q), ref))
        worst_tau = max(worst_tau, rel_err(inverse_dynamics(loaded, q, qd, qdd),
                                           pin.rnea(model, data, q, qd, qdd)))
    print(f"{robot.name} payload: D {worst_d:.2e}, tau {worst_tau:.2e}")
    assert worst_d < TOL and worst_tau < TOL
