"""[issue 30] The initial joint position solved by inverse kinematics lies inside the robot's
joint limits (jaxvcs.model.joint_limits.start_inside_limits, used by paper_params):
before, a 7-joint URDF arm without q_guess started at q4 = -16.6 rad against limits of
+-2.09 rad without a word. Oracles: forward kinematics of the answer (to 1e-9 m), the
limits themselves, the plain solver's answer (kept to the bit where it is inside)."""

import math
import os
import shutil

import numpy as np
import pytest

from jaxvcs.core.errors import InputError
from jaxvcs.model.joint_limits import start_inside_limits, wrap_into_limits
from jaxvcs.model.kinematics import forward_kinematics, inverse_kinematics
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.paper import paper_params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")
AXES = ["0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1"]


def arm7_urdf(limit: float) -> str:
    """A 7-joint arm (axes z y z y z y z, 0.3 m links, straight up at q = 0: singular),
    every joint limited to +-limit rad."""
    out = ['<?xml version="1.0"?>', '<robot name="arm7">', '  <link name="base"/>']
    parent = "base"
    for k in range(7):
        link, z = f"l{k + 1}", (0.1 if k == 0 else (0.3 if k % 2 == 1 else 0.0))
        out += [f'  <link name="{link}"><inertial><origin xyz="0 0 0.05" rpy="0 0 0"/>'
                '<mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" '
                'izz="0.01"/></inertial></link>',
                f'  <joint name="j{k + 1}" type="revolute"><parent link="{parent}"/>'
                f'<child link="{link}"/><origin xyz="0 0 {z}" rpy="0 0 0"/>'
                f'<axis xyz="{AXES[k]}"/><limit lower="{-limit}" upper="{limit}" '
                'velocity="2.0" effort="50"/></joint>']
        parent = link
    out += ['  <link name="tip"/>', '  <joint name="tipj" type="fixed"><parent link="l7"/>'
            '<child link="tip"/><origin xyz="0 0 0.1" rpy="0 0 0"/></joint>', '</robot>']
    return "\n".join(out)


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    folder = tmp_path_factory.mktemp("arm7")
    out = {}
    for name, limit in (("wide", 2.09), ("tight", 0.3)):
        path = folder / f"arm7_{name}.urdf"
        path.write_text(arm7_urdf(limit))
        out[name] = load_robot(str(path))
    task = folder / "start.toml"   # a circle whose start Xd(0) = centre + (r, 0, 0)
    task.write_text('kind = "circle"\ncenter = [0.3, 0.1, 0.6]\nradius = 0.1\n'
                    'rate = 1.0471975511965976\n')
    out["task"] = load_task(str(task))
    out["folder"] = folder
    return out


def _inside(robot, q):
    lo, hi = np.asarray(robot.limits.lower), np.asarray(robot.limits.upper)
    return bool(np.all((q >= lo) & (q <= hi)))


def test_seven_joint_urdf_without_q_guess_starts_inside_its_limits(arms):
    robot, motors, guess = arms["wide"]
    np.testing.assert_array_equal(guess, np.zeros(7))   # no q_guess: the ranges' middle
    xd0 = np.asarray(arms["task"].evaluate(0.0)[0], float)
    # the plain Newton solve from the (singular) guess reaches the target outside them
    plain = inverse_kinematics(robot, xd0, guess)
    assert not _inside(robot, wrap_into_limits(plain, -2.09 * np.ones(7), 2.09 * np.ones(7),
                                               np.ones(7, bool)))
    q0 = np.asarray(paper_params(robot=robot, motors=motors, q_guess=guess,
                                 task=arms["task"]).q0)
    assert _inside(robot, q0), q0
    np.testing.assert_allclose(np.asarray(forward_kinematics(robot, q0)), xd0, rtol=0,
                               atol=1e-9)


def test_whole_turns_bring_an_angle_inside_and_keep_the_pose(arms):
    robot = arms["wide"][0]
    lo, hi, rev = -2.09 * np.ones(7), 2.09 * np.ones(7), np.ones(7, bool)
    q = np.array([0.3, -1.0, 0.5, 1.2, -0.4, 0.9, 0.1])
    shifted = q + 2 * math.pi * np.array([0, 3, 0, -2, 0, 1, 0])
    w = wrap_into_limits(shifted, lo, hi, rev)
    np.testing.assert_allclose(w, q, rtol=0, atol=1e-13)
    assert w[0] == q[0] and w[2] == q[2]   # inside already: the same float
    np.testing.assert_allclose(np.asarray(forward_kinematics(robot, w)),
                               np.asarray(forward_kinematics(robot, shifted)), atol=1e-12)
    # no whole turn lands in [-0.3, 0.3] from 1.2: left as it is
    assert wrap_into_limits([1.2], [-0.3], [0.3], [True])[0] == 1.2
    # a prismatic coordinate is never shifted by 2 pi
    assert wrap_into_limits([7.0], [-1.0], [1.0], [False])[0] == 7.0


def test_no_solution_inside_the_limits_is_refused_naming_the_joint(arms):
    robot, motors, guess = arms["tight"]
    # below the shoulder (z = 0.3 m < 0.4 m): only reached by bending a joint past 0.3 rad
    xd0 = np.array([0.5, 0.0, 0.3])
    inverse_kinematics(robot, xd0, guess)   # reachable without the limits
    with pytest.raises(InputError, match=r"joint 'j2' at .* outside its limits \[-0\.3, 0\.3\]"
                                         r".*none inside the limits was found"):
        start_inside_limits(robot, "position", xd0, guess)


def test_panda_from_a_guess_outside_its_limits(tmp_path):
    # the Panda's joint 4 lies in [-3.07, -0.07] rad: q_guess = 0 is outside its limits
    shutil.copy(os.path.join(ROBOTS, "panda.urdf"), tmp_path / "panda.urdf")
    robot, motors, guess = load_robot(str(tmp_path / "panda.urdf"))   # no motors table
    xd0 = np.asarray(load_task(os.path.join(TASKS, "panda_circle.toml")).evaluate(0.0)[0])
    q = start_inside_limits(robot, "position", xd0, np.zeros(7))
    assert _inside(robot, q), q
    np.testing.assert_allclose(np.asarray(forward_kinematics(robot, q)), xd0, atol=1e-9)
    # the shipped example (its q_guess in panda.motors.toml) was inside already: the
    # answer is the plain solver's, to the bit (the committed results start from it)
    robot, motors, guess = load_robot(os.path.join(ROBOTS, "panda.urdf"))
    plain = inverse_kinematics(robot, xd0, guess)
    assert _inside(robot, plain)
    np.testing.assert_array_equal(start_inside_limits(robot, "position", xd0, guess), plain)
