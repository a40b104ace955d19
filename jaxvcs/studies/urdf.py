"""A robot from a URDF file: a serial chain of revolute, continuous and prismatic joints.

Parser: ``urdf_parser_py``, the ROS project's own Python reader of the format (ros/
urdf_parser_py, the Python side of urdfdom). It reads the XML into link / joint /
transmission objects and nothing more; it needs only the standard library's ElementTree,
lxml and PyYAML. The alternatives were weighed: yourdfpy reads the same elements but pulls
in trimesh[easy] (shapely, rtree, embreex, manifold3d, httpx, ...) for meshes we never
load; Pinocchio's and MuJoCo's readers are compiled engines that jaxvcs keeps as test-only
references (the tests load the same files with both and compare). No XML is parsed by hand
here: this module only checks what the parser returns and turns it into frames.

What is read, in SI units as the URDF has them:

* ``<joint type="revolute|continuous|prismatic|fixed">`` with ``<origin xyz rpy>`` (the
  fixed transform parent -> joint, rpy = roll-pitch-yaw about fixed x, y, z, i.e.
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``), ``<axis xyz>`` (normalized; default (1, 0, 0)) and
  ``<limit lower upper velocity effort>`` (kept in :class:`jaxvcs.model.robot.JointLimits`; a
  continuous joint has no position limit). A joint's variable q is the rotation about
  (translation along) its axis in the joint frame, as in URDF, Pinocchio and MuJoCo.
* Fixed joints are merged into their parent: the child's inertia is added to the moving
  link it rides on (parallel-axis theorem), and the chain's tip is the link at the end of
  the fixed joints after the last moving one (the task point X is its origin).
* ``<inertial>``: ``<origin xyz rpy>`` of the inertia frame in the link frame, ``<mass>``
  and the full ``<inertia ixx ixy ixz iyy iyz izz>`` about the centre of mass in the
  inertia frame's axes.
* ``<transmission>``: each actuator's ``<mechanicalReduction>`` N (motor turns per joint
  turn), read by :func:`transmission_reductions` for the gear ratio r = 1 / N.

The moving joints must form one chain from the root link (branches of fixed joints only,
e.g. a camera, are merged like any fixed link). Refused, with one line naming the element:
floating and planar joints, mimic joints, a joint whose parent or child is not a link, a
link with two parents, a cycle, a zero axis, a moving link without ``<inertial>``, a
negative mass, an inertia tensor that is not positive semi-definite or breaks the
triangle inequality, and any NaN / infinite number.

The frames become :mod:`jaxvcs.model.robot`'s general form: frame k is joint k's frame rotated
so that its z axis is the joint axis (``A_k``, a rotation taking z to the axis), so joint k
moves about / along z_k as in DH, and ``F_k = A_k^T T_{k+1} A_{k+1}`` is the fixed part
from joint k to joint k+1 (to the tip for the last joint).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from jaxvcs.core.errors import InputError

MOVING = ("revolute", "continuous", "prismatic")
SUPPORTED = MOVING + ("fixed",)
MAX_BYTES = 4_000_000    # a serial arm's URDF is kilobytes (meshes are separate files)
MAX_ELEMENTS = 1000      # links or joints: jaxvcs reads one serial arm, not a scene
QUOTE = 200              # characters of a file's text a message quotes at most
# the numeric attributes a URDF has, by element: (attribute, how many numbers; None: any)
NUMBERS = dict(origin=(("xyz", 3), ("rpy", 3)), axis=(("xyz", 3),),
               limit=(("lower", 1), ("upper", 1), ("velocity", 1), ("effort", 1)),
               mass=(("value", 1),),
               inertia=tuple((k, 1) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")),
               dynamics=(("damping", 1), ("friction", 1)))


def quoted(text, limit: int = QUOTE) -> str:
    """text cut to limit characters (a message quotes a file, never all of a large one)."""
    text = str(text)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def _owner(parents: dict, element) -> str:
    """'joint 'j1' <origin>': the named link / joint / transmission an element is in."""
    node, chain = element, [element.tag]
    while node in parents:
        node = parents[node]
        if node.tag in ("link", "joint", "transmission") and node.get("name") is not None:
            return f"{node.tag} {quoted(node.get('name'), 60)!r} <" + "><".join(
                reversed(chain)) + ">"
        chain.append(node.tag)
    return "<" + "><".join(reversed(chain)) + ">"


def _check_text(where: str, text: str) -> None:
    """Unexpanded xacro is refused by name (the parser would report a bad number or an
    unknown tag far from the cause)."""
    import re
    hit = re.search(r"<\s*xacro:|\$\{|\$\(", text)
    if hit:
        line = text.count("\n", 0, hit.start()) + 1
        snippet = quoted(text[hit.start():].split("\n", 1)[0].strip(), 60)
        raise InputError(f"{where}: unexpanded xacro at line {line} ({snippet!r}): expand it "
                         "with xacro first (xacro FILE.urdf.xacro > FILE.urdf)")


def _check_elements(where: str, root) -> None:
    """Structure the parser reports poorly, checked on the XML tree: duplicate link /
    joint names, too many elements, and every numeric attribute a list of the right
    count of plain numbers (SI units, none written)."""
    for tag in ("link", "joint"):
        found = root.findall(tag)
        if len(found) > MAX_ELEMENTS:
            raise InputError(f"{where}: {len(found)} <{tag}> elements: jaxvcs reads one "
                             f"serial arm (at most {MAX_ELEMENTS} links and joints)")
        seen = set()
        for element in found:
            name = element.get("name")
            if name in seen:
                raise InputError(f"{where}: {tag} {quoted(name, 60)!r} is defined twice "
                                 f"(each {tag} needs its own name)")
            seen.add(name)
    parents = {c: p for p in root.iter() for c in p}
    for element in root.iter():
        if element.tag == "mechanicalReduction":
            try:
                float((element.text or "").strip())
            except ValueError:
                raise InputError(f"{where}: {_owner(parents, element)} = "
                                 f"{quoted((element.text or '').strip(), 60)!r} is not a "
                                 "number (motor turns per joint turn)") from None
        for attr, count in NUMBERS.get(element.tag, ()):
            text = element.get(attr)
            if text is None:
                continue
            parts = text.split()
            for part in parts:
                try:
                    float(part)
                except ValueError:
                    raise InputError(f"{where}: {_owner(parents, element)} {attr}="
                                     f"{quoted(text, 60)!r}: {quoted(part, 30)!r} is not a "
                                     "number (URDF numbers are SI, written without "
                                     "units)") from None
            if len(parts) != count:
                raise InputError(f"{where}: {_owner(parents, element)} {attr}="
                                 f"{quoted(text, 60)!r} has {len(parts)} numbers, must have "
                                 f"{count}")


class UrdfInfo(NamedTuple):
    """What a URDF says beyond the rigid-body tables.

    joint_names: the n_dof moving joints, base to tip. link_names: the moving links.
    tip_link: the link whose origin is the task point. reductions: (n_dof,) the
    transmissions' mechanicalReduction N per joint (NaN where none). root_link: the base.
    """

    joint_names: tuple
    link_names: tuple
    tip_link: str
    root_link: str
    reductions: np.ndarray


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (rad) -> rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def align_z(axis: np.ndarray) -> np.ndarray:
    """A rotation A with A e_z = axis (unit): identity for +z, a half turn about x for -z;
    else the shortest rotation (Rodrigues) for an axis with z >= 0, and that of the axis
    turned by a half turn about x, followed by that turn, for z < 0."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(axis @ z)
    if np.allclose(axis, z, rtol=0, atol=1e-15):
        return np.eye(3)
    flip = np.diag([1.0, -1.0, -1.0])   # a half turn about x
    if c < 0:   # Rodrigues loses accuracy near -z: turn the axis to the upper half first
        return flip @ align_z(flip @ axis)
    v = np.cross(z, axis)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


class _Parsed(NamedTuple):
    robot: object     # urdf_parser_py Robot
    where: str


def _parse(path: str) -> _Parsed:
    where = f"URDF {quoted(path, 120)!r}"
    if not os.path.isfile(path):
        raise InputError(f"{where}: no such file")
    size = os.path.getsize(path)
    if size > MAX_BYTES:
        raise InputError(f"{where}: {size} bytes: a URDF of a serial arm is far smaller; "
                         f"jaxvcs reads files up to {MAX_BYTES} bytes")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{where}: cannot read it ({e})") from None
    from xml.etree import ElementTree

    from urdf_parser_py import urdf as up
    from urdf_parser_py.xml_reflection import core
    _check_text(where, text)
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as e:
        raise InputError(f"{where}: not XML ({quoted(e)})") from None
    if root.tag != "robot":
        raise InputError(f"{where}: the root element is <{quoted(root.tag, 60)}>, a URDF's "
                         "is <robot>")
    _check_elements(where, root)
    # the parser prints its warnings (unknown tags such as <gazebo>) to stderr: they are
    # not errors for jaxvcs, so they are kept out of the one-line report
    previous, core.on_error = core.on_error, (lambda message: None)
    try:
        robot = up.URDF.from_xml_string(text)
    except Exception as e:  # the parser raises bare Exceptions / AssertionErrors
        msg = " ".join(str(e).split())
        raise InputError(f"{where}: not a valid URDF ({quoted(msg)})") from None
    finally:
        core.on_error = previous
    return _Parsed(robot, where)


def _finite(where: str, element: str, value, shape=None) -> np.ndarray:
    arr = np.asarray(value, float)
    if shape is not None and arr.shape != shape:
        raise InputError(f"{where}: {element} = {np.asarray(value).tolist()} must have "
                         f"{shape[0] if shape else 1} numbers")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: {element} = {arr.tolist()} must be finite")
    return arr


def _pose(where: str, element: str, origin):
    """(R, p) of an <origin> (identity when absent)."""
    if origin is None:
        return np.eye(3), np.zeros(3)
    xyz = _finite(where, f"{element} <origin xyz>", origin.xyz if origin.xyz is not None
                  else [0, 0, 0], (3,))
    rpy = _finite(where, f"{element} <origin rpy>", origin.rpy if origin.rpy is not None
                  else [0, 0, 0], (3,))
    return rpy_matrix(rpy), xyz


def _inertial(where: str, link):
    """(mass, com (3,), inertia about com (3,3)) of a link in its own frame, or None."""
    inertial = link.inertial
    name = f"link {link.name!r}"
    if inertial is None:
        return None
    mass = float(_finite(where, f"{name} <inertial><mass value>", inertial.mass, ()))
    if mass < 0:
        raise InputError(f"{where}: {name} <inertial><mass value=\"{mass}\">: a mass must "
                         "be >= 0 kg")
    rot, com = _pose(where, f"{name} <inertial>", inertial.origin)
    tensor = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(
        inertial.inertia.to_matrix(), float)
    _finite(where, f"{name} <inertial><inertia>", tensor)
    principal = np.linalg.eigvalsh(tensor)
    scale = max(float(np.abs(principal).max()), 1e-300)
    tol = 1e-9 * scale
    a, b, c = principal
    if principal.min() < -tol or a + b < c - tol:
        raise InputError(f"{where}: {name} <inertial><inertia> has principal moments "
                         f"{principal.tolist()}: an inertia tensor must be positive "
                         "semi-definite with I1 + I2 >= I3 (triangle inequality)")
    if mass == 0 and np.any(tensor != 0):
        raise InputError(f"{where}: {name} <inertial>: mass 0 with a nonzero inertia")
    return mass, com, rot @ tensor @ rot.T


def _combine(bodies):
    """Sum of rigid bodies [(m, c, I about c)] in one frame -> (m, c, I about c)."""
    m = sum(b[0] for b in bodies)
    if m == 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(b[0] * b[1] for b in bodies) / m
    inertia = np.zeros((3, 3))
    for mi, ci, ii in bodies:
        r = ci - c
        inertia += ii + mi * (r @ r * np.eye(3) - np.outer(r, r))
    return m, c, inertia


def read_chain(path: str):
    """Parse and check a URDF; the serial chain as plain numbers.

    Returns a dict: joints (list of dicts name, type, R_o, p_o (origin in the parent
    moving body's frame), axis, limit), bodies (per moving joint: merged (m, c, I) in the
    child link's frame), tip (R, p) in the last body's frame, names, reductions.
    """
    parsed = _parse(str(path))
    rob, where = parsed.robot, parsed.where
    links = {}
    for link in rob.links:
        if link.name in links:
            raise InputError(f"{where}: link {link.name!r} is defined twice")
        links[link.name] = link
    if not links:
        raise InputError(f"{where}: no <link>")
    child_of = {}
    for joint in rob.joints:
        name = f"joint {joint.name!r}"
        if joint.type not in SUPPORTED:
            raise InputError(f"{where}: {name} has type {joint.type!r}: jaxvcs supports "
                             f"{list(SUPPORTED)} joints (a serial arm on a fixed base)")
        if joint.mimic is not None:
            raise InputError(f"{where}: {name} has <mimic joint={joint.mimic.joint!r}>: "
                             "mimic (coupled) joints are not supported")
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise InputError(f"{where}: {name} <{role} link={link!r}>: no <link> of "
                                 "that name")
        if joint.child in child_of:
            raise InputError(f"{where}: {name}: link {joint.child!r} is already the child "
                             f"of joint {child_of[joint.child].name!r} (a link has one "
                             "parent in a tree)")
        child_of[joint.child] = joint
    roots = [n for n in links if n not in child_of]
    if len(roots) != 1:
        if not roots:
            raise InputError(f"{where}: every link has a parent joint, so the joints form "
                             f"a cycle (e.g. through joint {rob.joints[0].name!r}); a URDF "
                             "is a tree with one root link")
        raise InputError(f"{where}: {len(roots)} root links {quoted(roots)} (links with no "
                         "parent joint): a URDF is one tree")
    root = roots[0]
    children = {n: [] for n in links}
    for joint in rob.joints:
        children[joint.parent].append(joint)
    # Walk the tree from the root: each link's moving body (-1: the base) and its pose
    # (R, p) in that body's frame. A link unreachable from the root sits on a cycle.
    body_of, pose_of = {root: -1}, {root: (np.eye(3), np.zeros(3))}
    moving = []   # per moving joint: dict
    order = [root]
    for link_name in order:
        b, (rb, pb) = body_of[link_name], pose_of[link_name]
        for joint in children[link_name]:
            name = f"joint {joint.name!r}"
            ro, po = _pose(where, name, joint.origin)
            r, p = rb @ ro, rb @ po + pb
            if joint.type == "fixed":
                body_of[joint.child], pose_of[joint.child] = b, (r, p)
            else:
                axis = _finite(where, f"{name} <axis xyz>", joint.axis if joint.axis
                               is not None else [1.0, 0.0, 0.0], (3,))
                norm = float(np.linalg.norm(axis))
                if norm < 1e-12:
                    raise InputError(f"{where}: {name} <axis xyz=\"{' '.join(map(str, axis))}"
                                     "\">: the axis must be a nonzero vector")
                if any(m["parent_body"] == b for m in moving):
                    other = next(m["name"] for m in moving if m["parent_body"] == b)
                    raise InputError(f"{where}: {name} and joint {other!r} both move on "
                                     f"the same link: jaxvcs needs a serial chain")
                if moving and b != len(moving) - 1:
                    raise InputError(f"{where}: {name} branches off the chain: jaxvcs "
                                     "needs one serial chain of moving joints")
                lim = joint.limit
                if joint.type == "continuous":
                    lower, upper = -np.inf, np.inf
                elif lim is None:
                    lower = upper = np.nan
                else:
                    lower, upper = lim.lower, lim.upper
                vel = np.inf if lim is None or lim.velocity is None else lim.velocity
                eff = np.inf if lim is None or lim.effort is None else lim.effort
                if lim is not None:
                    _finite(where, f"{name} <limit>", [v for v in (lim.lower, lim.upper,
                            lim.velocity, lim.effort) if v is not None])
                if joint.type != "continuous" and lim is not None and lower > upper:
                    raise InputError(f"{where}: {name} <limit lower=\"{lower:g}\" upper="
                                     f"\"{upper:g}\">: lower must be <= upper")
                if joint.type != "continuous" and lim is None:
                    raise InputError(f"{where}: {name} (type {joint.type!r}) has no <limit>"
                                     ": URDF requires lower, upper, effort and velocity")
                moving.append(dict(name=joint.name, type=joint.type, R_o=r, p_o=p,
                                   axis=axis / norm, parent_body=b, child=joint.child,
                                   limit=(float(lower), float(upper), float(vel),
                                          float(eff))))
                body_of[joint.child] = len(moving) - 1
                pose_of[joint.child] = (np.eye(3), np.zeros(3))
            order.append(joint.child)
    unreached = [n for n in links if n not in body_of]
    if unreached:
        raise InputError(f"{where}: links {quoted(unreached)} are not reachable from the root "
                         f"link {root!r}: their joints form a cycle")
    if not moving:
        raise InputError(f"{where}: no revolute, continuous or prismatic joint")
    # Inertials: moving links must have one; fixed children merge into their body.
    per_body = [[] for _ in moving]
    for link_name, link in links.items():
        b = body_of[link_name]
        inertial = _inertial(where, link)
        is_moving_link = b >= 0 and moving[b]["child"] == link_name
        if inertial is None:
            if is_moving_link:
                raise InputError(f"{where}: link {link_name!r} moves (child of joint "
                                 f"{moving[b]['name']!r}) but has no <inertial>")
            continue
        if b < 0:
            continue   # on the fixed base: never moves
        r, p = pose_of[link_name]
        m, c, inertia = inertial
        per_body[b].append((m, r @ c + p, r @ inertia @ r.T))
    bodies = [_combine(bs) for bs in per_body]
    for k, (m, _, _) in enumerate(bodies):
        if m <= 0:
            raise InputError(f"{where}: link {moving[k]['child']!r} (child of joint "
                             f"{moving[k]['name']!r}) has zero mass: a moving link must "
                             "have mass > 0")
    # Tip: follow fixed joints from the last moving link while the way is unique.
    tip = moving[-1]["child"]
    while True:
        fixed = [j for j in children[tip] if j.type == "fixed"]
        if len(fixed) != 1:
            break
        tip = fixed[0].child
    reductions = transmission_reductions(rob, [m["name"] for m in moving], where,
                                         all_joints=[j.name for j in rob.joints])
    return dict(joints=moving, bodies=bodies, tip=tip, tip_pose=pose_of[tip], root=root,
                name=rob.name or os.path.splitext(os.path.basename(str(path)))[0],
                reductions=reductions, where=where)


def transmission_reductions(rob, joint_names, where: str, all_joints=None) -> np.ndarray:
    """Per joint the <transmission>'s mechanicalReduction N (motor / joint), NaN where none.
    all_joints: every joint's name (moving and fixed): a transmission naming another is
    refused."""
    out = np.full(len(joint_names), np.nan)
    index = {n: i for i, n in enumerate(joint_names)}
    for tr in getattr(rob, "transmissions", []) or []:
        if hasattr(tr, "joints"):      # the new format: <joint name> and <actuator>
            joints = [j.name for j in tr.joints]
            values = [a.mechanicalReduction for a in tr.actuators]
        else:                          # the PR2 format
            joints, values = [tr.joint], [tr.mechanicalReduction]
        value = next((v for v in values if v is not None), None)
        if value is None:
            continue
        value = float(value)
        if not np.isfinite(value) or value == 0:
            raise InputError(f"{where}: transmission {tr.name!r} <mechanicalReduction> = "
                             f"{value}: must be a finite nonzero number")
        for j in joints:
            if all_joints is not None and j not in all_joints:
                raise InputError(f"{where}: transmission {quoted(tr.name, 60)!r} <joint "
                                 f"name={quoted(j, 60)!r}>: no <joint> of that name (the "
                                 f"moving joints are {list(joint_names)})")
            if j not in index:
                continue    # a fixed joint: nothing to drive
            out[index[j]] = abs(value)
    return out


def robot_from_urdf(path, dtype=None):
    """(:class:`jaxvcs.model.robot.Robot`, :class:`UrdfInfo`) of a URDF file (module docstring)."""
    from jaxvcs.model.robot import PRISMATIC, REVOLUTE, make_robot
    chain = read_chain(str(path))
    joints, bodies = chain["joints"], chain["bodies"]
    n = len(joints)
    align = [align_z(j["axis"]) for j in joints]
    # G_k: pose of frame k+1 (joint k+1's aligned frame, or the tip) in body k's frame.
    g = [(joints[k + 1]["R_o"] @ align[k + 1], joints[k + 1]["p_o"]) for k in range(n - 1)]
    g.append(chain["tip_pose"])
    fixed_rot = np.stack([align[k].T @ g[k][0] for k in range(n)])
    fixed_xyz = np.stack([align[k].T @ g[k][1] for k in range(n)])
    com, inertia, mass = [], [], []
    for k, (m, c, i_body) in enumerate(bodies):
        rg, pg = g[k]
        mass.append(m)
        com.append(rg.T @ (c - pg))
        inertia.append(rg.T @ i_body @ rg)
    types = tuple(PRISMATIC if j["type"] == "prismatic" else REVOLUTE for j in joints)
    lim = np.array([j["limit"] for j in joints]).T
    from jaxvcs.model.robot import JointLimits
    robot = make_robot(dh=np.zeros((n, 4)), mass=mass, com=com, inertia=inertia,
                       joint_types=types, gravity=(0.0, 0.0, -9.81), name=chain["name"],
                       dtype=dtype, fixed_rot=fixed_rot, fixed_xyz=fixed_xyz,
                       base_rot=joints[0]["R_o"] @ align[0], base_xyz=joints[0]["p_o"],
                       limits=JointLimits(*lim), joint_names=tuple(j["name"] for j in joints))
    info = UrdfInfo(joint_names=tuple(j["name"] for j in joints),
                    link_names=tuple(j["child"] for j in joints), tip_link=chain["tip"],
                    root_link=chain["root"], reductions=chain["reductions"])
    return robot, info
