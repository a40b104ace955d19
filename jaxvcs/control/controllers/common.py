"""Pieces shared by the task-space voltage controllers (docs/model.md, section 4)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control.schedules import Smoothstep
from jaxvcs.core.errors import InputError
from jaxvcs.core.named import named_leaves
from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.model.smallmat import (mmul, mtrans, mtvec, mvec, sadjugate3, scho_factor,
                                   scho_solve_columns, scho_solve_factored, scho_solve_spd,
                                   sdet3, sgram, sinv3, snorm, vadd, vscale, vsub)

# n != 3 joints (docs/redundancy.md): Jhat^+ = Jhat^T (Jhat Jhat^T + rho^2 I)^-1, the damped
# least-squares inverse; rho (m) keeps it bounded near singular poses at a relative error
# rho^2 / sigma^2 in the commanded task velocity (1e-4 / 0.24^2 = 0.17 % on the Puma's
# circle). For n > 3 the self-motion is damped: -k_N (I - Jhat^+ Jhat) qdot.
PINV_DAMPING = 1e-2       # rho, m
NULL_SPACE_DAMPING = 1.0  # k_N, dimensionless


class Measurement(NamedTuple):
    """What the sensors give the controller at time t (noise already added).

    In the scalar form (``control_sf``) the same fields hold lists of scalars.

    t: s. q (n,): encoders. qd (n,): joint rates (only the adaptive Jacobian controller
    uses them). x, x_dot (m,): task coordinates and their rate, m the task space's
    dimension (the paper's position: (3,) m and m/s; planar 2, pose 6 with x = (p, -e),
    docs/task_spaces.md), a task-space sensor. ia (n,), ia_dot (n,): motor currents, A,
    and their rate, A/s. Every loop builds it in one place (jaxvcs.sim.law_inputs).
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

    jhat (m, n): nominal task Jacobian Jhat(q), m the task space's dimension (3 for the
    paper's position). krhat (n,): diagonal of the Kr estimate. j_true (m, n), kr_true
    (n,): the true values, used only where docs/model.md says the controller is told them
    (the conventional bound's kinematic term). xd, xd_dot (m,): desired task coordinates
    and rate (the position's m, m/s; the pose's (p_d, 0) and exact rate), xd_ddot (m,) the
    trajectory's acceleration (m/s^2): from its ``evaluate`` at t. Every loop builds it in
    one place (jaxvcs.sim.law_inputs). In the scalar form (``control_sf``) vectors are lists
    and matrices lists of rows.
    """

    jhat: jax.Array
    krhat: jax.Array
    j_true: jax.Array
    kr_true: jax.Array
    xd: jax.Array
    xd_dot: jax.Array
    xd_ddot: jax.Array


def safe_norm(x: jax.Array) -> jax.Array:
    """Euclidean norm with a zero (not NaN) gradient at x = 0."""
    sq = jnp.sum(x * x)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


# Scalar form (lists; see jaxvcs.model.smallmat): what the closed loop's hot path calls.

def is_square(jhat: list) -> bool:
    """Jhat (3 x n lists) is square: n = 3, the paper's case (Assumption 2)."""
    return len(jhat[0]) == len(jhat)


def _damped_gram(jhat: list) -> list:
    """Jhat Jhat^T + rho^2 I (3 x 3), m^2."""
    a = sgram(jhat)
    rho2 = PINV_DAMPING ** 2
    return [[v + rho2 if i == j else v for j, v in enumerate(row)] for i, row in enumerate(a)]


def _gram_other(jhat: list) -> list:
    """A task of m != 3 coordinates (docs/task_spaces.md): Jhat Jhat^T (m x m), plus
    rho^2 I when Jhat is not square (n > m). Square: Jhat^T (Jhat Jhat^T)^-1 = Jhat^-1."""
    a = sgram(jhat)
    if is_square(jhat):
        return a
    rho2 = PINV_DAMPING ** 2
    return [[v + rho2 if i == j else v for j, v in enumerate(row)] for i, row in enumerate(a)]


def _solve_other(jhat: list, w: list) -> list:
    """Jhat^T (Jhat Jhat^T [+ rho^2 I])^-1 w for m != 3 (Cholesky of the m x m Gram)."""
    return mtvec(jhat, scho_solve_spd(_gram_other(jhat), w))


def jhat_inverse_sf(jhat: list) -> list:
    """Jhat^-1 (n = 3) or the damped pseudo-inverse Jhat^+ (n x 3 lists); for a task of
    m != 3 coordinates (m x n Jhat) the inverse (n = m) or the damped Jhat^+ (n x m)."""
    m = len(jhat)
    if m != 3:   # one Gram and one factorization for the m columns
        eye = [[1.0 if i == k else 0.0 for k in range(m)] for i in range(m)]
        gram_inv = scho_solve_columns(
            materialize_for_default_fusion(scho_factor(_gram_other(jhat))), eye)
        return mtrans([mtvec(jhat, [row[k] for row in gram_inv]) for k in range(m)])
    if is_square(jhat):
        return sinv3(jhat)
    return mmul(mtrans(jhat), sinv3(_damped_gram(jhat)))


def jhat_inverse_apply_sf(jhat: list, w: list) -> list:
    """Jhat^-1 w (n = 3, closed form) or Jhat^+ w (n != 3), (n,) lists (m != 3 task
    coordinates: :func:`jhat_inverse_sf`'s matrix applied by one Cholesky solve)."""
    if len(jhat) != 3:
        return _solve_other(jhat, w)
    if is_square(jhat):
        det = sdet3(jhat)
        return [v / det for v in mvec(sadjugate3(jhat), w)]
    a = _damped_gram(jhat)
    det = sdet3(a)
    return mtvec(jhat, [v / det for v in mvec(sadjugate3(a), w)])


def kp_apply_sf(kp, x_err: list) -> list:
    """Kp X~ (m,) list, 1/s x m: kp a scalar (Kp = k I, the paper's (46)) or an (m,)
    array, the diagonal of a per-task-axis Kp (jaxvcs.control.schedules.MonotoneSpline per
    axis). Any other shape is an InputError (raised while tracing, before any run)."""
    shape = jnp.shape(kp)
    if shape == ():
        return vscale(kp, x_err)
    if shape != (len(x_err),):
        raise InputError(f"the Kp(t) schedule returned shape {shape}: it must be a scalar "
                         f"(one gain for every task axis) or ({len(x_err)},), one gain per "
                         "task axis")
    return [kp[i] * e for i, e in enumerate(x_err)]


def nominal_voltage_sf(model: Model, x: list, kp, qd: list | None = None) -> list:
    """Krhat Jhat^{-1} (Xd_dot + Kp X~): the nominal part of (17) and (43), V; kp (1/s)
    a scalar, Kp = kp I, or the (m,) diagonal of a per-task-axis Kp (:func:`kp_apply_sf`).

    n != 3: Jhat^+ in place of Jhat^-1; for n > 3 and qd (rad/s) given, plus the
    null-space damping -k_N (I - Jhat^+ Jhat) qd (qd is not read when n = 3).
    """
    x_err = vsub(model.xd, x)
    if len(model.jhat) != 3:   # both applications share one Gram and its factorization
        lower = materialize_for_default_fusion(scho_factor(_gram_other(model.jhat)))
        # the solve's m values are read by all n entries of Jhat^T y: computed once
        # (XLA's default fusion only; issue 28, eleventh step)
        inverse = lambda v: mtvec(model.jhat, materialize_for_default_fusion(
            scho_solve_factored(lower, v)))
    else:
        inverse = lambda v: jhat_inverse_apply_sf(model.jhat, v)
    w = inverse(vadd(model.xd_dot, kp_apply_sf(kp, x_err)))
    if qd is not None and len(model.jhat[0]) > len(model.jhat):
        null = vsub(qd, inverse(mvec(model.jhat, qd)))
        w = vsub(w, vscale(NULL_SPACE_DAMPING, null))
    return [k * v for k, v in zip(model.krhat, w)]


def mu_vector_sf(model: Model, x: list) -> list:
    """mu^T = (X~^T Jhat Krhat^{-1})^T, (n,), of (24) / (36). Computed once, before the
    robust term's norm and entries read it (XLA's default fusion only)."""
    return materialize_for_default_fusion(
        [v / k for v, k in zip(mtvec(model.jhat, vsub(model.xd, x)), model.krhat)])


def robust_term_sf(mu: list, eta, lam, beta, t) -> list:
    """u_r = y eta / (||y|| + lam e^{-beta t}), y = eta mu^T: (23) / (35), V."""
    y = vscale(eta, mu)
    den = snorm(y) + lam * jnp.exp(-beta * t)
    return [v * eta / den for v in y]


def check_positive_gains(gains) -> None:
    """The paper controllers' rule: every gain finite and > 0, the bounds (``*_bound``)
    >= 0. Raises ValueError naming the gain."""
    import numpy as np

    for name, v in named_leaves(gains).items():
        a = np.asarray(v, float)
        bound = name.endswith("_bound")
        shown = a.tolist()
        if not np.all(np.isfinite(a)):
            raise ValueError(f"gains.{name} = {shown}: must be finite")
        if not (np.all(a >= 0) if bound else np.all(a > 0)):
            raise ValueError(f"gains.{name} = {shown}: must be {'>= 0' if bound else '> 0'}")


def paper_kp():
    """The paper's Kp(t) of (46): the smoothstep 5 -> 200 1/s over 2 s."""
    return Smoothstep(k0=jnp.asarray(5.0), k1=jnp.asarray(200.0), T=jnp.asarray(2.0))
