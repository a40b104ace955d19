"""Which form of RNEA and the mass matrix a program traces: ``Config.dynamics``, static
structure of the simulation (no process-wide switch). Programs of the two forms live side
by side in one process (different programs, the same values to rounding, no cache
clearing); ``auto`` is stacked on the Panda and unrolled on the SCARA, except in the
Monte-Carlo kernel, whose ``auto`` is exactly its unrolled program; a Monte-Carlo chunk of
one form is never served to a run that asked for the other; ``jaxvcs tune --dynamics``
sets the run's Configs."""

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


def _params(robot_file, task_file, cfg, dtype=jnp.float64):
    robot, motors, q_guess = load_robot(os.path.join(EX, "robots", robot_file))
    return jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=dtype,
                               task=load_task(os.path.join(EX, "tasks", task_file)),
                               q_guess=q_guess)


def test_no_process_wide_switch_is_left():
    for name in ("ARRAY_FORM_MIN_LINKS", "use_array_form", "array_form_key"):
        assert not hasattr(dynamics, name), name
    assert dynamics.DYNAMICS_FORMS == ("auto", "unrolled", "stacked")
    assert [dynamics.stacked_form("auto", n) for n in (4, 5, 7)] == [False, True, True]
    assert not dynamics.stacked_form("unrolled", 7) and dynamics.stacked_form("stacked", 2)


@pytest.mark.slow
def test_both_forms_in_one_process_differ_as_programs_and_agree_in_value():
    """A Panda plant step traced with each form: two programs (the stacked one smaller),
    one jitted function traced once per form, the same state to rounding; auto is the
    stacked program (7 links), and the SCARA's auto is its unrolled one (4 links)."""
    cfg = jaxvcs.Config(controller="legendre", horizon=0.01, integrator="etdrk4", dt=1e-3)
    p = _params("panda.urdf", "panda_circle.toml", cfg)
    n = p.robot.n_dof
    state = jaxvcs.PlantState(q=p.q0 + 0.1, qd=jnp.linspace(-0.5, 0.5, n),
                              ia=jnp.linspace(0.2, -0.2, n))
    v = jnp.linspace(-3.0, 3.0, n)
    traces = []

    def step(params, s, config):
        traces.append(config.dynamics)
        return jaxvcs.plant_step(params, s, v, 0.0, config)

    f = jax.jit(step, static_argnums=2)
    text = {form: str(jax.make_jaxpr(lambda s, c=cfg.replace(dynamics=form):
                                     step(p, s, c))(state))
            for form in dynamics.DYNAMICS_FORMS}
    assert text["unrolled"] != text["stacked"]
    assert text["auto"] == text["stacked"]
    assert text["stacked"].count("\n") < text["unrolled"].count("\n")
    traces.clear()
    out = {form: f(p, state, cfg.replace(dynamics=form)) for form in ("unrolled", "stacked")}
    out["unrolled again"] = f(p, state, cfg.replace(dynamics="unrolled"))
    assert traces == ["unrolled", "stacked"]   # one trace per form, each kept
    for field in ("q", "qd", "ia"):
        a, b, c = (getattr(out[k], field) for k in ("unrolled", "stacked", "unrolled again"))
        assert np.array_equal(a, c)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * float(jnp.abs(a).max()))
    assert not np.array_equal(np.asarray(out["unrolled"].qd), np.asarray(out["stacked"].qd))

    scara = jaxvcs.paper_params(cfg, dtype=jnp.float64)
    s0 = jaxvcs.PlantState(q=scara.q0, qd=jnp.full(3, 0.1), ia=jnp.zeros(3))
    scara_text = {form: str(jax.make_jaxpr(
        lambda s, c=cfg.replace(dynamics=form): jaxvcs.plant_step(scara, s, jnp.ones(3),
                                                                  0.0, c))(s0))
        for form in dynamics.DYNAMICS_FORMS}
    assert scara_text["auto"] == scara_text["unrolled"] != scara_text["stacked"]


@pytest.mark.slow
def test_the_monte_carlo_kernel_at_auto_is_its_unrolled_program():
    """The batch is run-time dominated: Monte Carlo resolves auto to unrolled, also on a
    7-joint arm, whose single rollouts take the stacked form; an explicit stacked is kept."""
    cfg = jaxvcs.Config(controller="legendre", horizon=0.01, integrator="etdrk4", dt=1e-3,
                        record="summary")
    assert montecarlo.batch_config(cfg) == cfg.replace(dynamics="unrolled")
    stacked = cfg.replace(dynamics="stacked")
    assert montecarlo.batch_config(stacked) is stacked
    p = _params("panda.urdf", "panda_circle.toml", cfg, jnp.float32)
    sc = jax.tree_util.tree_map(lambda x: jnp.stack([jnp.asarray(x)] * 2), p.scenario)
    g = jax.tree_util.tree_map(lambda x: jnp.stack([jnp.asarray(x)] * 2), p.gains)

    def kernel_text(config):
        fn = jax.vmap(lambda t, gg, s: montecarlo.pair_metrics(t, gg, s, config).cf,
                      in_axes=(None, 0, 0))
        return jax.jit(fn).lower(p, g, sc).as_text()

    auto = kernel_text(montecarlo.batch_config(cfg))
    assert auto == kernel_text(cfg.replace(dynamics="unrolled"))
    assert auto != kernel_text(stacked)
    assert kernel_text(cfg) == kernel_text(stacked)   # a single rollout's auto: stacked


def test_sensitivity_form_by_mode_and_size():
    """auto: unrolled in forward mode (as the plain batch), and in reverse mode only
    above REVERSE_STACKED_STEPS; an explicit form is kept."""
    from jaxvcs.studies.sensitivity import REVERSE_STACKED_STEPS, sensitivity_config
    cfg = jaxvcs.Config(controller="legendre", horizon=0.01)
    assert sensitivity_config(cfg, "forward", 1).dynamics == "unrolled"
    assert sensitivity_config(cfg, "reverse", REVERSE_STACKED_STEPS).dynamics == "auto"
    assert sensitivity_config(cfg, "reverse", REVERSE_STACKED_STEPS + 1).dynamics == "unrolled"
    for form in ("stacked", "unrolled"):
        for mode in ("forward", "reverse"):
            assert sensitivity_config(cfg.replace(dynamics=form), mode, 1).dynamics == form


@pytest.mark.parametrize("form, mode, traced", [("auto", "forward", "unrolled"),
                                                ("auto", "reverse", "auto"),
                                                ("stacked", "forward", "stacked")])
def test_the_sensitivity_kernel_is_traced_in_its_form(form, mode, traced, monkeypatch):
    """run_sensitivity builds its kernel with sensitivity_config's Config, on a 7-joint
    arm too. Stopped where the kernel is built: nothing is compiled."""
    from jaxvcs.studies import sensitivity
    cfg = jaxvcs.Config(controller="legendre", horizon=0.01, record="summary",
                        dynamics=form)
    p = _params("panda.urdf", "panda_circle.toml", cfg, jnp.float32)
    sc = jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * 2), p.scenario)
    sc = sc._replace(payload=np.asarray(sc.payload) * np.asarray([1.0, 1.2]) + [0.0, 0.1])
    seen = []

    class Built(Exception):
        pass

    def kernel(config, *rest):
        seen.append(config.dynamics)
        raise Built

    monkeypatch.setattr(sensitivity, "_kernel", kernel)
    with pytest.raises(Built):
        sensitivity.run_sensitivity(p, sc, cfg, chunk_size=2, mode=mode)
    assert seen == [traced]


def test_the_form_is_in_the_monte_carlo_key_and_both_forms_agree():
    cfg = jaxvcs.Config(controller="legendre", horizon=0.05, record="summary")
    tpl = _params("planar2.urdf", "planar2_circle.toml", cfg)
    # the template's own scenario twice, the second with 20 % more payload
    sc = jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * 2), tpl.scenario)
    sc = sc._replace(payload=np.asarray(sc.payload) * np.asarray([1.0, 1.2]) + [0.0, 0.1])
    cf, programs = {}, {}
    for form in ("auto", "unrolled", "stacked"):   # stacked: the 2-link arm's too
        n = len(montecarlo._COMPILED)
        cf[form] = np.asarray(montecarlo.run_batch(tpl, sc, cfg.replace(dynamics=form),
                                                   chunk_size=2).metrics["cf"])
        programs[form] = len(montecarlo._COMPILED) - n
    # auto is the unrolled program (the key holds the resolved Config); stacked is another
    assert programs["stacked"] == 1, "a program of the other form was served"
    assert programs["unrolled"] == 0   # auto's program, traced first, is served
    assert np.array_equal(cf["auto"], cf["unrolled"])
    assert np.all(np.isfinite(cf["unrolled"])) and np.all(cf["unrolled"] > 0)
    np.testing.assert_allclose(cf["stacked"], cf["unrolled"], rtol=1e-12)


@pytest.mark.parametrize("robot, choice, size, grad, resolved, form", [
    ("ur5e", "auto", "short", "forward", "auto", "stacked"),     # 2 x 100 x 40: compiling
    ("ur5e", "auto", "mid", "forward", "unrolled", "unrolled"),  # 64 x 1000 x 40: running
    ("ur5e", "auto", "mid", "reverse", "auto", "stacked"),       # reverse mode: compiling
    ("ur5e", "auto", "long", "reverse", "unrolled", "unrolled"),  # 64 x 6000 x 40
    ("ur5e", "stacked", "long", "forward", "stacked", "stacked"),  # an explicit form: kept
    ("ur5e", "unrolled", "short", "forward", "unrolled", "unrolled"),
    ("planar2", "auto", "long", "forward", "auto", "unrolled"),   # 2 links: always unrolled
    ("planar2", "stacked", "short", "forward", "stacked", "stacked"),
])
def test_tune_sets_the_form_in_the_runs_configs(robot, choice, size, grad, resolved, form,
                                                tmp_path):
    """--dynamics auto on a long chain: the link-stacked form for a run of at most
    small_run_limit(--grad-mode) gradient scenario-steps, unrolled above (written into
    the Configs, so the results file and the resume key say so); an explicit form is
    kept."""
    from jaxvcs.cli import build_parser
    from jaxvcs.cli.tune import check_args
    from jaxvcs.cli.tune_dynamics import small_run_limit
    from jaxvcs.cli.tune_run import _held_out_config, dynamics_note, traced_form
    task = dict(ur5e="ur5e_circle.toml", planar2="planar2_circle.toml")[robot]
    train, horizon = dict(short=("2", "0.1"), mid=("64", "1"), long=("64", "6"))[size]
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", "--robot", os.path.join(EX, "robots", f"{robot}.urdf"),
                              "--task", os.path.join(EX, "tasks", task), "--dynamics", choice,
                              "--bound", "none", "--train", train, "--holdout", "2",
                              "--horizon", horizon, "--grad-mode", grad,
                              "--out", str(tmp_path / "t.json")])
    setup = check_args(args)
    work = int(train) * setup["configs"]["train"].n_steps * args.steps
    over = dict(short=False, mid=grad == "forward", long=True)[size]
    assert (work > small_run_limit(grad)) == over
    for cfg in setup["configs"].values():
        assert cfg.dynamics == resolved
        # a default choice that stays auto leaves the repr (the run's fingerprint) as it was
        assert ("dynamics=" in repr(cfg)) == (resolved != "auto")
    assert traced_form(setup) == form
    # the held-out batches take the run's form, not Monte Carlo's auto
    assert _held_out_config(setup, setup["configs"]["val"]).dynamics == form
    note = dynamics_note(args, setup)
    assert (note is not None) == (choice == "auto" and robot == "ur5e")
    if note:
        assert note.startswith("tune: link-stacked dynamics (6 links" if form == "stacked"
                               else "tune: unrolled dynamics (6 links")
        assert f"{work} gradient scenario-steps" in note


@pytest.mark.parametrize("grad_mode", ["forward", "reverse"])
def test_tune_auto_form_threshold(grad_mode):
    """resolved_dynamics at its edges: the limit itself is still stacked (auto), one more
    is unrolled; reverse mode's limit is the larger; a 4-link chain stays auto (unrolled)
    at any size."""
    from jaxvcs.cli.tune_dynamics import (SMALL_TUNE_STEPS, SMALL_TUNE_STEPS_REVERSE,
                                          gradient_steps, resolved_dynamics)
    from jaxvcs.model.dynamics import STACKED_FROM_LINKS
    n = STACKED_FROM_LINKS
    limit = SMALL_TUNE_STEPS_REVERSE if grad_mode == "reverse" else SMALL_TUNE_STEPS
    assert SMALL_TUNE_STEPS < SMALL_TUNE_STEPS_REVERSE
    assert resolved_dynamics("auto", n, limit, grad_mode) == "auto"
    assert resolved_dynamics("auto", n, limit + 1, grad_mode) == "unrolled"
    assert resolved_dynamics("auto", n - 1, 10 ** 9, grad_mode) == "auto"
    assert resolved_dynamics("stacked", n, 10 ** 9, grad_mode) == "stacked"
    assert gradient_steps(256, 6000, 40) == 61_440_000


@pytest.mark.parametrize("robot, argv, form", [
    ("ur5e", ["--n", "16", "--horizon", "0.1"], "stacked"),       # 16 x 34 steps: small
    ("ur5e", ["--n", "1024", "--horizon", "6"], "auto"),          # 2 million: unrolled
    ("ur5e", ["--n", "16", "--horizon", "0.1", "--dynamics", "unrolled"], "unrolled"),
    ("planar2", ["--n", "16", "--horizon", "0.1"], "auto"),        # 2 links: unrolled
])
def test_montecarlo_takes_the_stacked_form_for_a_small_batch_of_a_long_chain(robot, argv,
                                                                            form):
    """--dynamics auto: a batch of at most SMALL_BATCH_STEPS scenario-steps on a chain of
    STACKED_FROM_LINKS links or more is compile dominated: its Configs say stacked (and
    the results file records it: flat()); a larger one keeps auto, which the kernel
    traces unrolled; an explicit form is kept."""
    from jaxvcs.cli import build_parser
    from jaxvcs.cli.study_options import study_spec
    task = dict(ur5e="ur5e_circle.toml", planar2="planar2_circle.toml")[robot]
    parser, _ = build_parser(asked="montecarlo")
    args = parser.parse_args(["montecarlo", "--robot",
                              os.path.join(EX, "robots", f"{robot}.urdf"),
                              "--task", os.path.join(EX, "tasks", task), *argv])
    study = study_spec(args).build()
    for run in study.runs.values():
        for cfg in run.configs.values():
            assert cfg.dynamics == form
            assert cfg.flat().get("dynamics", "auto") == form
            traced = montecarlo.batch_config(cfg).dynamics
            assert traced == ("unrolled" if form == "auto" else form)
    n_steps = next(iter(next(iter(study.runs.values())).configs.values())).n_steps
    n = int(argv[1])
    assert (n * n_steps <= montecarlo.SMALL_BATCH_STEPS) == (argv[1] == "16")
    helptext = parser._subparsers._group_actions[0].choices["montecarlo"].format_help()
    assert f"{dynamics.STACKED_FROM_LINKS} links" in " ".join(helptext.split())
    assert f"{montecarlo.SMALL_BATCH_STEPS} scenario-steps" in " ".join(helptext.split())
