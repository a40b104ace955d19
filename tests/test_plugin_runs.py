"""The README's plug-in commands (montecarlo, tune, bound) with a plug-in controller whose
law calls LAPACK (``jnp.linalg.pinv``, ``solve``, ``eigh``: tests/plugins/lapack_pd.py),
each run twice in a row on one compile cache, as a user runs them: both runs exit 0 and
compute the same numbers (before: a segmentation fault from the second montecarlo run
and the second and third tune runs, jaxvcs/jobs/compile_cache.py; the second run is the
first that reads the cache, so a third adds nothing but time). Tiny batches and horizons: the
point is the cache, not the numbers."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLUGIN = "tests/plugins/lapack_pd.py:LapackPD"

COMMANDS = {
    "montecarlo": ["montecarlo", "--controller", PLUGIN, "--compare", "legendre",
                   "--n", "4", "--horizon", "0.1"],
    "tune": ["tune", "--controller", PLUGIN, "--train", "2", "--holdout", "2",
             "--steps", "2", "--horizon", "0.1", "--baseline-evals", "2",
             "--holdout-candidates", "1"],
    "bound": ["bound", "--horizon", "0.05", "--window", "0.05", "--iterations", "2",
              "--polish", "1", "--no-refine", "--compare", "legendre", PLUGIN],
}

# what differs between identical runs: clocks and the output path
# (argv: the inputs block's command line, which names each run's own --out)
VOLATILE = ("created", "wall_s", "seconds", "timing", "compile_s", "solve_wall_s",
            "command", "options", "out", "argv")


def _stable(x):
    if isinstance(x, dict):
        return {k: _stable(v) for k, v in x.items() if k not in VOLATILE}
    if isinstance(x, list):
        return [_stable(v) for v in x]
    return x


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("plugin-cache"))


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.slow
def test_two_runs_on_one_cache(command, cache, tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE=cache)
    bodies = []
    for i in range(2):
        out = str(tmp_path / f"{command}{i}.json")
        proc = subprocess.run([sys.executable, "-X", "faulthandler", "-m", "jaxvcs",
                               *COMMANDS[command], "--out", out, "--quiet"],
                              cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, (command, i, proc.returncode, proc.stderr[-3000:])
        with open(out) as f:
            bodies.append(_stable(json.load(f)))
    assert bodies[0] == bodies[1]
    # no saved program or executable holds a LAPACK kernel (only legendre's are saved)
    programs = os.path.join(cache, "programs")
    for name in (os.listdir(programs) if os.path.isdir(programs) else []):
        with open(os.path.join(programs, name), "rb") as f:
            assert b"lapack" not in f.read().lower(), name
