"""The examples run (short horizons), from Python and through the command line, and the
shipped robot files are the built-in robots."""

import json
import os

import numpy as np
import pytest

import jaxvcs
from examples import figure_eight, puma560, task_pd
from jaxvcs.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")


@pytest.mark.parametrize("name", ["scara", "puma560"])
def test_robot_files_are_the_built_in_robots(name):
    robot, motors, q_guess = jaxvcs.studies.loaders.load_robot(os.path.join(EX, "robots", f"{name}.toml"))
    ref = getattr(jaxvcs, name)()
    for f in ("dh", "mass", "com", "inertia", "gravity"):
        np.testing.assert_array_equal(np.asarray(getattr(robot, f)), np.asarray(getattr(ref, f)))
    assert robot.joint_types == ref.joint_types
    for f in motors._fields:
        np.testing.assert_array_equal(np.asarray(getattr(motors, f)),
                                      np.asarray(getattr(jaxvcs.make_motors(ref.n_dof), f)))
    np.testing.assert_array_equal(q_guess, jaxvcs.studies.loaders.ROBOT_Q_GUESS[name])


def test_bad_robot_and_task_files_are_named(tmp_path):
    bad = tmp_path / "r.toml"
    bad.write_text('joint_types = ["revolute"]\ndh = [[0.0, 0.0, 1.0]]\n')
    with pytest.raises(ValueError, match=r"dh has shape \(1, 3\), must be \(1, 4\)"):
        jaxvcs.studies.loaders.load_robot(str(bad))
    task = tmp_path / "t.toml"
    task.write_text('kind = "circle"\ncentre = [0.0, 0.0, 0.0]\n')
    with pytest.raises(ValueError, match=r"unknown keys \['centre'\] for kind 'circle'"):
        jaxvcs.studies.loaders.load_task(str(task))


@pytest.mark.slow
def test_figure_eight_example():
    res, cfs = figure_eight.main(["--n", "3", "--horizon", "0.2"])
    assert res.summary["n_failed"] == 0 and np.all(np.diff(np.asarray(cfs)) > 0)


@pytest.mark.slow
def test_task_pd_example_from_python_and_the_command(tmp_path, capsys):
    res = task_pd.main(["--n", "3", "--horizon", "0.2"])
    assert res.summary["n_failed"] == 0
    out = str(tmp_path / "pd.json")
    spec = os.path.join(EX, "task_pd.py") + ":TaskPD"
    code = main(["montecarlo", "--controller", spec, "--compare", "legendre", "--n", "3",
                 "--chunk", "3", "--horizon", "0.2", "--dtype", "float64", "--no-figure",
                 "--integrator", "rk4",
                 "--quiet", "--out", out])
    assert code == 0, capsys.readouterr().err
    body = json.load(open(out))
    # named by the class's name (jaxvcs/studies/run_names.py), the spec kept
    np.testing.assert_allclose(body["controllers"]["task_pd"]["metrics"]["cf"],
                               res.metrics["cf"], rtol=1e-9)
    assert set(body["controllers"]) == {"task_pd", "legendre"}
    assert body["controllers"]["task_pd"]["spec"] == spec


@pytest.mark.slow
def test_puma560_example_and_command(tmp_path, capsys):
    results = puma560.main(["--horizon", "0.2", "--figure", str(tmp_path / "p.png")])
    for name in ("legendre", "conventional"):
        r = results[name]
        assert not bool(r.stats.failed) and float(r.stats.v_cmd_peak) < 40.0
        assert r.final_state.q.shape == (6,)
    assert os.path.getsize(tmp_path / "p.png") > 10_000
    out = str(tmp_path / "puma.json")
    code = main(["montecarlo", "--robot", "puma560", "--task",
                 os.path.join(EX, "tasks", "puma_circle.toml"), "--scenarios",
                 "paper_neighbourhood", "--n", "2", "--chunk", "2", "--horizon", "0.2",
                 "--dtype", "float64", "--no-figure", "--quiet", "--out", out])
    assert code == 0, capsys.readouterr().err
    s = json.load(open(out))["controllers"]["legendre"]["summary"]
    assert s["n_failed"] == 0 and s["v_cmd_peak"]["max"] < 40.0
