"""A montecarlo results file reruns from itself (issue 30 item 4): its "inputs" block
records the command line, the files and their SHA-256, the motors (every constant and
where they came from), the task, the scenario distribution and the seeds;
``jaxvcs montecarlo --from RESULTS.json`` gives the same Cf to the last bit, and refuses
in one line when a recorded file changed.

The runs use the float64 SCARA program of tests/test_cli_montecarlo.py (euler, 1 ms,
0.3 s, chunk 4), so within one pytest process it is compiled once.
"""

import json
import os
import shutil

import numpy as np
import pytest

from jaxvcs.cli import build_parser, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["montecarlo", "--controller", "legendre", "--n", "6", "--chunk", "4",
         "--horizon", "0.3", "--dt", "1e-3", "--integrator", "euler", "--seed", "3",
         "--quiet", "--paths", "0", "--dtype", "float64", "--no-figure"]


def one_line(err, *parts):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for p in parts:
        assert p in lines[0], (p, lines[0])


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    """A study on a robot file and a task file copied to a temporary folder, and its
    results."""
    folder = tmp_path_factory.mktemp("rerun")
    robot = shutil.copy(os.path.join(ROOT, "examples", "robots", "scara.toml"), folder)
    task = shutil.copy(os.path.join(ROOT, "examples", "tasks", "figure_eight.toml"), folder)
    out = str(folder / "first.json")
    code = main(SMALL + ["--robot", robot, "--task", task, "--out", out])
    assert code == 0
    with open(out) as f:
        return dict(folder=folder, robot=robot, task=task, out=out, body=json.load(f))


@pytest.mark.slow
def test_the_results_record_what_the_rerun_needs(first_run):
    prov = first_run["body"]["inputs"]
    from jaxvcs.studies.loaders import load_robot
    from jaxvcs.studies.provenance import sha256_of
    from jaxvcs.studies.scenarios import load_table
    _, motors, _ = load_robot(first_run["robot"])
    assert prov["files"]["--robot"]["sha256"] == sha256_of(first_run["robot"])
    assert prov["files"]["--task"]["sha256"] == sha256_of(first_run["task"])
    assert prov["robot"]["n_dof"] == 3 and prov["robot"]["path"] == first_run["robot"]
    assert prov["motors"]["kind"] == "robot file" and prov["motors"]["rule_fields"] == []
    for k, v in motors._asdict().items():   # every constant, per joint
        assert prov["motors"]["constants"][k] == np.asarray(v).tolist(), k
    assert prov["task"]["content"] == load_table(first_run["task"])
    assert prov["scenarios"]["kind"] == "preset" and prov["scenarios"]["given"] == "robustness"
    assert prov["scenarios"]["content"] == first_run["body"]["scenario_distribution"]
    assert prov["seeds"] == dict(scenarios=3, p0=0)
    assert prov["controllers"] == ["legendre"]
    assert prov["argv"][:2] == ["jaxvcs", "montecarlo"] and "--n" in prov["argv"]


@pytest.mark.slow
def test_a_rerun_gives_the_same_cf_to_the_last_bit(first_run, capsys):
    capsys.readouterr()
    again = str(first_run["folder"] / "again.json")
    code = main(["montecarlo", "--from", first_run["out"], "--out", again])
    assert code == 0, capsys.readouterr().err
    with open(again) as f:
        body = json.load(f)
    a = first_run["body"]["controllers"]["legendre"]
    b = body["controllers"]["legendre"]
    assert len(a["metrics"]["cf"]) == 6
    assert a["metrics"]["cf"] == b["metrics"]["cf"]      # bit for bit (JSON floats: repr)
    # the rerun drew the figure the first run left out, from the program the first run
    # ran: its traces and paths as recorded (none), not the figure's defaults
    assert os.path.exists(again[:-5] + ".png")
    for dest in ("traces", "paths"):
        assert body["options"][dest] == first_run["body"]["options"][dest] == 0, dest
    assert a["failed"] == b["failed"]
    assert body["rerun_of"] == os.path.abspath(first_run["out"])
    assert body["inputs"]["files"] == first_run["body"]["inputs"]["files"]


def test_a_changed_file_refuses_the_rerun_naming_it(first_run, capsys, tmp_path):
    task = tmp_path / "task.toml"
    shutil.copy(first_run["task"], task)
    body = json.loads(json.dumps(first_run["body"]))
    body["inputs"]["files"]["--task"].update(path=str(task))
    results = tmp_path / "results.json"
    results.write_text(json.dumps(body))
    task.write_text(task.read_text() + "\n# edited\n")
    out = tmp_path / "never.json"
    capsys.readouterr()
    code = main(["montecarlo", "--from", str(results), "--out", str(out)])
    assert code == 2
    one_line(capsys.readouterr().err, "--task file", str(task), "has changed since the run")
    assert not out.exists()
    task.unlink()
    code = main(["montecarlo", "--from", str(results), "--out", str(out)])
    assert code == 2
    one_line(capsys.readouterr().err, "--task file", str(task), "is gone")


def test_from_refuses_study_options_and_files_without_provenance(first_run, capsys, tmp_path):
    code = main(["montecarlo", "--from", first_run["out"], "--n", "3"])
    assert code == 2
    one_line(capsys.readouterr().err, "--n cannot be given with --from")
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"format": "jaxvcs-montecarlo/1"}))
    code = main(["montecarlo", "--from", str(old)])
    assert code == 2
    one_line(capsys.readouterr().err, "no 'inputs' block")
    code = main(["montecarlo", "--from", str(tmp_path / "none.json")])
    assert code == 2
    one_line(capsys.readouterr().err, "cannot be read")


def test_the_sizing_rule_is_recorded_and_said(tmp_path, capsys):
    """A URDF with no motors table: the provenance says which constants the rule gave,
    and the command prints one line saying the rule was applied (checked before any
    compilation: the check phase and the provenance block alone)."""
    from jaxvcs.cli.common import motors_note
    from jaxvcs.cli.montecarlo import prepare_montecarlo, provenance_block
    urdf = shutil.copy(os.path.join(ROOT, "examples", "robots", "ur5e.urdf"), tmp_path)
    task = os.path.join(ROOT, "examples", "tasks", "ur5e_circle.toml")
    argv = ["montecarlo", "--robot", urdf, "--task", task, "--n", "2", "--no-figure",
            "--out", str(tmp_path / "mc.json")]
    args = build_parser(asked="montecarlo")[0].parse_args(argv)
    args._argv = argv
    setup = prepare_montecarlo(args)
    prov = provenance_block(args, setup)
    assert prov["motors"]["kind"] == "sizing rule" and prov["motors"]["path"] is None
    assert prov["motors"]["rule_fields"] == ["R", "L", "Km", "Kb", "Jm", "Bm", "r", "v_max"]
    assert prov["robot"]["sha256"] == prov["files"]["--robot"]["sha256"]
    from jaxvcs.studies.urdf_motors import sizing_rule
    from jaxvcs.studies.urdf import robot_from_urdf
    robot, info = robot_from_urdf(urdf)
    rule = sizing_rule(np.asarray(robot.limits.effort), np.asarray(robot.limits.velocity),
                       info.reductions)
    for k, v in rule.items():   # as simulated: the run's float32
        np.testing.assert_array_equal(prov["motors"]["constants"][k],
                                      np.asarray(v, np.float32), err_msg=k)
    one_line(motors_note(args), "sizing rule", "gave R, L, Km", "--motors FILE")
    beside = tmp_path / "ur5e.motors.toml"
    shutil.copy(os.path.join(ROOT, "examples", "robots", "ur5e.motors.toml"), beside)
    args = build_parser(asked="montecarlo")[0].parse_args(argv)
    args._argv = argv
    prov = provenance_block(args, prepare_montecarlo(args))
    assert prov["motors"]["kind"] == "table" and prov["motors"]["path"] == str(beside)
    assert "motors beside the URDF" in prov["files"]
    assert motors_note(args) is None   # the table gives every constant


@pytest.mark.slow
def test_a_tune_rerun_gives_the_same_gains_and_held_out_cf(tmp_path, capsys):
    """jaxvcs tune --from: the same tuned gains and held-out Cf, bit for bit (a tiny
    tuning: 2 training and 2 held-out scenarios, 1 step, 0.1 s; two tuner compilations)."""
    task = shutil.copy(os.path.join(ROOT, "examples", "tasks", "figure_eight.toml"), tmp_path)
    first = str(tmp_path / "tune.json")
    argv = ["tune", "--train", "2", "--holdout", "2", "--steps", "1", "--horizon", "0.1",
            "--baseline", "none", "--bound", "none", "--no-figure", "--quiet",
            "--no-resume", "--dtype", "float64", "--task", task]
    assert main(argv + ["--out", first]) == 0, capsys.readouterr().err
    again = str(tmp_path / "again.json")
    assert main(["tune", "--from", first, "--out", again]) == 0, capsys.readouterr().err
    with open(first) as f:
        a = json.load(f)
    with open(again) as f:
        b = json.load(f)
    assert a["inputs"]["seeds"] == dict(train=1, holdout=2, tuner=0, p0=0)
    assert a["inputs"]["files"]["--task"]["path"] == task
    assert a["answer"]["gains"] == b["answer"]["gains"]
    for k in a["validation"]:
        assert a["validation"][k]["cf"] == b["validation"][k]["cf"], k
    assert b["rerun_of"] == first


def test_the_recorded_command_line_is_rewritten_with_absolute_paths(tmp_path, monkeypatch):
    """rerun_argv: relative file options (as --opt value and --opt=value, a FILE.py:Name
    plug-in) become the recorded absolute paths, the output options go, the rest stays."""
    from jaxvcs.studies.provenance import argv_files, rerun_argv
    (tmp_path / "t.toml").write_text('kind = "circle"\n')
    (tmp_path / "law.py").write_text("X = 1\n")
    monkeypatch.chdir(tmp_path)
    argv = ["jaxvcs", "montecarlo", "--task=t.toml", "--controller", "legendre",
            "--gains", "law.py:Gains", "--scenarios", "paper", "--out", "r/x.json",
            "--no-figure", "--compare", "conventional", "none", "--quiet", "--n", "4"]
    files = argv_files(argv, str(tmp_path))
    assert set(files) == {"--task", "--gains"}   # a preset is not a file
    block = dict(argv=argv, files=files)
    assert rerun_argv(block) == [
        "--task", str(tmp_path / "t.toml"), "--controller", "legendre",
        "--gains", str(tmp_path / "law.py") + ":Gains", "--scenarios", "paper",
        "--compare", "conventional", "none", "--n", "4"]
