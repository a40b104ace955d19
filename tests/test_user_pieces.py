"""A user's own pieces (controller, trajectory, gains) are checked once on concrete values
before anything is compiled (jaxvcs.sim.pieces, through jaxvcs.validate and every command):
each malformed piece ends in one line naming the piece (file:Class) and the field, what
it got and what it needs; on the command line exit 2 and nothing written.

Most cases call the raising function in process (cheap: no compilation); a handful go
through the command line's main() in process and two through a real subprocess.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli import main
from jaxvcs.core.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

HEAD = '''
from typing import NamedTuple
import jax, jax.numpy as jnp, jaxvcs

class G(NamedTuple):
    kp: jax.Array

class Base(jaxvcs.Controller):
    name = "user_law"
    tunable = ("kp",)
    gain_bounds = dict(kp=(1.0, 500.0))
    def default_gains(self, robot, motors):
        return G(kp=jnp.asarray(50.0))
'''

# name: (class body after `class C(Base):`, the field the message must name)
CONTROLLERS = {
    "v_too_long": ("def control(self, config, params, state, meas, model):\n"
                   "    return jnp.ones(4), (), {}", "v_cmd has shape (4,); it must have shape (3,)"),
    "v_too_short": ("def control(self, config, params, state, meas, model):\n"
                    "    return jnp.ones(2), (), {}", "v_cmd has shape (2,); it must have shape (3,)"),
    "v_nan": ("def control(self, config, params, state, meas, model):\n"
              "    return model.krhat * jnp.nan, (), {}", "v_cmd = [nan, nan, nan] at t = 0; it must be finite"),
    "v_text": ("def control(self, config, params, state, meas, model):\n"
               "    return 'volts', (), {}", "v_cmd is a str; it must be an array of shape (3,)"),
    "only_v": ("def control(self, config, params, state, meas, model):\n"
               "    return jnp.ones(3)", "returned an array of shape (3,); it must return three items"),
    "two_items": ("def control(self, config, params, state, meas, model):\n"
                  "    return jnp.ones(3), ()", "returned a tuple of 2 items; it must return three items"),
    "aux_not_dict": ("def control(self, config, params, state, meas, model):\n"
                     "    return jnp.ones(3), (), [1.0]", "aux is a list of 1 item; it must be a dict"),
    "aux_eta_vector": ("def control(self, config, params, state, meas, model):\n"
                       "    return jnp.ones(3), (), {'eta': jnp.ones(3)}",
                       "aux['eta'] has shape (3,); it must be a scalar"),
    "state_dot_structure": ("def control(self, config, params, state, meas, model):\n"
                            "    return jnp.ones(3), jnp.ones(3), {}",
                            "state_dot is an array of shape (3,) with structure PyTreeDef(*); it "
                            "must have the structure of the state init() gives, PyTreeDef(())"),
    "state_dot_shape": ("def init(self, config, params):\n"
                        "    return jnp.zeros(3)\n"
                        "def control(self, config, params, state, meas, model):\n"
                        "    return jnp.ones(3), jnp.ones(2), {}",
                        "state_dot has shape (2,); it must have the state's shape (3,)"),
    "state_dot_nan": ("def init(self, config, params):\n"
                      "    return jnp.zeros(3)\n"
                      "def control(self, config, params, state, meas, model):\n"
                      "    return jnp.ones(3), state / 0.0, {}",
                      "state_dot = [nan, nan, nan] at t = 0; it must be finite"),
    "init_nan": ("def init(self, config, params):\n"
                 "    return jnp.full(2, jnp.nan)\n"
                 "def control(self, config, params, state, meas, model):\n"
                 "    return jnp.ones(3), state, {}", "init() state = [nan, nan]; it must be finite"),
    "init_raises": ("def init(self, config, params):\n"
                    "    raise KeyError('no such table')\n"
                    "def control(self, config, params, state, meas, model):\n"
                    "    return jnp.ones(3), (), {}", "init(config, params) raised KeyError"),
    "law_raises": ("def control(self, config, params, state, meas, model):\n"
                   "    return jnp.linalg.solve(model.jhat, jnp.ones(4)), (), {}",
                   "control(...) at t = 0 raised ValueError"),
    "python_if": ("def control(self, config, params, state, meas, model):\n"
                  "    return (jnp.ones(3) if meas.t > 1 else jnp.zeros(3)), (), {}",
                  "control(...) cannot be traced by JAX (TracerBoolConversionError"),
    "no_control": ("pass", "has no method control(config, params, state, meas, model)"),
    "no_default_gains": ("default_gains = jaxvcs.Controller.default_gains\n"
                         "def control(self, config, params, state, meas, model):\n"
                         "    return jnp.ones(3), (), {}", "has no method default_gains(robot, motors)"),
    "gains_text": ("def default_gains(self, robot, motors):\n"
                   "    return G(kp='50')\n"
                   "def control(self, config, params, state, meas, model):\n"
                   "    return jnp.ones(3), (), {}", "gains.kp = '50' (str): must be a number"),
    "gains_plain_class": ("def default_gains(self, robot, motors):\n"
                          "    class Gains:\n"
                          "        kp = 50.0\n"
                          "    return Gains()\n"
                          "def control(self, config, params, state, meas, model):\n"
                          "    return jnp.ones(3), (), {}",
                          "the gains are a plain Gains, not a pytree; make them a "
                          "typing.NamedTuple"),
    "default_gains_raises": ("def default_gains(self, robot, motors):\n"
                             "    return G(kp=robot.stiffness)\n"
                             "def control(self, config, params, state, meas, model):\n"
                             "    return jnp.ones(3), (), {}",
                             "default_gains(robot, motors) raised AttributeError"),
}

GOOD_LAW = ("def control(self, config, params, state, meas, model):\n"
            "    w = model.xd_dot + params.gains.kp * (model.xd - meas.x)\n"
            "    return model.krhat * jnp.linalg.solve(model.jhat, w), (), {}")


def write_controller(folder, name, body, head=HEAD):
    path = folder / f"{name}.py"
    path.write_text(head + "\nclass C(Base):\n" + textwrap.indent(body, "    ") + "\n")
    return f"{path}:C"


@pytest.fixture(scope="module")
def plugins(tmp_path_factory):
    """One file per malformed controller, plus good ones and broken files."""
    folder = tmp_path_factory.mktemp("plugins")
    specs = {name: write_controller(folder, name, body)
             for name, (body, _) in CONTROLLERS.items()}
    specs["good"] = write_controller(folder, "good", GOOD_LAW)
    (folder / "syntax.py").write_text(HEAD + "\nclass C(Base)\n    pass\n")
    specs["syntax"] = f"{folder / 'syntax.py'}:C"
    (folder / "bad_import.py").write_text("import numpy\nimport no_such_helper_module\n")
    specs["bad_import"] = f"{folder / 'bad_import.py'}:C"
    specs["ctor"] = write_controller(folder, "ctor", GOOD_LAW + "\ndef __init__(self):\n"
                                     "    raise RuntimeError('licence server down')")
    # a plug-in importing a helper module beside it (its folder becomes importable)
    (folder / "pd_helpers.py").write_text("def gain():\n    return 42.0\n")
    specs["sibling"] = write_controller(
        folder, "sibling", GOOD_LAW.replace("params.gains.kp", "pd_helpers.gain()"),
        head="import pd_helpers\n" + HEAD)
    return folder, specs


def check_one_line(err: str, *parts):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for p in parts:
        assert p in lines[0], (p, lines[0])
    return lines[0]


def validate_error(spec, **kw):
    cfg = jaxvcs.Config(controller=spec, horizon=1.0)
    with pytest.raises(InputError) as e:
        jaxvcs.validate(jaxvcs.paper_params(cfg, **kw), cfg)
    return str(e.value)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
@pytest.mark.slow
def test_malformed_controller_one_line_naming_piece_and_field(plugins, name):
    folder, specs = plugins
    msg = validate_error(specs[name])
    check_one_line(msg, f"controller {folder / name}.py:C", CONTROLLERS[name][1])


def test_good_plugin_passes_and_its_sibling_module_is_importable(plugins):
    _, specs = plugins
    for name in ("good", "sibling"):
        cfg = jaxvcs.Config(controller=specs[name], horizon=1.0)
        jaxvcs.validate(jaxvcs.paper_params(cfg), cfg)


@pytest.mark.parametrize("name, expect", [
    ("syntax", "has a syntax error ("),
    ("bad_import", "failed at line 2: ModuleNotFoundError: No module named "
                   "'no_such_helper_module'"),
    ("ctor", "C() raised RuntimeError: licence server down"),
])
def test_broken_plugin_file_is_one_line(plugins, name, expect):
    _, specs = plugins
    with pytest.raises(ValueError) as e:
        jaxvcs.Config(controller=specs[name])
    check_one_line(str(e.value), repr(specs[name]), expect)


# ----------------------------------------------------------------------------- trajectories

TASKS = textwrap.dedent('''
    from typing import NamedTuple
    import jax, jax.numpy as jnp

    class Plain:                       # not a pytree
        def __init__(self):
            self.c = jnp.asarray([0.75, 0.75, 0.0])
        def evaluate(self, t):
            z = jnp.zeros(3)
            return self.c, z, z

    class Two(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75, 0.0])
        def evaluate(self, t):
            return self.c, jnp.zeros(3)

    class Flat(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75])
        def evaluate(self, t):
            return self.c, jnp.zeros(2), jnp.zeros(2)

    class Nan(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75, 0.0])
        def evaluate(self, t):
            return self.c, self.c / (t * 0.0), jnp.zeros(3)

    class Branchy(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75, 0.0])
        def evaluate(self, t):
            z = jnp.zeros(3)
            return (self.c if t < 1 else self.c + 0.01), z, z

    class Labelled(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75, 0.0])
        label: str = "circle"
        def evaluate(self, t):
            z = jnp.zeros(3)
            return self.c, z, z

    class NoEvaluate(NamedTuple):
        c: jax.Array = jnp.asarray([0.75, 0.75, 0.0])
''')

TASK_CASES = {
    "Plain": "is a plain class, not a pytree",
    "Two": "evaluate(t=0) returned a tuple of 2 items; it must return (xd, xd_dot, xd_ddot)",
    "Flat": "evaluate(t=0) xd has shape (2,); it must have shape (3,)",
    "Nan": "evaluate(t=0) xd_dot = [inf, inf, nan]; it must be finite",
    "Branchy": "evaluate(t) cannot be traced by JAX",
    "Labelled": "field label = 'circle' (str): a trajectory's fields must be numbers",
    "NoEvaluate": "a trajectory needs a method evaluate(t)",
}


@pytest.fixture(scope="module")
def task_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("tasks") / "paths.py"
    path.write_text(TASKS)
    return path


@pytest.mark.parametrize("cls", sorted(TASK_CASES))
def test_malformed_trajectory_one_line(task_file, cls):
    spec = f"{task_file}:{cls}"
    with pytest.raises(ValueError) as e:   # the loader checks the piece it loads
        jaxvcs.studies.loaders.load_task(spec)
    check_one_line(str(e.value), f"task {spec!r}", TASK_CASES[cls])
    if cls == "NoEvaluate":
        return
    obj = jaxvcs.studies.loaders.load_object(spec)()
    with pytest.raises(InputError) as e:   # and the API: paper_params / validate
        jaxvcs.paper_params(jaxvcs.Config(horizon=1.0), task=obj)
    check_one_line(str(e.value), f"task {task_file}:{cls}", TASK_CASES[cls])


def test_gains_overrides_are_checked(plugins):
    _, specs = plugins
    with pytest.raises(InputError, match=r"unknown gains \['kd'\] for controller .*its gains "
                                         r"are \['kp'\]"):
        jaxvcs.paper_gains(specs["good"], kd=1.0)
    with pytest.raises(InputError, match=r"gain kp = 'fast': must be a number"):
        jaxvcs.paper_gains(specs["good"], kp="fast")
    with pytest.raises(InputError, match=r"gain kp = nan: must be finite"):
        jaxvcs.paper_gains(specs["good"], kp=float("nan"))


# ----------------------------------------------------------------------------- commands

def run_cli(capsys, argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("name, expect", [
    ("v_too_long", "v_cmd has shape (4,); it must have shape (3,)"),
    ("state_dot_structure", "state_dot is an array of shape (3,)"),
    ("syntax", "has a syntax error"),
    ("bad_import", "ModuleNotFoundError"),
])
def test_montecarlo_with_a_malformed_plugin_exits_2_before_compiling(plugins, tmp_path,
                                                                     capsys, name, expect):
    _, specs = plugins
    out = tmp_path / "mc.json"
    code, stdout, err = run_cli(capsys, ["montecarlo", "--controller", specs[name], "--n", "2",
                                         "--horizon", "0.5", "--out", str(out)])
    assert code == 2, err
    # one line on stderr: no "compiling ..." line of jaxvcs.jobs.compile_cache came before it
    check_one_line(err, "jaxvcs montecarlo: error:", expect)
    assert not os.listdir(tmp_path)


def test_no_run_folder_is_left_by_bad_input(plugins, tmp_path, capsys, monkeypatch):
    _, specs = plugins
    monkeypatch.chdir(tmp_path)   # without --out a run writes into runs/<command>-<time>/
    code, _, err = run_cli(capsys, ["montecarlo", "--controller", specs["v_nan"], "--n", "2"])
    assert code == 2
    check_one_line(err, "v_cmd = [nan, nan, nan]")
    assert not os.path.exists("runs") or not os.listdir("runs")


def test_montecarlo_wrong_gains_names_for_a_plugin(plugins, tmp_path, capsys):
    _, specs = plugins
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"kd": 3.0}))
    code, _, err = run_cli(capsys, ["montecarlo", "--controller", specs["good"], "--gains",
                                    str(gains), "--n", "2", "--out", str(tmp_path / "r.json")])
    assert code == 2
    check_one_line(err, "unknown gains ['kd']", "its gains are ['kp']")
    assert not os.path.exists(tmp_path / "r.json")


def test_tune_with_a_malformed_plugin_exits_2(plugins, tmp_path, capsys):
    _, specs = plugins
    out = tmp_path / "t.json"
    code, _, err = run_cli(capsys, ["tune", "--controller", specs["v_nan"], "--train", "2",
                                    "--holdout", "2", "--steps", "1", "--bound", "none",
                                    "--horizon", "0.5", "--baseline", "none", "--out", str(out)])
    assert code == 2, err
    check_one_line(err, "jaxvcs tune: error:", "v_cmd = [nan, nan, nan]")
    assert not os.path.exists(out)


def test_montecarlo_task_plugin_plain_class(task_file, tmp_path, capsys):
    code, _, err = run_cli(capsys, ["montecarlo", "--task", f"{task_file}:Plain", "--n", "2",
                                    "--out", str(tmp_path / "r.json")])
    assert code == 2
    check_one_line(err, "is a plain class, not a pytree", "register_dataclass")


@pytest.mark.parametrize("name, expect", [("v_too_short", "v_cmd has shape (2,)"),
                                          ("syntax", "has a syntax error")])
@pytest.mark.slow
def test_real_command_line(plugins, tmp_path, name, expect):
    _, specs = plugins
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAXVCS_COMPILE_CACHE="off")
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, "-m", "jaxvcs", "montecarlo", "--controller",
                           specs[name], "--n", "2", "--out", str(out)], env=env,
                          capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert proc.returncode == 2, proc.stderr
    check_one_line(proc.stderr, expect)
    assert proc.stdout == "" and not out.exists()


def test_the_check_sees_what_the_closed_loop_passes_at_t0(plugins):
    """law_inputs (what the check calls the law with) equals the Measurement and Model the
    closed loop's right-hand side gives the law at t = 0, on a perturbed scenario."""
    from jaxvcs.sim.closed_loop import Continuous, derivatives
    from jaxvcs.sim.pieces import law_inputs
    _, specs = plugins
    cfg = jaxvcs.Config(controller=specs["good"], horizon=1.0)
    sc = jaxvcs.paper_scenario(jhat_scale=0.7, krhat_scale=0.85, km_scale=1.1,
                               link_scale=[1.02, 0.97, 1.0, 1.0], payload=2.0,
                               q0_offset=[0.01, -0.02, 0.003])
    p = jaxvcs.paper_params(cfg, scenario=sc)
    seen = []
    ctrl = jaxvcs.control.controllers.get(cfg.controller)
    law = type(ctrl).control
    try:   # record the (concrete, eager) inputs of the loop's call
        type(ctrl).control = lambda self, c, pp, s, m, mo: (seen.append((m, mo)),
                                                             law(self, c, pp, s, m, mo))[1]
        n = 3
        x0 = Continuous(q=p.q0 + sc.q0_offset, qd=jnp.zeros(n), ia=jnp.zeros(n), ctrl=(),
                        cf=jnp.zeros(()))
        derivatives(cfg, p, x0, jnp.zeros(()), jnp.zeros(n), None)
    finally:
        type(ctrl).control = law
    meas_loop, model_loop = seen[0]
    _, _, meas, model = law_inputs(p, cfg)
    for a, b in zip(tuple(meas) + tuple(model), tuple(meas_loop) + tuple(model_loop)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
