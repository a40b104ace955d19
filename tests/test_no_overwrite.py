"""A newcomer's first commands never change the committed results/.

In a copy of the repository (its tracked and new files, results/ included), run
``python -m experiments.reproduce --quick``, ``jaxvcs montecarlo`` and ``jaxvcs tune`` at
their default output settings (no --out, no --publish) and check that every file of
results/ is byte-identical afterwards and that each command wrote into a new
``runs/<command>-<UTC time>/`` folder instead.

Shortened for CI (the output settings are the defaults): reproduce --quick runs one
case (--cases sim2_legendre; all 12 take ~50 s here); montecarlo runs 8 scenarios over a 0.2 s horizon (default 1024 over 6 s);
tune 2 training / 2 held-out scenarios, 1 gradient step and no baseline over 0.2 s
(defaults 256 / 256, 40 steps, CMA-ES, 6 s). The three run side by side; almost all of
their time is compilation in fresh processes.
"""

import pytest
import hashlib
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _files(root):
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=root,
                         capture_output=True, text=True, check=True).stdout.split("\n")
    return [f for f in out if f and os.path.isfile(os.path.join(root, f))]


def _digest(folder):
    return {os.path.relpath(os.path.join(d, f), folder):
            hashlib.sha256(open(os.path.join(d, f), "rb").read()).hexdigest()
            for d, _, names in os.walk(folder) for f in names}


def _start(clone, *argv):
    # XLA_FLAGS kept: the suite's compile-fast settings (tests/conftest.py) serve here as
    # everywhere else; where a run writes does not depend on how XLA compiles, and the
    # commands' own flags (multi-output fusion) are tested in fresh processes in
    # tests/test_performance_options.py
    env = {**os.environ, "PYTHONPATH": clone, "JAX_PLATFORMS": "cpu"}
    return subprocess.Popen([sys.executable, *argv], cwd=clone, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _finish(proc):
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, out[-2000:] + err[-2000:]
    return out, err


@pytest.mark.slow
def test_default_runs_leave_results_untouched(tmp_path):
    clone = str(tmp_path / "clone")
    for f in _files(ROOT):
        os.makedirs(os.path.dirname(os.path.join(clone, f)), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f), os.path.join(clone, f))
    before = _digest(os.path.join(clone, "results"))
    assert "reproduction.json" in before and "montecarlo.json" in before \
        and "tune.json" in before

    # the three commands are independent: run them side by side (one compile each)
    procs = [_start(clone, "-m", "experiments.reproduce", "--quick", "--cases",
                    "sim2_legendre"),
             _start(clone, "-m", "jaxvcs", "montecarlo", "--n", "8", "--chunk", "8",
                    "--horizon", "0.2"),
             # --schedule paper: where a run writes does not depend on the search space,
             # and the smoothstep's gradient compiles ~30 s faster than the default spline's
             _start(clone, "-m", "jaxvcs", "tune", "--train", "2", "--holdout", "2",
                    "--steps", "1", "--baseline", "none", "--horizon", "0.2", "--chunk", "2",
                    "--schedule", "paper")]
    outputs = [_finish(p) for p in procs]
    assert "writing to runs" in outputs[1][1] and "writing to runs" in outputs[2][1]

    assert _digest(os.path.join(clone, "results")) == before
    runs = sorted(os.listdir(os.path.join(clone, "runs")))
    for name, wanted in (("montecarlo", "montecarlo.json"), ("tune", "tune.json"),
                         ("reproduce-quick", "reproduction.json")):
        folders = [n for n in runs if n.startswith(name + "-")]
        assert len(folders) == 1, (name, runs)
        assert os.path.exists(os.path.join(clone, "runs", folders[0], wanted))
