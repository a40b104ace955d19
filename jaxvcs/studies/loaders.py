"""Objects named on the command line: a plug-in ``module:Name`` / ``FILE.py:Name``, a task
(trajectory) file and a robot file. One-line ValueErrors name what is wrong.

Task file (TOML or JSON), one built-in trajectory kind with its numbers (m, s, rad/s)::

    kind = "figure_eight"          # circle | line | polyline | spline | lissajous | figure_eight
    center = [0.75, 0.75, 0.0]
    width = 0.2
    period = 6.0

  circle: center, radius, rate | line: start, end, duration[, start_time] |
  polyline, spline: points (m x 3), times (m) | lissajous: center, amplitude, frequency,
  phase | figure_eight: center, width, period[, height].

  Task space (docs/task_spaces.md): ``space = "planar" | "position" | "pose"`` (default
  position); planar takes ``plane = "xy" | "xz" | "yz"`` (default xy) and tracks those two
  coordinates of the path; pose needs an ``[orientation]`` table, ``kind = "held"`` with
  ``rotvec = [rx, ry, rz]`` (rad) or ``kind = "slerp"`` with ``rotvecs`` (k x 3, rad) and
  ``times`` (k, s). Examples: examples/tasks/planar2_circle.toml, ur5e_pose_circle.toml.

Robot file (TOML or JSON): the DH and inertial tables, optional motors and an IK start::

    name = "myarm"
    joint_types = ["revolute", "revolute", "prismatic"]
    gravity = [0.0, 0.0, -9.81]
    dh = [[theta, d, a, alpha], ...]        # standard DH, rad and m
    mass = [...]                            # kg
    com = [[x, y, z], ...]                  # m, in each link frame
    inertia = [[[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]], ...]  # kg m^2, about the COM
    q_guess = [...]                         # optional: inverse-kinematics start for q0
    [motors]                                # optional: scalars or one value per joint
    R = 1.26                                # Table 3 of the paper by default

``examples/robots/scara.toml`` and ``puma560.toml`` are the two robots shipped in
:mod:`jaxvcs.model.robots`, written this way. A robot may also be named: ``scara``, ``puma560``.

Robot from URDF (``FILE.urdf``, :mod:`jaxvcs.studies.urdf`): revolute, continuous, prismatic and
fixed joints, full inertials; its motors from a motors table (``--motors FILE``, or
``FILE.motors.toml`` beside it), the URDF's transmissions, or the documented sizing rule
(:mod:`jaxvcs.studies.urdf_motors`). Shipped: ``examples/robots/{planar2,ur5e,panda,puma560}.urdf``.
"""

from __future__ import annotations

import os

import numpy as np

from jaxvcs.core.plugins import load_object

TASK_KINDS = ("circle", "line", "polyline", "spline", "lissajous", "figure_eight")
ROBOT_NAMES = ("scara", "puma560")
# inverse-kinematics starts of the named robots (their branch): the SCARA's elbow
# theta2 > 0 as in the paper; the Puma's elbow-up, arm in front of the shoulder.
ROBOT_Q_GUESS = dict(scara=(-0.5, 1.8, -0.05), puma560=(0.3, -0.4, 0.9, 0.0, 0.0, 0.0))


def _vec(data, key, where, shape=None):
    if key not in data:
        raise ValueError(f"{where}: missing {key!r}")
    value = data[key]
    if isinstance(value, bool) or isinstance(value, str) or (
            isinstance(value, (list, tuple)) and _has_text_or_bool(value)):
        raise ValueError(f"{where}: {key} = {value!r} must be numbers")
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key} = {value!r} must be numbers") from None
    if shape is not None and v.shape != shape:
        raise ValueError(f"{where}: {key} has shape {v.shape}, must be {shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: {key} must be finite")
    return v


def _has_text_or_bool(value) -> bool:
    if isinstance(value, (list, tuple)):
        return any(_has_text_or_bool(v) for v in value)
    return isinstance(value, (bool, str)) or value is None


# Range rules of the task files' numbers: (test, what is allowed), by key; a vector's
# rule applies to every entry.
TASK_RULES = dict(radius=(lambda v: v > 0, "a number > 0 (m)"),
                  rate=(lambda v: v != 0, "a number != 0 (rad/s; negative: clockwise)"),
                  duration=(lambda v: v > 0, "a number > 0 (s)"),
                  start_time=(lambda v: v >= 0, "a number >= 0 (s)"),
                  width=(lambda v: v > 0, "a number > 0 (m)"),
                  height=(lambda v: v >= 0, "a number >= 0 (m)"),
                  period=(lambda v: v > 0, "a number > 0 (s)"),
                  amplitude=(lambda v: v >= 0, "numbers >= 0 (m)"),
                  frequency=(lambda v: v >= 0, "numbers >= 0 (rad/s)"),
                  times=(lambda v: v >= 0, "times >= 0 (s), increasing"))


def _ranged(data, key, where, shape=None, default=None):
    """_vec with the key's range rule of TASK_RULES (a missing key: default if given)."""
    if key not in data and default is not None:
        return np.asarray(default, float)
    v = _vec(data, key, where, shape)
    test, allowed = TASK_RULES[key]
    if not np.all(test(v)):
        raise ValueError(f"{where}: {key} = {v.tolist()} must be {allowed}")
    return v


TASK_SPACES = ("planar", "position", "pose")
ORIENTATION_KINDS = ("held", "slerp")


def task_from_table(data: dict, where: str = "task"):
    """A built-in trajectory from a table {[space,] kind, numbers[, orientation]} (see the
    module docstring): space ``position`` (the default) the 3-D path itself, ``planar``
    its (x, y) (:class:`jaxvcs.control.task_paths.Planar`), ``pose`` the path with the
    ``[orientation]`` table's orientation (:class:`jaxvcs.control.task_paths.Pose`).

    Ranges: radius, width, period, duration > 0; rate != 0; start_time, height,
    amplitude, frequency, times >= 0 (times increasing)."""
    from jaxvcs.control import task_paths
    data = dict(data)
    _check_task_keys(data, where)
    space = data.pop("space", "position")
    orientation = data.pop("orientation", None)
    plane = data.pop("plane", None)
    if plane is not None and space != "planar":
        raise ValueError(f"{where}: plane = {plane!r} needs space = \"planar\" (space is "
                         f"{space!r})")
    if plane is not None and plane not in task_paths.PLANES:
        raise ValueError(f"{where}: plane = {plane!r} must be one of "
                         f"{list(task_paths.PLANES)}")
    if space not in TASK_SPACES:
        raise ValueError(f"{where}: space = {space!r} must be one of {list(TASK_SPACES)}")
    if space != "pose" and orientation is not None:
        raise ValueError(f"{where}: an [orientation] table needs space = \"pose\" (space is "
                         f"{space!r})")
    path = path_from_table(data, where)
    if space == "planar":
        return task_paths.Planar(path, plane or "xy")
    if space == "pose":
        if not isinstance(orientation, dict):
            raise ValueError(f"{where}: space = \"pose\" needs an [orientation] table (kind = "
                             f"one of {list(ORIENTATION_KINDS)})")
        return task_paths.Pose(path, orientation_from_table(orientation,
                                                            f"{where} [orientation]"))
    return path


TASK_TABLE_KEYS = ("space", "plane", "orientation", "kind", "description")
KIND_KEYS = dict(circle=("center", "radius", "rate"),
                 line=("start", "end", "duration", "start_time"),
                 polyline=("points", "times"), spline=("points", "times"),
                 lissajous=("center", "amplitude", "frequency", "phase"),
                 figure_eight=("center", "width", "period", "height"))


def _check_task_keys(data: dict, where: str) -> None:
    """A task table's keys: a missing kind or an unknown (misspelled) key is named, with
    the keys that are allowed (those of the kind, when it is known, and the table's)."""
    kind = data.get("kind")
    if kind is None:
        every = sorted(set().union(*map(set, KIND_KEYS.values())) | set(TASK_TABLE_KEYS))
        unknown = sorted(set(data) - set(every))
        raise ValueError(f"{where}: no kind (one of {list(TASK_KINDS)})"
                         + (f"; unknown keys {unknown}, the keys are {every}"
                            if unknown else ""))
    if kind in KIND_KEYS:
        allowed = sorted(set(KIND_KEYS[kind]) | set(TASK_TABLE_KEYS))
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown} for kind {kind!r}; the keys "
                             f"are {allowed}")


def orientation_from_table(data: dict, where: str):
    """An orientation path from {kind, numbers}: ``held`` (rotvec (3,) rad) or ``slerp``
    (rotvecs (k, 3) rad, k >= 2, times (k,) s increasing, >= 0)."""
    from jaxvcs.control import task_paths
    from jaxvcs.core.host_arrays import host_array   # no compiled conversions
    kind = data.get("kind")
    if kind not in ORIENTATION_KINDS:
        raise ValueError(f"{where}: kind = {kind!r} must be one of {list(ORIENTATION_KINDS)}")
    keys = dict(held={"rotvec"}, slerp={"rotvecs", "times"})[kind]
    unknown = set(data) - keys - {"kind", "description"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)} for kind {kind!r}; its "
                         f"keys are {sorted(keys)}")
    if kind == "held":
        return task_paths.HeldOrientation(host_array(_vec(data, "rotvec", where, (3,))))
    rv, times = _vec(data, "rotvecs", where), _vec(data, "times", where)
    if rv.ndim != 2 or rv.shape[1] != 3 or rv.shape[0] < 2 or times.shape != rv.shape[:1]:
        raise ValueError(f"{where}: rotvecs must be (k, 3) with k >= 2 and times (k,); got "
                         f"{rv.shape} and {times.shape}")
    if not (np.all(np.diff(times) > 0) and np.all(times >= 0)):
        raise ValueError(f"{where}: times = {times.tolist()} must be >= 0 and increase")
    return task_paths.SlerpOrientation(rotvecs=host_array(rv), times=host_array(times))


def path_from_table(data: dict, where: str = "task"):
    """The 3-D path of a task table {kind, numbers} (:func:`task_from_table` without the
    space)."""
    from jaxvcs.control import reference as ref
    from jaxvcs.core.host_arrays import host_array   # no compiled conversions
    kind = data.get("kind")
    if kind not in TASK_KINDS:
        raise ValueError(f"{where}: kind = {kind!r} must be one of {list(TASK_KINDS)}")
    keys = dict(circle={"center", "radius", "rate"},
                line={"start", "end", "duration", "start_time"},
                polyline={"points", "times"}, spline={"points", "times"},
                lissajous={"center", "amplitude", "frequency", "phase"},
                figure_eight={"center", "width", "period", "height"})[kind]
    unknown = set(data) - keys - {"kind", "description"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)} for kind {kind!r}; "
                         f"its keys are {sorted(keys)}")
    if not isinstance(data.get("description", ""), str):
        raise ValueError(f"{where}: description = {data['description']!r} must be text")
    v = lambda k, shape=None: _vec(data, k, where, shape)
    r = lambda k, shape=(), default=None: _ranged(data, k, where, shape, default)
    if kind == "circle":
        return ref.Circle(center=host_array(v("center", (3,))),
                          radius=host_array(r("radius")), rate=host_array(r("rate")))
    if kind == "line":
        return ref.line(v("start", (3,)), v("end", (3,)), float(r("duration")),
                        float(r("start_time", default=0.0)))
    if kind in ("polyline", "spline"):
        pts, times = v("points"), v("times")
        if (pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2
                or times.shape != pts.shape[:1]):
            raise ValueError(f"{where}: points must be (m, 3) with m >= 2 and times (m,); got "
                             f"{pts.shape} and {times.shape}")
        if not np.all(np.diff(times) > 0):
            raise ValueError(f"{where}: times = {times.tolist()} must increase")
        r("times", times.shape)
        cls = ref.Polyline if kind == "polyline" else ref.Spline
        return cls(points=host_array(pts), times=host_array(times))
    if kind == "lissajous":
        return ref.Lissajous(center=host_array(v("center", (3,))),
                             amplitude=host_array(r("amplitude", (3,))),
                             frequency=host_array(r("frequency", (3,))),
                             phase=host_array(v("phase", (3,))))
    height = data.get("height")
    return ref.figure_eight(v("center", (3,)), float(r("width")), float(r("period")),
                            None if height is None else float(r("height")))


def load_task(spec: str):
    """A trajectory from a ``.toml`` / ``.json`` task file or a plug-in ``module:Name`` /
    ``FILE.py:Name`` (a trajectory object, a class built with no arguments, or a function
    t -> xd)."""
    from jaxvcs.control.reference import as_trajectory
    spec = str(spec)
    ext = os.path.splitext(spec)[1].lower()
    if ext not in ("", ".toml", ".json", ".py") and ":" not in spec:
        raise ValueError(f"task file {spec!r}: extension {ext!r} is not read: a task is a "
                         ".toml / .json file or a plug-in 'module:Name' / 'FILE.py:Name'")
    if ext in (".toml", ".json"):
        from jaxvcs.studies.scenarios import load_table
        return task_from_table(load_table(spec, what="task"), where=f"task file {spec!r}")
    obj = load_object(spec, what="task")
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as e:  # noqa: BLE001 - the user's constructor
            raise ValueError(f"task {spec!r}: {obj.__name__}() raised "
                             f"{type(e).__name__}: {e}") from None
    try:
        task = as_trajectory(obj)
    except TypeError as e:
        raise ValueError(f"task {spec!r}: {e}") from None
    from jaxvcs.sim.pieces import check_trajectory
    check_trajectory(task, where=f"task {spec!r}")
    return task


def robot_from_table(data: dict, where: str = "robot"):
    """(robot, motors, q_guess or None) from a robot table (see the module docstring)."""
    from jaxvcs.model.motor import make_motors
    from jaxvcs.model.robot import make_robot
    known = {"name", "joint_types", "gravity", "dh", "mass", "com", "inertia", "q_guess",
             "motors", "description"}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; the keys are "
                         f"{sorted(known)}")
    jt = data.get("joint_types")
    if not isinstance(jt, list) or not all(isinstance(j, str) for j in jt):
        raise ValueError(f"{where}: joint_types must be a list of 'revolute' | 'prismatic' | "
                         "'locked'")
    nl = len(jt)
    if nl == 0:
        raise ValueError(f"{where}: joint_types = []: a robot needs at least one joint")
    from jaxvcs.model.robot import MAX_LINKS
    if nl > MAX_LINKS:
        raise ValueError(f"{where}: joint_types has {nl} joints; a robot may have at most "
                         f"{MAX_LINKS} (the closed loop is unrolled per joint)")
    if not isinstance(data.get("name", "robot"), str):
        raise ValueError(f"{where}: name = {data['name']!r} must be text")
    try:
        robot = make_robot(dh=_vec(data, "dh", where, (nl, 4)),
                           mass=_vec(data, "mass", where, (nl,)),
                           com=_vec(data, "com", where, (nl, 3)),
                           inertia=_vec(data, "inertia", where, (nl, 3, 3)),
                           joint_types=tuple(jt),
                           gravity=tuple(_vec(data, "gravity", where, (3,)))
                           if "gravity" in data else (0.0, 0.0, -9.81),
                           name=str(data.get("name", "robot")))
    except ValueError as e:   # _vec's errors name the file already
        raise ValueError(str(e) if str(e).startswith(where) else f"{where}: {e}") from None
    motors_tab = data.get("motors", {})
    if not isinstance(motors_tab, dict):
        raise ValueError(f"{where}: [motors] must be a table")
    try:
        motors = make_motors(robot.n_dof, **motors_tab)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: [motors]: {e}") from None
    q_guess = None
    if "q_guess" in data:
        q_guess = _vec(data, "q_guess", where, (robot.n_dof,))
    return robot, motors, q_guess


def load_robot(spec: str, motors: str | None = None):
    """(robot, motors, q_guess) for a robot name (scara, puma560) or a robot file
    (.toml / .json tables, or .urdf). motors: a motors table file (TOML / JSON, see
    :mod:`jaxvcs.studies.urdf_motors`) replacing the robot's motors, for any robot."""
    robot, mot, q_guess, _ = load_robot_with_source(spec, motors)
    return robot, mot, q_guess


def load_robot_with_source(spec: str, motors: str | None = None):
    """:func:`load_robot` and where the motors came from: a dict ``kind`` (``"paper"``:
    Table 3 of the paper, ``"robot file"``: the robot file's [motors], ``"table"``: a
    motors table, ``"sizing rule"``: :mod:`jaxvcs.studies.urdf_motors`' rule), ``path``
    (the file, None for the paper's and the rule's) and ``rule_fields`` (the constants the
    sizing rule gave: [] when none)."""
    from jaxvcs.model.motor import make_motors
    spec = str(spec)
    if os.path.splitext(spec)[1].lower() == ".urdf":
        from jaxvcs.studies.urdf import robot_from_urdf
        from jaxvcs.studies.urdf_motors import motors_for
        robot, info = robot_from_urdf(spec)
        mot, q_guess, source = motors_for(robot, info, spec, motors, with_detail=True)
        if q_guess is None:   # the middle of the joint ranges (0 where unlimited)
            lo, hi = np.asarray(robot.limits.lower), np.asarray(robot.limits.upper)
            q_guess = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        return robot, mot, q_guess, source
    robot, mot, q_guess = _load_robot_tables(spec)
    source = dict(kind="paper" if spec in ROBOT_NAMES else "robot file",
                  path=None if spec in ROBOT_NAMES else spec, rule_fields=[])
    if motors is not None:
        from jaxvcs.studies.urdf_motors import read_table
        names = robot.joint_names or tuple(f"joint{i + 1}" for i in range(robot.n_dof))
        table = read_table(motors, names)
        where = table.pop("where")
        guess = table.pop("q_guess", None)
        table.pop("joints", None)
        table.pop("description", None)
        from jaxvcs.studies.urdf_motors import check_numbers
        check_numbers(table, robot.n_dof, where)
        try:
            mot = make_motors(robot.n_dof, **{**{k: np.asarray(v) for k, v in
                                                 mot._asdict().items()}, **table})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None
        if guess is not None:
            q_guess = _vec(dict(q_guess=guess), "q_guess", where, (robot.n_dof,))
        source = dict(kind="table", path=str(motors), rule_fields=[])
    return robot, mot, q_guess, source


def _load_robot_tables(spec: str):
    from jaxvcs.model.motor import make_motors
    if spec in ROBOT_NAMES:
        from jaxvcs.model import robots
        robot = getattr(robots, spec)()
        return robot, make_motors(robot.n_dof), np.asarray(ROBOT_Q_GUESS[spec], float)
    if os.path.splitext(spec)[1].lower() in (".toml", ".json"):
        from jaxvcs.studies.scenarios import load_table
        return robot_from_table(load_table(spec, what="robot"), where=f"robot file {spec!r}")
    ext = os.path.splitext(spec)[1]
    raise ValueError(f"robot {spec!r}: " + (f"extension {ext!r} is not read; " if ext else "")
                     + f"a robot is a name {list(ROBOT_NAMES)}, a .toml / .json robot file "
                     "or a .urdf file")
