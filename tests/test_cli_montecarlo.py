"""`jaxvcs montecarlo`: bad input -> exit 2 and one line; resume == one run; files written.

The runs use the float64 chunk program of test_montecarlo.py (same Config and chunk), so
within one pytest process it is compiled once.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxvcs.studies import montecarlo as mc
from jaxvcs.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["montecarlo", "--controller", "legendre", "--n", "6", "--chunk", "4",
         "--horizon", "0.3", "--dt", "1e-3", "--integrator", "euler", "--seed", "3",
         "--quiet", "--paths", "0"]   # paths: tests/test_montecarlo_figure.py


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(capsys, argv, expect):
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and expect in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("args, expect", [
    (["--n", "0"], "argument --n: 0 must be >= 1"),
    (["--n", "many"], "argument --n: 'many' is not an integer"),
    (["--controller", "pid"], "controller 'pid': must be one of ['adaptive_jacobian', "),
    (["--controller", "nowhere.py:Pid"], "controller 'nowhere.py:Pid': no file nowhere.py"),
    (["--controller", "json:Pid"], "controller 'json:Pid': json has no 'Pid'"),
    (["--controller", "json:dumps"], "controller 'json:dumps': json has no Controller subclass"),
    (["--dt", "-1"], "argument --dt: -1 must be a finite number > 0"),
    (["--dt", "0.007"], "Config.horizon / dt"),
    (["--scenarios", "nope.toml"], "neither a preset"),
    (["--out", "results/x.txt"], "must end with .json"),
    (["--det-threshold", "-1"], "det_threshold"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--dtype", "float64", "--check-f64"], "use it with --dtype float32"),
    (["--check-step", "0"], "argument --check-step: 0 must be >= 1"),
    (["--traces", "1"], "--traces 1: the per-step statistics need at least 2 samples"),
    (["--coordinator", "h:1"], "need --distributed"),
    (["--control-delay", "1"], "need --control-rate"),
    (["--encoder-counts", "512"], "need --control-rate"),
    (["--control-rate", "300"], "must be a whole number"),
    (["--control-rate", "0"], "argument --control-rate: 0 must be a finite number > 0"),
])
def test_bad_options_exit_2_with_one_line(capsys, args, expect):
    one_line_error(capsys, ["montecarlo"] + args, expect)


def test_bad_config_files_exit_2_with_one_line(capsys, tmp_path):
    bad_range = tmp_path / "range.toml"
    bad_range.write_text("jhat_scale = {uniform = [1.0, 0.5]}\n")
    bad_toml = tmp_path / "broken.toml"
    bad_toml.write_text("jhat_scale = {uniform = [\n")
    bad_json = tmp_path / "broken.json"
    bad_json.write_text("{'gamma': 1}")
    unknown_gain = tmp_path / "gains.json"
    unknown_gain.write_text(json.dumps({"gama": 8000}))
    negative_gain = tmp_path / "neg.toml"
    negative_gain.write_text("[legendre]\ngamma = -1\n")
    yaml = tmp_path / "gains.yaml"
    yaml.write_text("gamma: 1\n")
    out = str(tmp_path / "r.json")
    cases = [(["--scenarios", str(bad_range)], "jhat_scale: uniform [lo, hi] = [1.0, 0.5] "
                                                "needs lo <= hi"),
             (["--scenarios", str(bad_toml)], "not valid TOML"),
             (["--gains", str(bad_json)], "not valid JSON"),
             (["--gains", str(unknown_gain)], "unknown gains ['gama']"),
             (["--gains", str(negative_gain)], "gain gamma = -1: must be > 0"),
             (["--gains", str(yaml)], "must be .json or .toml"),
             (["--gains", str(tmp_path / "missing.json")], "cannot be read")]
    for args, expect in cases:
        one_line_error(capsys, ["montecarlo", "--out", out] + args, expect)
    assert not os.path.exists(out)


def test_dispatcher(capsys):
    one_line_error(capsys, [], "a subcommand is required")
    one_line_error(capsys, ["simulate"], "invalid choice: 'simulate'")
    code, out, _ = run(capsys, "montecarlo", "--help")
    assert code == 0 and "--controller" in out and "--resume" in out
    try:
        import jaxvcs.cli.tune  # noqa: F401
    except ImportError:
        one_line_error(capsys, ["tune", "--steps", "3"], "jaxvcs tune: not available")


def test_python_dash_m_help():
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "jaxvcs", "montecarlo", "--help"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "usage: jaxvcs montecarlo" in proc.stdout


def load(path):
    with open(path) as f:
        return json.load(f)


@pytest.mark.slow
def test_interrupted_run_resumes_to_the_one_run_result(capsys, tmp_path):
    a, b = str(tmp_path / "a.json"), str(tmp_path / "b.json")
    resume = str(tmp_path / "a.legendre.resume.json")
    code, _, err = run(capsys, *SMALL, "--dtype", "float64", "--out", a, "--max-chunks", "1")
    assert code == 0 and "stopped by --max-chunks 1 with 1/2 chunks" in err
    assert not os.path.exists(a) and os.path.exists(resume)
    code, out, _ = run(capsys, *SMALL, "--dtype", "float64", "--out", a)
    assert code == 0 and "wrote" in out and not os.path.exists(resume)
    code, out, _ = run(capsys, *SMALL, "--dtype", "float64", "--out", b, "--no-resume")
    assert code == 0
    ra, rb = load(a), load(b)
    assert ra["controllers"]["legendre"]["metrics"] == rb["controllers"]["legendre"]["metrics"]
    assert ra["controllers"]["legendre"]["summary"] == rb["controllers"]["legendre"]["summary"]
    assert ra["controllers"]["legendre"]["timing"]["resumed_chunks"] == 1
    assert ra["scenarios"] == rb["scenarios"]
    # the file says how to repeat the run
    assert ra["version"] and ra["seed"] == 3 and ra["options"]["n"] == 6
    assert ra["scenario_distribution"]["jhat_scale"] == {"uniform": [0.6, 1.0]}
    assert len(ra["scenarios"]["jhat_scale"]) == 6 and len(ra["scenarios"]["key"][0]) == 2
    s = ra["controllers"]["legendre"]["summary"]
    assert s["n"] == 6 and s["n_failed"] == 0 and s["cf"]["p99"] is not None
    assert os.path.getsize(str(tmp_path / "a.png")) > 10_000
    assert "Cf mean" in out and "CVaR95" in out and "legendre" in out
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_resume_file_of_another_run_is_refused(capsys, tmp_path):
    out = str(tmp_path / "a.json")
    with open(str(tmp_path / "a.legendre.resume.json"), "w") as f:
        json.dump(dict(format=mc.RESUME_FORMAT, fingerprint="0" * 64, chunks={}), f)
    one_line_error(capsys, SMALL + ["--dtype", "float64", "--out", out],
                   "was written by a run with other inputs")


@pytest.mark.slow
def test_step_check_reports_and_warns(capsys, tmp_path):
    """--check-step N: the first N scenarios again at dt / 2; the JSON's changes are those
    of the written Cf against an independent run at dt / 2, and the warning names the
    scenarios above 0.1 % exactly when there are any."""
    import jax.numpy as jnp
    import jaxvcs
    from jaxvcs.studies.scenarios import sample_scenarios
    out = str(tmp_path / "step.json")
    code, text, err = run(capsys, *SMALL, "--out", out, "--check-step", "5", "--no-figure")
    assert code == 0 and "[legendre] step check: Cf at dt = 0.001 s against dt = 0.0005 s " \
        "on 5/5 scenarios" in text
    body = load(out)
    check = body["step_check"]["legendre"]
    cf = np.asarray(body["controllers"]["legendre"]["metrics"]["cf"])[:5]
    cfg = jaxvcs.Config(controller="legendre", horizon=0.3, dt=5e-4, integrator="euler",
                        record="summary")
    half = mc.run_batch(jaxvcs.paper_params(cfg, dtype=jnp.float32),
                        sample_scenarios("robustness", 6, seed=3), cfg, 4)
    rel = np.abs(cf / np.asarray(half.metrics["cf"], float)[:5] - 1)
    np.testing.assert_allclose(check["rel_change"], rel, rtol=1e-6, atol=1e-7)
    assert check["n_above"] == int(np.sum(np.asarray(check["rel_change"]) > check["limit"]))
    warned = "change Cf by more than 0.1 % when the step is halved" in err
    assert warned == (check["n_above"] > 0), err
    if warned:
        assert "--dt 0.0005 or smaller" in err


@pytest.mark.slow
def test_float32_against_float64(capsys, tmp_path):
    out = str(tmp_path / "f32.json")
    code, text, _ = run(capsys, *SMALL, "--out", out, "--check-f64", "6", "--no-figure")
    assert code == 0 and "f32 - f64 Cf on 6/6 scenarios" in text
    check = load(out)["precision_check"]["legendre"]
    assert check["n_compared"] == 6 and check["failed_mismatch"] == 0
    assert 0 < check["max_abs"] < 1e-5 and check["max_rel"] < 1e-3
    res = load(out)["controllers"]["legendre"]
    assert res["config"]["controller"] == "legendre"
    assert np.all(np.isfinite(res["metrics"]["cf"]))
    assert not os.path.exists(str(tmp_path / "f32.png"))
