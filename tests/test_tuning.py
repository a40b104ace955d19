"""The gain tuner: gradients through saturation, resume, rejected steps, parameterization.

One forward-mode gradient program (float64, horizon 0.3 s, 2 scenarios) is compiled
once and shared by the tests that roll out; the rest use mock objectives.
"""

import functools
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import jaxvcs
from jaxvcs.studies.montecarlo import cvar
from jaxvcs.core.named import get_named
from jaxvcs.studies.scenarios import sample_scenarios
from tuning import baseline
from tuning.objective import ObjectiveSpec, make_value_and_grad, risk_measure
from tuning.params import DEFAULT_BOUNDS, GainSpace
from tuning.tuner import CheckpointMismatch, TunerSettings, tune

CFG = jaxvcs.Config(controller="legendre", horizon=0.3, record="summary")
SPACE = GainSpace.for_controller("legendre")
SPEC = ObjectiveSpec(v_target=30.0)


@functools.lru_cache(maxsize=None)
def setup():
    template = jaxvcs.paper_params(CFG)
    sc = sample_scenarios("robustness", 2, seed=1)
    sc = jax.tree_util.tree_map(jnp.asarray, sc)
    vg = make_value_and_grad(SPACE, template, CFG, SPEC, "forward")
    return template, sc, vg


def z_of(**gains):
    return jnp.asarray(SPACE.encode(jaxvcs.paper_gains(**gains)))


# ----------------------------------------------------------------------------- gradients

@pytest.mark.slow
def test_gradient_matches_central_differences_with_saturation_active():
    template, sc, vg = setup()
    z = z_of(k0=30.0)            # v_cmd(0) well past 40 V
    loss, grad, aux = vg(z, sc)
    assert float(aux["constraint"]) > 40.0          # |v_cmd| > v_max: clip(v_cmd) saturates
    assert float(aux["penalty"]) > 0.0              # the voltage penalty is active
    assert float(aux["soft_constraint"]) >= float(aux["constraint"])
    grad = np.asarray(grad)
    assert np.all(np.isfinite(grad)) and np.all(grad != 0.0)
    h = 1e-5
    fd = np.empty_like(grad)
    for i in range(SPACE.size):
        e = jnp.zeros(SPACE.size).at[i].set(h)
        fd[i] = (float(vg(z + e, sc)[0]) - float(vg(z - e, sc)[0])) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=2e-4, atol=1e-6 * np.abs(grad).max())


@pytest.mark.slow
def test_diverging_gains_give_a_flagged_zero_gradient_not_nan():
    template, sc, vg = setup()
    z = z_of().at[SPACE.names.index("gamma")].set(jnp.nan)  # NaN gain: every step non-finite
    loss, grad, aux = vg(z, sc)
    assert int(aux["n_failed"]) == 2
    assert math.isfinite(float(loss))
    assert np.all(np.asarray(grad) == 0.0)


# ----------------------------------------------------------------------------- tuner

def _strip(history):
    return [{k: v for k, v in row.items() if k != "seconds"} for row in history]


@pytest.mark.slow
def test_resume_after_interruption_equals_uninterrupted_run(tmp_path):
    template, sc, vg = setup()
    f = lambda z, it: vg(z, sc)
    s = TunerSettings(steps=4, learning_rate=0.1, checkpoint_every=1, seed=3,
                      init_jitter=0.05)
    z0 = SPACE.encode(jaxvcs.paper_gains())
    full = tune(f, z0, SPACE, s)

    ckpt = str(tmp_path / "tune.ckpt.json")

    def crash(row):
        if row["iteration"] == 3:   # iterations count from 1
            raise KeyboardInterrupt   # killed after iteration 3's work, before its checkpoint
    with pytest.raises(KeyboardInterrupt):
        tune(f, z0, SPACE, s, checkpoint_path=ckpt, progress=crash)
    with open(ckpt) as fh:
        assert json.load(fh)["iteration"] == 2
    resumed = tune(f, z0, SPACE, s, checkpoint_path=ckpt)
    assert resumed.resumed_from == 2
    assert _strip(resumed.history) == _strip(full.history)
    np.testing.assert_array_equal(resumed.z_last, full.z_last)
    np.testing.assert_array_equal(resumed.z_best, full.z_best)
    assert resumed.status == full.status == "max_steps"
    # a checkpoint of other inputs is refused, not mixed in
    with pytest.raises(CheckpointMismatch):
        tune(f, z0, SPACE, s.replace(learning_rate=0.2), checkpoint_path=ckpt)


def _quadratic(target, nan_at=(), nan_loss_at=()):
    calls = []

    def f(z, it):
        z = np.asarray(z, float)
        calls.append(z.copy())
        loss = float(np.sum((z - target) ** 2))
        grad = 2 * (z - target)
        if it in nan_at:
            grad = grad.copy()
            grad[1] = np.nan
        if it in nan_loss_at:
            loss = float("inf")
        return loss, grad, dict(constraint=10.0, n_failed=0)
    return f, calls


def test_nan_gradient_is_rejected_reported_and_never_applied():
    z0 = SPACE.encode(jaxvcs.paper_gains())
    target = z0 + 0.3
    f, calls = _quadratic(target, nan_at={2}, nan_loss_at={4})
    lines = []
    res = tune(f, z0, SPACE, TunerSettings(steps=8, learning_rate=0.05, patience=0),
               progress=lines.append)
    h = res.history
    assert [r["rejected"] for r in h] == [False, False, True, False, True, False, False, False]
    assert "non-finite gradient" in h[2]["reason"] and "not applied" in h[2]["reason"]
    assert "non-finite loss" in h[4]["reason"]
    # after the rejection the last accepted step (z1 -> z2) is retaken at half length
    np.testing.assert_allclose(calls[3], calls[1] + 0.5 * (calls[2] - calls[1]), rtol=0,
                               atol=1e-12)
    assert all(np.all(np.isfinite(c)) for c in calls)
    assert res.rejected == 2 and res.status == "max_steps"
    assert np.all(np.isfinite(res.z_last)) and res.best_feasible
    assert res.best_loss < h[0]["loss"]


def test_nan_every_step_stops_with_status_non_finite():
    z0 = SPACE.encode(jaxvcs.paper_gains())
    f, calls = _quadratic(z0 + 0.3, nan_at=set(range(1, 100)))
    res = tune(f, z0, SPACE, TunerSettings(steps=50, max_rejections=3))
    assert res.status == "non_finite" and res.rejected == 4 and res.iterations == 5
    assert all(np.all(np.isfinite(c)) for c in calls)
    f0, _ = _quadratic(z0, nan_at={0})
    assert tune(f0, z0, SPACE, TunerSettings(steps=5)).status == "non_finite"


def test_best_iterate_is_the_best_feasible_one_and_early_stop():
    z0 = SPACE.encode(jaxvcs.paper_gains())

    def f(z, it):
        loss = float(np.sum((np.asarray(z) - z0 - 0.5) ** 2))
        # pretend the voltage limit is broken once the loss is small
        return loss, 2 * (np.asarray(z) - z0 - 0.5), dict(
            constraint=45.0 if loss < 1.0 else 30.0, n_failed=0)
    res = tune(f, z0, SPACE, TunerSettings(steps=60, learning_rate=0.05, patience=5))
    assert res.status == "early_stop" and res.iterations < 60
    feas = [r for r in res.history if r["feasible"]]
    assert res.best_loss == min(r["loss"] for r in feas)
    assert all(r["aux_constraint"] == 30.0 for r in feas)


# ----------------------------------------------------------------------------- parameters

finite_z = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=6, max_size=6)


@given(finite_z)
@settings(max_examples=60, deadline=None)
def test_parameterization_keeps_gains_positive_and_in_their_box(z):
    zp = SPACE.project(np.asarray(z))
    g = SPACE.decode(jnp.asarray(zp), jaxvcs.paper_gains())
    for i, n in enumerate(SPACE.names):
        v = float(get_named(g, n))
        assert v > 0 and math.isfinite(v)
        assert SPACE.lower[i] * (1 - 1e-12) <= v <= SPACE.upper[i] * (1 + 1e-12)
    for n in set(jaxvcs.leaf_names(g)) - set(SPACE.names):   # untouched
        assert float(get_named(g, n)) == float(get_named(jaxvcs.paper_gains(), n))


def test_encode_decode_round_trip_and_bad_inputs():
    g = jaxvcs.paper_gains(k0=7.0, gamma=3000.0)
    back = SPACE.decode(jnp.asarray(SPACE.encode(g)), jaxvcs.paper_gains())
    for n in SPACE.names:
        assert float(get_named(back, n)) == pytest.approx(float(get_named(g, n)), rel=1e-12)
    with pytest.raises(ValueError, match="k1"):
        SPACE.encode(jaxvcs.replace_named(jaxvcs.paper_gains(), dict(k1=-1.0)))
    with pytest.raises(ValueError, match="outside its tuning box"):
        SPACE.encode(jaxvcs.paper_gains(gamma=1e7))
    with pytest.raises(ValueError, match="unknown gains"):
        GainSpace.create(["k0", "kappa"])
    with pytest.raises(ValueError, match="0 < lower < upper"):
        GainSpace.create(["k0"], {"k0": (0.0, 10.0)})
    paper_names = set().union(*(jaxvcs.leaf_names(jaxvcs.paper_gains(c))
                                for c in ("legendre", "conventional", "none")))
    assert set(DEFAULT_BOUNDS) == paper_names


def test_risk_measures_and_objective_spec_checks():
    v = jnp.asarray(np.arange(1.0, 21.0))
    spec = ObjectiveSpec(risk="cvar", cvar_level=0.9)
    assert float(risk_measure(v, spec)) == pytest.approx(cvar(np.asarray(v), 0.9))
    assert float(risk_measure(v, spec.replace(risk="worst"))) == 20.0
    assert float(risk_measure(v, spec.replace(risk="mean"))) == 10.5
    with pytest.raises(ValueError, match="risk"):
        ObjectiveSpec(risk="median")
    with pytest.raises(ValueError, match="v_target"):
        ObjectiveSpec(v_target=45.0)


# ----------------------------------------------------------------------------- baseline

@pytest.mark.parametrize("method", baseline.METHODS)
def test_gradient_free_baseline_keeps_budget_and_box(method):
    if method not in baseline.available_methods():
        pytest.skip("cma not installed")
    z0 = SPACE.encode(jaxvcs.paper_gains())
    target = z0 + 0.4
    ev = lambda z: (float(np.sum((z - target) ** 2)), dict(constraint=1.0, n_failed=0))
    out = baseline.search(ev, z0, SPACE, 30, method=method, seed=0)
    assert out["evaluations"] == 30 and len(out["history"]) == 30
    zs = np.asarray([h["z"] for h in out["history"]])
    assert np.all(zs >= SPACE.z_lower - 1e-12) and np.all(zs <= SPACE.z_upper + 1e-12)
    assert out["best_loss"] < float(np.sum((z0 - target) ** 2))
    again = baseline.search(ev, z0, SPACE, 30, method=method, seed=0)
    assert again["z_best"] == out["z_best"]       # seeded


# ----------------------------------------------------------------------------- command

@pytest.mark.parametrize("argv, message", [
    (["--train", "0"], "--train: 0 must be >= 1"),
    (["--steps", "x"], "is not an integer"),
    (["--train-seed", "3", "--holdout-seed", "3"], "must differ"),
    (["--tuned", "k0,kappa"], "unknown gains"),
    (["--out", "results/tune.txt"], "must end with .json"),
    (["--v-target", "45"], "v_target"),
    (["--scenarios", "nowhere.toml"], "neither a preset"),
    (["--control-delay", "2"], "need --control-rate"),
    (["--control-rate", "300"], "must be a whole number"),
    (["--bound", "nowhere.json"], "not a file; give the JSON written by 'jaxvcs bound'"),
    (["--nominal-cap", "0"], "--nominal-cap: 0 must be a finite number > 0"),
    (["--schedule", "spline:x"], "must be auto, paper, spline:M or spline:M:axis"),
    (["--tuned", "kp.k0,gamma"], "give --schedule spline:M too"),
])
def test_tune_command_rejects_bad_input_with_exit_2(argv, message, capsys, tmp_path):
    from jaxvcs.cli import main
    if "--out" not in argv:
        argv = argv + ["--out", str(tmp_path / "t.json")]
    assert main(["tune"] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_tune_command_rejects_bad_config_files_with_exit_2(capsys, tmp_path):
    from jaxvcs.cli import main
    cases = [('{"k0": [1, 2, 3]}', "must be a pair"), ('{"k0": [1, 2', "not valid JSON"),
             ('{"gamma": [10, 100]}', "outside its tuning box"),
             ('{"omega": [0.1, 10]}', "not tuned")]
    for text, message in cases:
        path = tmp_path / "bounds.json"
        path.write_text(text)
        assert main(["tune", "--bounds", str(path), "--out", str(tmp_path / "t.json")]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


def test_a_bound_file_that_cannot_give_the_ratios_is_refused_before_the_run(capsys, tmp_path):
    from jaxvcs.cli import main
    from jaxvcs.cli.tune import nominal_bound
    good = dict(format="jaxvcs-bound/1", cf=0.00988, cf_first=0.00985, first_window=0.5,
                horizon=6.0, index=0, options=dict(scenarios="paper"))
    cases = [("{", "cannot be read as JSON"),
             (json.dumps(dict(good, cf="x")), "missing or not numbers: ['cf']"),
             (json.dumps(dict(good, format="jaxvcs-tune/1")), "not a 'jaxvcs bound' result"),
             (json.dumps(dict(good, index=3)), "the ratios need the nominal case"),
             (json.dumps(dict(good, horizon=2.0)), "on a 2 s horizon")]
    path = tmp_path / "b.json"
    for text, message in cases:
        path.write_text(text)
        assert main(["tune", "--bound", str(path), "--out", str(tmp_path / "t.json")]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "jaxvcs bound --horizon 6" in err, err
        assert len(err.splitlines()) == 1 and "Traceback" not in err
    path.write_text(json.dumps(good))
    got = nominal_bound(str(path), 6.0)
    assert (got["path"], got["cf"], got["first_window"]) == (str(path), 0.00988, 0.5)
    # another task or robot: not the bound's plant
    task = os.path.join(os.path.dirname(__file__), "..", "examples", "tasks",
                        "figure_eight.toml")
    assert main(["tune", "--bound", str(path), "--task", task, "--out",
                 str(tmp_path / "t.json")]) == 2
    assert "differ from the nominal case of the bound" in capsys.readouterr().err
    # auto without a committed bound on that horizon: no Cf*, and the run says what to do
    auto = nominal_bound("auto", 2.5)
    assert auto["path"] is None and "`jaxvcs bound --horizon 2.5`" in auto["why"]


def test_tuner_defaults_search_the_spline_with_the_nominal_cap_and_paper_is_the_old_space(
        tmp_path):
    from jaxvcs.cli import build_parser
    from jaxvcs.cli.tune import AUTO_NOMINAL_CAP, _check_args
    from tuning.params import default_tuned
    parser = build_parser(asked="tune")[0]

    def setup(*extra):
        args = parser.parse_args(["tune", "--no-figure", "--out", str(tmp_path / "t.json"),
                                  *extra])
        return args, _check_args(args)
    args, s = setup()
    assert args.nominal_cap == AUTO_NOMINAL_CAP == s["configs"]["train"].nominal_cap
    assert s["space"].names[:8] == ("kp.k0",) + tuple(f"kp.inc{i}" for i in range(6)) \
        + ("kp.T",) and "k0" not in s["space"].names
    args, s = setup("--schedule", "paper")
    assert args.nominal_cap is None and s["schedule"] is None
    assert s["space"].names == default_tuned("legendre")
    args, s = setup("--nominal-cap", "none")
    assert args.nominal_cap is None and s["schedule"] is not None
    args, s = setup("--schedule", "paper", "--nominal-cap", "30")
    assert s["configs"]["val"].nominal_cap == 30.0
    # auto is the spline only where the controller tunes the smoothstep and no --tuned
    for extra in (["--controller", "adaptive_jacobian"], ["--tuned", "lam,beta"]):
        args, s = setup(*extra)
        assert (args.schedule, args.nominal_cap, s["schedule"]) == ("paper", None, None)
    args, s = setup("--controller", "conventional")
    assert args.schedule == "spline:6" and "kp.inc5" in s["space"].names


def test_tune_command_help(capsys):
    from jaxvcs.cli import main
    assert main(["tune", "--help"]) == 0
    assert "--holdout" in capsys.readouterr().out


# ----------------------------------------------------------------------------- held-out gate

@functools.lru_cache(maxsize=None)
def holdout_batch():
    return sample_scenarios("robustness", 4, seed=5)


@pytest.mark.slow
def test_gains_over_the_limit_on_held_out_are_never_the_answer():
    from tuning.validate import first_feasible_on_holdout
    template, _, _ = setup()
    hot = jaxvcs.paper_gains(k0=150.0)          # v_cmd(0) far above 40 V on every scenario
    row_hot = dict(gains=SPACE.as_dict(SPACE.encode(hot)), loss=0.1)
    row_paper = dict(gains=SPACE.as_dict(SPACE.encode(jaxvcs.paper_gains())), loss=0.2)
    cands = [("iteration 3", hot, row_hot), ("iteration 1", jaxvcs.paper_gains(), row_paper)]
    gate = first_feasible_on_holdout(template, holdout_batch(), CFG, cands, chunk_size=4)
    assert [c["feasible"] for c in gate["checks"]] == [False, True]
    assert gate["checks"][0]["peak_v_cmd"] > 40.0 and gate["checks"][0]["miss_v"] > 0
    assert gate["chosen"] == 1 and gate["gains"] == row_paper["gains"]
    assert gate["checks"][1]["peak_v_cmd"] <= 40.0
    # only infeasible candidates: no answer, and the miss is stated
    gate = first_feasible_on_holdout(template, holdout_batch(), CFG, cands[:1], chunk_size=4)
    assert gate["chosen"] is None and gate["gains"] is None
    miss = gate["checks"][0]["miss_v"]
    assert f"{miss:.4g} V over" in gate["why"]


def test_feasible_candidates_are_the_lowest_training_losses_with_distinct_gains():
    from tuning.validate import feasible_candidates
    rows = [dict(z=[0.0], loss=3.0, feasible=True), dict(z=[1.0], loss=1.0, feasible=False),
            dict(z=[2.0], loss=2.0, feasible=True), dict(z=[2.0], loss=2.0, feasible=True),
            dict(z=[3.0], loss="nan", feasible=True), dict(z=[4.0], loss=0.5, feasible=True)]
    got = feasible_candidates(rows, 3)
    assert [r["z"] for r in got] == [[4.0], [2.0], [0.0]]


def test_schedule_parameters_round_trip_through_the_gain_space():
    from jaxvcs.control.schedules import MonotoneSpline
    from tuning.params import schedule_names
    sp = MonotoneSpline.paper_like(4)
    space = GainSpace.create(schedule_names(4) + ("gamma",))
    template = jaxvcs.paper_params(CFG)._replace(kp=sp)
    z = space.encode(template.gains, sp)
    np.testing.assert_allclose(np.exp(z[1:5]), np.asarray(sp.increments), rtol=1e-12)
    p = space.apply(jnp.asarray(z) + 0.1, template)
    np.testing.assert_allclose(np.asarray(p.kp.increments), np.asarray(sp.increments)
                               * math.exp(0.1), rtol=1e-12)
    np.testing.assert_allclose(float(p.kp.T), 2.0 * math.exp(0.1), rtol=1e-12)
    np.testing.assert_allclose(float(p.gains.gamma), 1000.0 * math.exp(0.1), rtol=1e-12)
    assert float(p.gains.kp.k0) == 5.0       # the smoothstep's gains are left alone
    with pytest.raises(ValueError, match="needs a Kp schedule"):
        space.encode(template.gains)


def test_per_axis_schedule_parameters_round_trip_through_the_gain_space():
    from jaxvcs.control.schedules import MonotoneSpline
    from tuning.params import schedule_names
    sp = MonotoneSpline.paper_like(3, per_axis=True)
    sp = sp._replace(increments=sp.increments.at[2].multiply(2.0))   # z differs
    names = schedule_names(3, per_axis=True) + ("gamma",)
    assert len(names) == 3 * 4 + 1 + 1 and names[:3] == ("kp.k0.x", "kp.k0.y", "kp.k0.z")
    space = GainSpace.create(names, {"kp.inc": (1e-3, 5000.0)})
    assert space.upper[names.index("kp.inc1.z")] == 5000.0   # the base name's box
    template = jaxvcs.paper_params(CFG)._replace(kp=sp)
    z = space.encode(template.gains, sp)
    np.testing.assert_allclose(np.exp(z[names.index("kp.inc1.z")]),
                               float(sp.increments[2, 1]), rtol=1e-12)
    i = names.index("kp.inc2.y")
    p = space.apply(jnp.asarray(z).at[i].add(0.1), template)
    want = np.asarray(sp.increments).copy()
    want[1, 2] *= math.exp(0.1)
    np.testing.assert_allclose(np.asarray(p.kp.increments), want, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(p.kp.k0), np.asarray(sp.k0), rtol=1e-12)
    with pytest.raises(ValueError, match="per task axis.*kp.k0.x"):
        GainSpace.create(schedule_names(3)).encode(template.gains, sp)
    with pytest.raises(ValueError, match="3 intervals"):
        GainSpace.create(("kp.inc5.x",)).encode(template.gains, sp)


@pytest.mark.parametrize("schedule", ["spline:4:ax", "spline", "spline:0:axis",
                                      "spline:4:axis:x"])
def test_tune_command_rejects_a_bad_schedule_with_exit_2(schedule, capsys, tmp_path):
    from jaxvcs.cli import main
    assert main(["tune", "--schedule", schedule, "--out", str(tmp_path / "t.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "spline:M:axis" in err and len(err.splitlines()) == 1
