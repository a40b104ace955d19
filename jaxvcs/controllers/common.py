"""Pieces shared by the task-space voltage controllers (docs/model.md, section 4)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.smallmat import (adjugate3, det3, matvec, mtvec, mvec, sadjugate3, sdet3, snorm,
                              to_list, vadd, vecmat, vscale, vsub)


class Measurement(NamedTuple):
    """What the sensors give the controller at time t (noise already added).

    In the scalar form (``control_sf``) the same fields hold lists of scalars.

    t: s. q (n,): encoders. qd (n,): joint rates (only the adaptive Jacobian controller
    uses them). x, x_dot (3,): task position, m, and velocity, m/s (a task-space
    sensor). ia (n,), ia_dot (n,): motor currents, A, and their rate, A/s.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    x: jax.Array
    x_dot: jax.Array
    ia: jax.Array
    ia_dot: jax.Array


class Model(NamedTuple):
    """The controller's knowledge and the reference at time t.

    jhat (3, n): nominal Jacobian Jhat(q). krhat (n,): diagonal of the Kr estimate.
    j_true (3, n), kr_true (n,): the true values, used only where docs/model.md says the
    controller is told them (the conventional bound's kinematic term). xd, xd_dot (3,):
    desired task position and velocity. kp: scalar proportional gain k(t).
    In the scalar form (``control_sf``) vectors are lists and matrices lists of rows.
    """

    jhat: jax.Array
    krhat: jax.Array
    j_true: jax.Array
    kr_true: jax.Array
    xd: jax.Array
    xd_dot: jax.Array
    kp: jax.Array


def safe_norm(x: jax.Array) -> jax.Array:
    """Euclidean norm with a zero (not NaN) gradient at x = 0."""
    sq = jnp.sum(x * x)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def jhat_inverse_apply(jhat: jax.Array, w: jax.Array) -> jax.Array:
    """Jhat^{-1} w for a square 3x3 Jhat, in closed form (adjugate / determinant)."""
    return matvec(adjugate3(jhat), w) / det3(jhat)


def nominal_voltage(model: Model, x: jax.Array) -> jax.Array:
    """Krhat Jhat^{-1} (Xd_dot + Kp X~): the nominal part of (17) and (43), V."""
    x_err = model.xd - x
    return model.krhat * jhat_inverse_apply(model.jhat, model.xd_dot + model.kp * x_err)


def mu_vector(model: Model, x: jax.Array) -> jax.Array:
    """mu^T = (X~^T Jhat Krhat^{-1})^T, (n,), of (24) / (36)."""
    return vecmat(model.xd - x, model.jhat) / model.krhat


def robust_term(mu: jax.Array, eta: jax.Array, lam, beta, t) -> jax.Array:
    """u_r = y eta / (||y|| + lam e^{-beta t}), y = eta mu^T: (23) / (35), V."""
    y = eta * mu
    return y * eta / (safe_norm(y) + lam * jnp.exp(-beta * t))


# Scalar form (lists; see jaxvcs.smallmat): what the closed loop's hot path calls.

def jhat_inverse_apply_sf(jhat: list, w: list) -> list:
    det = sdet3(jhat)
    return [v / det for v in mvec(sadjugate3(jhat), w)]


def nominal_voltage_sf(model: Model, x: list) -> list:
    x_err = vsub(model.xd, x)
    w = jhat_inverse_apply_sf(model.jhat, vadd(model.xd_dot, vscale(model.kp, x_err)))
    return [k * v for k, v in zip(model.krhat, w)]


def mu_vector_sf(model: Model, x: list) -> list:
    return [v / k for v, k in zip(mtvec(model.jhat, vsub(model.xd, x)), model.krhat)]


def robust_term_sf(mu: list, eta, lam, beta, t) -> list:
    y = vscale(eta, mu)
    den = snorm(y) + lam * jnp.exp(-beta * t)
    return [v * eta / den for v in y]


def meas_to_lists(meas: Measurement) -> Measurement:
    """Array Measurement -> scalar form."""
    return Measurement(*(m if jnp.ndim(m) == 0 else to_list(m) for m in meas))


def model_to_lists(model: Model) -> Model:
    return Model(*(m if jnp.ndim(m) == 0 else to_list(m) for m in model))
