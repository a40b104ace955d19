"""Per-step traces decimated in the Monte-Carlo batch (jaxvcs.studies.montecarlo_traces)
and their statistics over scenarios (jaxvcs.studies.montecarlo_stats).

The oracle is a loop of single full-record rollouts: every traced sample equals the full
record at its step, every segment's max |v| the record's max over those steps, every
limit count the record's count; the bands equal NumPy percentiles of the record's
samples over the non-failed scenarios. 307 steps (a prime) into 50 samples pads the last
segment, so the masked steps are checked too; one scenario diverges (its failure is
counted, kept apart, cut at its freeze time) and a current limit acts on joint 1.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import montecarlo as mc
from jaxvcs.studies import montecarlo_stats as ms
from jaxvcs.studies import montecarlo_traces as mt
from jaxvcs.studies import scenarios as scn

CFG = jaxvcs.Config(controller="legendre", horizon=0.307, dt=1e-3, integrator="euler",
                    record="summary", drive_train=("current_limit",))
POINTS = 50
DIVERGING = 2


def make_scenarios():
    sc = scn.sample_scenarios("robustness", 5, seed=3)
    l_scale = sc.l_scale.copy()
    l_scale[DIVERGING] = 1e-3
    n = 3
    limit = np.full((5, n), 1000.0)
    limit[:, 0] = [0.3, 0.5, 0.3, 2.0, 1000.0]   # A: acts on joint 1 in some scenarios
    return sc._replace(l_scale=l_scale, current_limit=limit)


TEMPLATE = jaxvcs.paper_params(CFG)
SCENARIOS = make_scenarios()


@pytest.fixture(scope="module")
def runs():
    plain = mc.run_batch(TEMPLATE, SCENARIOS, CFG, 4)
    traced = mc.run_batch(TEMPLATE, SCENARIOS, CFG, 4, trace_points=POINTS)
    full = CFG.replace(record="full")
    roll = jax.jit(jaxvcs.rollout, static_argnames="config")
    singles = [roll(TEMPLATE._replace(scenario=jax.tree_util.tree_map(
        jnp.asarray, scn.take(SCENARIOS, i))), config=full)
        for i in range(scn.batch_size(SCENARIOS))]
    return plain, traced, singles


def test_segments():
    assert mt.segments(300, 50) == (6, 50)          # a divisor: nothing padded
    assert mt.segments(307, 50) == (7, 44)          # 307 is prime: 308 steps, 1 masked
    assert mt.segments(100, 200) == (1, 100)
    seg, n_seg = mt.segments(2833, 200)
    assert seg * n_seg >= 2833 and seg * (n_seg - 1) < 2833
    with pytest.raises(ValueError):
        mt.segments(100, 1)


@pytest.mark.slow
def test_traced_batch_equals_the_plain_batch_and_the_full_record(runs):
    plain, traced, singles = runs
    for m in mc.METRICS:   # the same rollout, scanned in segments: the same numbers
        np.testing.assert_array_equal(plain.metrics[m], traced.metrics[m], err_msg=m)
    assert np.array_equal(plain.failed, traced.failed) and traced.failed[DIVERGING]
    tr = traced.traces
    assert list(tr["scenario"]) == list(range(5))
    seg, n_seg = mt.segments(CFG.n_steps, POINTS)
    t_samples = mt.sample_times(CFG, POINTS)
    v_max = np.asarray(TEMPLATE.motors.v_max)
    for i, r in enumerate(singles):
        if i == DIVERGING:
            continue
        traj = r.trajectory
        t = np.asarray(traj.t)
        k = np.arange(n_seg) * seg
        np.testing.assert_allclose(t[k], t_samples, rtol=0, atol=1e-15)
        err = np.linalg.norm(np.asarray(traj.xd) - np.asarray(traj.x), axis=1)
        np.testing.assert_allclose(tr["err"][i], err[k], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(tr["v"][i], np.asarray(traj.v)[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tr["ia"][i], np.asarray(traj.ia)[k], rtol=1e-12,
                                   atol=1e-12)
        v, ia = np.abs(np.asarray(traj.v)), np.abs(np.asarray(traj.ia))
        for j in range(n_seg):   # the last segment is short: its masked step is not one
            s = slice(j * seg, min((j + 1) * seg, CFG.n_steps))
            np.testing.assert_allclose(tr["v_absmax"][i, j], v[s].max(0), rtol=1e-12,
                                       atol=1e-12)
            np.testing.assert_allclose(tr["ia_absmax"][i, j], ia[s].max(0), rtol=1e-12,
                                       atol=1e-12)
        v_cmd = np.asarray(traj.v_cmd)
        np.testing.assert_array_equal(tr["vlim_steps"][i], (np.abs(v_cmd) > v_max).sum(0))
        limited = np.clip(v_cmd, -v_max, v_max) != np.asarray(traj.v)
        np.testing.assert_array_equal(tr["ilim_steps"][i], limited.sum(0))
        np.testing.assert_array_equal(tr["ilim_any_steps"][i], limited.any(1).sum())
    # the limit acts where it is low: 0.3 A on joint 1 of scenario 0, never at 1000 A
    assert tr["ilim_steps"][0, 0] > 0 and tr["ilim_steps"][4].sum() == 0
    assert np.all(tr["ilim_steps"][:, 1:] == 0)


@pytest.mark.slow
def test_statistics_are_the_percentiles_of_the_non_failed_records(runs):
    _, traced, singles = runs
    seg, n_seg = mt.segments(CFG.n_steps, POINTS)
    k = np.arange(n_seg) * seg
    limit = mt.current_limits(SCENARIOS, 3)
    assert limit.shape == (5, 3) and limit[0, 0] == 0.3
    st = ms.trace_statistics(traced.traces, traced.metrics, traced.failed, traced.reasons,
                             CFG, mt.sample_times(CFG, POINTS),
                             np.asarray(TEMPLATE.motors.v_max), limit, 0.5, "position")
    ok = [i for i in range(5) if i != DIVERGING]
    err = np.stack([np.linalg.norm(np.asarray(singles[i].trajectory.xd)
                                   - np.asarray(singles[i].trajectory.x), axis=1)[k]
                    for i in ok])
    v = np.stack([np.asarray(singles[i].trajectory.v)[k] for i in ok])
    for key, q in ms.QUANTILES:
        np.testing.assert_allclose(st["error"]["norm"][key], np.percentile(err, q, axis=0),
                                   rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(st["voltage"][key], np.percentile(v, q, axis=0).T,
                                   rtol=1e-10, atol=1e-10)
    worst = np.stack([np.abs(np.asarray(singles[i].trajectory.v)) for i in ok]).max(0)
    assert np.max(st["voltage"]["worst"]) == pytest.approx(worst.max(), rel=1e-12)
    assert st["n_ok"] == 4 and st["failed"]["n"] == 1
    f = st["failed"]["shown"][0]
    assert f["scenario"] == DIVERGING and f["fail_time_from"] == "freeze"
    assert f["fail_time"] == pytest.approx(float(traced.metrics["fail_time"][DIVERGING]))
    assert all(e is None for e, t in zip(f["err"], st["t"]) if t > f["fail_time"])
    cur = st["limits"]["current"]
    ilim = np.asarray(traced.traces["ilim_steps"], float)[ok] / CFG.steps_of_dt
    np.testing.assert_allclose(cur["per_joint"]["mean"], ilim.mean(0), rtol=1e-12)
    assert cur["per_joint"]["scenarios_active"][0] == pytest.approx(
        np.mean(ilim[:, 0] > 0)) and cur["per_joint"]["max"][1] == 0.0
    assert st["current"]["limit"]["min"][0] == 0.3
    # no current limit in the drive train: no current block, and no current fraction
    none = ms.trace_statistics(traced.traces, traced.metrics, traced.failed,
                               traced.reasons, CFG, mt.sample_times(CFG, POINTS),
                               np.asarray(TEMPLATE.motors.v_max), None, 0.5, "position")
    assert none["limits"]["current"] is None and none["current"]["limit"] is None


def test_failure_time_of_an_error_bound_failure():
    t = np.linspace(0, 1, 11)
    err = np.array([0.1] * 5 + [0.6] * 6)
    assert ms.failure_time(np.inf, t, err, 0.5) == (0.5, "first sample past the error bound")
    assert ms.failure_time(0.25, t, err, 0.5) == (0.25, "freeze")
    assert ms.failure_time(np.inf, t, np.full(11, 0.1), 0.5) == (None, None)


def test_trace_points_are_checked_before_compiling():
    with pytest.raises(jaxvcs.core.errors.InputError, match="trace_points"):
        mc.run_batch(TEMPLATE, SCENARIOS, CFG, 4, trace_points=1)


def test_limit_lines_say_how_often_each_limit_acted():
    """The printed line per controller: a limit that never acts reads 0 %, a drive train
    without a current limit says so."""
    from jaxvcs.cli.montecarlo import limit_lines
    block = lambda mean, worst, share: dict(any_joint=dict(mean=mean, max=worst,
                                                           scenarios_active=share))
    lines = limit_lines({
        "a": dict(limits=dict(voltage=block(0.0, 0.0, 0.0), current=block(0.0012, 0.009,
                                                                          0.25))),
        "b": dict(limits=dict(voltage=block(0.5, 1.0, 1.0), current=None))})
    assert lines[0] == ("[a] voltage limit 0 % of the time (worst scenario 0 %, acted in 0 % "
                        "of scenarios); current limit 0.12 % of the time (worst scenario "
                        "0.9 %, acted in 25 % of scenarios)")
    assert lines[1] == ("[b] voltage limit 50 % of the time (worst scenario 100 %, acted in "
                        "100 % of scenarios); no current limit in the drive train")
