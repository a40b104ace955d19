"""Motors for URDF robots (jaxvcs.studies.urdf_motors), URDF robots in the closed loop and on the
command line from a temporary folder."""

import json
import os
import shutil

import jax
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli import main
from jaxvcs.core.errors import InputError
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.urdf import robot_from_urdf
from jaxvcs.studies.urdf_motors import (DAMPING_FRACTION, EMF_FRACTION, STALL_MARGIN,
                                        TAU_ELECTRICAL, TAU_MECHANICAL, W_MOTOR, motors_for,
                                        sizing_rule)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")


def test_the_table_beside_the_urdf_is_used():
    import tomllib
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, "panda.urdf"))
    with open(os.path.join(ROBOTS, "panda.motors.toml"), "rb") as f:
        table = tomllib.load(f)
    for k in motors._fields:
        np.testing.assert_array_equal(np.asarray(getattr(motors, k)), table[k])
    np.testing.assert_array_equal(q_guess, table["q_guess"])
    assert robot.n_dof == 7


def test_puma_urdf_with_its_table_is_the_dh_puma_with_table3_motors():
    _, motors, q_guess = load_robot(os.path.join(ROBOTS, "puma560.urdf"))
    _, ref, ref_guess = load_robot("puma560")
    for k in motors._fields:
        np.testing.assert_array_equal(np.asarray(getattr(motors, k)),
                                      np.asarray(getattr(ref, k)))
    np.testing.assert_array_equal(q_guess, ref_guess)


def test_sizing_rule_identities():
    effort, velocity = np.array([87.0, 12.0]), np.array([2.175, 2.61])
    m = sizing_rule(effort, velocity)
    n_gear = 1.0 / m["r"]
    np.testing.assert_allclose(n_gear * velocity, W_MOTOR)                 # top speeds
    np.testing.assert_allclose(m["Kb"] * n_gear * velocity, EMF_FRACTION * m["v_max"])
    np.testing.assert_allclose(m["Km"], m["Kb"])
    stall = n_gear * m["Km"] * m["v_max"] / m["R"]                          # joint side
    np.testing.assert_allclose(stall, STALL_MARGIN * effort)
    np.testing.assert_allclose(m["L"] / m["R"], TAU_ELECTRICAL)
    np.testing.assert_allclose(m["Jm"] * m["R"] / (m["Km"] * m["Kb"]), TAU_MECHANICAL)
    np.testing.assert_allclose(m["Bm"] * m["R"] / (m["Km"] * m["Kb"]), DAMPING_FRACTION)
    # a transmission's reduction replaces the speed rule's gear
    m50 = sizing_rule(effort, velocity, reduction=np.array([50.0, np.nan]))
    np.testing.assert_allclose(m50["r"], [1 / 50.0, m["r"][1]])


def test_transmission_gives_the_gear_and_a_partial_table_the_rest(tmp_path):
    src = os.path.join(ROBOTS, "puma560.urdf")
    path = tmp_path / "puma.urdf"            # no table beside it
    shutil.copy(src, path)
    robot, info = robot_from_urdf(str(path))
    with pytest.raises(InputError, match=r"joint 'joint1' <limit effort=0 velocity=0>: the "
                                         r"motor sizing rule needs"):
        motors_for(robot, info, str(path))
    table = tmp_path / "m.toml"
    table.write_text("R = 2.0\nL = 0.002\nKm = 0.3\nKb = 0.3\nJm = 1e-4\nBm = 1e-3\n"
                     "v_max = 24.0\n")
    motors, _, source = motors_for(robot, info, str(path), str(table))
    np.testing.assert_allclose(motors.r, 1.0 / info.reductions)   # RTB's Puma gears
    np.testing.assert_allclose(motors.R, 2.0)
    assert source == f"table {table}"


def test_motors_option_on_a_table_robot_and_bad_tables(tmp_path):
    table = tmp_path / "m.toml"
    table.write_text("R = [1.0, 2.0, 3.0]\n")
    _, motors, _ = load_robot("scara", str(table))
    np.testing.assert_allclose(motors.R, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(motors.Km, 0.26)                  # the rest: Table 3
    table.write_text("R = [1.0, 2.0]\n")
    with pytest.raises(ValueError, match=r"motors file .*m.toml.*motor R has shape \(2,\)"):
        load_robot("scara", str(table))
    table.write_text("resistance = 1.0\n")
    with pytest.raises(ValueError, match=r"unknown keys \['resistance'\]"):
        load_robot(os.path.join(ROBOTS, "ur5e.urdf"), str(table))
    table.write_text('joints = ["a", "b"]\n')
    with pytest.raises(ValueError, match=r"joints = \['a', 'b'\] must be the URDF's moving"):
        load_robot(os.path.join(ROBOTS, "ur5e.urdf"), str(table))


@pytest.mark.slow
def test_closed_loop_of_the_puma_urdf_equals_the_dh_puma(tmp_path):
    """The whole rollout (true plant with a payload, nominal Jacobian, motors) on the URDF's
    general frames against the DH tables, through examples/urdf_arm.py (and its figure)."""
    from examples import urdf_arm
    f64 = jax.numpy.float64
    _, dh = urdf_arm.run("puma560", horizon=0.3, robot_spec="puma560", dtype=f64,
                         payload=1.5)
    robot, urdf = urdf_arm.run("puma560", horizon=0.3, dtype=f64, payload=1.5)
    assert np.isfinite(float(dh.cf)) and float(dh.cf) > 0 and not bool(urdf.stats.failed)
    np.testing.assert_allclose(float(urdf.cf), float(dh.cf), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(urdf.trajectory.q), np.asarray(dh.trajectory.q),
                               rtol=0, atol=1e-12)
    urdf_arm.figure("puma560", robot, urdf, str(tmp_path / "p.png"))
    assert (tmp_path / "p.png").stat().st_size > 0


def test_link_scale_scales_the_general_frames_translations():
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, "ur5e.urdf"))
    cfg = jaxvcs.Config(controller="legendre")
    scale = np.linspace(0.9, 1.1, robot.n_links)
    params = jaxvcs.paper_params(cfg, robot=robot, motors=motors, q_guess=q_guess,
                                 task=load_task(os.path.join(TASKS, "ur5e_circle.toml")),
                                 scenario=jaxvcs.paper_scenario(robot.n_links, robot.n_dof,
                                                                link_scale=scale))
    true, _ = jaxvcs.true_plant(params)
    np.testing.assert_allclose(true.fixed_xyz, robot.fixed_xyz * scale[:, None], rtol=1e-15)
    np.testing.assert_array_equal(true.fixed_rot, robot.fixed_rot)
    from jaxvcs.sim.plant import kinematics_sf
    from jaxvcs.model.smallmat import to_list
    prep = jaxvcs.prepare(params)
    q = np.asarray(params.q0) + 0.1
    kin = kinematics_sf(prep, to_list(jax.numpy.asarray(q)), [0.0] * robot.n_dof)
    np.testing.assert_allclose(np.asarray(kin.pos, float),
                               jaxvcs.forward_kinematics(true, q), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(kin.j_nom, float), jaxvcs.jacobian(robot, q),
                               rtol=1e-13, atol=1e-15)


@pytest.mark.slow
def test_montecarlo_with_a_urdf_robot_from_a_temporary_folder(tmp_path, capsys):
    """The README's 'one file each' robot: a URDF and its motors table in any folder."""
    shutil.copy(os.path.join(ROBOTS, "ur5e.urdf"), tmp_path / "arm.urdf")
    shutil.copy(os.path.join(ROBOTS, "ur5e.motors.toml"), tmp_path / "arm.motors.toml")
    out = tmp_path / "mc.json"
    code = main(["montecarlo", "--robot", str(tmp_path / "arm.urdf"), "--task",
                 os.path.join(TASKS, "ur5e_circle.toml"), "--scenarios", "paper_neighbourhood",
                 "--n", "2", "--chunk", "2", "--horizon", "0.2", "--no-figure", "--quiet",
                 "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    body = json.load(open(out))
    cf = np.asarray(body["controllers"]["legendre"]["metrics"]["cf"])
    assert cf.shape == (2,) and np.all(np.isfinite(cf)) and np.all(cf > 0)


def test_the_planar_arm_is_refused_by_the_3d_task_in_one_line(capsys, tmp_path):
    """planar2.urdf loads (its Pinocchio / MuJoCo checks are in test_urdf.py), but the 3-D
    position task needs 3 joints: named before any inverse kinematics."""
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, "planar2.urdf"))
    assert robot.n_dof == 2
    with pytest.raises(InputError, match=r"robot 'planar2': n_dof = 2: a 3-D task position "
                                         r"needs at least 3 joints"):
        jaxvcs.paper_params(robot=robot, motors=motors, q_guess=q_guess)
    code = main(["montecarlo", "--robot", os.path.join(ROBOTS, "planar2.urdf"), "--scenarios",
                 "paper", "--n", "1", "--quiet", "--out", str(tmp_path / "m.json")])
    assert code == 2 and "n_dof = 2" in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()
