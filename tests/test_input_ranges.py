"""Range and type checks of every field of a task file, a robot file, gains, the
sampled-data, bound and tune options, and shapes at the public plant_step / measure: a
test per rule, each asserting one line that names the file or option, the field and what
is allowed (InputError / ValueError from the API; exit 2 and nothing written from the
command line). Scenario presets fitted to any joint count; --help lists every preset.

No test here compiles a rollout: every check runs before compilation.
"""

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import loaders
from jaxvcs.cli import build_parser, main
from jaxvcs.core.errors import InputError
from jaxvcs.studies.scenarios import PRESETS, load_scenario_config, preset, sample_scenarios
from one_line_checks import cli_error, one_line

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")


# ----------------------------------------------------------------------------- task files

CIRCLE = dict(kind="circle", center=[0.75, 0.75, 0.0], radius=0.1, rate=1.0)
LINE = dict(kind="line", start=[0.7, 0.7, 0.0], end=[0.8, 0.7, 0.0], duration=2.0)
EIGHT = dict(kind="figure_eight", center=[0.75, 0.75, 0.0], width=0.2, period=6.0)
LISSA = dict(kind="lissajous", center=[0.75, 0.75, 0.0], amplitude=[0.05, 0.05, 0.0],
             frequency=[1.0, 2.0, 0.0], phase=[0.0, 0.0, 0.0])
POLY = dict(kind="polyline", points=[[0.7, 0.7, 0.0], [0.8, 0.7, 0.0]], times=[0.0, 2.0])

TASK_RULES = {
    "negative radius": (dict(CIRCLE, radius=-0.1), "radius = -0.1 must be a number > 0 (m)"),
    "zero radius": (dict(CIRCLE, radius=0.0), "radius = 0.0 must be a number > 0"),
    "zero rate": (dict(CIRCLE, rate=0.0), "rate = 0.0 must be a number != 0"),
    "text radius": (dict(CIRCLE, radius="big"), "radius = 'big' must be numbers"),
    "bool rate": (dict(CIRCLE, rate=True), "rate = True must be numbers"),
    "nan radius": (dict(CIRCLE, radius=float("nan")), "radius must be finite"),
    "center shape": (dict(CIRCLE, center=[0.75, 0.75]), "center has shape (2,), must be (3,)"),
    "negative duration": (dict(LINE, duration=-2.0), "duration = -2.0 must be a number > 0 (s)"),
    "zero duration": (dict(LINE, duration=0.0), "duration = 0.0 must be a number > 0"),
    "negative start_time": (dict(LINE, start_time=-1.0), "start_time = -1.0 must be a number >= 0"),
    "text start_time": (dict(LINE, start_time="soon"), "start_time = 'soon' must be numbers"),
    "negative period": (dict(EIGHT, period=-6.0), "period = -6.0 must be a number > 0 (s)"),
    "zero period": (dict(EIGHT, period=0.0), "period = 0.0 must be a number > 0"),
    "zero width": (dict(EIGHT, width=0.0), "width = 0.0 must be a number > 0 (m)"),
    "negative height": (dict(EIGHT, height=-0.1), "height = -0.1 must be a number >= 0"),
    "negative amplitude": (dict(LISSA, amplitude=[-0.05, 0.05, 0.0]),
                           "amplitude = [-0.05, 0.05, 0.0] must be numbers >= 0 (m)"),
    "negative frequency": (dict(LISSA, frequency=[1.0, -2.0, 0.0]),
                           "frequency = [1.0, -2.0, 0.0] must be numbers >= 0"),
    "negative times": (dict(POLY, times=[-1.0, 2.0]), "times = [-1.0, 2.0] must be times >= 0"),
    "times not increasing": (dict(POLY, times=[2.0, 1.0]), "must increase"),
    "description not text": (dict(CIRCLE, description=3), "description = 3 must be text"),
    "unknown key": (dict(CIRCLE, radious=0.1), "unknown keys ['radious']"),
    "missing key": ({k: v for k, v in CIRCLE.items() if k != "rate"}, "missing 'rate'"),
    "unknown kind": (dict(CIRCLE, kind="square"), "kind = 'square' must be one of"),
}


@pytest.mark.parametrize("rule", sorted(TASK_RULES))
def test_task_file_rule(rule):
    data, expect = TASK_RULES[rule]
    with pytest.raises(ValueError) as e:
        loaders.task_from_table(data, where="task file 't.toml'")
    one_line(e.value, "task file 't.toml'", expect)


def test_good_task_tables_load():
    for data in (CIRCLE, LINE, EIGHT, LISSA, POLY, dict(EIGHT, height=0.0)):
        task = loaders.task_from_table(data)
        assert np.shape(task.evaluate(jnp.asarray(0.5))[0]) == (3,)


def test_task_file_on_the_command_line(capsys, tmp_path):
    bad = tmp_path / "task.json"
    bad.write_text(json.dumps(dict(CIRCLE, radius=-0.1)))
    out = tmp_path / "out" / "r.json"
    cli_error(capsys, ["montecarlo", "--task", str(bad), "--n", "2", "--out", str(out)],
              f"task file {str(bad)!r}", "radius = -0.1 must be a number > 0")
    assert not out.exists()
    bad.write_text(json.dumps(dict(EIGHT, period=0.0)))
    cli_error(capsys, ["montecarlo", "--task", str(bad), "--n", "2", "--out", str(out)],
              "period = 0.0 must be a number > 0")


# ----------------------------------------------------------------------------- robot files

def scara_table():
    import tomllib
    with open(os.path.join(EX, "robots", "scara.toml"), "rb") as f:
        return tomllib.load(f)


def many_joints(n):
    t = scara_table()
    return dict(t, joint_types=["revolute"] * n, dh=[[0, 0, 0.1, 0]] * n, mass=[1.0] * n,
                com=[[0, 0, 0]] * n, inertia=[np.eye(3).tolist()] * n)


ROBOT_RULES = {
    "too many joints": (lambda t: many_joints(40), "joint_types has 40 joints; a robot may "
                                                  "have at most 16"),
    "name not text": (lambda t: dict(t, name=5), "name = 5 must be text"),
    "unknown joint type": (lambda t: dict(t, joint_types=["revolute", "revolute", "screw",
                                                          "locked"]),
                           "joint_types[2] = 'screw': must be one of"),
    "joint_types not a list": (lambda t: dict(t, joint_types="revolute"),
                               "joint_types must be a list"),
    "dh shape": (lambda t: dict(t, dh=t["dh"][:2]), "dh has shape (2, 4), must be (4, 4)"),
    "negative mass": (lambda t: dict(t, mass=[-1.0] + t["mass"][1:]),
                      "mass[0] = -1.0: a link mass must be > 0"),
    "text mass": (lambda t: dict(t, mass=["heavy"] + t["mass"][1:]), "mass = "),
    "motor text": (lambda t: dict(t, motors=dict(R="low")), "motor R = 'low': must be a number"),
    "motor inf": (lambda t: dict(t, motors=dict(L=float("inf"))), "motor L = [inf, inf, inf]: "
                                                                   "must be finite"),
    "motor negative": (lambda t: dict(t, motors=dict(Jm=-1.0)), "motor Jm = [-1.0, -1.0, -1.0]: "
                                                                 "must be >= 0"),
    "motor zero ratio": (lambda t: dict(t, motors=dict(r=0.0)), "motor r = [0.0, 0.0, 0.0]: must "
                                                                "be > 0"),
    "motor unknown": (lambda t: dict(t, motors=dict(Rx=1.0)), "[motors]:"),
    "q_guess shape": (lambda t: dict(t, q_guess=[0.0, 0.0]), "q_guess has shape (2,), must be (3,)"),
    "unknown key": (lambda t: dict(t, colour="red"), "unknown keys ['colour']"),
}


@pytest.mark.parametrize("rule", sorted(ROBOT_RULES))
def test_robot_file_rule(rule):
    make, expect = ROBOT_RULES[rule]
    with pytest.raises(ValueError) as e:
        loaders.robot_from_table(make(scara_table()), where="robot file 'r.toml'")
    one_line(e.value, "robot file 'r.toml'", expect)


def test_robot_api_joint_limit():
    t = many_joints(17)
    with pytest.raises(InputError, match="17 joints; a robot may have at most 16"):
        jaxvcs.make_robot(t["dh"], t["mass"], t["com"], t["inertia"], t["joint_types"])


def test_robot_file_on_the_command_line(capsys, tmp_path):
    bad = tmp_path / "arm.json"
    bad.write_text(json.dumps(many_joints(200)))
    out = tmp_path / "r.json"
    cli_error(capsys, ["montecarlo", "--robot", str(bad), "--n", "2", "--out", str(out)],
              f"robot file {str(bad)!r}", "at most 16")
    assert not out.exists()


# ----------------------------------------------------------------------------- gains

def test_gains_file_values_must_be_numbers(capsys, tmp_path):
    g = tmp_path / "g.json"
    g.write_text(json.dumps({"gamma": "8000"}))
    cli_error(capsys, ["montecarlo", "--gains", str(g), "--n", "2", "--out",
                       str(tmp_path / "r.json")], f"gains file {str(g)!r}",
              "gamma = '8000' must be a number")
    g.write_text('{"gamma": NaN}')
    cli_error(capsys, ["montecarlo", "--gains", str(g), "--n", "2", "--out",
                       str(tmp_path / "r.json")], "gain gamma = nan: must be finite")


def test_gains_pytree_of_text_is_refused_by_the_api():
    cfg = jaxvcs.Config()
    gains = jaxvcs.paper_gains()._replace(gamma="1000")
    with pytest.raises(InputError) as e:
        jaxvcs.paper_params(cfg, gains=gains)
    one_line(e.value, "gains.gamma = '1000' (str): must be a number")


# ----------------------------------------------------------------------------- sampled data

@pytest.mark.parametrize("kw, expect", [
    (dict(control_period=7000, dt=1e-3, horizon=6.0),
     "Config.control_period = 7000 steps (7 s): the control period must not be longer "
     "than the horizon (6 s = 6000 steps of dt)"),
    (dict(control_period=100, control_delay=60, dt=1e-3, horizon=6.0),
     "Config.control_delay = 60 samples (6 s): the measurement delay must be shorter than "
     "the horizon (6 s)"),
    (dict(control_period=1, control_delay=10 ** 9, dt=1e-3, horizon=6.0),
     "Config.control_delay = 1000000000: must be at most 64 samples"),
    (dict(control_delay=2), "a measurement delay needs sampled-data control"),
    (dict(control_period=-1), "Config.control_period = -1: must be an int >= 0"),
])
def test_config_sampled_data_rules(kw, expect):
    with pytest.raises(InputError) as e:
        jaxvcs.Config(**kw)
    one_line(e.value, expect)


def test_config_sampled_data_limits_are_inclusive():
    jaxvcs.Config(control_period=6000, dt=1e-3, horizon=6.0)
    jaxvcs.Config(control_period=10, control_delay=64, dt=1e-3, horizon=6.0)


@pytest.mark.parametrize("argv, expect", [
    (["--control-rate", "0.1", "--horizon", "1"], "--control-rate 0.1 / --control-delay 0: "
                                                  "Config.control_period = 10000 steps"),
    (["--control-rate", "500", "--control-delay", "1000000000"],
     "Config.control_delay = 1000000000: must be at most 64"),
    (["--control-rate", "500", "--control-delay", "-1"], "--control-delay: -1 must be >= 0"),
    (["--control-rate", "nan"], "--control-rate: nan must be a finite number > 0"),
])
def test_sampled_data_options(capsys, tmp_path, argv, expect):
    out = tmp_path / "r.json"
    cli_error(capsys, ["montecarlo", "--n", "2", "--integrator", "rk4", "--dt", "1e-3",
                       "--out", str(out)] + argv, expect)
    assert not out.exists()


def test_old_spelling_delay_still_works_with_one_warning(capsys):
    parser, _ = build_parser()
    args = parser.parse_args(["montecarlo", "--control-rate", "500", "--delay", "2"])
    assert args.control_delay == 2
    one_line(capsys.readouterr().err, "--delay is deprecated, use --control-delay")
    assert parser.parse_args(["montecarlo"]).control_delay == 0


# ----------------------------------------------------------------------------- bound

@pytest.mark.parametrize("argv, expect", [
    (["--index", str(10 ** 12)], "--index 1000000000000: must be at most 99999"),
    (["--knot-dt", "2", "--horizon", "1"], "--knot-dt 2: must not be longer than --horizon"),
    (["--horizon", "nan"], "--horizon: nan must be a finite number > 0"),
    (["--index", "-1"], "--index: -1 must be >= 0"),
])
def test_bound_options(capsys, tmp_path, argv, expect):
    out = tmp_path / "b.json"
    cli_error(capsys, ["bound", "--out", str(out)] + argv, "jaxvcs bound", expect)
    assert not out.exists()


# ----------------------------------------------------------------------------- tune

def tune_error(capsys, tmp_path, argv, *parts):
    out = tmp_path / "t.json"
    cli_error(capsys, ["tune", "--out", str(out), "--bound", "none"] + argv, *parts)
    assert not out.exists()


@pytest.mark.parametrize("argv, expect", [
    (["--target", "150"], "--target 150: must be a percentage in (0, 100)"),
    (["--target", "100"], "--target 100: must be a percentage in (0, 100)"),
    (["--target", "nan"], "--target: nan must be a finite number > 0"),
    (["--lr", "nan"], "--lr: nan must be a finite number > 0"),
    (["--cvar-level", "1.5"], "--cvar-level 1.5: must be in (0, 1)"),
])
def test_tune_options(capsys, tmp_path, argv, expect):
    tune_error(capsys, tmp_path, argv, "jaxvcs tune: error:", expect)


@pytest.mark.parametrize("box, expect", [
    ('{"gamma": [NaN, 10000]}', "GainSpace bounds of gamma = (nan, 10000.0): need "
                                "0 < lower < upper < inf"),
    ('{"gamma": [5000, 100]}', "GainSpace bounds of gamma = (5000.0, 100.0)"),
    ('{"gamma": [0, 100]}', "GainSpace bounds of gamma = (0.0, 100.0)"),
    ('{"gamma": ["a", 100]}', "gamma = ['a', 100] must be a pair [lower, upper] of numbers"),
])
def test_tune_bounds_file(capsys, tmp_path, box, expect):
    f = tmp_path / "box.json"
    f.write_text(box)
    tune_error(capsys, tmp_path, ["--bounds", str(f), "--schedule", "paper"], expect)


def test_tune_bound_file_with_nan(capsys, tmp_path):
    f = tmp_path / "bound.json"
    f.write_text('{"format": "jaxvcs-bound/1", "cf": NaN, "cf_first": 0.01, '
                 '"first_window": 0.5, "horizon": 6.0, "index": 0, '
                 '"options": {"scenarios": "paper"}}')
    out = tmp_path / "t.json"
    cli_error(capsys, ["tune", "--out", str(out), "--bound", str(f)],
              f"--bound {str(f)!r}: cf = [nan] must be finite and > 0")


def test_tune_init_file(capsys, tmp_path):
    from jaxvcs.cli.tune import check_args
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"legendre": {"gamma": 2500.0, "lam": 2.0}}))
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", "--init", str(init), "--schedule", "paper",
                              "--bound", "none", "--out", str(tmp_path / "t.json")])
    s = check_args(args)
    g = jaxvcs.named_leaves(s["start"])
    assert float(g["gamma"]) == 2500.0 and float(g["lam"]) == 2.0 and float(g["k1"]) == 200.0
    assert s["reference"] == "initial"
    # the start is the tuner's z0: log of the init file's gains
    z0 = s["space"].encode(s["start"], s["schedule"])
    assert math.isclose(z0[s["space"].names.index("gamma")], math.log(2500.0))
    # wrong names and text in an init file: one line, exit 2
    init.write_text(json.dumps({"legendre": {"gama": 2500.0}}))
    tune_error(capsys, tmp_path, ["--init", str(init)], "unknown gains ['gama']")
    init.write_text(json.dumps({"gamma": "2500"}))
    tune_error(capsys, tmp_path, ["--init", str(init)], "gamma = '2500' must be a number")


def test_tune_reference_label():
    from jaxvcs.cli.tune import reference_label
    assert reference_label("legendre", None) == "paper"
    assert reference_label("legendre", "g.json") == "initial"
    assert reference_label(os.path.join(EX, "task_pd.py") + ":TaskPD", None) == "default"


def test_tune_old_spelling_gains_names(capsys):
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", "--gains", "lam,beta"])
    assert args.tuned == "lam,beta"
    one_line(capsys.readouterr().err, "--gains is deprecated, use --tuned NAMES")


# ----------------------------------------------------------------------------- plant API

@pytest.fixture(scope="module")
def plant_case():
    p = jaxvcs.paper_params(jaxvcs.Config(controller="none"))
    z = jnp.zeros(3)
    return p, jaxvcs.PlantState(q=p.q0, qd=z, ia=z)


@pytest.mark.parametrize("fn", ["plant_step", "measure", "plant_derivatives"])
@pytest.mark.parametrize("v, shape", [(jnp.ones(4), "(4,)"), (jnp.ones(2), "(2,)"),
                                      (jnp.asarray(1.0), "()")])
def test_public_plant_voltage_shape(plant_case, fn, v, shape):
    p, x = plant_case
    f = getattr(jaxvcs, fn)
    with pytest.raises(InputError) as e:
        f(p, x, v, 0.0)
    one_line(e.value, f"{fn}: v has shape {shape}; it must have shape (3,) (one voltage per "
                      "joint, V")
    with pytest.raises(InputError):   # shapes are static: the same under jit
        jax.jit(lambda v: f(p, x, v, 0.0))(v)


def test_public_plant_state_shape(plant_case):
    p, x = plant_case
    with pytest.raises(InputError) as e:
        jaxvcs.plant_step(p, x._replace(ia=jnp.zeros(4)), jnp.ones(3), 0.0)
    one_line(e.value, "plant_step: plant_state.ia has shape (4,); it must have shape (3,)")


# ----------------------------------------------------------------------------- presets

def test_presets_fit_any_joint_count():
    # the paper's SCARA: exactly the written-out presets (so every result stays the same)
    for name in PRESETS:
        assert preset(name) == PRESETS[name]
        assert preset(name, 3, ("revolute", "revolute", "prismatic", "locked")) == PRESETS[name]
    four = load_scenario_config("robustness", n_links=4, n_dof=4,
                                joint_types=("revolute", "prismatic", "revolute", "revolute"))
    assert four["q0_offset"] == {"uniform": [[-0.005, -0.002, -0.005, -0.005],
                                             [0.005, 0.002, 0.005, 0.005]]}
    base = jaxvcs.paper_scenario(n_links=6, n_dof=6)
    sc = sample_scenarios("robustness", 8, seed=0, base=base)
    assert np.shape(sc.q0_offset) == (8, 6) and np.all(np.abs(sc.q0_offset) <= 0.005)
    with pytest.raises(InputError, match="2 joint types"):
        preset("robustness", 3, ("revolute", "revolute"))


def test_robustness_preset_with_another_robot_on_the_command_line(tmp_path):
    from jaxvcs.cli.montecarlo import prepare_montecarlo
    parser, _ = build_parser()
    args = parser.parse_args(["montecarlo", "--robot", "puma560", "--task",
                              os.path.join(EX, "tasks", "puma_circle.toml"), "--n", "4",
                              "--out", str(tmp_path / "r.json")])
    setup = prepare_montecarlo(args)
    assert np.shape(setup["scenarios"].q0_offset) == (4, 6)


@pytest.mark.parametrize("command", ["montecarlo", "tune", "bound"])
def test_help_lists_every_preset(capsys, command):
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in PRESETS:
        assert name in text, name


def test_tune_old_spelling_seed(capsys):
    parser, _ = build_parser(asked="tune")
    assert parser.parse_args(["tune", "--seed", "4"]).seed == 4
    one_line(capsys.readouterr().err, "--seed is deprecated, use --tuner-seed")
    assert parser.parse_args(["tune", "--tuner-seed", "5"]).seed == 5
    assert parser.parse_args(["tune"]).seed == 0


def test_tune_result_line_never_contradicts_the_gate():
    from types import SimpleNamespace

    from jaxvcs.cli.tune import result_line
    res = SimpleNamespace(status="converged", iterations=20, rejected=1, best_iteration=15,
                          gains_best={"kp": 60.0}, best_feasible=False)
    line = result_line(res, 38.0)
    assert "no iterate was training-feasible" in line and "best training-feasible" not in line
    assert "the last accepted one, iterate 15" in line
    line = result_line(SimpleNamespace(**dict(vars(res), best_feasible=True)), 38.0)
    assert "best training-feasible iterate 15 (peak v_cmd <= 38 V" in line


def test_tune_init_file_with_a_spline(capsys, tmp_path):
    from jaxvcs.control.schedules import MonotoneSpline
    from jaxvcs.cli.tune import check_args
    spline = MonotoneSpline.paper_like(4)
    knots = (np.asarray(spline.knots, float) * 1.1).tolist()
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"legendre": {"gamma": 2000.0, "kp_spline": dict(
        knots=knots, T=float(np.asarray(spline.T)))}}))
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", "--init", str(init), "--schedule", "spline:4",
                              "--bound", "none", "--out", str(tmp_path / "t.json")])
    s = check_args(args)
    np.testing.assert_allclose(np.asarray(s["schedule"].knots), knots, rtol=1e-12)
    tune_error(capsys, tmp_path, ["--init", str(init), "--schedule", "spline:6"],
               "its kp_spline has knots of shape")
    tune_error(capsys, tmp_path, ["--init", str(init), "--schedule", "paper"],
               "has a kp_spline (a spline schedule's knots)")


def test_a_scenario_count_beyond_memory_is_refused_at_once(capsys, tmp_path):
    with pytest.raises(InputError, match=r"number of scenarios n = 1000000000000: their "
                                         r"table alone needs .* GiB, more than half"):
        sample_scenarios("robustness", 10 ** 12, seed=0)
    sample_scenarios("robustness", 4, seed=0)
    cli_error(capsys, ["montecarlo", "--n", str(10 ** 12), "--out", str(tmp_path / "r.json")],
              "number of scenarios n = 1000000000000")
    tune_error(capsys, tmp_path, ["--holdout", str(10 ** 12)], "--holdout 1000000000000: "
                                                               "number of scenarios")
