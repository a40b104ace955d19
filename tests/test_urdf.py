"""Robots from URDF against the tools users trust, loading the SAME file.

Pinocchio (buildModelFromUrdf): forward kinematics of the tip link, its geometric
Jacobian (LOCAL_WORLD_ALIGNED), M(q) (CRBA), C(q, qd) qd (nonLinearEffects - gravity) and
g(q), at random states, for every shipped URDF and for random URDFs with general joint
frames (random origins and rpy, unaligned axes, prismatic and continuous joints, fixed
joints carrying inertia, inertials with their own rpy). MuJoCo (its URDF compiler):
forward dynamics qdd = M^-1 (tau - C qd - g) at random states and torques. The Puma 560
URDF equals the DH Puma (jaxvcs.model.robots.puma560) to 1e-12.
"""

import os
import subprocess
import sys

import jax
import numpy as np
import pinocchio as pin
import pytest

import jaxvcs
from jaxvcs.model import dynamics
from jaxvcs.model.kinematics import geometric_jacobian
from jaxvcs.model.robot import as_joint_frames
from jaxvcs.studies.urdf import robot_from_urdf

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
SHIPPED = ["planar2", "ur5e", "panda", "puma560"]
N_STATES = 6
TOL = 1e-10

@jax.jit
def quantities(robot, q, qd):
    """(FK, geometric Jacobian, M, C qd + g, g): one program per robot, not five."""
    return (jaxvcs.forward_kinematics(robot, q), geometric_jacobian(robot, q),
            dynamics.mass_matrix(robot, q), dynamics.bias_forces(robot, q, qd),
            dynamics.gravity_forces(robot, q))


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def pin_q(model, q):
    """jaxvcs q (one angle per joint) -> Pinocchio q (cos, sin for continuous joints)."""
    out = []
    for k, jnt in enumerate(model.joints[1:]):
        if jnt.nq == 2:
            out += [np.cos(q[k]), np.sin(q[k])]
        else:
            out.append(q[k])
    return np.array(out)


def states(robot, seed, n=N_STATES):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.limits.lower), np.asarray(robot.limits.upper)
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    for _ in range(n):
        q = lo + (hi - lo) * rng.uniform(0.05, 0.95, robot.n_dof)
        yield q, rng.normal(size=robot.n_dof), rng.normal(size=robot.n_dof)


def pinocchio_errors(path, seed=0):
    """Worst relative error of each quantity over random states."""
    robot, info = robot_from_urdf(path)
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    assert model.nv == robot.n_dof
    assert tuple(model.names[1:]) == info.joint_names
    tip = model.getFrameId(info.tip_link)
    worst = dict(fk=0.0, jac=0.0, M=0.0, Cqd=0.0, g=0.0)
    for q, qd, _ in states(robot, seed):
        qp = pin_q(model, q)
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        m_pin = pin.crba(model, data, qp)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        g_pin = pin.computeGeneralizedGravity(model, data, qp)
        cqd_pin = pin.nonLinearEffects(model, data, qp, qd) - g_pin
        j_pin = pin.computeFrameJacobian(model, data, qp, tip, pin.LOCAL_WORLD_ALIGNED)
        x, jac, m, b, g = (np.asarray(v) for v in quantities(robot, q, qd))
        worst["fk"] = max(worst["fk"], rel(x, data.oMf[tip].translation))
        worst["jac"] = max(worst["jac"], rel(jac, j_pin))
        worst["M"] = max(worst["M"], rel(m, m_pin))
        worst["Cqd"] = max(worst["Cqd"], rel(b - g, cqd_pin))
        worst["g"] = max(worst["g"], rel(g, g_pin))
    return worst


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.slow
def test_shipped_urdf_matches_pinocchio(name):
    worst = pinocchio_errors(os.path.join(ROBOTS, f"{name}.urdf"))
    print(name, worst)
    assert max(worst.values()) <= TOL, worst


@pytest.mark.slow
def test_shipped_urdf_forward_dynamics_matches_mujoco():
    import mujoco
    worst = {}
    for name in SHIPPED:
        path = os.path.join(ROBOTS, f"{name}.urdf")
        robot, info = robot_from_urdf(path)
        model = mujoco.MjModel.from_xml_path(path)
        data = mujoco.MjData(model)
        assert model.nv == robot.n_dof
        assert [model.joint(i).name for i in range(model.njnt)] == list(info.joint_names)
        worst[name] = 0.0
        for q, qd, tau in states(robot, 7):
            data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qd, tau
            data.ctrl[:] = 0.0
            mujoco.mj_forward(model, data)
            assert data.nefc == 0     # no limit or contact constraint acting
            _, _, m, b, _ = quantities(robot, q, qd)
            qdd = np.linalg.solve(np.asarray(m), tau - np.asarray(b))
            worst[name] = max(worst[name], rel(qdd, data.qacc))
    print("MuJoCo forward dynamics, worst relative error:", worst)
    assert max(worst.values()) <= 1e-9, worst


@pytest.mark.slow
def test_puma_urdf_equals_dh_puma():
    dh = jaxvcs.model.robots.puma560()
    urdf, _ = robot_from_urdf(os.path.join(ROBOTS, "puma560.urdf"))
    general = as_joint_frames(dh)
    for q, qd, _ in states(urdf, 3):
        ref = quantities(dh, q, qd)
        for other in (urdf, general):
            for a, b in zip(quantities(other, q, qd), ref):   # FK, J, M, C qd + g, g
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_shipped_files_are_the_writer_output():
    """examples/robots/*.urdf are what write_urdfs.py writes from the published tables."""
    out = subprocess.run([sys.executable, os.path.join(ROBOTS, "write_urdfs.py"), "--check"],
                         capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert out.returncode == 0, out.stdout + out.stderr


def test_limits_and_transmissions_are_kept():
    robot, info = robot_from_urdf(os.path.join(ROBOTS, "panda.urdf"))
    np.testing.assert_allclose(robot.limits.lower[3], -3.0718)
    np.testing.assert_allclose(robot.limits.upper[5], 3.7525)
    np.testing.assert_allclose(robot.limits.velocity, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(robot.limits.effort, [87.0] * 4 + [12.0] * 3)
    assert np.all(np.isnan(info.reductions))
    _, info = robot_from_urdf(os.path.join(ROBOTS, "puma560.urdf"))
    np.testing.assert_allclose(info.reductions, [62.6111, 107.815, 53.7063, 76.0364,
                                                 71.923, 76.686])


# ------------------------------------------------------------- random general URDFs

def _fmt(v):
    return " ".join(repr(float(x)) for x in v)


def _random_inertial(rng, with_rpy=True):
    principal = np.sort(rng.uniform(0.01, 0.2, 3))
    principal[2] = min(principal[2], 0.9 * (principal[0] + principal[1]))
    a = rng.normal(size=(3, 3))
    rot, _ = np.linalg.qr(a)
    tensor = rot @ np.diag(principal) @ rot.T
    rpy = rng.uniform(-np.pi, np.pi, 3) if with_rpy else np.zeros(3)
    return (f'<inertial><origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rpy)}"/>'
            f'<mass value="{_fmt([rng.uniform(0.5, 5.0)])}"/><inertia ixx="{_fmt([tensor[0, 0]])}" '
            f'ixy="{_fmt([tensor[0, 1]])}" ixz="{_fmt([tensor[0, 2]])}" iyy="{_fmt([tensor[1, 1]])}" '
            f'iyz="{_fmt([tensor[1, 2]])}" izz="{_fmt([tensor[2, 2]])}"/></inertial>')


def random_urdf(seed, n=5):
    """A chain of n moving joints (revolute, continuous, prismatic; random origins, rpy and
    axes, some along +-x/y/z), fixed links with inertia between them and after the tip."""
    rng = np.random.default_rng(seed)
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    kinds = ["revolute", "continuous", "prismatic", "revolute", "revolute"][:n]
    rng.shuffle(kinds)
    for k in range(n):
        if k == 2:   # a fixed link with its own inertia between two moving joints
            links.append(f'<link name="spacer">{_random_inertial(rng)}</link>')
            joints.append(f'<joint name="fix_spacer" type="fixed"><parent link="{parent}"/>'
                          f'<child link="spacer"/><origin xyz="{_fmt(rng.uniform(-0.3, 0.3, 3))}"'
                          f' rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>')
            parent = "spacer"
        axis = (rng.normal(size=3) if k % 2 == 0
                else np.eye(3)[rng.integers(3)] * rng.choice([-1.0, 1.0]))
        child = f"link{k}"
        links.append(f'<link name="{child}">{_random_inertial(rng, with_rpy=k != 1)}</link>')
        limit = ('' if kinds[k] == "continuous" else
                 '<limit lower="-3.0" upper="3.0" velocity="2.0" effort="50.0"/>')
        joints.append(f'<joint name="j{k}" type="{kinds[k]}"><parent link="{parent}"/>'
                      f'<child link="{child}"/><origin xyz="{_fmt(rng.uniform(-0.5, 0.5, 3))}" '
                      f'rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/><axis xyz="{_fmt(axis)}"/>'
                      f'{limit}</joint>')
        parent = child
    links.append(f'<link name="tool">{_random_inertial(rng)}</link><link name="tcp"/>')
    joints.append(f'<joint name="fix_tool" type="fixed"><parent link="{parent}"/>'
                  f'<child link="tool"/><origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" '
                  f'rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>'
                  '<joint name="fix_tcp" type="fixed"><parent link="tool"/><child link="tcp"/>'
                  f'<origin xyz="0.0 0.0 0.1" rpy="0.3 0.0 0.0"/></joint>')
    return f'<robot name="random{seed}">' + "".join(links + joints) + "</robot>"


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow
def test_random_general_urdf_matches_pinocchio(seed, tmp_path):
    path = tmp_path / f"random{seed}.urdf"
    path.write_text(random_urdf(seed))
    robot, info = robot_from_urdf(str(path))
    assert info.tip_link == "tcp"
    worst = pinocchio_errors(str(path), seed)
    print(seed, worst)
    assert max(worst.values()) <= TOL, worst


def test_random_general_urdf_forward_dynamics_matches_mujoco(tmp_path):
    import mujoco
    path = tmp_path / "random5.urdf"
    path.write_text(random_urdf(5))
    robot, _ = robot_from_urdf(str(path))
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    worst = 0.0
    for q, qd, tau in states(robot, 11):
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qd, tau
        mujoco.mj_forward(model, data)
        assert data.nefc == 0
        _, _, m, b, _ = quantities(robot, q, qd)
        qdd = np.linalg.solve(np.asarray(m), tau - np.asarray(b))
        worst = max(worst, rel(qdd, data.qacc))
    assert worst <= 1e-9, worst
