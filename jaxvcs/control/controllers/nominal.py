"""Nominal task-space voltage control without a robust term (u_r = 0).

    v = Krhat Jhat^{-1} (Xd_dot + Kp(t) X~)

The paper's "estimating effect of the uncertainties" case of Simulation 2.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from jaxvcs.control.controllers.base import Controller, register
from jaxvcs.control.controllers.common import (Measurement, Model, check_positive_gains,
                                               nominal_voltage_sf, paper_kp)
from jaxvcs.model.scalar_form import to_sf

NEEDS_IA_DOT = False


class NominalGains(NamedTuple):
    """kp: the Kp(t) schedule (1/s), any pytree with evaluate(t) (jaxvcs.control.schedules)."""

    kp: Any


def init_state(config, params):
    return ()


def control_sf(config, params, ctrl_state, meas: Measurement, model: Model):
    """Scalar form (lists): (v_cmd list, (), aux)."""
    kp = params.gains.kp.evaluate(meas.t)
    return nominal_voltage_sf(model, meas.x, kp, meas.qd), (), dict(eta=jnp.zeros_like(meas.t))


def control(config, params, ctrl_state, meas: Measurement, model: Model):
    v_cmd, _, aux = control_sf(config, params, ctrl_state, to_sf(meas, matrices=True),
                               to_sf(model, matrices=True))
    return jnp.stack(v_cmd), (), aux


@register
class Nominal(Controller):
    """``none``: the nominal part only (u_r = 0); gains :class:`NominalGains`."""

    name = "none"
    tunable = ("k0", "k1", "T")

    def default_gains(self, robot=None, motors=None) -> NominalGains:
        return NominalGains(kp=paper_kp())

    def check(self, params, config):
        check_positive_gains(params.gains)

    def init(self, config, params):
        return init_state(config, params)

    def control(self, config, params, state, meas, model):
        return control(config, params, state, meas, model)

    def control_sf(self, config, params, state, meas, model):
        return control_sf(config, params, state, meas, model)
