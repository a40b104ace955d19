"""A controller and a trajectory written in one file outside the package, run through
run_batch, ``jaxvcs montecarlo`` and ``jaxvcs tune`` without touching any jaxvcs file."""

import json
import textwrap

import jax
import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import montecarlo as mc
from jaxvcs.cli import main
from jaxvcs.studies.scenarios import sample_scenarios

PLUGIN = textwrap.dedent('''
    """A user's file: a task-space PI voltage controller and a wavy path (public API only)."""
    from typing import NamedTuple

    import jax
    import jax.numpy as jnp

    import jaxvcs


    class PIGains(NamedTuple):
        kp: jax.Array   # 1/s
        ki: jax.Array   # 1/s^2


    class TaskPI(jaxvcs.Controller):
        """v = Krhat Jhat^-1 (Xd_dot + kp X~ + ki int X~ dt); state: int X~ dt (3,), m s."""

        name = "task_pi"
        tunable = ("kp", "ki")
        gain_bounds = dict(kp=(1.0, 500.0), ki=(0.1, 1000.0))

        def default_gains(self, robot, motors):
            return PIGains(kp=jnp.asarray(60.0), ki=jnp.asarray(20.0))

        def init(self, config, params):
            return jnp.zeros(3, params.q0.dtype)

        def control(self, config, params, state, meas, model):
            g = params.gains
            err = model.xd - meas.x
            w = model.xd_dot + g.kp * err + g.ki * state
            return model.krhat * jnp.linalg.solve(model.jhat, w), err, {}


    class Wave(NamedTuple):
        """A sideways wave through (0.75, 0.75, 0): x = c + a sin(w t), y = c + v t."""
        amplitude: jax.Array = jnp.asarray(0.03)
        rate: jax.Array = jnp.asarray(3.0)
        speed: jax.Array = jnp.asarray(0.05)

        def evaluate(self, t):
            s, c = jnp.sin(self.rate * t), jnp.cos(self.rate * t)
            z = jnp.zeros_like(s)
            a, w = self.amplitude, self.rate
            xd = jnp.stack([0.75 + a * s, 0.75 + self.speed * t, z])
            return (xd, jnp.stack([a * w * c, self.speed + z, z]),
                    jnp.stack([-a * w * w * s, z, z]))
''')

HORIZON = 0.2


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    path = tmp_path_factory.mktemp("user") / "my_ext.py"
    path.write_text(PLUGIN)
    return str(path)


@pytest.mark.slow
def test_plugin_through_run_batch(plugin):
    cfg = jaxvcs.Config(controller=f"{plugin}:TaskPI", horizon=HORIZON, record="summary")
    task = jaxvcs.studies.loaders.load_task(f"{plugin}:Wave")
    p = jaxvcs.paper_params(cfg, task=task)
    assert type(p.gains).__name__ == "PIGains" and jaxvcs.leaf_names(p.gains) == ("kp", "ki")
    jaxvcs.validate(p, cfg)
    sc = sample_scenarios("robustness", 3, seed=1)
    res = mc.run_batch(p, sc, cfg, chunk_size=3)
    assert not np.any(res.failed)
    singles = [float(jaxvcs.rollout(p._replace(scenario=jax.tree_util.tree_map(
        lambda x: x[i], sc)), cfg).cf) for i in range(3)]
    np.testing.assert_allclose(res.metrics["cf"], singles, rtol=1e-9)
    # the integral state acts: ki moves Cf
    p2 = p._replace(gains=jaxvcs.replace_named(p.gains, dict(ki=200.0)))
    assert float(jaxvcs.rollout(p2, cfg).cf) != pytest.approx(singles[0], rel=1e-6)


@pytest.mark.slow
def test_plugin_through_the_commands(plugin, tmp_path, capsys):
    spec = f"{plugin}:TaskPI"
    out = str(tmp_path / "mc.json")
    gains = tmp_path / "g.toml"
    gains.write_text(f'[{json.dumps(spec)}]\nkp = 80.0\n')
    code = main(["montecarlo", "--controller", spec, "--task", f"{plugin}:Wave", "--n", "2",
                 "--chunk", "2", "--horizon", str(HORIZON), "--scenarios", "paper",
                 "--gains", str(gains), "--dtype", "float64", "--no-figure", "--quiet",
                 "--integrator", "rk4",
                 "--out", out])
    assert code == 0, capsys.readouterr().err
    body = json.load(open(out))
    run = body["controllers"]["task_pi"]        # its name; the spec kept
    assert run["spec"] == spec
    assert run["gains"] == {"kp": 80.0, "ki": 20.0} and run["summary"]["n_failed"] == 0
    cfg = jaxvcs.Config(controller=spec, horizon=HORIZON, record="summary")
    p = jaxvcs.paper_params(cfg, task=jaxvcs.studies.loaders.load_task(f"{plugin}:Wave"),
                            gains={"kp": 80.0})
    np.testing.assert_allclose(run["metrics"]["cf"][0], float(jaxvcs.rollout(p, cfg).cf),
                               rtol=1e-9)
    # a wrong gain name is refused naming the controller's gains
    gains.write_text('kq = 1.0\n')
    assert main(["montecarlo", "--controller", spec, "--gains", str(gains), "--out", out]) == 2
    assert "its gains are ['kp', 'ki']" in capsys.readouterr().err

    tout = str(tmp_path / "tune.json")
    code = main(["tune", "--controller", spec, "--task", f"{plugin}:Wave", "--train", "2",
                 "--holdout", "2", "--steps", "2", "--horizon", str(HORIZON),
                 "--scenarios", "paper_neighbourhood", "--baseline", "none", "--no-figure",
                 "--quiet", "--no-resume", "--out", tout])
    assert code == 0, capsys.readouterr().err
    body = json.load(open(tout))
    assert body["gain_space"]["names"] == ["kp", "ki"]
    assert body["gain_space"]["lower"] == [1.0, 0.1]


@pytest.mark.slow
def test_a_controller_reading_dia_dt_gets_the_default_algebraic_loop():
    """A plug-in that reads meas.ia_dot and overrides only ``control`` (arrays) gets the
    base class's fixed-point solve of the dIa/dt loop: the conventional law written that
    way gives the built-in conventional controller's Cf (which solves the same loop on
    eta alone, with its own scalar form)."""
    from jaxvcs.control.controllers import conventional

    class ArrayConventional(jaxvcs.Controller):
        name = "array_conventional"
        needs_ia_dot = True
        default_dt = 5e-4

        def default_gains(self, robot, motors):
            return jaxvcs.paper_gains("conventional")

        def control(self, config, params, state, meas, model):
            return conventional.control(config, params, state, meas, model)

    jaxvcs.register(ArrayConventional)
    try:
        cfg = jaxvcs.Config(controller="array_conventional", horizon=HORIZON,
                            record="summary")
        ref = jaxvcs.Config(controller="conventional", horizon=HORIZON, record="summary")
        assert cfg.dt == ref.dt == 5e-4
        cf = float(jaxvcs.rollout(jaxvcs.paper_params(cfg), cfg).cf)
        cf_ref = float(jaxvcs.rollout(jaxvcs.paper_params(ref), ref).cf)
        np.testing.assert_allclose(cf, cf_ref, rtol=1e-8)
    finally:
        jaxvcs.control.controllers.REGISTRY.pop("array_conventional")
