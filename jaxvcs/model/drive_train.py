"""The drive train beyond the paper's ideal motor: friction, a current-limited driver,
cogging and thermal drift of R, per joint, all optional (off by default).

Which effects are modelled is static structure, ``Config.drive_train`` (a tuple of
EFFECTS; ``()`` is the paper's model, computed by exactly the paper's operations); their
parameters are traced :class:`~jaxvcs.sim.params.Scenario` fields (FIELDS, per joint:
a scalar or an (n,) vector), so they are drawn from scenario files, vmapped and
differentiated like every other uncertainty.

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

:func:`effects_of` turns on the effects a batch of scenarios needs (the command line
does that, as it turns on noise).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxvcs.model.driver import limited_voltage, temperature_rate, winding_resistance
from jaxvcs.core.errors import InputError
from jaxvcs.model.friction import (cogging_torque, lugre_rate, lugre_torque, stribeck_level,
                                   stribeck_torque)

EFFECTS = ("stribeck", "lugre", "current_limit", "cogging", "thermal")

# The Scenario fields, their values when not given (the model is then off or, for a
# field that must be > 0, inert), their rule and units.
DEFAULTS = dict(fric_coulomb=0.0, fric_static=0.0, fric_stribeck=10.0, fric_smooth=1.0,
                lugre_stiffness=0.0, lugre_damping=0.0, current_limit=1000.0,
                cogging_amp=0.0, cogging_poles=0.0, cogging_phase=0.0, thermal_rth=0.0,
                thermal_tau=60.0, thermal_alpha=0.00393)
FIELDS = tuple(DEFAULTS)
POSITIVE = ("fric_stribeck", "fric_smooth", "current_limit", "thermal_tau")
NONNEGATIVE = ("fric_coulomb", "fric_static", "lugre_stiffness", "lugre_damping",
               "cogging_amp", "cogging_poles", "thermal_rth", "thermal_alpha")
UNITS = dict(fric_coulomb="N m", fric_static="N m", fric_stribeck="rad/s",
             fric_smooth="rad/s", lugre_stiffness="N m/rad", lugre_damping="N m s/rad",
             current_limit="A", cogging_amp="N m", cogging_poles="1/rev",
             cogging_phase="rad", thermal_rth="K/W", thermal_tau="s", thermal_alpha="1/K")
USES = dict(stribeck=("fric_coulomb", "fric_static", "fric_stribeck", "fric_smooth"),
            lugre=("fric_coulomb", "fric_static", "fric_stribeck", "lugre_stiffness",
                   "lugre_damping"),
            current_limit=("current_limit",),
            cogging=("cogging_amp", "cogging_poles", "cogging_phase"),
            thermal=("thermal_rth", "thermal_tau", "thermal_alpha"))
NO_LIMIT = DEFAULTS["current_limit"]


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


def check_values(get, prefix: str = "scenario") -> None:
    """The range rules on concrete values: get(name) -> array. One line per rule."""
    for name in FIELDS:
        v = np.asarray(get(name), float)
        where = f"{prefix}.{name}"
        if not np.all(np.isfinite(v)):
            raise InputError(f"{where} = {v.tolist()}: must be finite ({UNITS[name]})")
        if name in POSITIVE and np.any(v <= 0):
            raise InputError(f"{where} = {float(np.min(v)):g}: must be > 0 ({UNITS[name]})"
                             + ("; a Stribeck velocity of 0 has no curve"
                                if name == "fric_stribeck" else ""))
        if name in NONNEGATIVE and np.any(v < 0):
            raise InputError(f"{where} = {float(np.min(v)):g}: must be >= 0 ({UNITS[name]})"
                             + ("; friction dissipates" if name.startswith(("fric", "lugre"))
                                else ""))
    fc, fs = np.asarray(get("fric_coulomb"), float), np.asarray(get("fric_static"), float)
    if np.any(fs < fc):
        raise InputError(f"{prefix}.fric_static = {np.asarray(fs).tolist()} is below "
                         f"fric_coulomb = {np.asarray(fc).tolist()}: the static (breakaway) "
                         "friction must be >= the Coulomb level")


def check_scenario(sc, effects: tuple = (), prefix: str = "scenario") -> None:
    """check_values on a Scenario, and that an enabled LuGre has a bristle stiffness
    where there is friction (static level > 0)."""
    effects = check_effects(effects, where="jaxvcs.drive_train.check_scenario: effects")
    check_values(lambda name: getattr(sc, name), prefix)
    s0, fs = np.broadcast_arrays(np.asarray(sc.lugre_stiffness, float),
                                 np.asarray(sc.fric_static, float))
    if "lugre" in effects and np.any((s0 <= 0) & (fs > 0)):
        raise InputError(f"{prefix}.lugre_stiffness = "
                         f"{np.asarray(sc.lugre_stiffness).tolist()}: the 'lugre' effect "
                         "needs a bristle stiffness > 0 (N m/rad) where fric_static > 0")


def effects_of(scenarios) -> tuple:
    """The effects a (batch of) scenario(s) needs: friction where any Fc or Fs > 0
    (``lugre`` where any lugre_stiffness > 0, else ``stribeck``), ``current_limit`` where
    any limit differs from NO_LIMIT, ``cogging`` where any amplitude != 0, ``thermal``
    where any Rth > 0."""
    val = lambda name: np.asarray(getattr(scenarios, name), float)
    out = []
    if np.any(val("fric_coulomb") > 0) or np.any(val("fric_static") > 0):
        out.append("lugre" if np.any(val("lugre_stiffness") > 0) else "stribeck")
    if np.any(val("current_limit") != NO_LIMIT):
        out.append("current_limit")
    if np.any(val("cogging_amp") != 0):
        out.append("cogging")
    if np.any(val("thermal_rth") > 0):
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
    """Scenario field ``name`` as n per-joint scalars (a scalar is broadcast)."""
    v = jnp.asarray(getattr(sc, name))
    return [v if v.ndim == 0 else v[i] for i in range(n)]


class Terms(NamedTuple):
    """What the drive train adds to the plant at one state (scalar form, lists per joint):
    motors (the motor lists with R at the winding temperature), tau (motor-side load
    torque, N m, or None), drive_dot (d/dt of the DriveState, or ())."""

    motors: dict
    tau: Any
    drive_dot: Any


def terms_sf(effects: tuple, sc, m: dict, q: list, qd: list, ia: list, drive) -> Terms:
    """The drive train's terms at (q, qd, ia, drive); m the true motors' lists."""
    effects = check_effects(effects, where="jaxvcs.drive_train.terms_sf: effects")
    n = len(qd)
    val = lambda name: joint_values(sc, name, n)
    omega = [qd[i] / m["r"][i] for i in range(n)]
    tau = [0.0] * n
    z_dot, t_dot = (), ()
    if "stribeck" in effects:
        fc, fs, vs, eps = (val(k) for k in USES["stribeck"])
        tau = [tau[i] + stribeck_torque(omega[i], fc[i], fs[i], vs[i], eps[i])
               for i in range(n)]
    if "lugre" in effects:
        fc, fs, vs, s0, s1 = (val(k) for k in USES["lugre"])
        z_dot = [lugre_rate(omega[i], drive.z[i], fc[i], fs[i], vs[i], s0[i])
                 for i in range(n)]
        tau = [tau[i] + lugre_torque(omega[i], drive.z[i], z_dot[i], s0[i], s1[i], fs[i])
               for i in range(n)]
    if "cogging" in effects:
        amp, poles, phase = (val(k) for k in USES["cogging"])
        # cogging adds to the motor's torque (MuJoCo dcmotor's sign): a load of minus it
        tau = [tau[i] - cogging_torque(q[i] / m["r"][i], amp[i], poles[i], phase[i])
               for i in range(n)]
    if "thermal" in effects:
        rth, tau_th, alpha = (val(k) for k in USES["thermal"])
        r_hot = [winding_resistance(m["R"][i], drive.temp[i], alpha[i]) for i in range(n)]
        t_dot = [temperature_rate(drive.temp[i], ia[i], r_hot[i], rth[i], tau_th[i])
                 for i in range(n)]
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
    i_max = joint_values(sc, "current_limit", len(v))
    return [limited_voltage(v[i], m["kr"][i] * qd[i] + phi[i], m["R"][i], i_max[i])
            for i in range(len(v))]


__all__ = ["DEFAULTS", "DriveState", "EFFECTS", "FIELDS", "NONNEGATIVE", "NO_LIMIT",
           "POSITIVE", "Terms", "USES", "check_effects", "check_scenario", "check_values",
           "driver_sf", "effects_of", "initial", "joint_values", "terms_sf"]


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
        fc, fs, vs, s0, _ = (joint_values(sc, k, n) for k in USES["lugre"])
        omega = [qd[i] / m["r"][i] for i in range(n)]
        z = [-s0[i] * jnp.abs(omega[i]) / stribeck_level(omega[i], fc[i], fs[i], vs[i])
             for i in range(n)]
    temp = [0.0] * n if "thermal" in effects else ()
    return DriveState(z=z, temp=temp)
