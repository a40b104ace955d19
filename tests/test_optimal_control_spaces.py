"""The optimal-control bound in the planar and the pose task spaces (docs/task_spaces.md).

What is checked: the reverse-mode gradient of the bound's objective against central
differences (a planar and a pose task), the open-loop plant's record and cost against an
independent recomputation from its joint positions with the array-form task_error (a pose
task), and ``jaxvcs bound`` on the planar arm, whose Cf* must be below the Legendre
controller's closed-loop Cf on the same task.

Costs: compilation dominates (CPU: a 2-joint reverse-mode rollout ~8 s, a 6-joint one
50-100 s; a 6-joint forward rollout ~6 s). So the pose case is the pose task on the
2-link arm: six task coordinates on two joints, the damped least-squares branch of the
feedback, with every pose-specific piece of the bound (log(R_d R^T) in the cost,
J_r(e)^-1 J_w and J_l(e)^-1 omega_d in the feedback). The UR5e's pose task (the square
6 x 6 branch) was run by hand: ``jaxvcs bound --robot examples/robots/ur5e.urdf --task
examples/tasks/ur5e_pose_circle.toml --horizon 0.05 --iterations 5 --no-refine``.
"""

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvcs.control.task_paths import HeldOrientation, Pose
from jaxvcs.model import orientation as so3
from jaxvcs.model.kinematics import tip_rotation
from jaxvcs.model.task_space import space_of, task_error, task_value
from jaxvcs.sim.params import Config
from jaxvcs.sim.prepare import true_plant
from jaxvcs.studies import optimal_control as oc
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.paper import paper_params, paper_scenario
from open_loop_replay import assert_open_loop_replays

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")
KNOT_DT = 0.005


@functools.lru_cache(maxsize=None)
def _params(robot_name, task_file, horizon):
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, f"{robot_name}.urdf"))
    config = Config(controller="none", horizon=horizon)
    params = paper_params(config, robot=robot, motors=motors,
                          task=load_task(os.path.join(TASKS, task_file)), q_guess=q_guess,
                          scenario=paper_scenario(robot.n_links, robot.n_dof))
    return params, config


def _planar2_pose(horizon):
    """The planar arm's circle as a pose task: the tip's start orientation turned by
    0.11 rad about a skew axis, held throughout (an error about all three axes, two of
    which the arm cannot reduce: a 6 x 2 task Jacobian). A larger turn makes the
    constant part of the cost dominate, and central differences lose digits to it."""
    params, config = _params("planar2", "planar2_circle.toml", horizon)
    r0 = so3.log(tip_rotation(params.robot, params.q0))
    task = Pose(position=params.task.path,
                orientation=HeldOrientation(rotvec=r0 + jnp.asarray([0.02, 0.1, -0.03])))
    return params._replace(task=task), config


@pytest.mark.parametrize("space", ["planar", "pose"])
@pytest.mark.slow
def test_bound_objective_gradient_matches_finite_differences(space):
    horizon = 0.02
    params, cfg = (_params("planar2", "planar2_circle.toml", horizon) if space == "planar"
                   else _planar2_pose(horizon))
    assert space_of(params.task) == {"planar": "planar_xz", "pose": "pose"}[space]
    vg = jax.jit(jax.value_and_grad(oc.bound_objective(params, cfg, KNOT_DT)))
    shape = (oc.n_knots(cfg, KNOT_DT), params.q0.shape[0])
    u = jnp.asarray(np.random.default_rng(0).normal(0.0, 5.0, shape))
    eps = jnp.asarray(1e-4)
    _, g = vg(u, eps)
    rng = np.random.default_rng(1)
    h = 1e-4
    for _ in range(3):
        d = jnp.asarray(rng.standard_normal(shape))
        fd = (float(vg(u + h * d, eps)[0]) - float(vg(u - h * d, eps)[0])) / (2 * h)
        assert abs(fd) > 0
        np.testing.assert_allclose(float(jnp.sum(g * d)), fd, rtol=1e-6)


def test_open_loop_record_and_cost_match_task_error_recomputed_from_q():
    """Pose task: x, xd and ||X~|| of simulate_open_loop against task_value, the task and
    the array-form task_error at its recorded q; and its Cf (RK4, the cost a state)
    against quadratures of those samples: Simpson's rule agrees with it far better than
    the trapezoid rule, which only an integral of the same integrand does."""
    params, cfg = _planar2_pose(0.02)
    space = space_of(params.task)
    n = params.q0.shape[0]
    t = np.arange(cfg.n_steps) * cfg.dt
    # a smooth signal from 0 V (|v| <= 20 V of 48), interpolated linearly: no voltage
    # steps, whose fast current transients (L / R ~ dt) the samples could not resolve
    v = 20.0 * np.sin(0.5 * np.pi * t[:, None] / cfg.horizon) * np.cos(np.pi * np.arange(n) / n)
    sim = jax.jit(lambda v: oc.simulate_open_loop(params, cfg, v, hold="linear"))(
        jnp.asarray(v))
    robot = true_plant(params)[0]
    xd = jax.vmap(lambda s: params.task.evaluate(s)[0])(jnp.asarray(sim.t))
    x_tilde = jax.jit(jax.vmap(lambda q, x: task_error(robot, q, space, x)))
    np.testing.assert_allclose(np.asarray(sim.xd), np.asarray(xd), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(sim.x),
                               np.asarray(jax.vmap(lambda q: task_value(robot, q, space))(sim.q)),
                               rtol=0, atol=1e-13)
    e = np.asarray(x_tilde(sim.q, xd))
    err = np.linalg.norm(e, axis=1)
    # both parts of X~ count: the tip leaves the path, and its orientation is off R_d
    assert np.linalg.norm(e[-1, :3]) > 1e-3 and np.linalg.norm(e[-1, 3:]) > 1e-3
    np.testing.assert_allclose(np.asarray(sim.err), err, rtol=1e-12, atol=1e-15)
    # the integrand at the horizon, from the final state
    xd_end = params.task.evaluate(jnp.asarray(cfg.horizon))[0]
    err = np.append(err, np.linalg.norm(np.asarray(x_tilde(sim.final.q[None], xd_end[None]))))
    trapezoid = cfg.dt * (err.sum() - 0.5 * (err[0] + err[-1]))
    simpson = cfg.dt / 3 * (err[0] + err[-1] + 4 * err[1:-1:2].sum() + 2 * err[2:-1:2].sum())
    cf = float(sim.cf_final)
    assert abs(cf - simpson) < 0.02 * abs(cf - trapezoid)
    assert abs(cf - simpson) < 1e-4 * cf


def test_open_loop_plant_fed_the_closed_loop_voltages_reproduces_it_in_the_planar_space():
    """The bound's plant and cost are the closed loop's (as the position test in
    tests/test_optimal_control.py, same horizon and tolerances): the Legendre controller's
    applied voltages, linearly interpolated, replayed open loop on the planar arm."""
    params, _ = _params("planar2", "planar2_circle.toml", 0.3)
    cfg = Config(controller="legendre", horizon=0.3)
    params = paper_params(cfg, robot=params.robot, motors=params.motors, task=params.task,
                          q0=params.q0, scenario=params.scenario)
    assert_open_loop_replays(params, cfg)   # tests/open_loop_replay.py


@pytest.mark.slow
def test_bound_command_on_the_planar_arm_is_below_the_legendre_controller(tmp_path, capsys):
    """``jaxvcs bound`` on the 2-link arm's planar task (in this process: its compiles
    are the cost; tests/test_bound_cli.py runs the command as a subprocess)."""
    from jaxvcs.cli import main
    out = str(tmp_path / "bound.json")
    code = main(["bound", "--robot", os.path.join(ROBOTS, "planar2.urdf"), "--task",
                 os.path.join(TASKS, "planar2_circle.toml"), "--horizon", "0.05",
                 "--iterations", "3", "--no-refine", "--compare", "legendre", "--out", out,
                 "--no-figure", "--quiet"])
    printed = capsys.readouterr()
    assert code == 0, printed.err[-3000:]
    with open(out) as f:
        body = json.load(f)
    assert body["task_space"] == "planar_xz" and body["v_max"] == [48.0, 48.0]
    assert np.asarray(body["v"]).shape == (50, 2) and np.max(np.abs(body["v"])) < 48.0
    cf, legendre = body["cf"], body["controllers"]["legendre"]["cf"]
    assert np.isfinite(cf) and 0 < cf < legendre
    assert cf < body["start_cf"]    # the solver improved on its start
    assert "Cf* =" in printed.out and "legendre      paper gains" in printed.out


def test_tune_refuses_a_bound_of_another_robot_as_the_nominal_one(tmp_path):
    """jaxvcs tune --bound FILE takes the nominal case's Cf*; a bound that the command
    now also computes for another robot or task (same scenario and index) is not it."""
    from jaxvcs.cli.tune import nominal_bound
    body = {"format": "jaxvcs-bound/1", "cf": 1e-5, "cf_first": 1e-5, "first_window": 0.5,
            "horizon": 6.0, "index": 0, "options": {"scenarios": "paper", "robot": None,
                                                   "task": None, "motors": None}}
    path = tmp_path / "bound.json"
    path.write_text(json.dumps(body))
    assert nominal_bound(str(path), 6.0)["cf"] == 1e-5
    body["options"]["robot"] = "examples/robots/planar2.urdf"
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="with --robot examples/robots/planar2.urdf on a 6 s"):
        nominal_bound(str(path), 6.0)
