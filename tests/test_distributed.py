"""A real multi-process run: two processes on this machine joined by jax.distributed
(coordinator on localhost, CPU, gloo collectives) run ``jaxvcs montecarlo
--distributed``; every scenario's Cf equals a single-process run with the same two
devices (one per process there, two host devices here), bit for bit."""

import pytest
import json
import os
import socket
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMMON = ["-m", "jaxvcs", "montecarlo", "--n", "6", "--chunk", "4", "--horizon", "0.09",
          "--no-figure", "--no-resume", "--quiet", "--seed", "5",
          "--paths", "40"]   # asked for: --no-figure alone keeps none


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra):
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE="off", **extra)
    # a command run earlier in this pytest process (jaxvcs.cli.main) leaves its host
    # device count in XLA_FLAGS; with it each process here had 2 devices, not 1 (4 in all)
    flags = [f for f in env.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    env["XLA_FLAGS"] = " ".join(flags)
    return env


@pytest.mark.slow
def test_two_processes_equal_one(tmp_path):
    port = _free_port()
    outs = [tmp_path / f"p{i}.json" for i in range(2)]
    procs = [subprocess.Popen(
        [sys.executable, *COMMON, "--host-devices", "1", "--out", str(outs[i]),
         "--distributed", "--coordinator", f"localhost:{port}", "--num-processes", "2",
         "--process-id", str(i)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=_env()) for i in range(2)]
    single = tmp_path / "single.json"
    env = _env()
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2")
    r = subprocess.run([sys.executable, *COMMON, "--out", str(single)], capture_output=True,
                       text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-2000:]
    assert outs[0].exists() and not outs[1].exists()   # only process 0 writes
    dist, one = json.loads(outs[0].read_text()), json.loads(single.read_text())
    assert dist["n_devices"] == one["n_devices"] == 2
    a = np.asarray(dist["controllers"]["legendre"]["metrics"]["cf"])
    b = np.asarray(one["controllers"]["legendre"]["metrics"]["cf"])
    assert a.shape == (6,) and np.all(a > 0)
    np.testing.assert_array_equal(a, b)
    # the figure's paths, re-run by process 0 alone, are the single process's
    assert dist["paths"]["controllers"]["legendre"] and dist["paths"] == one["paths"]
