"""Batched Monte-Carlo: vmap == loop of singles, sharding, failures, resume, sampling.

Short horizon and Euler steps keep compilation and run time small; one chunk program
(chunk 4, float64) is compiled once and shared by every test here and in
test_cli_montecarlo.py (the compile cache of jaxvcs.studies.montecarlo is per process).
"""

import json
import math
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxvcs
from jaxvcs.studies import montecarlo as mc
from jaxvcs.studies import scenarios as scn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = jaxvcs.Config(controller="legendre", horizon=0.3, dt=1e-3, integrator="euler",
                    record="summary")
CHUNK = 4
DIVERGING = 2   # index of the scenario made to diverge (L 1000x too small: stiff, Euler blows up)


def make_scenarios():
    sc = scn.sample_scenarios("robustness", 6, seed=3)
    l_scale = sc.l_scale.copy()
    l_scale[DIVERGING] = 1e-3
    return sc._replace(l_scale=l_scale)


TEMPLATE = jaxvcs.paper_params(CFG)
SCENARIOS = make_scenarios()


@pytest.fixture(scope="module")
def batch():
    return mc.run_batch(TEMPLATE, SCENARIOS, CFG, CHUNK)


@pytest.fixture(scope="module")
def singles():
    out = []
    for i in range(scn.batch_size(SCENARIOS)):
        s = jax.tree_util.tree_map(jnp.asarray, scn.take(SCENARIOS, i))
        out.append(jaxvcs.rollout(TEMPLATE._replace(scenario=s), CFG))
    return out


def single_metric(r, name):
    st_ = r.stats
    return dict(cf=r.cf, v_cmd_peak=st_.v_cmd_peak, v_peak=st_.v_peak,
                saturated_fraction=st_.saturated_steps / CFG.n_steps,
                final_error=r.final_error, err_peak=st_.err_peak, det_min=st_.det_min,
                fail_time=st_.fail_time, frozen=st_.failed)[name]


def test_vmapped_batch_equals_loop_of_single_rollouts(batch, singles):
    assert batch.complete and batch.timing["n_chunks"] == 2   # 6 = 4 + 2 padded
    for name in mc.METRICS:
        want = np.array([float(single_metric(r, name)) for r in singles])
        np.testing.assert_allclose(batch.metrics[name], want, rtol=1e-10, atol=1e-14,
                                   err_msg=name)   # the diverged one too: same freeze
    # The diverging one grows x1000 per step: both runs freeze it at the current bound
    # (code 2), before it overflows, with Cf = NaN.
    assert singles[DIVERGING].stats.failed == 2 and batch.metrics["frozen"][DIVERGING] == 2
    assert np.isnan(batch.metrics["cf"][DIVERGING]) and np.isnan(singles[DIVERGING].cf)


def test_diverging_scenario_is_flagged_and_excluded(batch):
    assert batch.failed.tolist() == [i == DIVERGING for i in range(6)]
    assert batch.reasons["diverged"][DIVERGING] and not batch.reasons["non_finite"].any()
    assert 0 <= batch.metrics["fail_time"][DIVERGING] < CFG.horizon   # its first step
    ok = ~batch.failed
    assert np.all(np.isfinite(batch.metrics["cf"][ok]))
    s = batch.summary
    assert (s["n"], s["n_ok"], s["n_failed"]) == (6, 5, 1)
    assert s["failure_rate"] == pytest.approx(1 / 6)
    assert s["failures"]["diverged"] == 1 and s["failures"]["non_finite"] == 0
    cf = batch.metrics["cf"][ok]
    assert s["cf"]["mean"] == pytest.approx(np.mean(cf), rel=1e-12)
    assert s["cf"]["std"] == pytest.approx(np.std(cf, ddof=1), rel=1e-12)
    assert s["cf"]["p95"] == pytest.approx(np.percentile(cf, 95), rel=1e-12)
    assert s["cf"]["worst"] == pytest.approx(cf.max(), rel=1e-12)
    assert s["cf"]["cvar95"] == pytest.approx(cf.max(), rel=1e-12)   # 5 % of 5 -> 1 value
    json.dumps(mc.to_jsonable(s), allow_nan=False)   # no NaN / inf anywhere


SHARDED_SCRIPT = textwrap.dedent("""
    import sys, jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    assert jax.device_count() == 2, jax.devices()
    sys.path.insert(0, {tests!r})
    import test_montecarlo as t
    from jaxvcs.studies import montecarlo as mc
    res = mc.run_batch(t.TEMPLATE, t.SCENARIOS, t.CFG, t.CHUNK)
    assert res.timing["n_devices"] == 2 and res.timing["chunk_size"] == 4
    np.savez({out!r}, failed=res.failed, **res.metrics)
""")


@pytest.mark.slow
def test_sharded_over_two_host_devices_equals_one_device(batch, tmp_path):
    out = str(tmp_path / "sharded.npz")
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    script = SHARDED_SCRIPT.format(tests=os.path.join(ROOT, "tests"), out=out)
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = np.load(out)
    np.testing.assert_array_equal(got["failed"], batch.failed)
    ok = ~batch.failed
    for name in mc.METRICS:
        np.testing.assert_allclose(got[name][ok], batch.metrics[name][ok], rtol=1e-10,
                                   atol=1e-14, err_msg=name)


def test_interrupted_run_resumes_to_the_same_result(batch, tmp_path):
    path = str(tmp_path / "run.resume.json")

    def stop(progress):
        if progress.phase == "chunk_done":
            raise KeyboardInterrupt   # after the first chunk was saved

    with pytest.raises(KeyboardInterrupt):
        mc.run_batch(TEMPLATE, SCENARIOS, CFG, CHUNK, resume_path=path, progress=stop)
    with open(path) as f:
        lines = [json.loads(line) for line in f]
    assert lines[0]["format"] == mc.RESUME_FORMAT and [r["chunk"] for r in lines[1:]] == [0]
    assert [p.name for p in tmp_path.iterdir()] == ["run.resume.json"]   # no temp left over
    part = mc.run_batch(TEMPLATE, SCENARIOS, CFG, CHUNK, resume_path=path, max_chunks=0)
    assert not part.complete and part.summary is None and len(part.metrics["cf"]) == 4
    res = mc.run_batch(TEMPLATE, SCENARIOS, CFG, CHUNK, resume_path=path)
    assert res.complete and res.timing["resumed_chunks"] == 1
    for name in mc.METRICS:
        np.testing.assert_array_equal(res.metrics[name], batch.metrics[name], err_msg=name)
    assert res.summary == batch.summary
    other = scn.sample_scenarios("robustness", 6, seed=4)
    with pytest.raises(mc.ResumeMismatch, match="other inputs"):
        mc.run_batch(TEMPLATE, other, CFG, CHUNK, resume_path=path)


def test_gain_grid(batch):
    grid, points = mc.gains_grid(TEMPLATE.gains, k1=[200.0, 100.0])
    assert points == [dict(k1=200.0), dict(k1=100.0)]
    sc = scn.take(SCENARIOS, slice(0, 2))
    res = mc.run_grid(TEMPLATE, grid, sc, CFG, CHUNK)   # 4 pairs: the same chunk program
    assert res.metrics["cf"].shape == (2, 2) and len(res.summary) == 2
    np.testing.assert_allclose(res.metrics["cf"][0], batch.metrics["cf"][:2], rtol=1e-12)
    gains = jaxvcs.replace_named(TEMPLATE.gains, dict(k1=100.0))
    for i in range(2):
        s = jax.tree_util.tree_map(jnp.asarray, scn.take(sc, i))
        single = jaxvcs.rollout(TEMPLATE._replace(gains=gains, scenario=s), CFG)
        np.testing.assert_allclose(res.metrics["cf"][1, i], single.cf, rtol=1e-10)
    assert np.all(res.metrics["cf"][1] > res.metrics["cf"][0])   # less gain, more error


def test_failure_reasons_and_statistics_never_nan():
    m = {k: np.zeros(5) for k in mc.METRICS}
    m["cf"] = np.array([0.01, 0.02, np.nan, 0.04, np.nan])
    m["frozen"] = np.array([0, 0, 1, 0.0, 2])
    m["det_min"] = np.array([0.6, 1e-4, 0.6, 0.6, 0.6])
    m["err_peak"] = np.array([0.1, 0.1, 0.1, 3.0, 0.1])
    failed, reasons = mc.failure_reasons(m, mc.FailureCriteria(det_threshold=1e-2,
                                                               err_bound=0.5))
    assert failed.tolist() == [False, True, True, True, True]
    assert [reasons[r].tolist() for r in mc.REASONS] == [
        [False, False, True, False, False], [False, False, False, False, True],
        [False, True, False, False, False], [False, False, False, True, False]]
    s = mc.summarize(m, failed, reasons)
    assert s["n_ok"] == 1 and s["cf"]["mean"] == 0.01 and s["cf"]["std"] == 0.0
    none = mc.summarize(m, np.ones(5, bool), reasons)
    assert none["cf"]["mean"] is None and none["failure_rate"] == 1.0
    json.dumps(mc.to_jsonable(none), allow_nan=False)
    assert mc.cvar(np.arange(1, 101.0)) == pytest.approx(np.mean(np.arange(96, 101.0)))
    with pytest.raises(jaxvcs.InputError, match="err_bound"):
        mc.FailureCriteria(err_bound=0.0)


# ----------------------------------------------------------------------------- sampling

def test_sampling_is_reproducible_and_prefix_stable():
    a = scn.sample_scenarios("robustness", 50, seed=7)
    b = scn.sample_scenarios("robustness", 50, seed=7)
    c = scn.sample_scenarios("robustness", 20, seed=7)
    d = scn.sample_scenarios("robustness", 50, seed=8)
    for f in jaxvcs.Scenario._fields:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        np.testing.assert_array_equal(getattr(a, f)[:20], getattr(c, f))
    assert not np.array_equal(a.jhat_scale, d.jhat_scale)
    assert not np.array_equal(a.key, d.key)
    assert a.link_scale.shape == (50, 4) and a.q0_offset.shape == (50, 3)
    assert a.key.shape == (50, 2) and a.key.dtype == np.uint32


def test_presets():
    paper = scn.sample_scenarios("paper", 3)
    base = jaxvcs.paper_scenario()
    for f in scn.FIELDS:
        np.testing.assert_allclose(getattr(paper, f),
                                   np.broadcast_to(np.asarray(getattr(base, f)),
                                                   getattr(paper, f).shape))
    assert paper.jhat_scale[0] == 0.8   # exactly, in float64
    inc = scn.sample_scenarios("increased_uncertainty", 2)
    assert inc.jhat_scale.tolist() == [0.5, 0.5] and inc.krhat_scale.tolist() == [0.25, 0.25]
    r = scn.sample_scenarios("robustness", 2000, seed=0)
    for f, lo, hi in [("jhat_scale", 0.6, 1.0), ("krhat_scale", 0.7, 1.1),
                      ("r_scale", 0.8, 1.2), ("l_scale", 0.8, 1.2), ("km_scale", 0.8, 1.2),
                      ("payload", 0.0, 5.0), ("dist_amp", 0.0, 2.0), ("dist_onset", 2.0, 5.0),
                      ("link_scale", 0.95, 1.05)]:
        v = getattr(r, f)
        assert v.min() >= lo and v.max() <= hi and v.max() - v.min() > 0.9 * (hi - lo), f
    assert np.all(np.abs(r.q0_offset) <= [0.005, 0.005, 0.002])
    assert not scn.has_noise(r)


def test_config_files_json_and_toml(tmp_path):
    (tmp_path / "a.toml").write_text(
        'seed = 5\njhat_scale = {uniform = [0.6, 1.0]}\n'
        'q0_offset = {normal = [0.0, [0.01, 0.01, 0.0]]}\nnoise_x = 1e-4\n')
    (tmp_path / "a.json").write_text(json.dumps(
        {"seed": 5, "jhat_scale": {"uniform": [0.6, 1.0]},
         "q0_offset": {"normal": [0.0, [0.01, 0.01, 0.0]]}, "noise_x": 1e-4}))
    t = scn.sample_scenarios(str(tmp_path / "a.toml"), 10)
    j = scn.sample_scenarios(str(tmp_path / "a.json"), 10)
    np.testing.assert_array_equal(t.jhat_scale, j.jhat_scale)
    np.testing.assert_array_equal(t.q0_offset, j.q0_offset)
    assert np.all(t.q0_offset[:, 2] == 0) and np.all(t.noise_x == 1e-4)
    assert scn.has_noise(t)
    with pytest.raises(ValueError, match="noise levels"):
        mc.run_batch(TEMPLATE, t, CFG, CHUNK)   # refused before compiling


@pytest.mark.parametrize("cfg, message", [
    ({"jhat": 0.8}, "scenario field 'jhat' is unknown"),
    ({"jhat_scale": {"uniform": [1.0, 0.6]}},
     "jhat_scale: uniform [lo, hi] = [1.0, 0.6] needs lo <= hi"),
    ({"dist_amp": {"normal": [1.0, -0.1]}},
     "dist_amp: normal [mean, std] = [1.0, -0.1] needs std >= 0"),
    ({"r_scale": 0.0}, "r_scale: value 0 is <= 0; a scale must be > 0"),
    ({"link_scale": {"uniform": [-0.1, 1.0]}}, "link_scale: uniform lo -0.1 is <= 0"),
    ({"km_scale": {"normal": [1.0, 2.0]}}, "km_scale: normal [1.0] +- [2.0] drew"),
    ({"payload": -1.0}, "payload: value -1 is < 0"),
    ({"link_scale": [1.0, 1.0]}, "link_scale: value = [1.0, 1.0] must be a number or a list of 4"),
    ({"jhat_scale": {"beta": [1, 2]}}, "exactly one key 'uniform' or 'normal'"),
    ({"jhat_scale": {"uniform": [0.5]}}, "uniform = [0.5] must be a pair [lo, hi]"),
    ({"jhat_scale": "big"}, "jhat_scale: value = 'big' must be a number"),
    ({"dist_amp": float("nan")}, "must be finite"),
    ({"seed": -3}, "seed = -3: must be an int >= 0"),
    ({"key": [1, 2]}, "give 'seed' instead"),
])
def test_config_validation_messages(cfg, message):
    with pytest.raises(ValueError) as e:
        scn.sample_scenarios(cfg, 100, seed=0)
    assert message in str(e.value)


def test_bad_sources():
    with pytest.raises(ValueError, match="neither a preset"):
        scn.load_scenario_config("no_such_file.toml")
    with pytest.raises(ValueError, match="n = 0"):
        scn.sample_scenarios("paper", 0)


bounds = st.tuples(st.floats(0.05, 3.0), st.floats(0.0, 2.0))


@settings(max_examples=40, deadline=None)
@given(jhat=bounds, payload=bounds, std=st.floats(0.0, 0.05), seed=st.integers(0, 2**31),
       n=st.integers(1, 40))
def test_random_valid_configs_sample_within_their_ranges(jhat, payload, std, seed, n):
    cfg = {"jhat_scale": {"uniform": [jhat[0], jhat[0] + jhat[1]]},
           "payload": {"uniform": [payload[1], payload[1] + payload[0]]},
           "q0_offset": {"normal": [0.0, std]}, "dist_onset": 3.0}
    sc = scn.sample_scenarios(cfg, n, seed=seed)
    assert sc.jhat_scale.shape == (n,)
    assert np.all((sc.jhat_scale >= jhat[0]) & (sc.jhat_scale <= jhat[0] + jhat[1]))
    assert np.all(sc.payload >= 0) and np.all(sc.dist_onset == 3.0)
    assert np.all(np.isfinite(sc.q0_offset))
    assert not math.isnan(float(np.sum(sc.q0_offset)))


def test_default_chunk_size_without_device_memory_statistics(monkeypatch):
    """A backend without memory statistics (as the CPU one can be) falls back on the
    host's physical memory: the default chunk is CHUNK_PER_DEVICE per device, not an
    error (a missing import once broke `jaxvcs montecarlo` at its default chunk)."""
    dev_type = type(jax.devices()[0])
    monkeypatch.setattr(dev_type, "memory_stats", lambda self: None, raising=False)
    n = len(jax.devices())
    got = mc.default_chunk_size()
    assert got == mc.CHUNK_PER_DEVICE * n
    assert mc.default_chunk_size(1) == mc.CHUNK_PER_DEVICE


@pytest.mark.slow
def test_step_check_estimates_the_error_at_the_schemes_order(batch):
    """Halving the step of a first-order scheme halves the change of Cf: the check's
    change is the step's error (Euler: ratio 2 between successive halvings), and it is
    the change between two independent runs of run_batch; failed scenarios are left out."""
    half = CFG.replace(dt=CFG.dt / 2)
    coarse = mc.step_check(TEMPLATE, SCENARIOS, CFG, CHUNK, coarse_result=batch)
    finer = mc.step_check(TEMPLATE, SCENARIOS, half, CHUNK)
    cf_half = np.asarray(mc.run_batch(TEMPLATE, SCENARIOS, half, CHUNK).metrics["cf"])
    cf = np.asarray(batch.metrics["cf"])
    ok = ~np.asarray(batch.failed)
    assert not ok[DIVERGING] and ok.sum() == 5
    for c in (coarse, finer):
        assert c["n"] == 6 and c["n_compared"] == 5 and c["failed_mismatch"] == 0
        assert c["rel_change"][DIVERGING] is None
    rel = np.array([coarse["rel_change"][i] for i in np.flatnonzero(ok)])
    np.testing.assert_allclose(rel, np.abs(cf[ok] / cf_half[ok] - 1), rtol=1e-9)
    assert coarse["max_rel"] == rel.max()
    assert coarse["worst"] == np.flatnonzero(ok)[np.argmax(rel)]
    assert coarse["n_above"] == int(np.sum(rel > mc.STEP_CHECK_LIMIT))
    ratio = rel / np.array([finer["rel_change"][i] for i in np.flatnonzero(ok)])
    assert np.all((1.8 < ratio) & (ratio < 2.2)), ratio
    with pytest.raises(ValueError, match="must be a number > 0"):
        mc.step_check(TEMPLATE, SCENARIOS, CFG, CHUNK, coarse_result=batch, limit=0)
