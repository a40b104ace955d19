"""The proposed controller, Simulation 2 (docs/model.md, section 4, eqs. 30, 35, 36, 41, 43).

    eta_hat = P^T xi(sin(omega t)),   dP/dt = gamma ||mu|| xi,   mu = X~^T Jhat Krhat^{-1}
    v = Krhat Jhat^{-1} (Xd_dot + Kp X~) + y eta_hat / (||y|| + lam e^{-beta t}),  y = eta_hat mu^T

The basis xi is Legendre by default (Config.basis: chebyshev, fourier) with
Config.n_terms terms. Feedbacks: X and q only. The coefficients P are controller state,
integrated with the plant; P(0) = params.p0.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxvcs.bases import basis_sf
from jaxvcs.controllers.common import (Measurement, Model, meas_to_lists, model_to_lists,
                                       mu_vector_sf, nominal_voltage_sf, robust_term_sf)
from jaxvcs.smallmat import from_list, snorm, to_list, vadd, vdot, vscale

NEEDS_IA_DOT = False


def init_state(config, params):
    return params.p0


def control_sf(config, params, coeffs: list, meas: Measurement, model: Model):
    """Scalar form: coeffs, meas and model hold lists; returns (v_cmd, dP/dt, aux) lists."""
    g = params.gains
    xi = basis_sf(config.basis, jnp.sin(g.omega * meas.t), config.n_terms)
    eta_hat = vdot(coeffs, xi)
    mu = mu_vector_sf(model, meas.x)
    u_r = robust_term_sf(mu, eta_hat, g.lam, g.beta, meas.t)
    coeffs_dot = vscale(g.gamma * snorm(mu), xi)
    v_cmd = vadd(nominal_voltage_sf(model, meas.x), u_r)
    return v_cmd, coeffs_dot, dict(eta=eta_hat)


def control(config, params, coeffs, meas: Measurement, model: Model):
    v_cmd, coeffs_dot, aux = control_sf(config, params, to_list(coeffs), meas_to_lists(meas),
                                        model_to_lists(model))
    return jnp.stack(v_cmd), from_list(coeffs_dot, coeffs.dtype), aux
