"""Run names (jaxvcs/studies/run_names.py): a controller given by a spec (``dir/file.py:Class``, an
absolute path) is named in a run by its ``name`` (a plug-in without one: its class name),
file-system safe and unique; the resume files use the name, so a run stopped with
``--max-chunks 1`` and resumed gives what an uninterrupted run gives, with no chunk lost,
and the JSON keeps the spec."""

import json
import os
import subprocess
import sys

import pytest

from jaxvcs.studies.run_names import run_names, safe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAPACK = "tests/plugins/lapack_pd.py:LapackPD"                       # no name: class
TASK_PD = os.path.join(ROOT, "examples", "task_pd.py") + ":TaskPD"    # name = "task_pd"


def test_names_from_name_or_class_safe_and_unique(tmp_path):
    twin = tmp_path / "task pd copy.py"          # the same class in another file
    with open(os.path.join(ROOT, "examples", "task_pd.py")) as f:
        twin.write_text(f.read())
    specs = ["legendre", os.path.join(ROOT, LAPACK), TASK_PD, f"{twin}:TaskPD",
             "conventional"]
    names = run_names(specs)
    assert list(names) == specs
    assert list(names.values()) == ["legendre", "LapackPD", "task_pd", "task_pd-2",
                                    "conventional"]
    for name in names.values():
        assert safe(name) == name and os.sep not in name and ":" not in name


def test_safe():
    assert safe("a/b:c d") == "a_b_c_d"
    assert safe("../x") == "_x"
    assert safe(".hidden") == "hidden"
    assert safe("-rf") == "rf"
    assert safe("///") == "_"
    assert safe("") == "controller"


def _montecarlo(out, cache, *extra):
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE=cache)
    cmd = [sys.executable, "-m", "jaxvcs", "montecarlo", "--controller", LAPACK,
           "--compare", TASK_PD, "--n", "8", "--chunk", "4", "--horizon", "0.1",
           "--out", out, "--quiet", *extra]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run-names")
    cache = str(folder / "cache")
    whole, part = str(folder / "whole.json"), str(folder / "part.json")
    gains = folder / "gains.json"      # a table named by the run name, as tune writes it
    gains.write_text(json.dumps({"LapackPD": {"kp": 25.0}}))
    extra = ("--gains", str(gains))
    uninterrupted = _montecarlo(whole, cache, *extra)
    stopped = _montecarlo(part, cache, "--max-chunks", "1", *extra)
    resume_files = sorted(n for n in os.listdir(folder) if n.endswith(".resume.json"))
    resumed = _montecarlo(part, cache, *extra)
    left = sorted(n for n in os.listdir(folder) if n.endswith(".resume.json"))
    return dict(uninterrupted=uninterrupted, stopped=stopped, resumed=resumed,
                resume_files=resume_files, left=left, whole=whole, part=part)


@pytest.mark.slow
def test_stopped_and_resumed_run_equals_an_uninterrupted_one(runs):
    for key in ("uninterrupted", "stopped", "resumed"):
        assert runs[key].returncode == 0, (key, runs[key].stderr[-2000:])
    err = runs["stopped"].stderr
    assert "could not be written" not in err and "cannot add chunk" not in err, err
    assert err.count("1/2 chunks done") == 2, err
    # one resume file per controller, named by the run name; removed once written
    assert runs["resume_files"] == ["part.LapackPD.resume.json", "part.task_pd.resume.json"]
    assert runs["left"] == []
    with open(runs["whole"]) as f:
        whole = json.load(f)
    with open(runs["part"]) as f:
        part = json.load(f)
    assert list(whole["controllers"]) == list(part["controllers"]) == ["LapackPD", "task_pd"]
    for name, spec in (("LapackPD", LAPACK), ("task_pd", TASK_PD)):
        a, b = whole["controllers"][name], part["controllers"][name]
        assert a["spec"] == b["spec"] == spec
        assert a["config"]["controller"] == spec
        assert len(a["failed"]) == 8
        assert a["metrics"] == b["metrics"] and a["failed"] == b["failed"]
        assert a["summary"] == b["summary"]
    assert whole["controllers"]["LapackPD"]["gains"]["kp"] == 25.0
    # its defaults (examples/task_pd.py: the Kp ramp 3 -> 200 1/s over 2 s, kd 0.2)
    # (float32 in the JSON: 0.2 is 0.20000000298)
    assert whole["controllers"]["task_pd"]["gains"] == pytest.approx(
        dict(k0=3.0, k1=200.0, T=2.0, kd=0.2), rel=1e-7)
    # the printed table labels the controllers by name, not by path
    table = runs["resumed"].stdout
    assert "LapackPD" in table and "task_pd" in table and "lapack_pd.py" not in table


def test_tune_gains_file_table_is_named_by_the_run_name():
    from types import SimpleNamespace

    from jaxvcs.cli.tune import gains_file_body
    args = SimpleNamespace(controller=os.path.join(ROOT, LAPACK), nominal_cap=None)
    body = gains_file_body(args, {"kp": 3.0, "kd": 0.1}, None, SimpleNamespace(kp=None))
    assert body == {"LapackPD": {"kp": 3.0, "kd": 0.1}}
