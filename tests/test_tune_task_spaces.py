"""`jaxvcs tune` on a planar task (issue 22): the 2-link arm of examples/robots/planar2.urdf
on its x-z circle, as a user runs it. The held-out table it prints is what `jaxvcs
montecarlo` measures with the gains file it writes (same scenarios, per scenario, to the
last bit), the answer keeps the arm's own 48 V limit (its motors' v_max) on the held-out set, and the gradient steps
lower the training loss. (The pose task on the Panda is the benchmark's section
tune_panda: a compile of minutes is no test.)"""

import pytest
import json
import os

import numpy as np

from jaxvcs.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARM = [os.path.join(ROOT, "examples", "robots", "planar2.urdf")]
CASE = ["--robot", ARM[0],
        "--task", os.path.join(ROOT, "examples", "tasks", "planar2_circle.toml"),
        "--scenarios", os.path.join(ROOT, "examples", "scenarios", "planar2_robustness.toml"),
        "--horizon", "0.1"]


@pytest.mark.slow
def test_tune_on_a_planar_task_and_its_gains_in_montecarlo(tmp_path, capsys):
    out = tmp_path / "tune.json"
    # --schedule paper: the smoothstep's gradient compiles much faster than the spline's
    assert main(["tune", *CASE, "--train", "2", "--holdout", "2", "--steps", "2",
                 "--baseline", "none", "--schedule", "paper", "--no-figure", "--quiet",
                 "--out", str(out)]) == 0
    body = json.loads(out.read_text())
    assert body["options"]["robot"] == ARM[0]
    val = body["validation"]
    assert set(val) >= {"paper", "tuned"}
    for name in ("paper", "tuned"):
        assert val[name]["summary"]["n_failed"] == 0
        assert np.all(np.isfinite(val[name]["cf"]))
    assert body["objective"]["v_limit"] == 48.0 and body["v_max"] == [48.0, 48.0]
    assert body["answer"]["feasible"] and max(val["tuned"]["v_cmd_peak"]) <= 48.0
    hist = [h["loss"] for h in body["tuner"]["history"] if isinstance(h.get("loss"), float)]
    assert len(hist) == 2 and hist[1] < hist[0]

    # the printed held-out Cf is what montecarlo measures with the written gains file
    cfg = body["config_validation"]
    mc = tmp_path / "mc.json"
    capsys.readouterr()
    assert main(["montecarlo", *CASE, "--n", "2", "--seed", str(body["seeds"]["holdout"]),
                 "--dt", str(cfg["dt"]), "--integrator", cfg["integrator"],
                 "--gains", body["answer"]["gains_file"], "--no-figure", "--out",
                 str(mc)]) == 0
    again = json.loads(mc.read_text())["controllers"]["legendre"]
    assert again["config"] == cfg
    assert again["metrics"]["cf"] == val["tuned"]["cf"]
