"""Issue 30's "every bad input one line": a test per rule, each asserting one line that
names the file or argument, the field and what is allowed (InputError from the API;
exit 2 and nothing written from the command line), for URDFs, motors tables, task files,
the commands and the public API helpers.

No test here compiles a rollout: every check runs before compilation.
"""

import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.core.errors import InputError
from jaxvcs.studies import loaders, urdf
from jaxvcs.studies.urdf import robot_from_urdf
from one_line_checks import cli_error, one_line

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")
INERTIAL = ('<inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="1.0"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')
LIMIT = '<limit lower="-3" upper="3" velocity="2" effort="50"/>'


def arm(origin1="0 0 0.3", limit1=LIMIT, axis2="0 1 0", name2="j2", link2="l2", extra=""):
    """A three-joint arm with a few replaceable pieces."""
    return (f'<robot name="arm"><link name="base"/><link name="l1">{INERTIAL}</link>'
            f'<link name="{link2}">{INERTIAL}</link><link name="l3">{INERTIAL}</link>'
            f'<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
            f'<origin xyz="{origin1}" rpy="0 0 0"/><axis xyz="0 0 1"/>{limit1}</joint>'
            f'<joint name="{name2}" type="revolute"><parent link="l1"/><child link="l2"/>'
            f'<origin xyz="0.5 0 0"/><axis xyz="{axis2}"/>{LIMIT}</joint>'
            f'<joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>'
            f'<origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>{LIMIT}</joint>{extra}</robot>')


def transmission(joint, reduction="50"):
    return (f'<transmission name="t1"><type>transmission_interface/SimpleTransmission</type>'
            f'<joint name="{joint}"><hardwareInterface>EffortJointInterface'
            f'</hardwareInterface></joint><actuator name="m1"><mechanicalReduction>'
            f'{reduction}</mechanicalReduction></actuator></transmission>')


XACRO_NS = '<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">'

# ----------------------------------------------------------------------------- URDF

URDF_RULES = {
    "duplicate joint name": (arm(name2="j1"), "joint 'j1' is defined twice"),
    "duplicate link name": (arm(link2="l1"), "link 'l1' is defined twice"),
    "lower above upper": (arm(limit1='<limit lower="2" upper="-2" velocity="2" effort="5"/>'),
                          "joint 'j1' <limit lower=\"2\" upper=\"-2\">: lower must be <= upper"),
    "transmission of no joint": (arm(extra=transmission("jX")),
                                 "transmission 't1' <joint name='jX'>: no <joint> of that name"),
    "number with a unit": (arm(origin1="0 0 0.3m"),
                           "joint 'j1' <origin> xyz='0 0 0.3m': '0.3m' is not a number "
                           "(URDF numbers are SI, written without units)"),
    "vector too short": (arm(origin1="0 0"),
                         "joint 'j1' <origin> xyz='0 0' has 2 numbers, must have 3"),
    "axis too long": (arm(axis2="0 1 0 0"),
                      "joint 'j2' <axis> xyz='0 1 0 0' has 4 numbers, must have 3"),
    "inertial number with a unit": (
        arm().replace('<mass value="1.0"/>', '<mass value="1kg"/>', 1),
        "link 'l1' <inertial><mass> value='1kg': '1kg' is not a number"),
    "reduction not a number": (arm(extra=transmission("j1", "50:1")),
                               "transmission 't1' <actuator><mechanicalReduction> = '50:1' "
                               "is not a number"),
    "xacro tag": (arm(extra='<xacro:property name="h" value="1"/>').replace(
        '<robot name="arm">', XACRO_NS), "unexpanded xacro at line 1"),
    "xacro property": (arm(origin1="0 0 ${h}"), "unexpanded xacro at line 1 ('${h}"),
    "xacro substitution": (arm(extra='<link name="m"><visual><geometry><mesh filename="'
                                     '$(find arm)/m.stl"/></geometry></visual></link>'),
                           "unexpanded xacro at line 1 ('$(find arm)"),
    "too many links": (arm(extra="".join(f'<link name="x{i}"/>' for i in range(1001))),
                       "1005 <link> elements: jaxvcs reads one serial arm (at most 1000"),
}


@pytest.mark.parametrize("rule", sorted(URDF_RULES))
def test_urdf_rule(rule, tmp_path):
    text, expect = URDF_RULES[rule]
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        robot_from_urdf(str(path))
    one_line(e.value, f"URDF {str(path)!r}: ", expect)
    assert "xacro" not in str(e.value) or "expand it with xacro first" in str(e.value)


def test_urdf_rules_on_the_command_line(capsys, tmp_path):
    out = tmp_path / "mc.json"
    for rule in sorted(URDF_RULES):
        path = tmp_path / "bad.urdf"
        path.write_text(URDF_RULES[rule][0])
        cli_error(capsys, ["montecarlo", "--robot", str(path), "--n", "1", "--no-figure",
                           "--quiet", "--out", str(out)], "jaxvcs montecarlo: error: URDF",
                  URDF_RULES[rule][1])
        assert not out.exists(), rule


def test_a_large_urdf_is_refused_by_its_size(tmp_path, monkeypatch):
    path = tmp_path / "big.urdf"
    path.write_text(arm() + " " * 5000)
    monkeypatch.setattr(urdf, "MAX_BYTES", 4096)
    with pytest.raises(InputError) as e:
        robot_from_urdf(str(path))
    one_line(e.value, f"{os.path.getsize(path)} bytes", "up to 4096 bytes")
    monkeypatch.undo()   # the stated limit, 4 MB, reads it
    assert urdf.MAX_BYTES == 4_000_000 and robot_from_urdf(str(path))[0].n_dof == 3


def test_a_message_quotes_at_most_a_few_hundred_characters(tmp_path):
    long = "q" * 100_000
    for text in (arm(name2=long).replace('name="j3"', f'name="{long}"'),   # duplicate
                 arm(origin1="0 0 " + "7" * 50_000 + "m")):              # a bad number
        path = tmp_path / "long.urdf"
        path.write_text(text)
        with pytest.raises(InputError) as e:
            robot_from_urdf(str(path))
        one_line(e.value)
        assert len(str(e.value)) < 400, len(str(e.value))
    assert urdf.quoted("x" * 500).endswith("... (500 characters)")
    assert len(urdf.quoted("x" * 500)) < urdf.QUOTE + 30


def test_a_transmission_of_a_fixed_joint_is_still_fine(tmp_path):
    text = arm(extra=f'<link name="tool">{INERTIAL}</link><joint name="fix" type="fixed">'
                     '<parent link="l3"/><child link="tool"/></joint>' + transmission("fix"))
    path = tmp_path / "ok.urdf"
    path.write_text(text)
    robot, info = robot_from_urdf(str(path))
    assert robot.n_dof == 3 and np.all(np.isnan(info.reductions))


# ----------------------------------------------------------------------------- motors tables

@pytest.fixture()
def good_urdf(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(arm())
    return str(path)


MOTORS_RULES = {
    "string inside a list": ('R = [2.0, "2.0", 2.0]\n',
                             "motor R = [2.0, '2.0', 2.0]: must be a number or a list of 3"),
    "string q_guess": ('q_guess = "0 0 0"\n', "q_guess = '0 0 0' must be a list of 3 numbers"),
    "negative gear ratio": ("r = -0.01\n", "motor r = [-0.01, -0.01, -0.01]: must be > 0"),
    "zero gear ratio": ("r = 0.0\n", "motor r = [0.0, 0.0, 0.0]: must be > 0"),
    "wrong count": ("Km = [0.1, 0.1]\n", "motor Km has shape (2,): expected a scalar or (3,)"),
}


@pytest.mark.parametrize("rule", sorted(MOTORS_RULES))
def test_motors_table_rule_for_a_urdf(rule, good_urdf, tmp_path):
    text, expect = MOTORS_RULES[rule]
    table = tmp_path / "m.motors.toml"
    table.write_text(text)
    with pytest.raises(InputError) as e:
        loaders.load_robot(good_urdf, str(table))
    one_line(e.value, f"motors file {str(table)!r}: ", expect)
    if "gear ratio" in rule:   # the field written, never one the sizing rule derives
        assert "Km" not in str(e.value) and "Kb" not in str(e.value)


@pytest.mark.parametrize("rule", ["string inside a list", "negative gear ratio"])
def test_motors_table_rule_for_a_table_robot(rule, tmp_path, capsys):
    text, expect = MOTORS_RULES[rule]
    table = tmp_path / "m.toml"
    table.write_text(text)
    cli_error(capsys, ["montecarlo", "--motors", str(table), "--n", "1", "--no-figure",
                       "--out", str(tmp_path / "mc.json")], f"motors file {str(table)!r}",
              expect)


def test_make_motors_refuses_text_inside_a_list():
    with pytest.raises(InputError) as e:
        jaxvcs.make_motors(3, R=[2.0, "2.0", 2.0])
    one_line(e.value, "motor R = [2.0, '2.0', 2.0]: must be a number or a list of 3 numbers")
    with pytest.raises(InputError):
        jaxvcs.make_motors(3, Km=[0.2, None, 0.2])
    np.testing.assert_array_equal(jaxvcs.make_motors(3, R=[2.0, 2, 3.0]).R, [2.0, 2.0, 3.0])


# ----------------------------------------------------------------------------- task files

CIRCLE = dict(kind="circle", center=[0.75, 0.75, 0.0], radius=0.1, rate=1.0)
TASK_RULES = {
    "misspelled top-level key": (dict(CIRCLE, spaec="planar"),
                                 "unknown keys ['spaec'] for kind 'circle'; the keys are "
                                 "['center', 'description', 'kind', 'orientation', 'plane', "
                                 "'radius', 'rate', 'space']"),
    "misspelled kind": ({("knd" if k == "kind" else k): v for k, v in CIRCLE.items()},
                        "no kind (one of ['circle', 'line', 'polyline', 'spline', 'lissajous',"
                        " 'figure_eight']); unknown keys ['knd'], the keys are ['amplitude',"),
    "misspelled orientation": (dict(CIRCLE, space="pose", orientaton=dict(kind="held")),
                               "unknown keys ['orientaton'] for kind 'circle'"),
}


@pytest.mark.parametrize("rule", sorted(TASK_RULES))
def test_task_key_rule(rule):
    data, expect = TASK_RULES[rule]
    with pytest.raises(ValueError) as e:
        loaders.task_from_table(data, where="task file 't.toml'")
    one_line(e.value, "task file 't.toml': ", expect)


POSE = ('space = "pose"\nkind = "circle"\ncenter = [0.75, 0.75, 0.0]\nradius = 0.1\n'
        'rate = 1.0\n[orientation]\nkind = "held"\nrotvec = [0.0, 0.0, 0.0]\n')


@pytest.mark.parametrize("command", ["montecarlo", "tune"])
def test_a_pose_task_on_three_joints_is_one_line_in_every_command(command, tmp_path, capsys):
    task = tmp_path / "pose.toml"
    task.write_text(POSE)
    extra = ["--n", "1"] if command == "montecarlo" else ["--steps", "1"]
    cli_error(capsys, [command, "--task", str(task), "--horizon", "0.1", "--no-figure",
                       "--out", str(tmp_path / "r.json")] + extra,
              f"jaxvcs {command}: error: robot 'scara': n_dof = 3: a 6-D pose task")


# ----------------------------------------------------------------------------- commands

@pytest.mark.parametrize("option, what", [("--task", "task file"), ("--robot", "robot"),
                                          ("--scenarios", "scenarios file"),
                                          ("--motors", "motors file")])
def test_a_yaml_file_names_the_extensions_read(option, what, tmp_path, capsys):
    path = tmp_path / "x.yaml"
    path.write_text("kind: circle\n")
    err = cli_error(capsys, ["montecarlo", option, str(path), "--n", "1", "--no-figure",
                             "--out", str(tmp_path / "r.json")], f"{what} {str(path)!r}",
                    "extension '.yaml'")
    assert ".toml" in err and ".json" in err


@pytest.mark.parametrize("argv", [["--control-delay", "2"],
                                  ["--control-rate", "100", "--dt", "0.001",
                                   "--control-delay", "50", "--horizon", "0.1"],
                                  ["--control-rate", "100", "--dt", "0.001",
                                   "--control-delay", "1000"]])
def test_control_delay_errors_name_the_option(argv, tmp_path, capsys):
    cli_error(capsys, ["montecarlo", "--n", "1", "--no-figure", "--out",
                       str(tmp_path / "r.json")] + argv, "--control-delay")


@pytest.mark.parametrize("command", ["montecarlo", "tune"])
def test_a_robot_file_with_no_joints(command, tmp_path, capsys):
    path = tmp_path / "none.toml"
    path.write_text("joint_types = []\ndh = []\nmass = []\ncom = []\ninertia = []\n")
    extra = ["--n", "1"] if command == "montecarlo" else ["--steps", "1"]
    err = cli_error(capsys, [command, "--robot", str(path), "--no-figure", "--out",
                             str(tmp_path / "r.json")] + extra,
                    f"robot file {str(path)!r}: joint_types = []: a robot needs at least "
                    "one joint")
    assert err.count(str(path)) == 1   # the file named once


# ----------------------------------------------------------------------------- the API

@pytest.fixture(scope="module")
def plant():
    params = jaxvcs.paper_params(jaxvcs.Config())
    z = jnp.zeros(3)
    return params, z


DRIVE_RULES = {   # plant_state.drive -> the line
    "missing (lugre)": (("lugre",), (), "plant_state.drive is (): the drive train "
                                        "('lugre',) needs a jaxvcs.drive_train.DriveState"),
    "wrong length": (("lugre",), "z2", "plant_state.drive.z has shape (2,): the drive train "
                                      "('lugre',) needs shape (3,)"),
    "a bare array": (("thermal",), "array", "plant_state.drive is a ArrayImpl of shape (3,)"),
    "a tuple": (("lugre",), "tuple", "plant_state.drive is a tuple of shape (1, 3)"),
    "temp missing (thermal)": (("lugre", "thermal"), "z3", "plant_state.drive.temp has "
                                                         "shape (): the drive train"),
}


def _drive(kind):
    from jaxvcs.model.drive_train import DriveState
    return {(): (), "z2": DriveState(z=jnp.zeros(2)), "z3": DriveState(z=jnp.zeros(3)),
            "array": jnp.zeros(3), "tuple": (jnp.zeros(3),)}[kind]


@pytest.mark.parametrize("fn", ["plant_step", "measure", "plant_derivatives"])
@pytest.mark.parametrize("rule", sorted(DRIVE_RULES))
def test_drive_state_rule(plant, fn, rule):
    params, z = plant
    effects, drive, expect = DRIVE_RULES[rule]
    state = jaxvcs.PlantState(z, z, z, _drive(drive))
    call = dict(plant_step=lambda: jaxvcs.plant_step(params, state, z, 0.0, jaxvcs.Config(
                    drive_train=effects)),
                measure=lambda: jaxvcs.measure(params, state, z, 0.0, jaxvcs.Config(
                    drive_train=effects)),
                plant_derivatives=lambda: jaxvcs.plant_derivatives(params, state, z, 0.0,
                                                                   effects=effects))[fn]
    with pytest.raises(InputError) as e:
        call()
    one_line(e.value, f"{fn}: ", expect)


def test_the_right_drive_state_passes(plant):
    from jaxvcs.model.drive_train import initial
    params, z = plant
    for effects in ((), ("stribeck",), ("lugre",), ("lugre", "thermal")):
        state = jaxvcs.PlantState(z, z, z, initial(effects, 3, z.dtype))
        d = jaxvcs.plant_derivatives(params, state, z, 0.0, effects=effects)
        assert jnp.shape(d.q) == (3,)


@pytest.mark.parametrize("fn", ["geometric_jacobian", "jacobian", "forward_kinematics",
                                "link_frames"])
@pytest.mark.parametrize("q, shape", [(jnp.zeros(2), "(2,)"), (jnp.zeros(5), "(5,)"),
                                      (0.3, "()"), (jnp.zeros((3, 1)), "(3, 1)")])
def test_kinematics_q_shape(fn, q, shape):
    with pytest.raises(InputError) as e:
        getattr(jaxvcs, fn)(jaxvcs.scara(), q)
    one_line(e.value, f"jaxvcs.{fn}: q has shape {shape}; it must have shape (3,)")


def test_as_joint_frames_with_a_three_column_dh_table():
    robot = jaxvcs.scara()
    with pytest.raises(InputError) as e:
        jaxvcs.as_joint_frames(robot.replace(dh=robot.dh[:, :3]))
    one_line(e.value, "as_joint_frames: robot.dh has shape (4, 3); it must have shape (4, 4)")


@pytest.mark.parametrize("helper", ["initial", "check_scenario", "terms_sf", "driver_sf"])
@pytest.mark.parametrize("effects, expect", [
    ("lugre", "effects = 'lugre': must be a tuple of effects"),
    ("stribeck_lugre", "effects = 'stribeck_lugre': must be a tuple"),
    (("lugree",), "effects: unknown effect(s) ['lugree']")])
def test_drive_train_helpers_refuse_strings_and_unknown_effects(helper, effects, expect):
    from jaxvcs import drive_train
    sc = jaxvcs.paper_scenario()
    call = dict(initial=lambda: drive_train.initial(effects, 3, jnp.float64),
                check_scenario=lambda: drive_train.check_scenario(sc, effects),
                terms_sf=lambda: drive_train.terms_sf(effects, sc, {}, [], [], [], ()),
                driver_sf=lambda: drive_train.driver_sf(effects, sc, {}, [], [], []))[helper]
    with pytest.raises(InputError) as e:
        call()
    one_line(e.value, f"jaxvcs.drive_train.{helper}: ", expect)


@pytest.mark.parametrize("field, value, expect", [
    ("r_scale", jnp.ones(5), "scenario.r_scale = shape (5,): must have shape () or (3,)"),
    ("link_scale", jnp.ones(3), "scenario.link_scale = shape (3,): must have shape () or (4,)"),
    ("q0_offset", jnp.zeros((3, 1)), "scenario.q0_offset = shape (3, 1)"),
    ("fric_coulomb", jnp.zeros(2), "scenario.fric_coulomb = shape (2,)"),
    ("key", jnp.zeros(3, jnp.uint32), "scenario.key = shape (3,): must have shape (2,)")])
def test_validate_per_joint_field_shape(field, value, expect):
    params = jaxvcs.paper_params(jaxvcs.Config())
    bad = params._replace(scenario=params.scenario._replace(**{field: value}))
    with pytest.raises(InputError) as e:
        jaxvcs.validate(bad, jaxvcs.Config(), check_path=False)
    one_line(e.value, expect)


@pytest.mark.parametrize("fn, args", [
    ("solve", (jnp.eye(3) * (1 + 1j), jnp.ones(3))), ("inv", (jnp.eye(2) * 1j,)),
    ("det", (jnp.eye(4) + 0j,)), ("dpinv", (jnp.ones((3, 6)) * 1j,)),
    ("spectral_norm", (jnp.ones((3, 3)) + 1j,))])
def test_linalg_refuses_complex_input(fn, args):
    with pytest.raises(InputError) as e:
        getattr(jaxvcs.linalg, fn)(*args)
    one_line(e.value, f"jaxvcs.model.linalg.{fn}: a has dtype complex", "must be real")


def test_linalg_refuses_complex_b_and_a_damping_of_the_wrong_shape():
    with pytest.raises(InputError) as e:
        jaxvcs.linalg.solve(jnp.eye(3), jnp.ones(3) * 1j)
    one_line(e.value, "jaxvcs.model.linalg.solve: b has dtype complex")
    for damping in (jnp.ones(3), [0.1, 0.1]):
        with pytest.raises(InputError) as e:
            jaxvcs.linalg.dpinv(jnp.ones((3, 4)), damping=damping)
        one_line(e.value, "jaxvcs.model.linalg.dpinv: damping has shape", "must be a scalar")
    a = np.random.default_rng(0).normal(size=(3, 5))   # a scalar damping still works
    np.testing.assert_allclose(jaxvcs.linalg.dpinv(a, damping=0.0), np.linalg.pinv(a),
                               rtol=1e-10, atol=1e-12)
