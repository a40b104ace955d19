"""The saturation-aware nominal term (Config.nominal_cap): the Kp(t) the control law sees.

Part of the loop, not of the schedules: it reads the controller's model (Jhat, Krhat) and
the loop's Config, so it sits above both (:mod:`jaxvcs.control.schedules` holds only the
Kp(t) families). Used by the continuous closed loop and the sampled-data loop alike.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxvcs.control.controllers.common import jhat_inverse_apply_sf, kp_apply_sf
from jaxvcs.control.schedules import Constant
from jaxvcs.model.smallmat import vsub


def nominal_rate_factor_sf(model, x: list, v_cap, kp):
    """The factor a of :func:`jaxvcs.control.schedules.limit_task_rate` in the closed loop's scalar form: the
    Kp X~ share of the nominal voltage Krhat Jhat^-1 (Xd_dot + Kp X~) is scaled by a so
    every motor's nominal voltage stays within v_cap (Config.nominal_cap); kp: Kp(t), 1/s
    (a scalar or the (m,) per-axis diagonal: one factor a scales every axis, so the
    direction of the feedback rate is kept)."""
    base = jhat_inverse_apply_sf(model.jhat, model.xd_dot)
    fb = jhat_inverse_apply_sf(model.jhat, kp_apply_sf(kp, vsub(model.xd, x)))
    factors = []
    for k, b, f in zip(model.krhat, base, fb):
        room = jnp.maximum(v_cap - jnp.abs(k * b), 0.0)
        over = jnp.abs(k * f) > room
        # the division only where it is taken (a zero feedback has no NaN gradient)
        factors.append(jnp.where(over, room / jnp.where(over, jnp.abs(k * f), 1.0), 1.0))
    out = factors[0]
    for a in factors[1:]:
        out = jnp.minimum(out, a)
    return out


def effective_params(config, params, model, x: list, t):
    """params with the Kp schedule the control law sees at t (scalar form).

    ``params.kp`` (a schedule pytree, or None) replaces the controller's own
    ``gains.kp``, and ``Config.nominal_cap`` (V, or None) scales Kp(t) by
    :func:`nominal_rate_factor_sf` at the measured task position x. Unchanged params when
    neither is set, so the paper's loop traces exactly as before. Called by the
    continuous closed loop and by the sampled-data loop (one place for both).
    """
    if params.kp is None and config.nominal_cap is None:
        return params
    sched = params.kp if params.kp is not None else params.gains.kp
    if config.nominal_cap is not None:
        kp = sched.evaluate(t)
        sched = Constant(k=kp * nominal_rate_factor_sf(model, x, config.nominal_cap, kp))
    return params._replace(gains=params.gains._replace(kp=sched))


__all__ = ["effective_params", "nominal_rate_factor_sf"]
