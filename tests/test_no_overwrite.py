"""A newcomer's first commands never change the committed results/.

In a copy of the repository (its tracked and new files, results/ included), run
``python -m experiments.reproduce --quick``, ``jaxvcs montecarlo`` and ``jaxvcs tune`` at
their default output settings (no --out, no --publish) and check that every file of
results/ is byte-identical afterwards and that each command wrote into a new
``runs/<command>-<UTC time>/`` folder instead.

Shortened for CI (the output settings are the defaults): reproduce --quick runs one
case (--cases sim2_legendre; all 12 take ~50 s here); montecarlo runs 8 scenarios over a 0.2 s horizon (default 1024 over 6 s);
tune 2 training / 2 held-out scenarios, 1 gradient step and 1 baseline evaluation over
0.2 s (defaults 256 / 256, 40 steps, 6 s). About 60 s on a loaded 2-core machine, almost
all of it compilation in the three fresh processes.
"""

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


def _run(clone, *argv):
    env = {**os.environ, "PYTHONPATH": clone, "JAX_PLATFORMS": "cpu"}
    env.pop("XLA_FLAGS", None)
    r = subprocess.run([sys.executable, *argv], cwd=clone, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return r


def test_default_runs_leave_results_untouched(tmp_path):
    clone = str(tmp_path / "clone")
    for f in _files(ROOT):
        os.makedirs(os.path.dirname(os.path.join(clone, f)), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f), os.path.join(clone, f))
    before = _digest(os.path.join(clone, "results"))
    assert "reproduction.json" in before and "montecarlo.json" in before \
        and "tune.json" in before

    _run(clone, "-m", "experiments.reproduce", "--quick", "--cases", "sim2_legendre")
    r = _run(clone, "-m", "jaxvcs", "montecarlo", "--n", "8", "--chunk", "8",
             "--horizon", "0.2")
    assert "writing to runs" in r.stderr
    _run(clone, "-m", "jaxvcs", "tune", "--train", "2", "--holdout", "2", "--steps", "1",
         "--baseline-evals", "1", "--horizon", "0.2", "--chunk", "2")

    assert _digest(os.path.join(clone, "results")) == before
    runs = sorted(os.listdir(os.path.join(clone, "runs")))
    for name, wanted in (("montecarlo", "montecarlo.json"), ("tune", "tune.json"),
                         ("reproduce-quick", "reproduction.json")):
        folders = [n for n in runs if n.startswith(name + "-")]
        assert len(folders) == 1, (name, runs)
        assert os.path.exists(os.path.join(clone, "runs", folders[0], wanted))
