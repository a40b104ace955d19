"""A plug-in law with static options of its own (tests/plugins/options_pd.py): its options
are fields of the law's frozen dataclass, so adding one needs no edit outside the law's
file. Through the Python API it is ``Config(controller=OptionsPD(damping=False))``; on the
command line ``--controller 'FILE.py:OptionsPD(damping=False)'``
(jaxvcs.control.controllers.base.plugin_options)."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.control import controllers
from jaxvcs.control.controllers.base import plugin_options
from jaxvcs.core.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILE = "tests/plugins/options_pd.py"


def _law(**options):
    cls = controllers.get(f"{FILE}:OptionsPD").__class__
    return cls(**options)


def _cf(controller):
    cfg = jaxvcs.Config(controller=controller, horizon=0.05, record="summary")
    return float(jaxvcs.cost(jaxvcs.paper_params(cfg, dtype=jnp.float64), cfg))


@pytest.mark.slow
def test_the_law_reads_its_own_options_through_config():
    on, off, double = _law(), _law(damping=False), _law(order=2)
    cfs = [_cf(c) for c in (on, off, double)]
    assert len(set(cfs)) == 3, cfs   # each option changes the closed loop
    # equal options are an equal (static) Config: one program, not a recompile
    assert jaxvcs.Config(controller=_law(order=2)) == jaxvcs.Config(controller=double)
    assert hash(jaxvcs.Config(controller=_law(order=2))) == hash(jaxvcs.Config(
        controller=double))
    assert jaxvcs.Config(controller=on) != jaxvcs.Config(controller=off)


def test_the_spec_with_options_is_the_same_law_as_the_object():
    spec = f"{os.path.join(ROOT, FILE)}:OptionsPD(damping=False, order=2)"
    law = controllers.get(spec)
    assert (law.damping, law.order) == (False, 2)
    assert _cf(spec) == _cf(_law(damping=False, order=2))


@pytest.mark.parametrize("spec, words", [
    ("x.py:OptionsPD(2)", "must be named"),
    ("x.py:OptionsPD(order=len)", "is not a literal"),
    ("x.py:OptionsPD(order=)", "key=value"),
])
def test_malformed_options_are_one_line(spec, words):
    with pytest.raises(ValueError, match=words) as e:
        plugin_options(spec)
    assert "\n" not in str(e.value)


def test_an_option_the_law_refuses_is_one_line_naming_it():
    spec = f"{os.path.join(ROOT, FILE)}:OptionsPD(order=0)"
    with pytest.raises(InputError, match=r"OptionsPD\(order=0\) raised ValueError: order = 0"):
        jaxvcs.Config(controller=spec)
    spec = f"{os.path.join(ROOT, FILE)}:OptionsPD(gain=3)"
    with pytest.raises(InputError, match="unexpected keyword argument 'gain'"):
        jaxvcs.Config(controller=spec)


def test_a_spec_without_options_is_unchanged():
    assert plugin_options("pkg.mod:Law") == ("pkg.mod:Law", {})
    assert plugin_options("a/b.py:Law") == ("a/b.py:Law", {})


@pytest.mark.slow
def test_montecarlo_with_an_option_on_the_command_line_twice_on_one_cache(tmp_path):
    """As a user runs it: the option reaches the law (Cf differs from the default's), the
    run is named after it, and the second run on the same compile cache gives the same
    numbers."""
    env = dict(os.environ, PYTHONPATH=ROOT, JAXVCS_COMPILE_CACHE=str(tmp_path / "cache"))
    runs = []
    for i, spec in enumerate([f"{FILE}:OptionsPD(damping=False)",
                              f"{FILE}:OptionsPD(damping=False)", f"{FILE}:OptionsPD"]):
        out = str(tmp_path / f"run{i}.json")
        proc = subprocess.run([sys.executable, "-m", "jaxvcs", "montecarlo", "--controller",
                               spec, "--n", "2", "--horizon", "0.05", "--no-figure",
                               "--quiet", "--out", out], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, (spec, proc.stderr[-3000:])
        with open(out) as f:
            (name, body), = json.load(f)["controllers"].items()
        runs.append((name, body["metrics"]["cf"]))
    assert runs[0][0] == runs[1][0] == "OptionsPD-damping_False" and runs[2][0] == "OptionsPD"
    assert runs[0][1] == runs[1][1]
    assert not np.allclose(runs[0][1], runs[2][1], rtol=1e-6)
