"""One uncertainty scenario as sub-pytrees by concern, all traced.

A :class:`Scenario` holds

* ``knowledge`` (:class:`Knowledge`): what the law knows, Jhat = jhat_scale J_nominal(q),
  Krhat = krhat_scale Kr;
* ``plant`` (:class:`PlantScales`): how the true plant differs from the tables (link
  lengths, R, L, Km = Kb, a payload);
* ``disturbance`` (:class:`Disturbance`): the step disturbance phi;
* ``start`` (:class:`Start`): the initial joint offset;
* ``sensors`` (:class:`Sensors`): measurement noise, its PRNG key, encoder resolution;
* ``drive_train`` (:class:`~jaxvcs.model.drive_train.DriveTrain`): one typed effect per
  slot (friction, LuGre, current limit, cogging, heating) and, static, the effects the
  scenario asks for.

The scenario files and today's flat calls keep their flat names through one table,
:data:`FLAT` (flat name -> field path): ``Scenario(jhat_scale=..., dist_amp=...)`` (or
:meth:`Scenario.from_flat`), ``sc.dist_amp`` and ``sc._replace(dist_amp=...)`` read and
write ``sc.disturbance.amp``. FLAT's order is the order of the pytree's leaves and the
scenario sampler's random-stream numbers (jaxvcs.studies.scenarios), as the fields were
numbered when Scenario was one flat tuple, so sampled scenarios are bit-identical.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax

from jaxvcs.model.drive_effects import SLOTS
from jaxvcs.model.drive_train import DriveTrain, effects_named, field_path
from jaxvcs.model.drive_train import FIELDS as DRIVE_FIELDS
from jaxvcs.core.flat_args import positional_as_named


class Knowledge(NamedTuple):
    """What the law knows: its Jacobian is jhat_scale J_nominal(q), its K_r estimate
    krhat_scale Kr (dimensionless)."""

    jhat_scale: Any
    krhat_scale: Any


class PlantScales(NamedTuple):
    """The true plant against the tables: link_scale (n_links,) true link lengths
    a_i = link_scale_i table a_i (a kinematic error the law does not know); r_scale,
    l_scale, km_scale true R, L and Km = Kb relative to Table 3; payload a point mass at
    the end effector, kg."""

    link_scale: Any
    r_scale: Any
    l_scale: Any
    km_scale: Any
    payload: Any


class Disturbance(NamedTuple):
    """The step disturbance phi: amp (V) from onset (s) on."""

    amp: Any
    onset: Any


class Start(NamedTuple):
    """q0_offset: (n,) added to the initial joint position (rad or m)."""

    q0_offset: Any


class Sensors(NamedTuple):
    """noise_x (m), noise_xd (m/s), noise_ia (A), noise_ia_dot (A/s): standard deviations
    of white measurement noise, sampled once per integration step (Config.noise on);
    key: (2,) uint32 PRNG key data for that noise; encoder_counts: counts per motor
    revolution seen by the sampled-data controller (0: ideal encoders; the continuous
    loop's sensors are ideal, :func:`jaxvcs.validate` refuses counts > 0 there)."""

    noise_x: Any
    noise_xd: Any
    noise_ia: Any
    noise_ia_dot: Any
    key: Any
    encoder_counts: Any = 0.0


CONCERNS = dict(knowledge=Knowledge, plant=PlantScales, disturbance=Disturbance,
                start=Start, sensors=Sensors, drive_train=DriveTrain)

# Flat name (scenario files, Scenario(**flat), sc.<flat>) -> field path. Its order is the
# pytree's leaf order and the sampler's stream numbers: do not reorder; a new field goes
# at the end (of its concern and of the table).
FLAT: dict[str, tuple] = {
    **{f: ("knowledge", f) for f in Knowledge._fields},
    **{f: ("plant", f) for f in PlantScales._fields},
    "dist_amp": ("disturbance", "amp"), "dist_onset": ("disturbance", "onset"),
    "q0_offset": ("start", "q0_offset"),
    **{f: ("sensors", f) for f in Sensors._fields},
    **{f: ("drive_train",) + field_path(f) for f in DRIVE_FIELDS},
}
# the flat fields a flat construction must give (those without a default)
REQUIRED = tuple(name for name, path in FLAT.items() if path[0] != "drive_train"
                 and path[1] not in CONCERNS[path[0]]._field_defaults)


def _get(sc, path):
    out = sc
    for p in path:
        out = getattr(out, p)
    return out


@jax.tree_util.register_pytree_with_keys_class
class Scenario:
    """One uncertainty scenario, all traced, as six sub-pytrees by concern (module
    docstring): ``Scenario(knowledge=..., plant=..., disturbance=..., start=...,
    sensors=..., drive_train=...)``, or by today's flat names (:meth:`from_flat`;
    ``Scenario(jhat_scale=..., ...)`` and positional values in FLAT's order do the same).

    The flat view: ``sc.<flat name>`` reads the field, ``sc._replace(<flat name>=...)``
    writes it (values only: which drive-train effects are on is kept, see
    :meth:`with_effects`), ``Scenario._fields`` lists the flat names in FLAT's order.
    """

    __slots__ = tuple(CONCERNS)
    _fields = tuple(FLAT)

    def __init__(self, *args, **kw):
        kw = positional_as_named("Scenario", FLAT, args, kw)
        effects = kw.pop("effects", None)
        concerns = {c: kw.pop(c) for c in CONCERNS if c in kw}
        built = _from_flat(kw, effects, skip=set(concerns))
        for c, cls in CONCERNS.items():
            value = concerns[c] if c in concerns else built[c]
            if not isinstance(value, cls):
                raise TypeError(f"Scenario.{c} = {value!r}: must be a {cls.__name__}")
            object.__setattr__(self, c, value)

    @classmethod
    def from_flat(cls, values: Mapping | None = None, effects=None, **flat) -> "Scenario":
        """A Scenario from flat names (a mapping and / or keywords, as FLAT). effects: the
        drive-train effects it asks for; None: those whose fields are named
        (:func:`jaxvcs.model.drive_train.effects_named`)."""
        return cls(**dict(values or {}, **flat), effects=effects)

    def flat(self) -> dict:
        """{flat name: value} of every field, in FLAT's order."""
        return {name: _get(self, path) for name, path in FLAT.items()}

    def _replace(self, **changes) -> "Scenario":
        """A copy with concerns (by name) and / or fields (by flat name) replaced."""
        parts = {c: getattr(self, c) for c in CONCERNS}
        for c in [k for k in changes if k in CONCERNS]:
            parts[c] = changes.pop(c)
        unknown = sorted(set(changes) - set(FLAT))
        if unknown:
            raise ValueError(f"Scenario._replace: unknown field(s) {unknown}: known are "
                             f"{list(CONCERNS)} and the flat names {list(FLAT)}")
        by = {}
        for name, value in changes.items():
            path = FLAT[name]
            by.setdefault(path[:-1], {})[path[-1]] = value
        for prefix, fields in sorted(by.items(), key=lambda kv: len(kv[0]), reverse=True):
            if len(prefix) == 2:   # a drive-train effect: (drive_train, slot)
                dt = parts["drive_train"]
                parts["drive_train"] = dt._replace(**{prefix[1]: getattr(dt, prefix[1])
                                                      ._replace(**fields)})
            else:
                parts[prefix[0]] = parts[prefix[0]]._replace(**fields)
        return Scenario.tree_unflatten(None, [parts[c] for c in CONCERNS])

    def with_effects(self, effects) -> "Scenario":
        """A copy asking for these drive-train effects (the structure; values kept)."""
        return self._replace(drive_train=self.drive_train._replace(effects=tuple(effects)))

    def __setattr__(self, name, value):
        raise AttributeError("Scenario is immutable; use _replace")

    def tree_flatten_with_keys(self):
        return [(jax.tree_util.GetAttrKey(c), getattr(self, c)) for c in CONCERNS], None

    def tree_flatten(self):
        return [getattr(self, c) for c in CONCERNS], None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for c, child in zip(CONCERNS, children):
            object.__setattr__(obj, c, child)
        return obj

    def __reduce__(self):
        return (Scenario.tree_unflatten, (None, self.tree_flatten()[0]))

    def __repr__(self):
        return "Scenario(" + ", ".join(f"{c}={getattr(self, c)!r}" for c in CONCERNS) + ")"


def _flat_property(name, path):
    return property(lambda self: _get(self, path),
                    doc=f"Flat view of {'.'.join(path)} (the scenario files' {name}).")


for _name, _path in FLAT.items():
    setattr(Scenario, _name, _flat_property(_name, _path))


def _from_flat(values: dict, effects, skip=()) -> dict:
    """The concerns (those not in skip) built from flat values; TypeError for an unknown
    name, a missing required one, or a flat name of a concern given whole."""
    unknown = sorted(set(values) - set(FLAT))
    if unknown:
        raise TypeError(f"Scenario() got unknown field(s) {unknown}: known are "
                        f"{list(CONCERNS)} and the flat names {list(FLAT)}")
    both = sorted(n for n in values if FLAT[n][0] in skip)
    if both:
        raise TypeError(f"Scenario(): {both} given with their concern "
                        f"{sorted({FLAT[n][0] for n in both})} whole; give one")
    missing = [n for n in REQUIRED if FLAT[n][0] not in skip and n not in values]
    if missing:
        raise TypeError(f"Scenario() missing required field(s) {missing}")
    out = {}
    for c, cls in CONCERNS.items():
        if c in skip or c == "drive_train":
            continue
        out[c] = cls(**{FLAT[n][1]: v for n, v in values.items() if FLAT[n][0] == c})
    if "drive_train" not in skip:
        drive = {n: v for n, v in values.items() if FLAT[n][0] == "drive_train"}
        slots = {slot: cls(**{FLAT[n][2]: v for n, v in drive.items() if FLAT[n][1] == slot})
                 for slot, cls in SLOTS.items()}
        out["drive_train"] = DriveTrain(**slots, effects=effects_named(drive)
                                        if effects is None else tuple(effects))
    elif effects is not None:
        raise TypeError("Scenario(): effects given with a whole drive_train; set "
                        "DriveTrain.effects instead")
    return out


__all__ = ["CONCERNS", "FLAT", "REQUIRED", "Disturbance", "Knowledge", "PlantScales",
           "Scenario", "Sensors", "Start"]
