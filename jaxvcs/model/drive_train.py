"""The drive train beyond the paper's ideal motor: friction, a current-limited driver,
cogging and thermal drift of R, per joint, all optional (off by default).

Which effects a run models is static structure, ``Config.drive_train`` (a tuple of
EFFECTS; ``()`` is the paper's model, computed by exactly the paper's operations). Their
parameters are the traced :class:`DriveTrain` of a :class:`~jaxvcs.sim.params.Scenario`
(``scenario.drive_train``): one typed effect each (:mod:`jaxvcs.model.drive_effects`:
:class:`Friction`, :class:`LuGre`, :class:`CurrentLimit`, :class:`Cogging`,
:class:`Thermal`, owning their fields, units, checks and laws), per joint (a scalar or an
(n,) vector), so they are drawn from scenario files, vmapped and differentiated like
every other uncertainty. Which effects a scenario asks for is the DriveTrain's static
``effects`` (the effects whose fields its file or flat constructor names; part of the
pytree structure, never read from the values); :func:`effects_of` returns it, and the
command line runs those.

Effects (the laws in :mod:`jaxvcs.model.friction` and :mod:`jaxvcs.model.driver`; everything on the
motor side, omega = qdot / r, theta = q / r, a load torque tau reaching the joint as
tau / r):

* ``stribeck``: tau = g(omega) tanh(omega / eps), g the Stribeck curve of fric_coulomb
  (Fc, N m), fric_static (Fs >= Fc, N m), fric_stribeck (vs > 0, rad/s); fric_smooth
  (eps > 0, rad/s) the smoothing velocity.
* ``lugre``: the LuGre model with the same g, lugre_stiffness (sigma0 > 0, N m/rad) and
  lugre_damping (sigma1, N m s/rad); its bristle deflection z (rad) is a state
  integrated with the plant (State.drive.z). Viscous sigma2 is the motor's Bm.
* ``current_limit``: a current-limited H-bridge, current_limit (Imax > 0, A).
* ``cogging``: cogging_amp sin(cogging_poles theta + cogging_phase) added to the motor
  torque Km Ia (MuJoCo dcmotor's sign; theta = q / r from q = 0).
* ``thermal``: R(T) = R (1 + thermal_alpha dT), tau_th d(dT)/dt = Rth R(T) Ia^2 - dT with
  thermal_rth (K/W), thermal_tau (s); dT (K) is a state (State.drive.temp).

(The flat names above are the scenario files' keys and the Scenario's flat view;
docs/layout.md maps them to the typed spelling.)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.drive_effects import (READS, SLOTS, Cogging, CurrentLimit, Friction, LuGre,
                                        Thermal, per_joint)
from jaxvcs.model.drive_effects import joint_values as _joint_values

EFFECTS = ("stribeck", "lugre", "current_limit", "cogging", "thermal")

# Flat views of the effects' own tables (drive_effects: each effect's PARAMS and field
# defaults), kept for the callers that name a field by its flat key: one entry per field
# in the Scenario's order (friction, lugre, current limit, cogging, thermal).
_PARAMS = {p.flat: (slot, field, p) for slot, cls in SLOTS.items()
           for field, p in zip(cls._fields, cls.PARAMS)}
DEFAULTS = {flat: SLOTS[slot]._field_defaults[field]
            for flat, (slot, field, _) in _PARAMS.items()}
FIELDS = tuple(_PARAMS)
POSITIVE = tuple(f for f, (_, _, p) in _PARAMS.items() if p.rule == "> 0")
NONNEGATIVE = tuple(f for f, (_, _, p) in _PARAMS.items() if p.rule == ">= 0")
UNITS = {f: p.unit for f, (_, _, p) in _PARAMS.items()}
USES = {effect: tuple(p.flat for slot, fields in READS[effect]
                      for f, p in zip(SLOTS[slot]._fields, SLOTS[slot].PARAMS)
                      if fields is None or f in fields)
        for effect in EFFECTS}
NO_LIMIT = DEFAULTS["current_limit"]


def field_path(flat: str) -> tuple:
    """(slot, field) of a flat drive-train key in a DriveTrain: ``fric_coulomb`` ->
    ("friction", "coulomb")."""
    slot, field, _ = _PARAMS[flat]
    return slot, field


def param(flat: str):
    """The :class:`~jaxvcs.model.drive_effects.Param` (unit, rule) of a flat key."""
    return _PARAMS[flat][2]


def check_effects(effects, where: str = "Config.drive_train") -> tuple:
    """effects (Config.drive_train, or a helper's ``effects`` argument, named by where)
    as a tuple in EFFECTS' order, or InputError. A string is refused: ``"lugre" in
    "lugre_x"`` would be a substring match, not a choice of effect."""
    if isinstance(effects, str) or not isinstance(effects, (tuple, list)):
        raise InputError(f"{where} = {effects!r}: must be a tuple of effects "
                         f"from {EFFECTS} (() for the paper's ideal motor)"
                         + (f", e.g. ({effects!r},)" if isinstance(effects, str) else ""))
    bad = [e for e in effects if e not in EFFECTS]
    if bad:
        raise InputError(f"{where}: unknown effect(s) {bad}: choose from {EFFECTS}")
    if "stribeck" in effects and "lugre" in effects:
        raise InputError(f"{where}: 'stribeck' and 'lugre' are two models of the "
                         "same friction; choose one")
    return tuple(e for e in EFFECTS if e in effects)


def effects_named(keys) -> tuple:
    """The effects whose fields the flat keys name (a scenario file's, a flat
    constructor's): ``lugre`` where a lugre_* key is named, else ``stribeck`` where a
    fric_* key is; ``current_limit``, ``cogging``, ``thermal`` where one of theirs is.
    Named, not valued: ``fric_coulomb = 0`` turns friction on (with no friction)."""
    slots = {_PARAMS[k][0] for k in keys if k in _PARAMS}
    out = ["lugre" if "lugre" in slots else "stribeck"] if slots & {"friction", "lugre"} \
        else []
    out += [e for e in ("current_limit", "cogging", "thermal") if e in slots]
    return check_effects(out)


def merged(*effect_sets) -> tuple:
    """The union of effect tuples, LuGre taking the place of Stribeck (both are the
    friction on one curve; LuGre adds the bristles)."""
    out = {e for s in effect_sets for e in s}
    if "lugre" in out:
        out.discard("stribeck")
    return check_effects(tuple(out))


@jax.tree_util.register_pytree_with_keys_class
class DriveTrain:
    """The drive train's parameters: one typed effect per slot (friction, lugre,
    current_limit, cogging, thermal; every slot always present, an effect off or not
    given at its inert defaults, so a batch has one shape), traced; and effects, static
    (the pytree's structure): the effects this scenario asks for (EFFECTS' names, as
    ``Config.drive_train``). ``_replace`` changes values (or, named, ``effects``)."""

    __slots__ = (*SLOTS, "effects")

    def __init__(self, friction: Friction = Friction(), lugre: LuGre = LuGre(),
                 current_limit: CurrentLimit = CurrentLimit(), cogging: Cogging = Cogging(),
                 thermal: Thermal = Thermal(), effects: tuple = ()):
        given = dict(friction=friction, lugre=lugre, current_limit=current_limit,
                     cogging=cogging, thermal=thermal)
        for slot, cls in SLOTS.items():
            if not isinstance(given[slot], cls):
                raise InputError(f"DriveTrain.{slot} = {given[slot]!r}: must be a "
                                 f"jaxvcs.model.drive_effects.{cls.__name__}")
            object.__setattr__(self, slot, given[slot])
        object.__setattr__(self, "effects", check_effects(effects, "DriveTrain.effects"))

    def __setattr__(self, name, value):
        raise AttributeError("DriveTrain is immutable; use _replace")

    def tree_flatten_with_keys(self):
        return ([(jax.tree_util.GetAttrKey(s), getattr(self, s)) for s in SLOTS],
                self.effects)

    def tree_flatten(self):
        return [getattr(self, s) for s in SLOTS], self.effects

    @classmethod
    def tree_unflatten(cls, effects, children):
        obj = object.__new__(cls)
        for slot, child in zip(SLOTS, children):
            object.__setattr__(obj, slot, child)
        object.__setattr__(obj, "effects", effects)
        return obj

    def __reduce__(self):
        return (DriveTrain.tree_unflatten, (self.effects, self.tree_flatten()[0]))

    def __repr__(self):
        inner = ", ".join(f"{s}={getattr(self, s)!r}" for s in SLOTS)
        return f"DriveTrain({inner}, effects={self.effects!r})"

    def _replace(self, **changes) -> "DriveTrain":
        bad = set(changes) - set(self.__slots__)
        if bad:
            raise TypeError(f"DriveTrain._replace: unknown field(s) {sorted(bad)}")
        effects = check_effects(changes.pop("effects", self.effects), "DriveTrain.effects")
        return DriveTrain.tree_unflatten(effects, [changes.get(s, getattr(self, s))
                                                   for s in SLOTS])

    def flat(self) -> dict:
        """{flat key: value} of every field (the scenario files' spelling)."""
        return {flat: getattr(getattr(self, slot), field)
                for flat, (slot, field, _) in _PARAMS.items()}

    def check(self, prefix: str = "scenario", effects: tuple = ()) -> None:
        """Every effect's rules on concrete values (fields finite and in range, Fs >= Fc),
        and, where LuGre is on (in effects or in self.effects), a bristle stiffness where
        the curve has friction."""
        for slot in SLOTS:
            getattr(self, slot).check(prefix)
        if "lugre" in tuple(effects) + self.effects:
            self.lugre.check_on(self.friction, prefix)


def _drive_of(sc):
    """The DriveTrain of a Scenario (or a DriveTrain itself)."""
    return sc if isinstance(sc, DriveTrain) else sc.drive_train


def check_values(get, prefix: str = "scenario") -> None:
    """The range rules on concrete values: get(name) -> array, name a flat key (FIELDS).
    One line per rule; the rules are the effects' own (:meth:`DriveTrain.check`)."""
    parts = {slot: {} for slot in SLOTS}
    for flat in FIELDS:
        slot, field = field_path(flat)
        parts[slot][field] = get(flat)
    DriveTrain(**{slot: SLOTS[slot](**f) for slot, f in parts.items()}).check(prefix)


def check_scenario(sc, effects: tuple = (), prefix: str = "scenario") -> None:
    """The rules of a Scenario's drive train (:meth:`DriveTrain.check`) on concrete
    values, LuGre's bristle rule where effects (a run's Config.drive_train) or the
    scenario turn it on."""
    effects = check_effects(effects, where="jaxvcs.drive_train.check_scenario: effects")
    _drive_of(sc).check(prefix, effects)


def effects_of(scenarios) -> tuple:
    """The effects a (batch of) scenario(s) asks for: its DriveTrain's static effects
    (those its file or flat constructor named; :func:`effects_named`), structure, not
    values."""
    return _drive_of(scenarios).effects


def effects_in_values(scenarios) -> tuple:
    """The effects whose values in a (batch of) scenario(s) are not inert: friction where
    any Fc or Fs > 0 (``lugre`` where any lugre_stiffness > 0, else ``stribeck``),
    ``current_limit`` where any limit differs from NO_LIMIT, ``cogging`` where any
    amplitude != 0, ``thermal`` where any Rth > 0. Not a switch (a run models
    Config.drive_train, a scenario asks for :func:`effects_of`): the guard of a study
    that does not model the drive train (the bound), which must not ignore such values."""
    d = _drive_of(scenarios)
    val = lambda x: np.asarray(x, float)
    out = []
    if np.any(val(d.friction.coulomb) > 0) or np.any(val(d.friction.static) > 0):
        out.append("lugre" if np.any(val(d.lugre.stiffness) > 0) else "stribeck")
    if np.any(val(d.current_limit.i_max) != NO_LIMIT):
        out.append("current_limit")
    if np.any(val(d.cogging.amp) != 0):
        out.append("cogging")
    if np.any(val(d.thermal.rth) > 0):
        out.append("thermal")
    return check_effects(out)


class DriveState(NamedTuple):
    """The drive train's own states, per joint: z the LuGre bristle deflection (rad, motor
    side), temp the winding temperature rise dT (K); () where the effect is off."""

    z: Any = ()
    temp: Any = ()


def initial(effects: tuple, n: int, dtype):
    """The drive state at rest (z = 0, dT = 0) as (n,) arrays; () when nothing is
    stateful (the paper's model carries no extra state)."""
    import jax.numpy as jnp
    effects = check_effects(effects, where="jaxvcs.drive_train.initial: effects")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"jaxvcs.drive_train.initial: n = {n!r} must be the joint count, "
                         "an integer >= 1")
    if "lugre" not in effects and "thermal" not in effects:
        return ()
    zero = jnp.zeros(n, dtype)
    return DriveState(z=zero if "lugre" in effects else (),
                      temp=zero if "thermal" in effects else ())


def joint_values(sc, name: str, n: int) -> list:
    """Scenario field ``name`` (a flat key) as n per-joint scalars (a scalar is
    broadcast)."""
    slot, field = field_path(name)
    return _joint_values(getattr(getattr(_drive_of(sc), slot), field), n)


class Terms(NamedTuple):
    """What the drive train adds to the plant at one state (scalar form, lists per joint):
    motors (the motor lists with R at the winding temperature), tau (motor-side load
    torque, N m, or None), drive_dot (d/dt of the DriveState, or ())."""

    motors: dict
    tau: Any
    drive_dot: Any


def terms_sf(effects: tuple, sc, m: dict, q: list, qd: list, ia: list, drive) -> Terms:
    """The drive train's terms at (q, qd, ia, drive); m the true motors' lists, sc the
    Scenario (or its DriveTrain)."""
    effects = check_effects(effects, where="jaxvcs.drive_train.terms_sf: effects")
    d = _drive_of(sc) if effects else None
    n = len(qd)
    omega = [qd[i] / m["r"][i] for i in range(n)]
    tau = [0.0] * n
    z_dot, t_dot = (), ()
    if "stribeck" in effects:
        fr = per_joint(d.friction, n)
        tau = [tau[i] + fr[i].torque(omega[i]) for i in range(n)]
    if "lugre" in effects:
        curve = per_joint(d.friction, n, Friction.CURVE)
        lu = per_joint(d.lugre, n)
        z_dot = [lu[i].rate(omega[i], drive.z[i], curve[i]) for i in range(n)]
        tau = [tau[i] + lu[i].torque(omega[i], drive.z[i], z_dot[i], curve[i])
               for i in range(n)]
    if "cogging" in effects:
        cog = per_joint(d.cogging, n)
        # cogging adds to the motor's torque (MuJoCo dcmotor's sign): a load of minus it
        tau = [tau[i] - cog[i].torque(q[i] / m["r"][i]) for i in range(n)]
    if "thermal" in effects:
        th = per_joint(d.thermal, n)
        r_hot = [th[i].resistance(m["R"][i], drive.temp[i]) for i in range(n)]
        t_dot = [th[i].rate(drive.temp[i], ia[i], r_hot[i]) for i in range(n)]
        m = dict(m, R=r_hot)
    stateful = "lugre" in effects or "thermal" in effects
    friction = any(e in effects for e in ("stribeck", "lugre", "cogging"))
    return Terms(motors=m, tau=tau if friction else None,
                 drive_dot=DriveState(z=z_dot, temp=t_dot) if stateful else ())


def driver_sf(effects: tuple, sc, m: dict, v: list, qd: list, phi: list) -> list:
    """The bridge voltage for the (clipped) command v: the current-limited window where
    ``current_limit`` is on (jaxvcs.model.driver), v itself otherwise."""
    effects = check_effects(effects, where="jaxvcs.drive_train.driver_sf: effects")
    if "current_limit" not in effects:
        return v
    lim = per_joint(_drive_of(sc).current_limit, len(v))
    return [lim[i].voltage(v[i], m["kr"][i] * qd[i] + phi[i], m["R"][i])
            for i in range(len(v))]


def stiff_rates(effects: tuple, sc, m: dict, qd: list, drive):
    """The diagonal rates (1/s) an exponential step (Config.integrator ``etdrk4``) solves
    exactly for the drive state, frozen at the step's start: -sigma0 |omega| / g(omega)
    of the LuGre bristle (dz/dt is linear in z with that rate, stiff at speed); 0 (RK4's
    formulas) for the winding temperature (tau_th is seconds). None when stateless."""
    effects = check_effects(effects, where="jaxvcs.drive_train.stiff_rates: effects")
    if drive == ():
        return None
    n = len(qd)
    z = ()
    if "lugre" in effects:
        d = _drive_of(sc)
        curve = per_joint(d.friction, n, Friction.CURVE)
        lu = per_joint(d.lugre, n, ("stiffness",))
        omega = [qd[i] / m["r"][i] for i in range(n)]
        z = [lu[i].stiff_rate(omega[i], curve[i]) for i in range(n)]
    temp = [0.0] * n if "thermal" in effects else ()
    return DriveState(z=z, temp=temp)


__all__ = ["DEFAULTS", "DriveState", "DriveTrain", "EFFECTS", "FIELDS", "NONNEGATIVE",
           "NO_LIMIT", "POSITIVE", "Terms", "USES", "check_effects", "check_scenario",
           "check_values", "driver_sf", "effects_in_values", "effects_named", "effects_of",
           "field_path", "initial", "joint_values", "merged", "param", "stiff_rates",
           "terms_sf"]
