"""Tests run in float64 (switched on here, by the caller, never by the library), with
XLA's compile-fast settings: the suite's time is almost all compilation. (The commands'
multi-output fusion is tested in fresh processes, tests/test_performance_options.py:
the two settings must not be combined, see jaxvcs.jobs.xla_flags.)

One compile cache for the whole run: the first process that reads this file (pytest's
controller, before it starts the xdist workers) makes a temporary folder and puts it in
``$JAXVCS_COMPILE_CACHE``; the workers and every command a test starts in a subprocess
inherit it, so a program compiled once anywhere in the run is read back everywhere else
(the same Monte-Carlo chunk is compiled by many files' commands). Tests that test the
cache itself point the variable at folders of their own. The folder is removed when the
run ends; ``~/.cache`` is never written. Set ``JAXVCS_COMPILE_CACHE=off`` to run the
suite without a cache, or to a folder to keep one between runs.

``-m "not slow"`` is the fast tier for the edit-test loop (README.md, "Tests").

The heaviest files run first (:data:`HEAVY_FIRST`): with ``--dist loadfile`` a file is one
unit of work, and a long file handed out last keeps one worker busy while the other waits.
pytest-xdist would instead order the files by their number of tests, which put the
one-test, 90 s tests/test_no_overwrite.py near the end (addopts: ``--no-loadscope-reorder``).
"""

import os
import shutil
import tempfile

_OWNER = "JAXVCS_TEST_CACHE_OWNER"
if "JAXVCS_COMPILE_CACHE" not in os.environ:
    os.environ["JAXVCS_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="jaxvcs-test-cache-")
    os.environ[_OWNER] = str(os.getpid())

from jaxvcs.jobs import compile_cache  # noqa: E402
from jaxvcs.jobs.xla_flags import use_fast_compile  # noqa: E402

use_fast_compile()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
compile_cache.enable()      # this process's own programs too (None when switched off)


# Files of over ~26 worker-seconds in a full run on main at 8f40c4b (junit XML, 2 workers),
# the three this list's commit shortened (test_drive_train, test_task_spaces,
# test_bound_cli) at their measured new share; slowest first; all others follow in
# collection order. Only the balance depends on this list: a stale or missing name costs
# time, never a test.
HEAVY_FIRST = ("test_plugin_runs.py", "test_drive_train.py", "test_performance_options.py",
               "test_task_spaces.py", "test_compile_cache_safety.py", "test_sensitivity.py",
               "test_exponential_integrator.py", "test_sampled_task_spaces.py",
               "test_montecarlo_figure.py", "test_run_names.py", "test_bound_cli.py",
               "test_plugin_task_spaces.py", "test_tune_limits.py", "test_optimal_control.py",
               "test_own_loop.py", "test_optimal_control_spaces.py", "test_no_overwrite.py")


def pytest_collection_modifyitems(config, items):
    """The files of HEAVY_FIRST first, in that order (a stable sort: each file's own
    tests keep their order, the other files theirs)."""
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def pytest_unconfigure(config):
    """The process that made the run's cache folder removes it."""
    if os.environ.get(_OWNER) == str(os.getpid()):
        shutil.rmtree(os.environ["JAXVCS_COMPILE_CACHE"], ignore_errors=True)
