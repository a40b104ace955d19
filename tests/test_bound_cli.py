"""``jaxvcs bound`` as a user runs it (a subprocess): at its defaults with a short horizon
it solves, refines, compares the three built-in controllers with their paper gains and
writes the results (before: AttributeError 'NominalGains' object has no attribute
'r_bound' after the whole solve, rc 1, nothing written); a wrong --compare is refused
before anything is solved."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _bound(tmp_path, *options):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "jaxvcs", "bound", *options],
                          cwd=str(tmp_path), env=env, capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def defaults(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bound")
    out = str(folder / "bound.json")
    proc = _bound(folder, "--horizon", "0.1", "--out", out)
    # the same command again on the run's compile cache (conftest.py), as a user runs it
    # twice: its programs are loaded, not traced again
    again = _bound(folder, "--horizon", "0.1", "--out", str(folder / "again.json"))
    return proc, out, again


@pytest.mark.slow
def test_bound_at_its_defaults_short_horizon(defaults):
    proc, out, _ = defaults
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert os.path.exists(out) and os.path.exists(out[:-5] + ".png")
    with open(out) as f:
        body = json.load(f)
    assert body["horizon"] == 0.1 and body["dt"] == 1e-3 and body["knot_dt"] == 5e-3
    cf = body["cf"]
    assert np.isfinite(cf) and cf > 0
    # the refinement ran (default --refine) and agrees to a few per cent at this horizon
    ref = body["refinement"]
    assert ref["coarse"]["cf"] == cf and abs(ref["relative_change"]) < 0.05
    # the default comparison: the three built-in controllers, their spec kept
    assert list(body["controllers"]) == ["conventional", "legendre", "none"]
    for name, c in body["controllers"].items():
        assert c["spec"] == name and c["builtin"] is True
        assert np.isfinite(c["cf"]) and c["ratio"] == pytest.approx(c["cf"] / cf, rel=1e-12)
        # a closed loop within |v| <= 40 V is one of the signals the bound minimises over
        assert c["cf"] >= cf * (1 - 1e-3)
    assert "Cf* =" in proc.stdout and "legendre      paper gains" in proc.stdout


@pytest.mark.slow
def test_a_second_bound_loads_its_saved_programs(defaults):
    """The bound's value-and-gradient program and its rollout are saved by the first run
    and loaded by the second (jaxvcs/jobs/compile_cache.py), which finds the same Cf*."""
    proc, out, again = defaults
    assert again.returncode == 0, again.stderr[-3000:]
    for what in ("the bound's value and gradient", "the bound's rollout"):
        lines = [line for line in again.stderr.splitlines()
                 if line.startswith(f"compiled {what} in")]
        assert lines and all("the saved executable loaded" in line for line in lines), \
            again.stderr[-3000:]
    with open(out) as f, open(os.path.join(os.path.dirname(out), "again.json")) as g:
        assert json.load(g)["cf"] == json.load(f)["cf"]


def _bound_here(tmp_path, monkeypatch, capsys, *options):
    """``jaxvcs bound`` through jaxvcs.cli.main in this process, from tmp_path: (exit
    code, stdout, stderr). For the refusals, which end before anything is compiled (a
    subprocess each only added Python's and JAX's start-up); the solving run above is a
    subprocess, as a user runs it."""
    from jaxvcs.cli import main
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    code = main(["bound", *options])
    out, err = capsys.readouterr()
    return code, out, err


def test_bound_refuses_an_unknown_controller_before_solving(tmp_path, monkeypatch, capsys):
    out = str(tmp_path / "b.json")
    code, _, err = _bound_here(tmp_path, monkeypatch, capsys, "--horizon", "0.1",
                               "--compare", "no_such_law", "--out", out)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "no_such_law" in lines[0] and "jaxvcs bound: error" in lines[0]
    assert not os.path.exists(out)


# [issue 30] What the bound does not model is refused in one line, before anything is
# solved or written (before: the friction-free Cf* was printed, to 8 digits the same).
def _refused(tmp_path, monkeypatch, capsys, scenarios, *words):
    out = str(tmp_path / "b.json")
    code, _, err = _bound_here(tmp_path, monkeypatch, capsys, "--horizon", "0.1",
                               "--scenarios", scenarios, "--no-compare", "--out", out)
    assert code == 2, err[-2000:]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxvcs bound: error: --scenarios"), lines
    for w in words:
        assert w in lines[0], lines[0]
    assert not os.path.exists(out)


def test_bound_refuses_the_friction_preset(tmp_path, monkeypatch, capsys):
    _refused(tmp_path, monkeypatch, capsys, "friction", "does not model the drive train",
             "stribeck", "current_limit", "fric_coulomb")


def test_bound_refuses_a_drive_train_field_from_a_file(tmp_path, monkeypatch, capsys):
    # one effect alone (heating: thermal) is refused as the whole preset is
    (tmp_path / "heat.toml").write_text("thermal_rth = 2.0\n")
    _refused(tmp_path, monkeypatch, capsys, str(tmp_path / "heat.toml"),
             "does not model the drive train", "thermal (thermal_rth)")


def test_bound_refuses_measurement_noise(tmp_path, monkeypatch, capsys):
    (tmp_path / "noise.toml").write_text("noise_x = 1e-4\nnoise_ia = 0.01\n")
    _refused(tmp_path, monkeypatch, capsys, str(tmp_path / "noise.toml"),
             "measurement noise", "noise_x, noise_ia")


def test_solve_bound_refuses_a_drive_train():
    # the API refuses too: a scenario with friction, or Config.drive_train, is not bounded
    import jax
    from jaxvcs.core.errors import InputError
    from jaxvcs.sim.params import Config
    from jaxvcs.studies import optimal_control as oc
    from jaxvcs.studies.paper import paper_params, paper_scenario
    cfg = Config(controller="none", horizon=0.05)
    sc = paper_scenario(4, 3)._replace(current_limit=jax.numpy.asarray(20.0))
    with pytest.raises(InputError, match="does not model the drive train.*current_limit"):
        oc.solve_bound(paper_params(cfg, scenario=sc), cfg)
    with pytest.raises(InputError, match="does not model the drive train.*stribeck"):
        oc.solve_bound(paper_params(cfg), cfg.replace(drive_train=("stribeck",)))
