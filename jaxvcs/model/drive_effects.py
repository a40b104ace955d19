"""The drive train's effects as typed parameter sets: each owns its fields, their units,
defaults and range rules, its check on concrete values and its law (torque, voltage,
rate), written once.

Every field is per joint (a scalar, broadcast, or an (n,) vector) and on the motor
side (omega = qdot / r, theta = q / r; :mod:`jaxvcs.model.friction`). The effects, by
the name :class:`~jaxvcs.sim.params.Config` ``drive_train`` gives them:

* ``stribeck``: :class:`Friction`, the Stribeck curve g (Coulomb Fc, static Fs >= Fc,
  Stribeck velocity vs) smoothed by tanh(omega / eps). The curve is also LuGre's level.
* ``lugre``: :class:`LuGre`, the bristles (sigma0, sigma1) on :class:`Friction`'s curve.
* ``current_limit``: :class:`CurrentLimit`, a current-limited H-bridge (Imax).
* ``cogging``: :class:`Cogging`, amp sin(poles theta + phase).
* ``thermal``: :class:`Thermal`, R(T) = R (1 + alpha dT) with the winding's first-order
  heating (Rth, tau_th).

The value a field takes when not given makes its effect inert (no friction, a limit far
above any stall current, no cogging, no heating) or, for a field that must be > 0,
harmless. Each field's flat name (``fric_coulomb``, ...) is the scenario files' key
(:data:`jaxvcs.sim.scenario.FLAT`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.driver import limited_voltage, temperature_rate, winding_resistance
from jaxvcs.model.friction import (cogging_torque, lugre_rate, lugre_torque, stribeck_level,
                                   stribeck_torque)


class Param(NamedTuple):
    """One field of an effect: flat (the scenario files' key), unit, rule (``"> 0"``,
    ``">= 0"`` or None: any finite number) and a hint appended to a refusal of the rule.
    Its default (the inert value) is the effect's field default."""

    flat: str
    unit: str
    rule: str | None
    hint: str = ""


_DISSIPATES = "; friction dissipates"


def static_below_coulomb(fc, fs):
    """The index (a tuple, as np.argwhere's first row) of the first element whose static
    (breakaway) level Fs is below its Coulomb level Fc, or None where Fs >= Fc holds
    everywhere. The one copy of the rule Fs >= Fc (N m): the checks of a Scenario
    (:meth:`Friction.check`), of a scenario file's constants and of drawn batches
    (:mod:`jaxvcs.studies.scenarios`) all ask it."""
    fc, fs = np.broadcast_arrays(np.asarray(fc, float), np.asarray(fs, float))
    low = np.argwhere(np.atleast_1d(fs < fc))
    return None if low.size == 0 else tuple(int(i) for i in low[0])


def static_below_coulomb_line(where: str, fs, fc, context: str = "") -> str:
    """The refusal of :func:`static_below_coulomb`, one line: where is the prefix of the
    field names (``"scenario."``, ``"scenario field "``), context what was found (e.g.
    which drawn scenario)."""
    return (f"{where}fric_static = {np.asarray(fs).tolist()} is below Coulomb friction "
            f"fric_coulomb = {np.asarray(fc).tolist()} N m{context}: the static "
            "(breakaway) friction must be >= the Coulomb level")


def check_param(param: Param, values, where: str) -> None:
    """InputError (one line naming where, the value, the rule and the unit) if values
    are not finite or break param's rule."""
    v = np.asarray(values, float)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{where} = {v.tolist()}: must be finite ({param.unit})")
    if param.rule == "> 0" and np.any(v <= 0):
        raise InputError(f"{where} = {float(np.min(v)):g}: must be > 0 ({param.unit})"
                         + param.hint)
    if param.rule == ">= 0" and np.any(v < 0):
        raise InputError(f"{where} = {float(np.min(v)):g}: must be >= 0 ({param.unit})"
                         + param.hint)


def check_fields(effect, prefix: str = "scenario") -> None:
    """effect's range rules (its PARAMS) on concrete values, one line per rule, fields in
    order."""
    for param, value in zip(effect.PARAMS, effect):
        check_param(param, value, f"{prefix}.{param.flat}")


def per_joint(effect, n: int, fields=None) -> list:
    """effect at each of n joints (a scalar field broadcast; fields: the names to take,
    in that order, the others None), for the scalar-form laws."""
    names = effect._fields if fields is None else fields
    cols = {f: joint_values(getattr(effect, f), n) for f in names}
    return [type(effect)(**{f: cols[f][i] if f in cols else None for f in effect._fields})
            for i in range(n)]


def joint_values(value, n: int) -> list:
    """A per-joint field as n scalars (a scalar is broadcast)."""
    v = jnp.asarray(value)
    return [v if v.ndim == 0 else v[i] for i in range(n)]


class Friction(NamedTuple):
    """The ``stribeck`` effect: tau = g(omega) tanh(omega / eps), N m, with the Stribeck
    curve g(omega) = Fc + (Fs - Fc) exp(-(omega / vs)^2) (:mod:`jaxvcs.model.friction`).
    The curve (coulomb, static, stribeck) is also :class:`LuGre`'s level."""

    coulomb: Any = 0.0     # Coulomb friction Fc, N m
    static: Any = 0.0      # static (breakaway) friction Fs >= Fc, N m
    stribeck: Any = 10.0   # Stribeck velocity vs > 0, rad/s
    smooth: Any = 1.0      # smoothing velocity eps of tanh(omega / eps), rad/s (stribeck only)

    PARAMS = (Param("fric_coulomb", "N m", ">= 0", _DISSIPATES),
              Param("fric_static", "N m", ">= 0", _DISSIPATES),
              Param("fric_stribeck", "rad/s", "> 0",
                    "; a Stribeck velocity of 0 has no curve"),
              Param("fric_smooth", "rad/s", "> 0"))
    CURVE = ("coulomb", "static", "stribeck")

    def check(self, prefix: str = "scenario") -> None:
        """The range rules, then Fs >= Fc."""
        check_fields(self, prefix)
        if static_below_coulomb(self.coulomb, self.static) is not None:
            raise InputError(static_below_coulomb_line(f"{prefix}.", self.static,
                                                       self.coulomb))

    def level(self, omega):
        """g(omega), N m."""
        return stribeck_level(omega, self.coulomb, self.static, self.stribeck)

    def torque(self, omega):
        """The smoothed Stribeck torque at motor speed omega (rad/s), N m."""
        return stribeck_torque(omega, self.coulomb, self.static, self.stribeck, self.smooth)


class LuGre(NamedTuple):
    """The ``lugre`` effect's bristles on :class:`Friction`'s curve g: dz/dt = omega -
    sigma0 |omega| z / g, tau = sigma0 z + sigma1 dz/dt (its viscous sigma2 is the
    motor's Bm); z (rad) a state integrated with the plant."""

    stiffness: Any = 0.0   # bristle stiffness sigma0 > 0 where there is friction, N m/rad
    damping: Any = 0.0     # bristle damping sigma1, N m s/rad

    PARAMS = (Param("lugre_stiffness", "N m/rad", ">= 0", _DISSIPATES),
              Param("lugre_damping", "N m s/rad", ">= 0", _DISSIPATES))

    def check(self, prefix: str = "scenario") -> None:
        """The range rules on concrete values, one line each."""
        check_fields(self, prefix)

    def check_on(self, curve: Friction, prefix: str = "scenario") -> None:
        """The rule of an enabled LuGre: a bristle stiffness > 0 where the curve has
        friction (static level > 0)."""
        s0, fs = np.broadcast_arrays(np.asarray(self.stiffness, float),
                                     np.asarray(curve.static, float))
        if np.any((s0 <= 0) & (fs > 0)):
            raise InputError(f"{prefix}.lugre_stiffness = "
                             f"{np.asarray(self.stiffness).tolist()}: the 'lugre' effect "
                             "needs a bristle stiffness > 0 (N m/rad) where fric_static > 0")

    def rate(self, omega, z, curve: Friction):
        """dz/dt, rad/s."""
        return lugre_rate(omega, z, curve.coulomb, curve.static, curve.stribeck,
                          self.stiffness)

    def torque(self, omega, z, z_dot, curve: Friction):
        """sigma0 z + sigma1 dz/dt, N m (0 on a joint without friction)."""
        return lugre_torque(omega, z, z_dot, self.stiffness, self.damping, curve.static)

    def stiff_rate(self, omega, curve: Friction):
        """-sigma0 |omega| / g(omega), 1/s: dz/dt's rate in z, frozen at the step's
        start (what an exponential step solves exactly)."""
        return -self.stiffness * jnp.abs(omega) / curve.level(omega)


class CurrentLimit(NamedTuple):
    """The ``current_limit`` effect: a current-limited H-bridge, |Ia| <= Imax."""

    i_max: Any = 1000.0   # driver current limit Imax > 0, A (1000: none in practice)

    PARAMS = (Param("current_limit", "A", "> 0"),)

    def check(self, prefix: str = "scenario") -> None:
        """The range rules on concrete values, one line each."""
        check_fields(self, prefix)

    def voltage(self, v, back_emf, r):
        """The bridge voltage for the command v (V) given the back emf + disturbance
        (V) and R (Ohm) (:func:`jaxvcs.model.driver.limited_voltage`)."""
        return limited_voltage(v, back_emf, r, self.i_max)


class Cogging(NamedTuple):
    """The ``cogging`` effect: amp sin(poles theta + phase) added to Km Ia."""

    amp: Any = 0.0     # cogging amplitude, N m
    poles: Any = 0.0   # cogging periods per motor revolution
    phase: Any = 0.0   # cogging phase, rad

    PARAMS = (Param("cogging_amp", "N m", ">= 0"),
              Param("cogging_poles", "1/rev", ">= 0"),
              Param("cogging_phase", "rad", None))

    def check(self, prefix: str = "scenario") -> None:
        """The range rules on concrete values, one line each."""
        check_fields(self, prefix)

    def torque(self, theta):
        """The cogging torque at motor angle theta (rad), N m (adds to Km Ia)."""
        return cogging_torque(theta, self.amp, self.poles, self.phase)


class Thermal(NamedTuple):
    """The ``thermal`` effect: R(T) = R (1 + alpha dT), tau_th d(dT)/dt = Rth R(T) Ia^2
    - dT; dT (K) a state integrated with the plant."""

    rth: Any = 0.0        # winding-to-ambient thermal resistance, K/W
    tau: Any = 60.0       # thermal time constant Rth C_th, s
    alpha: Any = 0.00393  # temperature coefficient of R, 1/K (copper)

    PARAMS = (Param("thermal_rth", "K/W", ">= 0"),
              Param("thermal_tau", "s", "> 0"),
              Param("thermal_alpha", "1/K", ">= 0"))

    def check(self, prefix: str = "scenario") -> None:
        """The range rules on concrete values, one line each."""
        check_fields(self, prefix)

    def resistance(self, r, temp):
        """R at the temperature rise temp (K), Ohm."""
        return winding_resistance(r, temp, self.alpha)

    def rate(self, temp, ia, r_hot):
        """d(dT)/dt, K/s."""
        return temperature_rate(temp, ia, r_hot, self.rth, self.tau)


# The Scenario's drive train holds one of each, in this order (its slots' names).
SLOTS = dict(friction=Friction, lugre=LuGre, current_limit=CurrentLimit, cogging=Cogging,
             thermal=Thermal)
# Config.drive_train's effect names -> (slot, fields read; None: all) of each: LuGre reads
# the Stribeck curve of the friction slot, not its tanh smoothing.
READS = dict(stribeck=(("friction", None),),
             lugre=(("friction", Friction.CURVE), ("lugre", None)),
             current_limit=(("current_limit", None),), cogging=(("cogging", None),),
             thermal=(("thermal", None),))

__all__ = ["Cogging", "CurrentLimit", "Friction", "LuGre", "Param", "READS", "SLOTS",
           "Thermal", "check_fields", "check_param", "joint_values", "per_joint", "static_below_coulomb",
           "static_below_coulomb_line"]
