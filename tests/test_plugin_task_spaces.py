"""A plug-in law in every task space (issue 29 item 6): the piece check
(jaxvcs.sim.pieces) calls a user's law with the inputs the loop gives it in the task it
runs in (a planar task's 2-entry X and (2, n) Jacobians, a pose task's 6), not the 3-D
tip position; and `jaxvcs montecarlo --controller FILE.py:Class` runs on the planar arm
and on the UR5e pose task, twice on one compile cache as a user does.

Oracle of the first test: the Measurement and Model the closed loop's own right-hand
side hands the law at t = 0 (recorded by wrapping the law), on a perturbed scenario.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.model import task_space as ts
from jaxvcs.sim.params import Config
from jaxvcs.studies.loaders import load_robot, load_task
from jaxvcs.studies.paper import paper_params, paper_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")
PLUGIN = os.path.join(EX, "task_pd.py") + ":TaskPD"
CASES = {"planar2": ("planar2.urdf", "planar2_circle.toml", "planar_xz", 2),
         "ur5e": ("ur5e.urdf", "ur5e_pose_circle.toml", "pose", 6)}


@functools.lru_cache(maxsize=None)
def _params(name: str):
    urdf, task, _, _ = CASES[name]
    robot, motors, q_guess = load_robot(os.path.join(EX, "robots", urdf))
    config = Config(controller=PLUGIN, horizon=0.1)
    n = robot.n_dof
    sc = paper_scenario(robot.n_links, n)._replace(
        jhat_scale=jnp.asarray(0.8), krhat_scale=jnp.asarray(0.9),
        km_scale=jnp.asarray(1.05), q0_offset=jnp.asarray(0.01 * (-1.0) ** np.arange(n)))
    params = paper_params(config, robot=robot, motors=motors,
                          task=load_task(os.path.join(EX, "tasks", task)), q_guess=q_guess,
                          scenario=sc)
    return params, config


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_check_hands_the_law_the_task_spaces_inputs(name):
    """law_inputs equals what the continuous loop's right-hand side passes the law at
    t = 0 in a planar and a pose task, with the task's sizes; validate accepts the law."""
    from jaxvcs.sim.closed_loop import Continuous, derivatives
    from jaxvcs.sim.pieces import law_inputs
    p, cfg = _params(name)
    _, _, space, m = CASES[name]
    assert ts.space_of(p.task) == space
    n = p.robot.n_dof
    seen = []
    ctrl = jaxvcs.control.controllers.get(cfg.controller)
    law = type(ctrl).control
    try:   # record the (concrete, eager) inputs of the loop's call
        type(ctrl).control = lambda self, c, pp, s, me, mo: (seen.append((me, mo)),
                                                              law(self, c, pp, s, me, mo))[1]
        x0 = Continuous(q=p.q0 + p.scenario.q0_offset, qd=jnp.zeros(n), ia=jnp.zeros(n),
                        ctrl=(), cf=jnp.zeros(()))
        derivatives(cfg, p, x0, jnp.zeros(()), jnp.zeros(n), None)
    finally:
        type(ctrl).control = law
    meas_loop, model_loop = seen[0]
    _, _, meas, model = law_inputs(p, cfg)
    assert np.shape(meas.x) == (m,) and np.shape(model.jhat) == (m, n)
    for a, b in zip(tuple(meas) + tuple(model), tuple(meas_loop) + tuple(model_loop)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    jaxvcs.validate(p, cfg, check_path=False)   # was: "incompatible shapes (2,), (3,)"


def _montecarlo(name: str, cache: str, out: str):
    urdf, task, _, _ = CASES[name]
    cmd = [sys.executable, "-m", "jaxvcs", "montecarlo", "--controller", PLUGIN,
           "--robot", os.path.join(EX, "robots", urdf),
           "--task", os.path.join(EX, "tasks", task), "--n", "2", "--horizon", "0.02",
           "--no-figure", "--quiet", "--out", out]
    if name == "planar2":
        cmd += ["--scenarios", os.path.join(EX, "scenarios", "planar2_robustness.toml")]
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAXVCS_COMPILE_CACHE=cache)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900,
                          cwd=ROOT)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_montecarlo_runs_a_plugin_law_twice_on_one_compile_cache(name, tmp_path):
    """The command runs the plug-in on the task (exit 0, no failed scenario, finite Cf),
    and a second process on the same compile cache gives the same numbers."""
    cache = str(tmp_path / "cache")
    cfs = []
    for i in range(2):
        out = str(tmp_path / f"mc{i}.json")
        proc = _montecarlo(name, cache, out)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "Traceback" not in proc.stderr
        res = json.load(open(out))["controllers"]["task_pd"]
        assert res["summary"]["n_failed"] == 0 and not any(res["failed"])
        cfs.append(np.asarray(res["metrics"]["cf"], float))
    assert np.all(np.isfinite(cfs[0])) and np.all(cfs[0] > 0)
    np.testing.assert_array_equal(cfs[0], cfs[1])
