"""`jaxvcs tune` tells the truth (issues 29 and 30): the robot's own voltage limit
everywhere in the tuner, a non-finite gradient said as such (and the friction NaN's
cause fixed), and what montecarlo refuses in one line refused by tune in the same line.

The whole runs are short (horizon 0.1 s, one or two iterations, two scenarios) on the
2-link arm of examples/robots/planar2.urdf; the rest check the phase before compiling."""

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli import build_parser, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")
ARM = os.path.join(EX, "robots", "planar2.urdf")
CIRCLE = os.path.join(EX, "tasks", "planar2_circle.toml")
PLANAR = ["--robot", ARM, "--task", CIRCLE]


def motors_file(tmp_path, v_max) -> str:
    """examples/robots/planar2.motors.toml with v_max replaced (V, per joint)."""
    text = open(os.path.join(EX, "robots", "planar2.motors.toml"), encoding="utf-8").read()
    lines = [f"v_max = {list(map(float, v_max))}" if line.startswith("v_max") else line
             for line in text.splitlines()]
    path = tmp_path / "planar2_motors.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def check(argv, tmp_path):
    from jaxvcs.cli.tune import check_args
    parser, _ = build_parser(asked="tune")
    args = parser.parse_args(["tune", *argv, "--bound", "none", "--train", "2",
                              "--holdout", "2", "--out", str(tmp_path / "t.json")])
    return args, check_args(args)


# ------------------------------------------------------------- the robot's voltage limit

def test_limit_target_margin_and_nominal_cap_come_from_the_motors(tmp_path):
    from jaxvcs.cli.tune import gains_file_body
    # the SCARA's 40 V: the numbers of the paper's tuning runs, exactly
    args, s = check(["--horizon", "0.1"], tmp_path)
    spec, settings = s["spec"], s["settings"]
    assert (spec.v_limit, spec.v_target, spec.joint_limits) == (40.0, 38.0, None)
    assert settings.v_limit == 38.0 and args.v_margin == 2.0
    assert args.nominal_cap == 35.0 == s["configs"]["train"].nominal_cap
    # a motors file at v_max = 8 V: every voltage of the tuner at 8 V's scale
    m8 = motors_file(tmp_path, [8.0, 8.0])
    args, s = check([*PLANAR, "--motors", m8, "--horizon", "0.1"], tmp_path)
    spec, settings = s["spec"], s["settings"]
    assert (spec.v_limit, spec.joint_limits) == (8.0, None)
    assert math.isclose(spec.v_target, 8.0 * 38 / 40) and math.isclose(args.v_margin, 0.4)
    assert math.isclose(settings.v_limit, 8.0 - 0.4)
    assert math.isclose(args.nominal_cap, 7.0)
    assert s["configs"]["train"].nominal_cap == s["configs"]["val"].nominal_cap == args.nominal_cap
    start = {n: float(np.asarray(v)) for n, v in jaxvcs.named_leaves(s["start"]).items()}
    gains = start | {n: float(np.exp(z)) for n, z in zip(
        s["space"].names, s["space"].encode(s["start"], s["schedule"]))}
    body = gains_file_body(args, gains, s["space"], s["template"], spec)
    table = body["legendre"]
    assert table["v_max"] == [8.0, 8.0] and math.isclose(table["nominal_cap"], 7.0)
    # the gains file stays readable by montecarlo (the record is not taken for a gain)
    from jaxvcs.cli.common import gains_overrides
    path = tmp_path / "g.json"
    path.write_text(json.dumps(body))
    assert "v_max" not in gains_overrides(str(path), "legendre", ["legendre"])
    # a given target above the robot's limit is refused in one line, naming the limit
    with pytest.raises(ValueError, match="v_target = 9.0 V is above v_limit = 8.0 V"):
        check([*PLANAR, "--motors", m8, "--v-target", "9"], tmp_path)


def test_joints_with_different_limits_are_one_scaled_constraint(tmp_path):
    """v_max = (8, 16) V: the tightest joint is the limit, the voltages enter scaled by
    v_limit / v_max_j, and the scaled hard peak the objective reports is that of the
    rollout's own v_cmd record (an independent computation)."""
    from tuning.objective import scenario_metrics, voltage_weights
    args, s = check([*PLANAR, "--motors", motors_file(tmp_path, [8.0, 16.0]),
                     "--horizon", "0.05", "--schedule", "paper", "--dtype", "float64"],
                    tmp_path)
    spec = s["spec"]
    assert spec.v_limit == 8.0 and spec.joint_limits == (8.0, 16.0)
    w = voltage_weights(spec.joint_limits, spec.v_limit)
    assert w == (1.0, 0.5) and voltage_weights((8.0, 8.0), 8.0) is None
    cfg = s["configs"]["train"]
    p = s["template"]
    m = jax.jit(lambda p: scenario_metrics(p, cfg, spec.sharpness, weights=w))(p)
    r = jaxvcs.rollout(p, cfg.replace(record="full"))
    v = np.abs(np.asarray(r.trajectory.v_cmd, float))
    assert float(m.v_limit_peak) == pytest.approx(float(np.max(v * np.asarray(w))), rel=1e-12)
    assert float(m.v_cmd_peak) == pytest.approx(float(np.max(v)), rel=1e-12)
    assert float(m.v_soft) >= float(m.v_limit_peak)


@pytest.mark.slow
def test_tune_on_a_robot_with_v_max_8_uses_8_volts_and_reports_saturation(tmp_path,
                                                                            capsys):
    m8 = motors_file(tmp_path, [8.0, 8.0])
    out = tmp_path / "tune.json"
    fig = tmp_path / "tune.png"
    assert main(["tune", *PLANAR, "--motors", m8, "--scenarios",
                 os.path.join(EX, "scenarios", "planar2_robustness.toml"),
                 "--horizon", "0.1", "--train", "2", "--holdout", "2", "--steps", "1",
                 "--schedule", "paper", "--baseline", "none", "--bound", "none",
                 "--quiet", "--figure", str(fig), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    body = json.loads(out.read_text())
    assert body["v_max"] == [8.0, 8.0] and body["objective"]["v_limit"] == 8.0
    assert math.isclose(body["objective"]["v_target"], 7.6)
    assert math.isclose(body["tuner_settings"]["v_limit"], 7.6)
    # held-out saturation: per scenario, and a scenario saturates exactly when its peak
    # command passes the motors' 8 V
    for name, v in body["validation"].items():
        sat = np.asarray(v["saturated_fraction"], float)
        peak = np.asarray(v["v_cmd_peak"], float)
        assert np.array_equal(sat > 0, peak > 8.0)
        assert body["holdout_saturation"][name]["mean_fraction"] == pytest.approx(
            float(np.mean(sat)), rel=1e-12)
    assert "voltage limit: v_max = 8 V" in printed and "held-out saturation" in printed
    # the figure draws the robot's limit, not 40 V
    from tuning.figure import tune_figure_from_results
    f = tune_figure_from_results(body)
    ax_v = f.axes[1]
    levels = {float(np.asarray(line.get_ydata())[0]): line.get_label()
              for line in ax_v.get_lines() if len(set(np.asarray(line.get_ydata()))) == 1
              and len(np.asarray(line.get_ydata())) == 2}
    assert 8.0 in levels and "8 V" in levels[8.0] and 40.0 not in levels


# ------------------------------------------------------------ non-finite gradients

def test_an_injected_non_finite_gradient_is_named_with_its_step_and_stops():
    from tuning.params import GainSpace
    from tuning.tuner import TunerSettings, tune
    space = GainSpace.for_controller("legendre")
    z0 = space.encode(jaxvcs.paper_gains())

    def f(z, it):
        d = np.asarray(z, float) - z0 - 0.3
        grad = 2 * d
        if it >= 1:
            grad[[0, 3]] = [np.nan, np.inf]
        return float(np.sum(d ** 2)), grad, dict(constraint=10.0, n_failed=0)
    res = tune(f, z0, space, TunerSettings(steps=10, max_rejections=2, patience=0))
    rows = res.history
    assert [r["rejected"] for r in rows] == [False, True, True, True]
    bad = [space.names[0], space.names[3]]
    assert all(r["non_finite_gains"] == bad for r in rows[1:])
    assert "non-finite gradient at iteration 2" in rows[1]["reason"]
    assert "falling back: the last accepted step retaken" in rows[1]["reason"]
    assert res.status == "non_finite" and res.stop_reason == rows[-1]["reason"]
    assert "iteration 4" in res.stop_reason and "stopping" in res.stop_reason
    assert all(n in res.stop_reason for n in bad)


def test_tune_says_a_non_finite_gradient_not_infeasible(tmp_path, capsys, monkeypatch):
    """A gradient that is NaN from the first iteration, injected into the command: the
    run names the parameters and the step, returns no gains, and never says infeasible."""
    import tuning.objective as objective

    def nan_gradient(space, template, config, spec, mode="forward"):
        def vg(z, scenarios):
            grad = jnp.zeros_like(z).at[1].set(jnp.nan)
            aux = dict(risk_cf=0.01, mean_cf=0.01, penalty=0.0, constraint=12.0,
                       soft_constraint=13.0, n_failed=0, violations=0)
            return jnp.asarray(1.0), grad, aux
        return vg
    monkeypatch.setattr(objective, "make_value_and_grad", nan_gradient)
    out = tmp_path / "t.json"
    assert main(["tune", "--horizon", "0.05", "--train", "2", "--holdout", "2",
                 "--steps", "3", "--schedule", "paper", "--baseline", "none",
                 "--bound", "none", "--no-figure", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr()
    printed = text.out + text.err
    assert "NO FEASIBLE GAINS" not in printed and "infeasible" not in printed.replace(
        "not an infeasibility", "")
    assert "tuned: NO TUNED GAINS" in printed
    assert "non-finite gradient at iteration 1 (d loss / d log k1;" in printed
    body = json.loads(out.read_text())
    assert body["tuner"]["status"] == "non_finite"
    assert "k1" in body["tuner"]["stop_reason"]
    assert body["answer"]["feasible"] is None and body["answer"]["gains"] is None
    assert body["answer"]["stopped"] == body["tuner"]["stop_reason"]
    assert body["verdict"]["tuned"]["feasible"] is None


# The SCARA's friction preset written out as a file, so the planar arm gets it as written
# (the preset itself is sized to each robot's motors, jaxvcs.studies.scenarios.preset):
# on the planar arm's small motors this friction makes a mode faster than 1 ms allows.
SCARA_FRICTION = """
fric_coulomb = {uniform = [0.05, 0.25]}
fric_static = {uniform = [0.25, 0.33]}
fric_stribeck = {uniform = [5.0, 20.0]}
fric_smooth = 1.0
current_limit = {uniform = [10.0, 30.0]}
"""


@pytest.mark.slow
def test_friction_gradient_on_a_urdf_arm_is_finite_and_matches_differences(tmp_path):
    """The SCARA's Stribeck friction on the 2-link URDF arm: its small motors put the
    smoothed friction's mode past RK4's limit at the controller's 1 ms (there the rollout
    chatters and its forward-mode gradient overflowed: the NaN); tune's step is below the
    limit, and its gradient is finite and that of central differences of the same loss."""
    from jaxvcs.sim.stability import FRICTION_STABILITY_LIMIT, friction_step_limit
    from tuning.objective import make_evaluator, make_value_and_grad
    strong = tmp_path / "scara_friction.toml"
    strong.write_text(SCARA_FRICTION)
    args, s = check([*PLANAR, "--scenarios", str(strong), "--schedule", "paper",
                     "--horizon", "0.1", "--dtype", "float64"], tmp_path)
    cfg, template, space, spec = (s["configs"]["train"], s["template"], s["space"],
                                  s["spec"])
    assert "stribeck" in cfg.drive_train
    limit = FRICTION_STABILITY_LIMIT["rk4"] * friction_step_limit(template, s["train"])["tau"]
    assert 1e-3 > limit > cfg.dt   # the controller's own step is past it; tune's is not
    assert any("friction" in n for n in s["notes"])
    sc = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[:1]), s["train"])
    z0 = jnp.asarray(space.encode(s["start"], s["schedule"]))
    loss, grad, _ = make_value_and_grad(space, template, cfg, spec, "forward")(z0, sc)
    grad = np.asarray(grad)
    assert np.all(np.isfinite(grad)) and np.isfinite(float(loss))
    ev = make_evaluator(space, template, cfg, spec)
    h = 1e-4
    for name in ("k0", "lam"):
        i = space.names.index(name)
        e = jnp.zeros_like(z0).at[i].set(h)
        fd = (float(ev(z0 + e, sc)[0]) - float(ev(z0 - e, sc)[0])) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-9 * abs(float(loss)))


# ------------------------------------------------------------------ measurement noise

@pytest.mark.slow
def test_tune_sees_the_measurement_noise_its_scenarios_state(tmp_path):
    """Scenarios with measurement noise are tuned (and checked on the held-out batch) with
    that noise, as montecarlo runs them: before, tune built its Configs without noise and
    tuned the noiseless problem without a word. The loss the tuner sees is the loss of
    the noisy rollouts (the same batch with the noise switched off gives another)."""
    from tuning.objective import make_evaluator
    noisy = tmp_path / "noisy.toml"
    noisy.write_text('description = "paper case, noisy measurements"\nseed = 0\n'
                     'noise_x = 2e-3\nnoise_ia = 1e-2\n')
    _, quiet = check(["--horizon", "0.1", "--dtype", "float64"], tmp_path)
    assert not quiet["configs"]["train"].noise and not quiet["configs"]["val"].noise
    _, s = check(["--scenarios", str(noisy), "--horizon", "0.1", "--dtype", "float64"],
                 tmp_path)
    cfg = s["configs"]["train"]
    assert cfg.noise and s["configs"]["val"].noise
    sc = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[:1]), s["train"])
    assert float(np.asarray(sc.noise_x)[0]) == 2e-3
    z0 = jnp.asarray(s["space"].encode(s["start"], s["schedule"]))
    loss = float(make_evaluator(s["space"], s["template"], cfg, s["spec"])(z0, sc)[0])
    off = float(make_evaluator(s["space"], s["template"], cfg.replace(noise=False),
                               s["spec"])(z0, sc)[0])
    assert np.isfinite(loss) and np.isfinite(off)
    assert abs(loss - off) > 1e-6 * abs(off)   # the noise acts on what is tuned


# ------------------------------------------------- what montecarlo refuses, tune refuses

def _one_line(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err.split(": error: ", 1)[1]


TUNE = ["--train", "2", "--holdout", "2", "--steps", "1", "--baseline", "none",
        "--bound", "none", "--no-figure", "--quiet"]


# (friction with --control-rate was refused by both until the sampled-data loop carried
# the drive train; it composes now: tests/test_sampled_drive_train.py, docs/composition.md)
@pytest.mark.parametrize("case", ["pose task on a 3-joint arm", "unreachable task"])
def test_tune_refuses_what_montecarlo_refuses_in_the_same_line(case, tmp_path, capsys):
    if case == "pose task on a 3-joint arm":
        argv = ["--task", os.path.join(EX, "tasks", "ur5e_pose_circle.toml")]
    else:
        far = tmp_path / "far.toml"
        far.write_text('space = "planar"\nplane = "xz"\nkind = "circle"\n'
                       'center = [3.0, 0.0, 0.3]\nradius = 0.1\nrate = 1.0\n')
        argv = ["--robot", ARM, "--task", str(far)]
    common = ["--horizon", "0.2", "--out", str(tmp_path / "r.json")]
    mc = _one_line(capsys, ["montecarlo", *argv, "--n", "2", *common])
    tu = _one_line(capsys, ["tune", *argv, *TUNE, *common])
    assert tu == mc
    assert not os.path.exists(tmp_path / "r.json")


def test_a_per_axis_spline_on_a_planar_task_is_refused_in_one_line(tmp_path, capsys):
    """tune's own --schedule names the option; a per-axis spline in a gains file
    (--init for tune, --gains for montecarlo) is refused by the shared validate."""
    from jaxvcs.control.schedules import MonotoneSpline
    common = ["--horizon", "0.2", "--out", str(tmp_path / "r.json")]
    tu = _one_line(capsys, ["tune", *PLANAR, "--schedule", "spline:6:axis", *TUNE, *common])
    assert "--schedule spline:6:axis" in tu and "use --schedule spline:6" in tu
    spline = MonotoneSpline.paper_like(6, per_axis=True)
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"legendre": {"kp_spline": dict(
        knots=np.asarray(spline.knots, float).tolist(), T=float(np.asarray(spline.T)))}}))
    mc = _one_line(capsys, ["montecarlo", *PLANAR, "--gains", str(gains), "--n", "2",
                            *common])
    assert mc.startswith("Params.kp = Kp(t) of shape (3,): a planar_xz task has 2 axes")


def test_the_friction_step_rule_spares_the_scara_and_catches_the_urdf_arm(tmp_path):
    """The SCARA with friction keeps the controller's 1 ms (its limit is far above);
    the URDF arm with the SCARA's friction is below 1 ms: tune takes a whole fraction of
    1 ms below it, a given --dt above it is refused in one line, and montecarlo's warning
    names it; the preset sized to the arm's motors keeps 1 ms."""
    from jaxvcs.sim.stability import describe_friction_step
    _, s = check(["--scenarios", "friction", "--schedule", "paper", "--horizon", "0.1"],
                 tmp_path)
    cfg = s["configs"]["train"]
    assert "stribeck" in cfg.drive_train and cfg.dt == 1e-3 and not s["notes"]
    assert describe_friction_step(s["template"], s["train"], cfg) is None
    _, s = check([*PLANAR, "--scenarios", "friction", "--schedule", "paper",
                  "--horizon", "0.1"], tmp_path)
    assert s["configs"]["train"].dt == 1e-3 and not s["notes"]   # the sized preset
    strong = tmp_path / "scara_friction.toml"
    strong.write_text(SCARA_FRICTION)
    _, s = check([*PLANAR, "--scenarios", str(strong), "--schedule", "paper",
                  "--horizon", "0.1"], tmp_path)
    cfg = s["configs"]["train"]
    k = round(1e-3 / cfg.dt)
    assert k > 1 and cfg.dt == 1e-3 / k
    assert describe_friction_step(s["template"], s["train"], cfg) is None
    line = describe_friction_step(s["template"], s["train"], cfg.replace(dt=1e-3))
    assert line and "smoothed Stribeck friction" in line
    with pytest.raises(ValueError, match=r"--dt 0.001: the smoothed Stribeck friction's "
                                         r"mode .* give --dt below"):
        check([*PLANAR, "--scenarios", str(strong), "--schedule", "paper", "--horizon",
               "0.1", "--dt", "0.001"], tmp_path)


def test_the_held_out_rule_is_the_peak_or_with_per_joint_limits_no_saturation():
    from tuning.validate import within_limits
    summary = lambda peak, sat: dict(v_cmd_peak=dict(max=peak),
                                     saturation=dict(max_fraction=sat, mean_fraction=sat))
    assert within_limits(summary(8.0, 0.0), 8.0) and not within_limits(summary(8.01, 0.0), 8.0)
    # per joint (v_max 8 and 16 V): a 12 V peak on the 16 V joint with no saturation keeps
    # the limits; any saturated step does not, whatever the peak
    assert within_limits(summary(12.0, 0.0), 8.0, per_joint=True)
    assert not within_limits(summary(7.0, 0.001), 8.0, per_joint=True)
    assert not within_limits(summary(None, None), 8.0, per_joint=True)
