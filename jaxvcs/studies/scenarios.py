"""Uncertainty scenarios and the distributions they are drawn from, as plain data.

A *scenario distribution* is a small mapping (a dict, or a JSON / TOML file) that gives,
for each :class:`~jaxvcs.sim.params.Scenario` field, one of

* a constant: ``0.8`` (vector fields take a scalar, broadcast, or a full list),
* ``{"uniform": [lo, hi]}``: independent uniform draws on [lo, hi],
* ``{"normal": [mean, std]}``: independent normal draws,

where ``lo``, ``hi``, ``mean``, ``std`` of a vector field (``link_scale``, ``q0_offset``) may
be scalars (broadcast) or lists of the field's length. A field left out keeps the base
scenario's value (by default the paper's Simulations 1-2: Jhat = 0.8 J, Krhat = 0.9 Kr,
exact plant, 1 V step disturbance at 4 s, no noise). Two more keys are allowed:
``seed`` (int >= 0, used when :func:`sample_scenarios` gets no seed) and
``description`` (text). The noise key of each scenario is drawn from the seed too.

Example (TOML)::

    seed = 1
    jhat_scale = {uniform = [0.6, 1.0]}
    payload = {uniform = [0.0, 5.0]}
    q0_offset = {normal = [0.0, [0.01, 0.01, 0.005]]}

Sampling is reproducible and *prefix-stable*: every field has its own NumPy stream
seeded by ``(seed, field index)`` (its place in :data:`jaxvcs.sim.scenario.FLAT`, the
numbering of the flat Scenario it replaced), so the first ``n`` scenarios of a batch of ``N > n``
equal the batch of ``n`` (a run can be extended or resumed chunk by chunk).

Rules checked (a ``ValueError`` names the field, the value and the rule): unknown field;
a spec that is not a number / list / one-key ``uniform`` or ``normal`` table; wrong vector
length; non-finite numbers; ``lo > hi``; ``std < 0``; a scale (``*_scale``) that is <= 0;
a negative payload, noise level, encoder count or disturbance onset; for the drive-train
fields (:mod:`jaxvcs.model.drive_train`) negative friction, a static friction below the Coulomb
level, a Stribeck or smoothing velocity, current limit or thermal time constant <= 0
(for a normal spec the drawn values are checked, since a normal can leave the allowed
range). The drive-train effects a sampled batch asks for (its
``drive_train.effects``, static) are those whose fields the distribution names
(:func:`jaxvcs.model.drive_train.effects_named`), with the base scenario's.
"""

from __future__ import annotations

import copy
import json
import os
from typing import Mapping

import numpy as np

import jax

from jaxvcs.model import drive_train
from jaxvcs.core.errors import InputError
from jaxvcs.model.drive_effects import (check_param, static_below_coulomb,
                                        static_below_coulomb_line)
from jaxvcs.sim.params import Scenario
from jaxvcs.sim.scenario import FLAT

FIELDS = tuple(f for f in FLAT if f != "key")
# each field's random stream: its place in FLAT (the flat Scenario's field order)
STREAMS = {name: i for i, name in enumerate(FLAT)}
SCALE_FIELDS = ("jhat_scale", "krhat_scale", "link_scale", "r_scale", "l_scale", "km_scale")
NONNEGATIVE_FIELDS = ("payload", "dist_onset", "noise_x", "noise_xd", "noise_ia",
                      "noise_ia_dot", "encoder_counts")
NOISE_FIELDS = ("noise_x", "noise_xd", "noise_ia", "noise_ia_dot")
META_KEYS = ("seed", "description")
KINDS = ("uniform", "normal")

# The paper's nominal case (docs/model.md, section 3), written out in float64.
PAPER_VALUES = dict(jhat_scale=0.8, krhat_scale=0.9, link_scale=1.0, r_scale=1.0,
                    l_scale=1.0, km_scale=1.0, payload=0.0, dist_amp=1.0, dist_onset=4.0,
                    q0_offset=0.0, noise_x=0.0, noise_xd=0.0, noise_ia=0.0, noise_ia_dot=0.0,
                    encoder_counts=0.0, **drive_train.DEFAULTS)

PRESETS: dict[str, dict] = {
    "paper": dict(
        description="Simulations 1-2: Jhat = 0.8 J, Krhat = 0.9 Kr, 1 V step at 4 s "
                    "(every scenario identical)",
        seed=0, jhat_scale=0.8, krhat_scale=0.9),
    "increased_uncertainty": dict(
        description="Figs. 9-10: Jhat = 0.5 J, Krhat = 0.25 Kr, 1 V step at 4 s "
                    "(every scenario identical)",
        seed=0, jhat_scale=0.5, krhat_scale=0.25),
    "robustness": dict(
        description="Broad robustness study: kinematic, actuator, motor-constant, payload, "
                    "disturbance and initial-position uncertainty",
        seed=0,
        jhat_scale={"uniform": [0.6, 1.0]},
        krhat_scale={"uniform": [0.7, 1.1]},
        link_scale={"uniform": [0.95, 1.05]},
        r_scale={"uniform": [0.8, 1.2]},
        l_scale={"uniform": [0.8, 1.2]},
        km_scale={"uniform": [0.8, 1.2]},
        payload={"uniform": [0.0, 5.0]},
        dist_amp={"uniform": [0.0, 2.0]},
        dist_onset={"uniform": [2.0, 5.0]},
        # theta1, theta2 (rad), d3 (m): a few mm at the end effector
        q0_offset={"uniform": [[-0.005, -0.005, -0.002], [0.005, 0.005, 0.002]]}),
    "paper_neighbourhood": dict(
        description="The paper's task with small uncertainty around its Simulation 2 case "
                    "(the setting of the tuning target: the paper's gains stay under 40 V)",
        seed=0,
        jhat_scale={"uniform": [0.75, 0.85]},
        krhat_scale={"uniform": [0.85, 0.95]},
        r_scale={"uniform": [0.95, 1.05]},
        l_scale={"uniform": [0.95, 1.05]},
        km_scale={"uniform": [0.95, 1.05]},
        payload={"uniform": [0.0, 0.5]},
        dist_amp={"uniform": [0.8, 1.2]}),
    # [issue 23] The Puma 560's published joint-1 friction (Coulomb ~25 N m, viscous ~6
    # N m s/rad at the link; static ~30 % above Coulomb) as the top of the range, on
    # the motor side (x r = 0.01: 0.25 N m), on every joint of the paper's SCARA, with a
    # driver current limit between 10 A and 30 A (stall current v_max / R = 32 A).
    "friction": dict(
        description="Drive-train friction up to the Puma-560-like level (Coulomb "
                    "0.05-0.25 N m, static 0.25-0.33 N m at the motor: 5-25 and 25-33 N m "
                    "at the link), smoothed Stribeck curve, driver current limit 10-30 A, "
                    "on the paper's Simulation 2 case",
        seed=0,
        fric_coulomb={"uniform": [0.05, 0.25]},
        fric_static={"uniform": [0.25, 0.33]},
        fric_stribeck={"uniform": [5.0, 20.0]},
        fric_smooth=1.0,
        current_limit={"uniform": [10.0, 30.0]}),
}


# The presets' per-joint fields, for any robot: {preset: {field: {joint type: amplitude}}}.
# The PRESETS above write them out for the paper's SCARA (revolute, revolute, prismatic);
# for another robot the field is built from its joint types, uniform in +-amplitude:
# 5 mrad per revolute joint and 2 mm per prismatic one, a few mm at the end effector.
PER_JOINT = {"robustness": {"q0_offset": {"revolute": 0.005, "prismatic": 0.002}}}
SCARA_JOINTS = ("revolute", "revolute", "prismatic")

# [issue 30] The presets' drive-train torques and currents are sized from each robot's
# motors: PRESETS write them for the SCARA's Table 3 motors (stall torque Km v_max / R =
# 8.25 N m, stall current v_max / R = 31.7 A, motor side), and another robot's joint i
# gets the SCARA's number times its own stall torque (fields in N m: friction, cogging) or
# stall current (fields in A: the current limit) over the SCARA's. The fractions of the
# stall values are thus the SCARA's (friction: Coulomb 0.6-3.0 %, static 3.0-4.0 % of the
# stall torque; current limit 31-94 % of the stall current, below it on every joint), and
# motors equal to Table 3 (the SCARA's, the DH Puma 560's) give PRESETS' numbers exactly
# (the ratio is 1.0). Velocities (Stribeck, smoothing: rad/s) are kept as written.
STALL_UNITS = ("N m", "A")


def stall_values(motors, n_dof: int) -> dict:
    """{"N m": stall torque Km v_max / R, "A": stall current v_max / R}, (n_dof,) float64
    arrays, of a Motors (None: Table 3's, make_motors' defaults); float32 numbers are
    widened through their shortest decimal (so Table 3 in float32 is Table 3)."""
    import inspect

    from jaxvcs.model.motor import make_motors
    if motors is None:
        defaults = inspect.signature(make_motors).parameters
        get = lambda k: np.full(n_dof, float(defaults[k].default))
    else:
        get = lambda k: np.broadcast_to(_widen(np.atleast_1d(np.asarray(getattr(motors, k)))),
                                        (n_dof,))
    km, v_max, r = get("Km"), get("v_max"), get("R")
    return {"N m": km * v_max / r, "A": v_max / r}


def size_for_motors(cfg: dict, motors, n_dof: int) -> dict:
    """cfg with its drive-train fields in N m / A scaled per joint by the robot's stall
    torque / current over Table 3's (STALL_UNITS); unchanged where the ratios are all 1."""
    ours, table3 = stall_values(motors, n_dof), stall_values(None, n_dof)
    ratio = {u: ours[u] / table3[u] for u in STALL_UNITS}
    fields = [f for f in cfg if drive_train.UNITS.get(f) in STALL_UNITS]
    if not any(np.any(ratio[drive_train.UNITS[f]] != 1.0) for f in fields):
        return cfg
    for f in fields:
        k = ratio[drive_train.UNITS[f]]
        scale = lambda v: (float(v) * k).tolist()   # the presets' numbers are scalars
        spec = cfg[f]
        cfg[f] = ({kind: [scale(v) for v in pair] for kind, pair in spec.items()}
                  if isinstance(spec, Mapping) else scale(spec))
    cfg["description"] = cfg.get("description", "") + (
        "; sized from this robot's motors: the fields in N m scaled by each joint's stall "
        "torque Km v_max / R, those in A by its stall current v_max / R, over the SCARA's "
        "(Table 3)")
    return cfg


def preset(name: str, n_dof: int = 3, joint_types=None, motors=None) -> dict:
    """A copy of the named preset distribution ("paper", "increased_uncertainty",
    "robustness", "paper_neighbourhood", "friction") for a robot with n_dof joints.

    joint_types: the robot's actuated joint types (``"revolute"`` / ``"prismatic"``,
    locked joints left out), which size the per-joint fields (PER_JOINT); default: the
    SCARA's for 3 joints, all revolute otherwise. motors: the robot's Motors, which size
    the drive-train torques and currents (:func:`size_for_motors`; None: Table 3's, as
    paper_params). For the SCARA the result is PRESETS.
    """
    if name not in PRESETS:
        raise InputError(f"scenario preset {name!r}: must be one of {sorted(PRESETS)}")
    cfg = copy.deepcopy(PRESETS[name])
    if joint_types is None:
        joint_types = SCARA_JOINTS if n_dof == 3 else ("revolute",) * n_dof
    joint_types = [j for j in joint_types if j != "locked"]
    if len(joint_types) != n_dof:
        raise InputError(f"scenario preset {name!r}: {len(joint_types)} joint types "
                         f"{joint_types} for {n_dof} joints")
    for field, amplitude in PER_JOINT.get(name, {}).items():
        a = [amplitude[j] for j in joint_types]
        cfg[field] = {"uniform": [[-v for v in a], a]}
    return size_for_motors(cfg, motors, n_dof)


def preset_names() -> str:
    """The presets as a ' | '-separated list, for help texts."""
    return " | ".join(PRESETS)


def load_scenario_config(source: str | os.PathLike | Mapping, n_links: int = 4,
                         n_dof: int = 3, joint_types=None, motors=None) -> dict:
    """A distribution from a preset name, a ``.json`` / ``.toml`` file or a mapping.

    joint_types, motors: the robot's actuated joint types and its Motors, which size a
    preset's per-joint fields and drive-train torques / currents (:func:`preset`). The
    result is validated (see the module docstring) but not sampled.
    """
    if isinstance(source, Mapping):
        cfg = copy.deepcopy(dict(source))
    elif str(source) in PRESETS:
        cfg = preset(str(source), n_dof, joint_types, motors)
    else:
        path = os.fspath(source)
        if not os.path.isfile(path):
            raise InputError(f"scenarios {path!r}: neither a preset {sorted(PRESETS)} "
                             "nor an existing .json / .toml file")
        cfg = load_table(path, what="scenarios")
    validate_config(cfg, n_links, n_dof)
    return cfg


def load_table(path: str, what: str = "config") -> dict:
    """Read a JSON or TOML file (by extension) into a dict, with one-line errors."""
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".json":
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
        elif ext == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:   # Python 3.10: the same parser, from PyPI
                import tomli as tomllib
            with open(path, "rb") as f:
                data = tomllib.load(f)
        else:
            raise InputError(f"{what} file {path!r}: extension {ext!r} must be .json or .toml")
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{what} file {path!r}: not valid JSON: {e}") from None
    except OSError as e:
        raise InputError(f"{what} file {path!r}: cannot be read: {e.strerror}") from None
    except Exception as e:  # tomllib.TOMLDecodeError
        if type(e).__name__ == "TOMLDecodeError":
            raise InputError(f"{what} file {path!r}: not valid TOML: {e}") from None
        raise
    if not isinstance(data, dict):
        raise InputError(f"{what} file {path!r}: the top level must be a table / object, "
                         f"got {type(data).__name__}")
    return data


def _field_shape(name: str, n_links: int, n_dof: int) -> tuple:
    if name in drive_train.FIELDS:   # per joint; a scalar is broadcast
        return (n_dof,)
    return {"link_scale": (n_links,), "q0_offset": (n_dof,)}.get(name, ())


def _as_array(name: str, what: str, value, shape: tuple) -> np.ndarray:
    """A number or a list as a float array broadcastable to shape, else ValueError."""
    if isinstance(value, bool) or not _is_numeric(value):
        raise InputError(f"scenario field {name}: {what} = {value!r} must be a number"
                         + (f" or a list of {shape[0]} numbers" if shape else ""))
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and (not shape or arr.shape != shape)):
        rule = f"a number or a list of {shape[0]} numbers" if shape else "a number"
        raise InputError(f"scenario field {name}: {what} = {value!r} must be {rule}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"scenario field {name}: {what} = {value!r} must be finite")
    return np.broadcast_to(arr, shape)


def _is_numeric(value) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float, np.integer, np.floating)):
        return True
    if isinstance(value, (list, tuple)):
        return len(value) > 0 and all(isinstance(v, (int, float, np.integer, np.floating))
                                      and not isinstance(v, bool) for v in value)
    return isinstance(value, np.ndarray) and value.dtype.kind in "fiu"


def _parse_spec(name: str, spec, shape: tuple):
    """('const', value) | ('uniform', lo, hi) | ('normal', mean, std), arrays of shape."""
    if isinstance(spec, Mapping):
        keys = list(spec)
        if len(keys) != 1 or keys[0] not in KINDS:
            raise InputError(f"scenario field {name}: {dict(spec)!r} must be a number, a list "
                             "or a table with exactly one key 'uniform' or 'normal'")
        kind = keys[0]
        pair = spec[kind]
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise InputError(f"scenario field {name}: {kind} = {pair!r} must be a pair "
                             + ("[lo, hi]" if kind == "uniform" else "[mean, std]"))
        if kind == "uniform":
            lo = _as_array(name, "uniform lo", pair[0], shape)
            hi = _as_array(name, "uniform hi", pair[1], shape)
            if np.any(lo > hi):
                raise InputError(f"scenario field {name}: uniform [lo, hi] = {list(pair)!r} "
                                 "needs lo <= hi")
            return ("uniform", lo, hi)
        mean = _as_array(name, "normal mean", pair[0], shape)
        std = _as_array(name, "normal std", pair[1], shape)
        if np.any(std < 0):
            raise InputError(f"scenario field {name}: normal [mean, std] = {list(pair)!r} "
                             "needs std >= 0")
        return ("normal", mean, std)
    return ("const", _as_array(name, "value", spec, shape))


def _check_range(name: str, values: np.ndarray, what: str) -> None:
    """The physical range rules (scales > 0, some fields >= 0) on given values."""
    if name in SCALE_FIELDS and np.any(values <= 0):
        raise InputError(f"scenario field {name}: {what} {float(np.min(values)):g} is <= 0; "
                         "a scale must be > 0")
    if name in NONNEGATIVE_FIELDS and np.any(values < 0):
        raise InputError(f"scenario field {name}: {what} {float(np.min(values)):g} is < 0; "
                         "it must be >= 0")
    if name in drive_train.FIELDS:   # the effect's own rule and unit
        check_param(drive_train.param(name), values, f"scenario field {name}: {what}")


def validate_config(cfg: Mapping, n_links: int = 4, n_dof: int = 3) -> None:
    """Raise ValueError (naming field, value and rule) if cfg is not a valid distribution."""
    if not isinstance(cfg, Mapping):
        raise InputError(f"scenario config must be a table / dict, got {type(cfg).__name__}")
    for key, spec in cfg.items():
        if key == "seed":
            if isinstance(spec, bool) or not isinstance(spec, (int, np.integer)) or spec < 0:
                raise InputError(f"scenario config seed = {spec!r}: must be an int >= 0")
            continue
        if key == "description":
            if not isinstance(spec, str):
                raise InputError(f"scenario config description = {spec!r}: must be text")
            continue
        if key == "key":
            raise InputError("scenario field key: the noise keys are drawn from the seed; "
                             "give 'seed' instead")
        if key not in FIELDS:
            raise InputError(f"scenario field {key!r} is unknown: known fields are "
                             f"{list(FIELDS)} (and {list(META_KEYS)})")
        parsed = _parse_spec(key, spec, _field_shape(key, n_links, n_dof))
        if parsed[0] == "const":
            _check_range(key, parsed[1], "value")
        elif parsed[0] == "uniform":
            _check_range(key, parsed[1], "uniform lo")
        elif key in SCALE_FIELDS:
            _check_range(key, parsed[1], "normal mean")
    consts = {k: _parse_spec(k, cfg[k], _field_shape(k, n_links, n_dof))
              for k in ("fric_coulomb", "fric_static") if k in cfg}
    if (len(consts) == 2 and all(c[0] == "const" for c in consts.values())
            and static_below_coulomb(consts["fric_coulomb"][1],
                                     consts["fric_static"][1]) is not None):
        raise InputError(static_below_coulomb_line("scenario field ", cfg["fric_static"],
                                                   cfg["fric_coulomb"]))


def _widen(values: np.ndarray) -> np.ndarray:
    """float64 copy; a float32 base is widened through its shortest decimal (0.8f -> 0.8)."""
    values = np.asarray(values)
    if values.dtype == np.float32:
        return np.asarray([float(str(v)) for v in values.ravel()],
                          float).reshape(values.shape)
    return values.astype(float)


def _base_values(base: Scenario | None, n_links: int, n_dof: int) -> dict:
    if base is None:
        return {k: np.broadcast_to(np.asarray(v, float), _field_shape(k, n_links, n_dof))
                for k, v in PAPER_VALUES.items()}
    return {k: _widen(np.asarray(getattr(base, k))) for k in FIELDS}


def _physical_memory() -> int | None:
    """This machine's memory in bytes (None where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def check_table_size(n: int, n_links: int = 4, n_dof: int = 3) -> None:
    """InputError if n scenarios' table (float64 fields and keys) would take more than
    half of this machine's memory: refused at once instead of a MemoryError (or a swap
    storm) after the sampling starts."""
    per = 8 * sum(int(np.prod(_field_shape(f, n_links, n_dof))) for f in FIELDS) + 8
    total = _physical_memory()
    if total and n * per > total / 2:
        raise InputError(f"number of scenarios n = {n}: their table alone needs "
                         f"{n * per / 2 ** 30:.3g} GiB, more than half this machine's memory "
                         f"({total / 2 ** 30:.3g} GiB); run at most {int(total / 2 / per)}")


def sample_scenarios(config: Mapping | str, n: int, seed: int | None = None,
                     base: Scenario | None = None, joint_types=None,
                     motors=None) -> Scenario:
    """Draw n scenarios from a distribution.

    Args:
      config: a distribution mapping, a preset name or a file path (see module docs).
      n: number of scenarios (>= 1).
      seed: overrides the config's ``seed`` (default 0 when neither is given).
      base: the scenario whose values the fields left out keep (default: the paper's,
        ``paper_scenario()``, in float64). Its vector lengths decide those of
        ``link_scale`` and ``q0_offset``.
      joint_types: the robot's actuated joint types, for a preset's per-joint fields
        (:func:`preset`; default: the SCARA's for 3 joints, else all revolute).
      motors: the robot's Motors, for a preset's drive-train torques and currents
        (:func:`size_for_motors`; default: Table 3's, the SCARA's).

    Returns:
      A :class:`~jaxvcs.sim.params.Scenario` whose leaves are NumPy arrays with a leading
      batch axis n: float64 (cast to the simulation dtype by the caller, e.g.
      :func:`jaxvcs.studies.montecarlo.run_batch`) and ``key`` (n, 2) uint32.

    Example:
      >>> sc = sample_scenarios("robustness", 1024, seed=0)
      >>> sc.jhat_scale.shape
      (1024,)
    """
    n_links = 4 if base is None else int(np.shape(base.link_scale)[-1])
    n_dof = 3 if base is None else int(np.shape(base.q0_offset)[-1])
    cfg = load_scenario_config(config, n_links, n_dof, joint_types, motors)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"number of scenarios n = {n!r}: must be an int >= 1")
    check_table_size(n, n_links, n_dof)
    if seed is None:
        seed = int(cfg.get("seed", 0))
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed = {seed!r}: must be an int >= 0")
    values = _base_values(base, n_links, n_dof)
    out = {}
    for name in FIELDS:
        shape = _field_shape(name, n_links, n_dof)
        # stream = place in FLAT: a field added at its end leaves the others' draws
        rng = np.random.default_rng([int(seed), STREAMS[name]])
        if name not in cfg:
            out[name] = np.broadcast_to(values[name], (n,) + shape).copy()
            continue
        parsed = _parse_spec(name, cfg[name], shape)
        if parsed[0] == "const":
            draw = np.broadcast_to(parsed[1], (n,) + shape).copy()
        elif parsed[0] == "uniform":
            lo, hi = parsed[1], parsed[2]
            draw = lo + (hi - lo) * rng.random((n,) + shape)
        else:
            mean, std = parsed[1], parsed[2]
            draw = mean + std * rng.standard_normal((n,) + shape)
            _check_range(name, draw, f"normal {[float(m) for m in np.ravel(mean)]} "
                                     f"+- {[float(s) for s in np.ravel(std)]} drew")
        out[name] = draw.astype(float)
    low = static_below_coulomb(out["fric_coulomb"], out["fric_static"])
    if low is not None:
        i = low[0]
        raise InputError(static_below_coulomb_line(
            "scenario field ", out["fric_static"][i], out["fric_coulomb"][i],
            f" (scenario {i} drew them; give ranges that do not overlap)"))
    key_rng = np.random.default_rng([int(seed), STREAMS["key"]])
    out["key"] = key_rng.integers(0, 2 ** 32, size=(n, 2), dtype=np.uint32)
    asked = drive_train.effects_named(cfg)
    if base is not None:
        asked = drive_train.merged(asked, base.drive_train.effects)
    return Scenario.from_flat(out, effects=asked)


def has_noise(scenarios: Scenario) -> bool:
    """True if any scenario has a non-zero noise level (then Config(noise=True) is needed)."""
    return any(bool(np.any(np.asarray(getattr(scenarios, f)) != 0)) for f in NOISE_FIELDS)


def batch_size(scenarios: Scenario) -> int:
    return int(np.shape(scenarios.jhat_scale)[0])


def take(scenarios: Scenario, index) -> Scenario:
    """The scenarios at index (an int keeps no batch axis; a slice / array keeps it)."""
    return jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[index], scenarios)


def stack(scenarios: list[Scenario]) -> Scenario:
    """Stack single (unbatched) scenarios into a batch."""
    return jax.tree_util.tree_map(lambda *leaves: np.stack([np.asarray(x) for x in leaves]),
                                  *scenarios)


def to_columns(scenarios: Scenario) -> dict[str, list]:
    """{field: per-scenario values as (nested) lists} for a JSON results file."""
    return {f: np.asarray(v).tolist() for f, v in scenarios.flat().items()}


def describe(cfg: Mapping) -> str:
    """One line per field: 'jhat_scale  uniform [0.6, 1.0]'."""
    lines = []
    for name in FIELDS:
        if name in cfg:
            lines.append(f"{name:14s} {json.dumps(cfg[name])}")
    return "\n".join(lines)


__all__ = ["FIELDS", "PRESETS", "SCALE_FIELDS", "STREAMS", "batch_size", "check_table_size", "describe",
           "has_noise", "load_scenario_config", "load_table", "preset", "preset_names",
           "sample_scenarios", "size_for_motors", "stack", "stall_values", "take", "to_columns",
           "validate_config"]
