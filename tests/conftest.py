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


def pytest_unconfigure(config):
    """The process that made the run's cache folder removes it."""
    if os.environ.get(_OWNER) == str(os.getpid()):
        shutil.rmtree(os.environ["JAXVCS_COMPILE_CACHE"], ignore_errors=True)
