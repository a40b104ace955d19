"""One path for every task space (issue 29 item 1): the piece check, the continuous loop,
the sampled-data loop, the sensors of a user's loop (jaxvcs.measure) and the own-loop
helper (jaxvcs.controller_model) hand a law the same Measurement and Model, built by one
builder (jaxvcs.sim.law_inputs) through the space object, the paper's 3-D position task
included.

Oracles: the inputs each loop really passes the law at t = 0, recorded by wrapping a
plug-in law (examples/task_pd.py) and run eagerly (jax.disable_jit: the sampled loop's
lax.cond then calls the law on concrete values), on a perturbed scenario (Jhat, Krhat,
Km scaled, q0 offset), against each other; and a count of the calls of the space's own
terms method, which every loop must make.
"""

from __future__ import annotations

import functools
import os

import jax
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
CASES = {"scara": (None, None, "position", 3),
         "planar2": ("planar2.urdf", "planar2_circle.toml", "planar_xz", 2),
         "ur5e": ("ur5e.urdf", "ur5e_pose_circle.toml", "pose", 6)}


@functools.lru_cache(maxsize=None)
def _params(name: str):
    urdf, task, _, _ = CASES[name]
    kw = {}
    if urdf is not None:
        robot, motors, q_guess = load_robot(os.path.join(EX, "robots", urdf))
        kw = dict(robot=robot, motors=motors, q_guess=q_guess,
                  task=load_task(os.path.join(EX, "tasks", task)))
    config = Config(controller=PLUGIN, horizon=0.1)
    params = paper_params(config, **kw)
    n, n_links = params.robot.n_dof, params.robot.n_links
    sc = paper_scenario(n_links, n)._replace(
        jhat_scale=jnp.asarray(0.8), krhat_scale=jnp.asarray(0.9),
        km_scale=jnp.asarray(1.05), q0_offset=jnp.asarray(0.01 * (-1.0) ** np.arange(n)))
    return params._replace(scenario=sc), config


def _recorded(cfg, run):
    """[(Measurement, Model)] the law was called with while run() ran."""
    seen = []
    ctrl = jaxvcs.control.controllers.get(cfg.controller)
    law = type(ctrl).control
    try:
        type(ctrl).control = lambda self, c, pp, s, me, mo: (seen.append((me, mo)),
                                                              law(self, c, pp, s, me, mo))[1]
        with jax.disable_jit():
            run()
    finally:
        type(ctrl).control = law
    return seen


def _continuous(p, cfg):
    from jaxvcs.sim.closed_loop import Continuous, derivatives
    n = p.robot.n_dof
    x0 = Continuous(q=p.q0 + p.scenario.q0_offset, qd=jnp.zeros(n), ia=jnp.zeros(n),
                    ctrl=(), cf=jnp.zeros(()))
    return lambda: derivatives(cfg, p, x0, jnp.zeros(()), jnp.zeros(n), None)


def _sampled(p, cfg):
    from jaxvcs.sim import sampled
    from jaxvcs.sim.closed_loop import initial_state, scalar_state
    from jaxvcs.sim.prepare import prepare
    cfg_s = cfg.replace(control_period=2)
    n = p.robot.n_dof

    def run():
        state = scalar_state(initial_state(p, cfg_s))
        sampled.advance_sf(cfg_s, p, prepare(p), state, jnp.zeros(()), None, [0.0] * n)
    return run


def _assert_same(a, b):
    for u, v in zip(tuple(a[0]) + tuple(a[1]), tuple(b[0]) + tuple(b[1])):
        np.testing.assert_allclose(np.asarray(u, float), np.asarray(v, float), rtol=1e-12,
                                   atol=1e-14)


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_loop_hands_the_law_the_same_inputs(name):
    """The piece check's law inputs, the continuous loop's, the sampled loop's and the
    own-loop helpers' (measure + controller_model) are one Measurement and one Model at
    t = 0, of the task's sizes, in each space (position, planar, pose)."""
    from jaxvcs.sim.pieces import law_inputs
    p, cfg = _params(name)
    _, _, space, m = CASES[name]
    assert ts.space_of(p.task) == space and ts.task_space(p.task).dim == m
    n = p.robot.n_dof
    _, _, meas, model = law_inputs(p, cfg)
    assert np.shape(meas.x) == (m,) and np.shape(meas.x_dot) == (m,)
    assert np.shape(model.jhat) == (m, n) and np.shape(model.xd) == (m,)
    continuous = _recorded(cfg, _continuous(p, cfg))
    sampled = _recorded(cfg, _sampled(p, cfg))
    assert continuous and sampled
    _assert_same((meas, model), continuous[0])
    _assert_same((meas, model), sampled[0])
    state = jaxvcs.PlantState(q=p.q0 + p.scenario.q0_offset, qd=jnp.zeros(n),
                              ia=jnp.zeros(n))
    own = jaxvcs.measure(p, state, jnp.zeros(n), 0.0, cfg)._replace(ia_dot=jnp.zeros(n))
    _assert_same((meas, model), (own, jaxvcs.controller_model(p, own)))
    # the perturbation is seen: Jhat is the scaled nominal, not the true Jacobian
    assert not np.allclose(np.asarray(model.jhat), np.asarray(model.j_true))


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_loop_builds_the_terms_through_the_space_object(name, monkeypatch):
    """Each loop calls the task's space object for its terms (the position task too: no
    path of its own), and the object is the one the trajectory names."""
    p, cfg = _params(name)
    space = ts.task_space(p.task)
    calls = []
    terms = type(space).terms_sf

    def counted(self, *a):
        calls.append(self)
        return terms(self, *a)
    monkeypatch.setattr(type(space), "terms_sf", counted)
    n = p.robot.n_dof
    state = jaxvcs.PlantState(q=p.q0, qd=jnp.zeros(n), ia=jnp.zeros(n))
    for run in (_continuous(p, cfg), _sampled(p, cfg),
                lambda: jaxvcs.controller_model(p, jaxvcs.measure(p, state, jnp.zeros(n),
                                                                  0.0, cfg))):
        before = len(calls)
        with jax.disable_jit():
            run()
        assert len(calls) > before
    assert all(s is space for s in calls)


def test_the_space_objects():
    """Static and hashable (a jit static argument), by name and from a trajectory; the
    name functions are the objects' methods."""
    assert ts.resolve("pose") is ts.TASK_SPACES["pose"] and ts.resolve(ts.Pose()) == ts.Pose()
    assert {ts.Position(), ts.Position()} == {ts.Position()}
    assert ts.Planar(name="planar_xz", axes=(0, 2)) == ts.TASK_SPACES["planar_xz"]
    assert [ts.dimension(s) for s in ("planar", "position", "pose")] == [2, 3, 6]
    assert ts.SPACES == {k: s.dim for k, s in ts.TASK_SPACES.items()}
    assert ts.PLANE_AXES == {"planar": (0, 1), "planar_xz": (0, 2), "planar_yz": (1, 2)}

    class Plain:   # a trajectory without a space: the paper's position
        pass

    class Named:
        space = ts.Planar(name="planar_yz", axes=(1, 2))
    assert ts.task_space(Plain()) is ts.TASK_SPACES["position"]
    assert ts.space_of(Named()) == "planar_yz"
    with pytest.raises(ValueError, match="must be one of"):
        ts.resolve("cylindrical")
