"""An own control loop with the public pieces (plant_step, measure, controller_model,
control_law) reproduces the built-in sampled-data rollout (Config(control_period=1):
sense, call the law, hold the voltage over the step, Euler-step the law's state), for
the Legendre law (adaptive state), the conventional one (reads dIa/dt) and a Kp
schedule override; controller_model equals the Model the law is handed."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.control import controllers


def own_loop(cfg, params):
    """The README's own loop: any registered law on the public Model."""
    law = controllers.get(cfg.controller)
    n = params.q0.shape[0]
    plant0 = jaxvcs.PlantState(q=params.q0 + params.scenario.q0_offset,
                               qd=jnp.zeros(n), ia=jnp.zeros(n))

    def body(carry, k):
        plant, ctrl, v = carry
        t = k * cfg.dt
        m = jaxvcs.measure(params, plant, v, t, cfg, k=k)    # dIa/dt under the held v
        v_cmd, ctrl_dot, _ = jaxvcs.control_law(cfg, params, ctrl, m)
        ctrl = jax.tree_util.tree_map(lambda c, d: c + cfg.dt * d, ctrl, ctrl_dot)
        plant = jaxvcs.plant_step(params, plant, v_cmd, t, cfg)
        return (plant, ctrl, v_cmd), (plant.q, v_cmd)

    ctrl0 = law.init(cfg, params)
    return jax.lax.scan(body, (plant0, ctrl0, jnp.zeros(n)), jnp.arange(cfg.n_steps))


CASES = {
    "legendre": dict(controller="legendre"),
    "conventional": dict(controller="conventional"),
}


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.slow
def test_own_loop_equals_the_sampled_rollout(name):
    cfg = jaxvcs.Config(horizon=0.3, control_period=1, **CASES[name])
    params = jaxvcs.paper_params(cfg, scenario=jaxvcs.paper_scenario(
        q0_offset=[0.01, -0.02, 0.003]))
    built_in = jaxvcs.rollout(params, cfg)
    (plant, ctrl, _), (q, v_cmd) = jax.jit(lambda p: own_loop(cfg, p))(params)
    fin = built_in.final_state
    tr = built_in.trajectory
    np.testing.assert_allclose(v_cmd, tr.v_cmd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q[:-1], tr.q[1:], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.q, fin.q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.ia, fin.ia, rtol=1e-12, atol=1e-12)
    for a, b in zip(jax.tree_util.tree_leaves(ctrl), jax.tree_util.tree_leaves(fin.ctrl)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    assert float(jnp.max(jnp.abs(tr.v_cmd))) > 1.0   # the law acted


@pytest.mark.slow
def test_kp_schedule_override_goes_through_control_law():
    cfg = jaxvcs.Config(horizon=0.1, control_period=1)
    params = jaxvcs.paper_params(cfg)._replace(kp=jaxvcs.Smoothstep(
        k0=jnp.asarray(20.0), k1=jnp.asarray(90.0), T=jnp.asarray(0.05)))
    built_in = jaxvcs.rollout(params, cfg)
    (_, _, _), (_, v_cmd) = jax.jit(lambda p: own_loop(cfg, p))(params)
    np.testing.assert_allclose(v_cmd, built_in.trajectory.v_cmd, rtol=1e-12, atol=1e-12)
    base = jaxvcs.rollout(params._replace(kp=None), cfg)
    assert np.max(np.abs(np.asarray(base.trajectory.v_cmd) - np.asarray(v_cmd))) > 1e-3


def test_controller_model_is_what_the_law_is_handed():
    """A probe law records its Model: equal to controller_model at the same measurement;
    jhat = jhat_scale J_nominal(q), j_true the true plant's J, xd the task's."""
    seen = {}

    class Probe(jaxvcs.Controller):
        name = "test_own_loop_probe"

        def default_gains(self, robot, motors):
            return ()

        def control(self, config, params, state, meas, model):
            seen["model"] = model
            return jnp.zeros(3), (), {}

    controllers.REGISTRY[Probe.name] = Probe()
    try:
        cfg = jaxvcs.Config(controller=Probe.name, control_period=1, horizon=0.01)
        params = jaxvcs.paper_params(cfg, scenario=jaxvcs.paper_scenario(
            link_scale=[1.1, 0.9, 1.0, 1.0]))
        plant = jaxvcs.PlantState(q=params.q0 + 0.01, qd=jnp.full(3, 0.1), ia=jnp.ones(3))
        m = jaxvcs.measure(params, plant, jnp.zeros(3), 0.5, cfg)
        jaxvcs.control_law(cfg, params, (), m)
        model = jaxvcs.controller_model(params, m)
        for a, b in zip(seen["model"], model):
            np.testing.assert_array_equal(a, b)
        sc = params.scenario
        np.testing.assert_allclose(model.jhat, sc.jhat_scale * jaxvcs.jacobian(
            params.robot, m.q), rtol=1e-13)
        robot, motors = jaxvcs.true_plant(params)
        np.testing.assert_allclose(model.j_true, jaxvcs.jacobian(robot, m.q), rtol=1e-13)
        np.testing.assert_allclose(model.krhat, sc.krhat_scale * params.motors.kr, rtol=1e-15)
        np.testing.assert_allclose(model.kr_true, motors.kr, rtol=1e-15)
        xd, xd_dot, xd_ddot = params.task.evaluate(0.5)
        np.testing.assert_array_equal(model.xd, xd)
        np.testing.assert_array_equal(model.xd_ddot, xd_ddot)
        assert np.max(np.abs(np.asarray(model.jhat) - np.asarray(model.j_true))) > 1e-2
    finally:
        controllers.REGISTRY.pop(Probe.name)


def test_the_readme_own_loop_example_runs_and_prints_its_numbers(capsys):
    """The README's "Your own control loop" block, run as written: it prints the Cf,
    final error and peak voltage its comment quotes (peak under the 40 V limit)."""
    import os
    import re
    readme = open(os.path.join(os.path.dirname(__file__), "..", "README.md")).read()
    section = readme[readme.index("## Your own control loop"):]
    code = section[section.index("```python") + len("```python"):]
    code = code[:code.index("```")]
    exec(compile(code, "README own loop", "exec"), {})
    cf, err, v_peak = map(float, capsys.readouterr().out.split())
    quoted = re.search(r"# Cf ([0-9.]+) m s, final error ([0-9.]+) mm, peak \|v\| ([0-9.]+) V",
                       code)
    assert quoted, "the example's comment with its numbers"
    assert round(cf, 4) == float(quoted.group(1))
    assert round(1e3 * err, 1) == float(quoted.group(2))
    assert round(v_peak, 1) == float(quoted.group(3)) and v_peak < 40.0


@pytest.mark.parametrize("robot, task, controller", [
    ("planar2.urdf", "planar2_circle.toml", "legendre"),
    ("ur5e.urdf", "ur5e_pose_circle.toml", "none")])
@pytest.mark.slow
def test_own_loop_equals_the_sampled_rollout_in_planar_and_pose_tasks(robot, task,
                                                                       controller):
    """measure, controller_model and control_law in the task's own coordinates: the
    own loop is the built-in sampled loop of a planar and a pose task."""
    import os

    from jaxvcs.studies.loaders import load_robot, load_task
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples")
    rob, motors, q_guess = load_robot(os.path.join(root, "robots", robot))
    cfg = jaxvcs.Config(horizon=0.05, control_period=1, controller=controller)
    params = jaxvcs.paper_params(cfg, robot=rob, motors=motors, q_guess=q_guess,
                                 task=load_task(os.path.join(root, "tasks", task)))
    params = params._replace(scenario=params.scenario._replace(
        q0_offset=0.01 * jnp.ones(rob.n_dof)))
    built_in = jaxvcs.rollout(params, cfg)
    (plant, _, _), (q, v_cmd) = jax.jit(lambda p: own_loop(cfg, p))(params)
    np.testing.assert_allclose(v_cmd, built_in.trajectory.v_cmd, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(plant.q, built_in.final_state.q, rtol=1e-12, atol=1e-14)
    assert float(jnp.max(jnp.abs(built_in.trajectory.v_cmd))) > 1.0
