"""The compile cache (jaxvcs/jobs/compile_cache.py) never crashes a run: a program with a custom
call (LAPACK kernels behind jnp.linalg.pinv / solve / eigh) is never saved as a program or
an executable, so its third run on one cache folder computes what the first did (before:
a segmentation fault from the second run); a plug-in's code is not saved (its source is
not in the key: an edited plug-in must not reuse the old program); a damaged saved file is
recompiled with one warning."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import pytest

from jaxvcs.jobs import compile_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# one process: enable the cache in argv[1], compile argv[2]'s program, print its output
SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp
    from jaxvcs.jobs import compile_cache
    compile_cache.enable(sys.argv[1])
    lines = []
    compile_cache.set_log(lines.append)

    def lapack(p, a):       # LAPACK kernels: gesdd (pinv), getrf (solve), syevd (eigh)
        m = a + p["shift"] * jnp.eye(3)
        return (jnp.linalg.pinv(m) @ jnp.ones(3) + jnp.linalg.solve(m, jnp.arange(3.0))
                + jnp.linalg.eigh(m @ m.T)[0])

    def plain(p, a):        # no custom call: saved, and its executable too
        def body(c, _):
            return jnp.sin(c) * p["shift"] + c * c * 1e-3, None
        return jax.lax.scan(body, a[0], None, length=20)[0]

    from typing import NamedTuple

    class Out(NamedTuple):  # an output pytree JAX cannot serialize: the plain path
        y: object

    def named(p, a):
        return Out(y=jnp.tanh(a).sum(axis=0) * p["shift"])

    fn = dict(lapack=lapack, plain=plain, named=named)[sys.argv[2]]
    args = ({"shift": jnp.float32(2.0)},
            jnp.asarray([[1.0, 0.2, 0.0], [0.1, 1.5, 0.3], [0.0, 0.4, 2.0]], jnp.float32))
    before = compile_cache.totals()
    program = compile_cache.compile_traced(fn, args, "safety-" + sys.argv[2], "the program")
    after = compile_cache.totals()
    out = program(*args)
    out = out.y if sys.argv[2] == "named" else out
    print(json.dumps(dict(out=[float(v) for v in out], lines=lines,
                          totals={k: after[k] - before[k] for k in after})))
""")


def _run(folder, which):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("JAXVCS_COMPILE_CACHE", None)
    r = subprocess.run([sys.executable, "-c", SCRIPT, folder, which], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


def _saved(folder, ext):
    programs = os.path.join(folder, "programs")
    if not os.path.isdir(programs):
        return []
    return sorted(os.path.join(programs, n) for n in os.listdir(programs) if n.endswith(ext))


def test_custom_calls_found_in_a_lapack_program_and_not_in_a_plain_one():
    a = jnp.eye(3) * 2.0
    lowered = jax.jit(lambda m: jnp.linalg.pinv(m) + jnp.linalg.solve(m, m)
                      + jnp.linalg.eigh(m)[1]).lower(a)
    found = compile_cache.custom_calls(lowered.as_text())
    assert len(found) >= 3 and all("lapack" in name for name in found), found
    compiled = lowered.compile()
    assert compile_cache.custom_calls(compiled.as_text()) == found
    plain = jax.jit(lambda m: jnp.sin(m) @ m).lower(a)
    assert compile_cache.custom_calls(plain.as_text()) == set()
    assert compile_cache.custom_calls(plain.compile().as_text()) == set()
    # the SPMD partitioner's annotations are not kernels
    assert compile_cache.custom_calls('stablehlo.custom_call @Sharding(%0)') == set()


@pytest.mark.slow
def test_a_lapack_program_runs_twice_on_one_cache(tmp_path):
    # twice: the second run is the first to read the cache (the crash was its first call)
    folder = str(tmp_path)
    runs = [_run(folder, "lapack") for _ in range(2)]
    # nothing of ours saved for it (neither the traced program nor an executable)
    assert _saved(folder, ".jaxexport") == [] and _saved(folder, ".xlaexec") == []
    outs = [r[0]["out"] for r in runs]
    assert outs[0] == outs[1]
    assert all(r[0]["totals"]["executable_loads"] == 0 for r in runs)
    # the same numbers as without any cache, in this process
    want = jax.jit(lambda m: (jnp.linalg.pinv(m) @ jnp.ones(3)
                              + jnp.linalg.solve(m, jnp.arange(3.0))
                              + jnp.linalg.eigh(m @ m.T)[0]))(
        jnp.asarray([[1.0, 0.2, 0.0], [0.1, 1.5, 0.3], [0.0, 0.4, 2.0]], jnp.float32)
        + 2.0 * jnp.eye(3, dtype=jnp.float32))
    assert outs[0] == pytest.approx([float(v) for v in want], rel=1e-5)


@pytest.mark.slow
def test_damaged_saved_program_is_recompiled_with_one_warning(tmp_path):
    folder = str(tmp_path)
    first, _ = _run(folder, "plain")
    exported, executables = _saved(folder, ".jaxexport"), _saved(folder, ".xlaexec")
    assert len(exported) == 1 and len(executables) == 1
    second, err = _run(folder, "plain")
    assert second["totals"]["executable_loads"] == 1 and "warning" not in err
    for path in exported + executables:     # one byte changed in each: checksum mismatch
        with open(path, "r+b") as f:
            f.seek(os.path.getsize(path) // 2)
            byte = f.read(1)
            f.seek(-1, 1)
            f.write(bytes([byte[0] ^ 0xFF]))
    third, err = _run(folder, "plain")
    warnings = [line for line in err.splitlines() if "warning" in line]
    # one line per damaged file, naming it; the program traced and compiled again
    assert len(warnings) == 2, err
    assert exported[0] in warnings[0] and executables[0] in warnings[1], err
    assert third["totals"]["executable_loads"] == 0 and third["totals"]["trace"] > 0
    assert third["out"] == first["out"]
    # a file cut short, and one that is not a cache entry at all
    for path in _saved(folder, ".jaxexport"):
        with open(path, "r+b") as f:
            f.truncate(10)
    fourth, err = _run(folder, "plain")
    assert fourth["out"] == first["out"]
    assert sum("warning" in line for line in err.splitlines()) == 1, err
    for path in _saved(folder, ".jaxexport"):
        with open(path, "wb") as f:
            f.write(b"not a program")
    fifth, err = _run(folder, "plain")
    assert fifth["out"] == first["out"]
    assert sum("warning" in line for line in err.splitlines()) == 1, err


@pytest.mark.slow
def test_damaged_xla_cache_entries_do_not_crash(tmp_path):
    """JAX's own cache files (beside programs/) damaged: the program compiles again."""
    folder = str(tmp_path)
    first, _ = _run(folder, "lapack")
    entries = [os.path.join(folder, n) for n in os.listdir(folder) if n.endswith("-cache")]
    assert entries
    for path in entries:
        with open(path, "r+b") as f:
            f.seek(os.path.getsize(path) // 2)
            f.write(b"\x00" * 64)
    second, _ = _run(folder, "lapack")
    assert second["out"] == first["out"]


def test_own_code_is_false_for_a_plugin(tmp_path):
    import jaxvcs
    from jaxvcs.core.plugins import load_object
    path = tmp_path / "mine.py"
    path.write_text("from typing import NamedTuple\n"
                    "class G(NamedTuple):\n    k: float\n")
    cls = load_object(f"{path}:G")
    assert not compile_cache.own_code(cls)
    assert not compile_cache.own_code({"gains": cls(k=1.0)})
    params = jaxvcs.paper_params(jaxvcs.Config())
    assert compile_cache.own_code(params, jaxvcs.control.controllers.get("legendre"))
    assert not compile_cache.own_code(params._replace(gains=cls(k=1.0)))


PLAIN_PLUGIN = """
from typing import NamedTuple
import jax, jax.numpy as jnp
import jaxvcs

class G(NamedTuple):
    kp: jax.Array

class Plain(jaxvcs.Controller):
    name = "plain_law"
    def default_gains(self, robot, motors):
        return G(kp=jnp.asarray(20.0))
    def control(self, config, params, state, meas, model):
        w = model.xd_dot + params.gains.kp * (model.xd - meas.x)
        return model.krhat * (SCALE * (model.jhat.T @ w)), (), {}
"""


@pytest.mark.slow
def test_an_edited_plugin_is_not_served_its_old_program(tmp_path):
    """A plug-in without custom calls, edited between two runs on one cache: the second
    run computes the edited law (a program saved under the spec would be the old one)."""
    plugin = tmp_path / "plain_law.py"
    cache, spec = str(tmp_path / "cache"), f"{tmp_path / 'plain_law.py'}:Plain"
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE=cache)

    def run(scale, i):
        plugin.write_text(PLAIN_PLUGIN.replace("SCALE", scale))
        out = str(tmp_path / f"mc{i}.json")
        r = subprocess.run([sys.executable, "-m", "jaxvcs", "montecarlo", "--controller",
                            spec, "--n", "2", "--horizon", "0.05", "--out", out, "--quiet",
                            "--no-figure"], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        with open(out) as f:
            return json.load(f)["controllers"]["plain_law"]["metrics"]["cf"]

    first = run("1.0", 0)
    edited = run("0.5", 1)
    assert edited != first
    assert run("0.5", 2) == edited
    assert _saved(cache, ".jaxexport") == [] and _saved(cache, ".xlaexec") == []


@pytest.mark.slow
def test_a_program_whose_output_cannot_be_serialized_compiles_the_plain_way(tmp_path):
    folder = str(tmp_path)
    runs = [_run(folder, "named") for _ in range(2)]
    assert runs[0][0]["out"] == runs[1][0]["out"]
    assert _saved(folder, ".jaxexport") == [] and _saved(folder, ".xlaexec") == []


def _paths_run(folder, out, devices=None):
    """``jaxvcs montecarlo`` with a paths' re-run, as a user runs it, on cache ``folder``
    (devices: a host device count for XLA_FLAGS; None: the command's own, one per core)."""
    ex = os.path.join(ROOT, "examples")
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE=folder)
    if devices is not None:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "")
                            + f" --xla_force_host_platform_device_count={devices}").strip()
    r = subprocess.run([sys.executable, "-m", "jaxvcs", "montecarlo",
                        "--robot", os.path.join(ex, "robots", "planar2.urdf"),
                        "--task", os.path.join(ex, "tasks", "planar2_circle.toml"),
                        "--n", "4", "--horizon", "0.2", "--paths", "20", "--no-figure",
                        "--out", out], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(out) as f:
        return json.load(f)["paths"], [line for line in r.stderr.splitlines()
                                       if "full record of its paths in" in line]


@pytest.mark.slow
def test_the_paths_program_is_saved_and_another_device_count_compiles_its_own(tmp_path):
    """The paths' re-run (the full-record program of ``jaxvcs montecarlo``) is saved like
    the batch's: the second run loads its executable and records the same paths. A run on
    one host device on the same cache compiles its own and records them too (a saved
    executable of it, loaded by a run on 2 devices, was once refused: 'expected args to
    have 2 shards'; the executables are now keyed by the arguments' layout and loaded
    onto their own devices, jaxvcs/jobs/compile_cache.py)."""
    folder = str(tmp_path / "cache")
    first, first_line = _paths_run(folder, str(tmp_path / "a.json"))
    second, second_line = _paths_run(folder, str(tmp_path / "b.json"))
    one, one_line = _paths_run(folder, str(tmp_path / "c.json"), devices=1)
    assert "XLA" in first_line[0] and "the saved executable loaded" in second_line[0]
    assert "the saved executable loaded" not in one_line[0]
    assert second == first and one == first
    assert first["controllers"]["legendre"]
