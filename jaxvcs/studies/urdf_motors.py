"""Motors for a URDF robot: a motors table beside the URDF, or a sizing rule.

A URDF describes the arm, not its drives. jaxvcs needs, per joint, the PMDC motor of the
paper's equation (12) and its gear (:class:`jaxvcs.model.motor.Motors`). In order:

1. A motors table (TOML or JSON), ``--motors FILE``; without the option, the file
   ``<name>.motors.toml`` beside ``<name>.urdf`` if there is one::

       joints = ["joint1", "joint2", ...]   # optional: checked against the URDF's order
       R = 1.26        # ohm          each key a scalar (all joints) or one value per joint
       L = 0.001       # H
       Km = 0.26       # N m / A
       Kb = 0.26       # V s / rad
       Jm = 0.0002     # kg m^2      rotor inertia
       Bm = 0.001      # N m s / rad viscous damping at the motor
       r = 0.01        # gear ratio q = r theta_motor (1 / N for an N:1 reduction)
       v_max = 40.0    # V
       q_guess = [...] # optional: the inverse-kinematics start (selects the IK branch)

   A key left out takes the sizing rule's value (below), so a table may give only what
   is known.
2. The URDF's ``<transmission>`` ``<mechanicalReduction>`` N, where present, gives the
   gear ratio r = 1 / N (a table's r wins).
3. The **sizing rule** (a rule, not data: it makes a plausible drive from the URDF's
   ``<limit effort velocity>`` so that a robot runs at all; real drives differ):

   * gear: N from the transmission, else N = W_MOTOR / velocity (the joint's top speed
     is the motor's top speed W_MOTOR = 314 rad/s, 3000 rpm); r = 1 / N;
   * voltage v_max = 48 V; back-emf Kb = 0.8 v_max / (N velocity) (80 % of the supply at
     top speed), Km = Kb (SI units, an ideal PMDC motor);
   * resistance R = 0.5 v_max / I_peak with I_peak = effort / (N Km) (the supply drives
     twice the current of the peak torque at stall);
   * L = 1 ms x R (electrical time constant 1 ms; the paper's is 0.8 ms);
   * Jm = 5 ms x Km Kb / R (mechanical time constant 5 ms; the paper's is 3.7 ms);
   * Bm = 0.02 Km Kb / R (the paper's Bm / (Km Kb / R) is 0.019).

   A joint without a finite positive effort and velocity cannot be sized: the error
   asks for a motors table.

Unequal gear ratios across joints (the rule's, when the velocity limits differ, or a
URDF's transmissions) make the joint-side reflected-inertia matrix of (10) unsymmetric
as :mod:`jaxvcs.sim.plant` writes it (row i scaled by r_i), while its acceleration solve is a
Cholesky one; until that solve takes the symmetric form, a shipped table gives every joint
one ratio (``examples/robots/panda.motors.toml``).
"""

from __future__ import annotations

import os

import numpy as np

from jaxvcs.core.errors import InputError

W_MOTOR = 314.0          # rad/s, the rule's motor top speed (3000 rpm)
V_SUPPLY = 48.0          # V
EMF_FRACTION = 0.8       # back-emf at top speed / supply
STALL_MARGIN = 2.0       # stall current / peak-torque current
TAU_ELECTRICAL = 1e-3    # s, L / R
TAU_MECHANICAL = 5e-3    # s, Jm R / (Km Kb)
DAMPING_FRACTION = 0.02  # Bm / (Km Kb / R)
FIELDS = ("R", "L", "Km", "Kb", "Jm", "Bm", "r", "v_max")


def sizing_rule(effort, velocity, reduction=None, joint_names=None, where="URDF") -> dict:
    """The rule's motor constants (module docstring) as a dict of (n,) arrays.

    effort (N m or N), velocity (rad/s or m/s): the URDF limits, (n,). reduction: (n,)
    mechanicalReduction N (NaN: none, use the speed rule).
    """
    effort, velocity = np.asarray(effort, float), np.asarray(velocity, float)
    n = effort.shape[0]
    names = joint_names or [f"joint {i}" for i in range(n)]
    for i in range(n):
        if not (np.isfinite(effort[i]) and effort[i] > 0 and np.isfinite(velocity[i])
                and velocity[i] > 0):
            raise InputError(f"{where}: joint {names[i]!r} <limit effort="
                             f"{effort[i]:g} velocity={velocity[i]:g}>: the motor sizing "
                             "rule needs a finite positive effort and velocity; give a "
                             "motors table (--motors FILE)")
    red = np.full(n, np.nan) if reduction is None else np.asarray(reduction, float)
    n_gear = np.where(np.isfinite(red), red, W_MOTOR / velocity)
    kb = EMF_FRACTION * V_SUPPLY / (n_gear * velocity)
    km = kb
    i_peak = effort / (n_gear * km)
    r_arm = V_SUPPLY / (STALL_MARGIN * i_peak)
    emf = km * kb / r_arm
    return dict(R=r_arm, L=TAU_ELECTRICAL * r_arm, Km=km, Kb=kb, Jm=TAU_MECHANICAL * emf,
                Bm=DAMPING_FRACTION * emf, r=1.0 / n_gear, v_max=np.full(n, V_SUPPLY))


def beside(urdf_path: str) -> str:
    """The motors table a URDF may have beside it: ``<stem>.motors.toml``."""
    return os.path.splitext(str(urdf_path))[0] + ".motors.toml"


def read_table(path: str, joint_names) -> dict:
    """A motors table (module docstring): its keys as given (scalars or lists)."""
    from jaxvcs.studies.scenarios import load_table
    where = f"motors file {str(path)!r}"
    data = load_table(str(path), what="motors")
    if "motors" in data and isinstance(data["motors"], dict):   # a [motors] table
        data = {**{k: v for k, v in data.items() if k != "motors"}, **data["motors"]}
    known = set(FIELDS) | {"joints", "q_guess", "description"}
    unknown = set(data) - known
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)}; the keys are "
                         f"{sorted(known)}")
    if "joints" in data and list(data["joints"]) != list(joint_names):
        raise InputError(f"{where}: joints = {data['joints']} must be the URDF's moving "
                         f"joints in chain order {list(joint_names)}")
    return {"where": where, **data}


def check_numbers(table: dict, n: int, where: str) -> None:
    """Each motor constant a table gives, checked as the user wrote it (before the sizing
    rule derives others from it, so an error names the field written, e.g. ``r``, and
    not a derived ``Km``): a number or n numbers, finite, in range (make_motors' rules)."""
    from jaxvcs.model.motor import make_motors
    for key in FIELDS:
        if key in table:
            try:
                make_motors(n, **{key: table[key]})
            except (TypeError, ValueError) as e:
                raise InputError(f"{where}: {e}") from None


def motors_for(robot, info, urdf_path: str, motors_path=None, dtype=None,
               with_detail: bool = False):
    """(Motors, q_guess or None, source) for a URDF robot: the table, the transmission
    and the sizing rule combined as the module docstring says. source names what was
    used (for the run's description); with_detail: source is a dict kind (``"table"`` or
    ``"sizing rule"``), path (the table or None), rule_fields (the constants the rule
    gave)."""
    from jaxvcs.model.motor import make_motors
    n = robot.n_dof
    path = motors_path if motors_path is not None else (
        beside(urdf_path) if os.path.isfile(beside(urdf_path)) else None)
    table = read_table(path, info.joint_names) if path is not None else {}
    where = table.pop("where", f"URDF {str(urdf_path)!r}")
    q_guess = table.pop("q_guess", None)
    table.pop("joints", None)
    table.pop("description", None)
    check_numbers(table, n, where)
    if q_guess is not None:
        from jaxvcs.model.motor import has_text
        if has_text(q_guess) or np.ndim(q_guess) != 1:
            raise InputError(f"{where}: q_guess = {q_guess!r} must be a list of {n} numbers "
                             "(rad or m, one per joint)")
    values = dict(table)
    missing = [k for k in FIELDS if k not in values]
    if "r" in missing and np.all(np.isfinite(info.reductions)):
        values["r"] = 1.0 / np.asarray(info.reductions)
        missing.remove("r")
    if missing:
        lim = robot.limits
        red = info.reductions
        if "r" in values:   # the rule sizes the motor for the gear actually used
            red = 1.0 / np.broadcast_to(np.asarray(values["r"], float), (n,))
        rule = sizing_rule(np.asarray(lim.effort), np.asarray(lim.velocity), red,
                           list(info.joint_names), where)
        for k in missing:
            values[k] = rule[k]
    try:
        motors = make_motors(n, dtype=dtype, **values)
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}: {e}") from None
    if q_guess is not None:
        q_guess = np.asarray(q_guess, float)
        if q_guess.shape != (n,) or not np.all(np.isfinite(q_guess)):
            raise InputError(f"{where}: q_guess must be {n} finite numbers (one per joint)")
    if with_detail:
        return motors, q_guess, dict(kind="table" if path is not None else "sizing rule",
                                     path=None if path is None else str(path),
                                     rule_fields=list(missing))
    source = ("table " + str(path)) if path is not None else "sizing rule"
    if path is not None and missing:
        source += f" (+ sizing rule for {missing})"
    return motors, q_guess, source
