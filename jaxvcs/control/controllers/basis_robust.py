"""The proposed controller, Simulation 2 (docs/model.md, section 4, eqs. 30, 35, 36, 41, 43).

    eta_hat = P^T xi(sin(omega t)),   dP/dt = gamma ||mu|| xi,   mu = X~^T Jhat Krhat^{-1}
    v = Krhat Jhat^{-1} (Xd_dot + Kp X~) + y eta_hat / (||y|| + lam e^{-beta t}),  y = eta_hat mu^T

The basis xi is Legendre by default (Config.basis: chebyshev, fourier) with
Config.n_terms terms. Feedbacks: X and q only. The coefficients P are controller state,
integrated with the plant; P(0) = params.p0.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control.bases import basis_sf
from jaxvcs.control.controllers.base import Controller, register
from jaxvcs.control.controllers.common import (Measurement, Model, check_positive_gains,
                                               mu_vector_sf, nominal_voltage_sf, paper_kp,
                                               robust_term_sf)
from jaxvcs.core.host_arrays import host_array
from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.model.scalar_form import from_list, to_list, to_sf
from jaxvcs.model.smallmat import snorm, vadd, vdot, vscale

NEEDS_IA_DOT = False


class LegendreGains(NamedTuple):
    """Gains of the basis-function robust controller (all traced).

    kp: Kp(t) schedule (1/s; the paper's Smoothstep(5, 200, 2)). lam (V), beta (1/s):
    the robust term's lambda e^{-beta t}. gamma: adaptation rate of (41), V^-1 s^-1 m^-1
    scale. omega (rad/s): x = sin(omega t) of the basis.
    """

    kp: Any
    lam: jax.Array
    beta: jax.Array
    gamma: jax.Array
    omega: jax.Array


def init_state(config, params):
    return params.p0


def control_sf(config, params, coeffs: list, meas: Measurement, model: Model):
    """Scalar form: coeffs, meas and model hold lists; returns (v_cmd, dP/dt, aux) lists."""
    g = params.gains
    # xi is read by eta_hat and every dP/dt: computed once (XLA's default fusion only)
    xi = materialize_for_default_fusion(
        basis_sf(config.basis, jnp.sin(g.omega * meas.t), config.n_terms))
    eta_hat = vdot(coeffs, xi)
    mu = mu_vector_sf(model, meas.x)
    u_r = robust_term_sf(mu, eta_hat, g.lam, g.beta, meas.t)
    coeffs_dot = vscale(g.gamma * snorm(mu), xi)
    v_cmd = vadd(nominal_voltage_sf(model, meas.x, g.kp.evaluate(meas.t), meas.qd), u_r)
    return v_cmd, coeffs_dot, dict(eta=eta_hat)


def control(config, params, coeffs, meas: Measurement, model: Model):
    v_cmd, coeffs_dot, aux = control_sf(config, params, to_list(coeffs), to_sf(meas, matrices=True),
                                        to_sf(model, matrices=True))
    return jnp.stack(v_cmd), from_list(coeffs_dot, coeffs.dtype), aux


@register
class BasisRobust(Controller):
    """``legendre``: the proposed controller; gains :class:`LegendreGains`, state P
    (Config.n_terms,) with P(0) = params.p0."""

    name = "legendre"
    tunable = ("k0", "k1", "T", "lam", "beta", "gamma")

    def default_gains(self, robot=None, motors=None) -> LegendreGains:
        f = lambda v: host_array(v, float)   # no compiled conversions
        return LegendreGains(kp=paper_kp(), lam=f(1.0), beta=f(1.0), gamma=f(1000.0),
                             omega=f(2.0))

    def check(self, params, config):
        check_positive_gains(params.gains)
        import numpy as np
        p0 = np.asarray(params.p0, float)
        if p0.shape != (config.n_terms,):
            raise ValueError(f"p0 = shape {p0.shape}: must have shape ({config.n_terms},) "
                             "= (Config.n_terms,)")

    def init(self, config, params):
        return init_state(config, params)

    def control(self, config, params, state, meas, model):
        return control(config, params, state, meas, model)

    def control_sf(self, config, params, state, meas, model):
        return control_sf(config, params, state, meas, model)
