"""The commands' compile cache (jaxvcs/jobs/compile_cache.py): a second process with the same
program loads the saved executable (no tracing, lowering or XLA) and computes the same
numbers; a damaged saved executable falls back on the saved StableHLO program."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp
    from jaxvcs.jobs import compile_cache
    compile_cache.enable(sys.argv[1])
    lines = []
    compile_cache.set_log(lines.append)

    def f(p, x):
        def body(c, _):
            return jnp.sin(c) * p["a"] + c * c * p["b"], None
        return jax.lax.scan(body, x, None, length=50)[0]

    args = ({"a": jnp.float32(0.9), "b": jnp.float32(1e-3)}, jnp.linspace(0, 1, 8))
    jax.block_until_ready(args)
    before = compile_cache.totals()
    program = compile_cache.compile_traced(f, args, "test-program", "the test program")
    after = compile_cache.totals()
    out = program(*args)
    print(json.dumps(dict(out=[float(v) for v in out], lines=lines,
                          totals={k: after[k] - before[k] for k in after})))
""")


def _run(folder, script=SCRIPT):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("JAXVCS_COMPILE_CACHE", None)
    r = subprocess.run([sys.executable, "-c", script, folder], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _executables(folder):
    programs = os.path.join(folder, "programs")
    return [os.path.join(programs, n) for n in os.listdir(programs) if n.endswith(".xlaexec")]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("xla-cache"))
    first = _run(folder)
    second = _run(folder)
    saved = _executables(folder)
    for path in saved:                       # damage the executable: StableHLO + XLA cache
        with open(path, "wb") as f:
            f.write(b"not an executable")
    third = _run(folder)
    after_damage = _executables(folder)
    fourth = _run(folder)                    # XLA's cache again, no executable saved
    return dict(first=first, second=second, third=third, fourth=fourth, saved=saved,
                after_damage=after_damage)


@pytest.mark.slow
def test_second_run_loads_the_saved_executable(runs):
    first, second = runs["first"], runs["second"]
    assert len(runs["saved"]) == 1
    assert first["totals"]["executable_loads"] == 0 and first["totals"]["xla"] > 0
    assert second["totals"]["executable_loads"] == 1
    # nothing traced, lowered or compiled by XLA in the second process
    assert second["totals"]["trace"] == 0 and second["totals"]["lower"] == 0
    assert second["totals"]["xla"] == 0 and second["totals"]["cache_misses"] == 0
    assert "the saved executable loaded" in second["lines"][-1]
    assert second["out"] == first["out"]


@pytest.mark.slow
def test_damaged_executable_falls_back_to_the_saved_program(runs):
    first, third, fourth = runs["first"], runs["third"], runs["fourth"]
    assert third["totals"]["executable_loads"] == 0
    # the saved StableHLO program lowered, XLA's own cache read: nothing compiled again
    assert third["totals"]["cache_hits"] >= 1 and third["totals"]["cache_misses"] == 0
    assert third["out"] == first["out"]
    # the damaged file is removed, and an executable XLA's cache loaded is not saved
    # (it would serialize without its kernels and fail at its first call)
    assert runs["after_damage"] == []
    assert fourth["totals"]["executable_loads"] == 0 and fourth["out"] == first["out"]


def _run_moved(folder, pad: int, source: str):
    """SCRIPT with its program pad lines further down and another jaxvcs source digest
    (what an edit of jaxvcs that moves code does to the saved program's key)."""
    script = "\n" * pad + SCRIPT.replace(
        "compile_cache.enable(sys.argv[1])",
        f"compile_cache.enable(sys.argv[1]); compile_cache._SOURCE = {source!r}")
    return _run(folder, script)


@pytest.mark.slow
def test_moved_code_keeps_the_saved_executable(tmp_path):
    # the executable is keyed by the program without its source locations: traced again
    # (the source changed), the same program finds its executable, XLA compiles nothing
    first = _run_moved(str(tmp_path), 0, "before the edit")
    second = _run_moved(str(tmp_path), 7, "after the edit")
    assert first["totals"]["xla"] > 0 and len(_executables(str(tmp_path))) == 1
    assert second["totals"]["trace"] > 0
    assert second["totals"]["executable_loads"] == 1
    assert second["totals"]["xla"] == 0 and second["totals"]["cache_misses"] == 0
    assert second["out"] == first["out"]


@pytest.fixture
def results_folder(tmp_path):
    """remembered() keeps its values in this folder for the test (the suite's cache folder
    is restored after)."""
    import jax
    old = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    yield tmp_path
    jax.config.update("jax_compilation_cache_dir", old)


def test_remembered_keeps_a_value_with_its_bits_and_never_a_failure(results_folder):
    from typing import NamedTuple

    import numpy as np

    from jaxvcs.jobs.compile_cache import remembered
    from jaxvcs.model.robots.scara import scara

    calls = []
    value = np.array([0.1, 1 / 3, np.pi, -2.0 ** -40])

    def compute():
        calls.append(1)
        return value

    inputs = (scara(), np.arange(3.0))
    first = remembered("test value", inputs, compute)
    second = remembered("test value", (scara(), np.arange(3.0)), compute)
    assert len(calls) == 1, "the second call must read the kept value"
    assert first is value and second.dtype == value.dtype
    assert np.array_equal(second.view(np.uint64), value.view(np.uint64))
    assert os.listdir(results_folder / "results")
    # another leaf value, another what: computed again
    remembered("test value", (scara(), np.arange(3.0) + 1e-12), compute)
    remembered("another value", inputs, compute)
    assert len(calls) == 3
    # a passed check (None) is kept, a failure never
    checks = []

    def check():
        checks.append(1)

    def failing():
        checks.append(1)
        raise ValueError("refused")
    assert remembered("test check", inputs, check) is None
    assert remembered("test check", inputs, check) is None
    assert len(checks) == 1
    for _ in range(2):
        with pytest.raises(ValueError, match="refused"):
            remembered("test failure", inputs, failing)
    assert len(checks) == 3

    class Mine(NamedTuple):   # a class outside jaxvcs: its source is not in the key
        x: object
    remembered("test plug-in", Mine(np.ones(2)), compute)
    remembered("test plug-in", Mine(np.ones(2)), compute)
    assert len(calls) == 5


def test_paper_params_second_start_reads_q0(results_folder, monkeypatch):
    import numpy as np

    from jaxvcs.studies import paper

    solves = []
    solve = paper.start_inside_limits

    def counted(*args, **kwargs):
        solves.append(1)
        return solve(*args, **kwargs)
    monkeypatch.setattr(paper, "start_inside_limits", counted)
    first = np.asarray(paper.paper_params().q0)
    second = np.asarray(paper.paper_params().q0)
    assert len(solves) == 1
    assert np.array_equal(first.view(np.uint64), second.view(np.uint64))
