"""Which form of RNEA and the mass matrix a program traces (jaxvcs.model.dynamics
.use_array_form), and that the choice is part of every cached program's key: a
Monte-Carlo chunk compiled with the unrolled form is never served to a run that asked for
the stacked one (and the two give the same Cf to rounding); ``jaxvcs tune --dynamics``
picks the form per arm and leaves the process's form as it found it."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.model import dynamics
from jaxvcs.studies import montecarlo
from jaxvcs.studies.loaders import load_robot, load_task

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")


@pytest.fixture
def restore_form():
    before = dynamics.ARRAY_FORM_MIN_LINKS
    yield
    dynamics.use_array_form(before)


def test_the_form_is_in_the_monte_carlo_key_and_both_forms_agree(restore_form):
    robot, motors, q_guess = load_robot(os.path.join(EX, "robots", "planar2.urdf"))
    cfg = jaxvcs.Config(controller="legendre", horizon=0.05, record="summary")
    tpl = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float64,
                              task=load_task(os.path.join(EX, "tasks", "planar2_circle.toml")),
                              q_guess=q_guess)
    # the template's own scenario twice, the second with 20 % more payload
    sc = jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * 2), tpl.scenario)
    sc = sc._replace(payload=np.asarray(sc.payload) * np.asarray([1.0, 1.2]) + [0.0, 0.1])
    cf = {}
    for form in (None, 1):   # 1: every chain stacked, the 2-link arm's too
        dynamics.use_array_form(form)
        n = len(montecarlo._COMPILED)
        cf[form] = np.asarray(montecarlo.run_batch(tpl, sc, cfg, chunk_size=2)
                              .metrics["cf"])
        assert len(montecarlo._COMPILED) == n + 1, "a program of the other form was served"
    assert np.all(np.isfinite(cf[None])) and np.all(cf[None] > 0)
    np.testing.assert_allclose(cf[1], cf[None], rtol=1e-12)
    assert dynamics.array_form_key() == "stacked from 1 links"
    dynamics.use_array_form(None)
    assert dynamics.array_form_key() == "unrolled"
    with pytest.raises(ValueError, match="min_links"):
        dynamics.use_array_form(0)


@pytest.mark.parametrize("robot, choice, form", [
    ("ur5e", "auto", dynamics.STACKED_FROM_LINKS),
    ("ur5e", "unrolled", None),
    ("planar2", "auto", None),
    ("planar2", "stacked", 1),
])
def test_tune_picks_the_form_per_arm(robot, choice, form, restore_form, tmp_path):
    from jaxvcs.cli import build_parser
    from jaxvcs.cli.tune import check_args
    from jaxvcs.cli.tune_run import _use_dynamics
    task = dict(ur5e="ur5e_circle.toml", planar2="planar2_circle.toml")[robot]
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", "--robot", os.path.join(EX, "robots", f"{robot}.urdf"),
                              "--task", os.path.join(EX, "tasks", task), "--dynamics", choice,
                              "--bound", "none", "--train", "2", "--holdout", "2",
                              "--horizon", "0.1", "--out", str(tmp_path / "t.json")])
    setup = check_args(args)
    dynamics.use_array_form(None)
    _use_dynamics(args, setup)
    assert dynamics.ARRAY_FORM_MIN_LINKS == form
