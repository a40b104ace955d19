"""[issue 30] The drive-train presets are sized from each robot's motors
(jaxvcs.studies.scenarios.size_for_motors): the SCARA's numbers as fractions of its stall
torque Km v_max / R and stall current v_max / R, applied to each joint's own. Before, the
`friction` preset's 10-30 A current limit was above the small joints' stall current of a
URDF arm (the Panda's joints 5-7: 1.6 A), so it never acted, and its SCARA-sized friction
doubled Cf. The SCARA's preset is unchanged to the bit (its results depend on it)."""

import os

import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from jaxvcs.model.drive_train import effects_of
from jaxvcs.model.joint_limits import start_inside_limits
from jaxvcs.model.motor import make_motors
from jaxvcs.model.task_space import space_of
from jaxvcs.sim.params import Config
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.paper import paper_params, paper_scenario
from jaxvcs.studies.scenarios import PRESETS, preset, sample_scenarios, take

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")
SCARA_STALL_TORQUE, SCARA_STALL_CURRENT = 0.26 * 40.0 / 1.26, 40.0 / 1.26   # Table 3


def _motor_values(motors, n):
    return {k: np.broadcast_to(np.asarray(getattr(motors, k), float), (n,))
            for k in ("R", "Km", "v_max")}


def test_the_scara_and_table3_motors_keep_the_preset_to_the_bit():
    assert preset("friction") == PRESETS["friction"]
    assert preset("friction", 3, None, make_motors(3)) == PRESETS["friction"]
    # the DH Puma 560 (Table 3 motors, 6 joints) and its URDF's table written in float64
    for name in ("puma560", os.path.join(ROBOTS, "puma560.urdf")):
        robot, motors, _ = load_robot(name)
        assert preset("friction", robot.n_dof, robot.joint_types, motors) == \
            PRESETS["friction"]
    a = sample_scenarios("friction", 5, seed=3)
    b = sample_scenarios("friction", 5, seed=3, motors=make_motors(3))
    for f in a._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))


def test_a_urdf_arms_preset_is_the_scaras_fractions_of_its_own_stall_values():
    robot, motors, _ = load_robot(os.path.join(ROBOTS, "panda.urdf"))
    n = robot.n_dof
    m = _motor_values(motors, n)
    stall_i = m["v_max"] / m["R"]
    stall_t = m["Km"] * m["v_max"] / m["R"]
    assert np.any(PRESETS["friction"]["current_limit"]["uniform"][0] > stall_i)  # the bug
    cfg = preset("friction", n, robot.joint_types, motors)
    lo, hi = (np.asarray(v) for v in cfg["current_limit"]["uniform"])
    assert lo.shape == hi.shape == (n,)
    assert np.all(hi < stall_i), (hi, stall_i)          # below each joint's stall current
    for field, stall, ref in (("current_limit", stall_i, SCARA_STALL_CURRENT),
                              ("fric_coulomb", stall_t, SCARA_STALL_TORQUE),
                              ("fric_static", stall_t, SCARA_STALL_TORQUE)):
        for side in (0, 1):
            got = np.asarray(cfg[field]["uniform"][side]) / stall
            want = PRESETS["friction"][field]["uniform"][side] / ref
            np.testing.assert_allclose(got, want, rtol=1e-12)
    # what is not a torque or a current stays as written (rad/s)
    assert cfg["fric_stribeck"] == PRESETS["friction"]["fric_stribeck"]
    assert cfg["fric_smooth"] == PRESETS["friction"]["fric_smooth"]
    sc = sample_scenarios(cfg, 4, base=paper_scenario(robot.n_links, n))
    assert np.all(np.asarray(sc.current_limit) < stall_i)
    assert np.all(np.asarray(sc.fric_static) >= np.asarray(sc.fric_coulomb))


def _limit_active(record, v_max):
    """(steps, n) True where the driver's current window changed the voltage: the applied
    v differs from the command clipped to +-v_max (jaxvcs.model.driver.limited_voltage)."""
    v, v_cmd = np.asarray(record.v), np.asarray(record.v_cmd)
    return np.abs(v - np.clip(v_cmd, -v_max, v_max)) > 1e-9 * v_max


def test_the_sized_current_limit_acts_part_of_the_time_in_a_short_run():
    robot, motors, guess = load_robot(os.path.join(ROBOTS, "planar2.urdf"))
    task = load_task(os.path.join(TASKS, "planar2_circle.toml"))
    # the paper's kind of start: at the circle's centre, 0.1 m off the path (the SCARA's
    # Simulations 1-2), so the loop has a transient to drive
    q0 = start_inside_limits(robot, space_of(task), np.array([0.6, 0.3]), guess)
    base = paper_scenario(robot.n_links, robot.n_dof)
    sized = sample_scenarios("friction", 3, base=base, joint_types=robot.joint_types,
                             motors=motors)
    scara_sized = sample_scenarios("friction", 3, base=base)   # today's numbers, 10-30 A
    cfg = Config(controller="legendre", horizon=0.3, drive_train=effects_of(sized))
    assert effects_of(scara_sized) == cfg.drive_train
    template = paper_params(cfg, robot=robot, motors=motors, task=task, q0=q0)
    roll = jax.jit(lambda p: jaxvcs.rollout(p, cfg).trajectory)
    v_max = np.asarray(motors.v_max, float)

    def active(batch):
        out = []
        for i in range(3):
            one = jax.tree_util.tree_map(jnp.asarray, take(batch, i))
            record = roll(template._replace(scenario=one))
            assert np.all(np.isfinite(np.asarray(record.cf)))
            out.append(_limit_active(record, v_max).mean(axis=0))
        return np.array(out)   # (scenarios, joints): fraction of the time
    frac = active(sized)
    assert np.any(frac > 0) and np.all(frac < 1), frac
    # the SCARA's amperes are out of this arm's reach: that limit never acts
    np.testing.assert_array_equal(active(scara_sized), 0.0)
