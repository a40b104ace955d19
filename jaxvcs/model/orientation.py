"""Rotations on SO(3) for the pose task (docs/task_spaces.md): the exponential and the
logarithm (rotation vectors, rad), and the inverses of SO(3)'s left and right Jacobians,
which turn angular velocities (rad/s) into the rate of a rotation-vector error.

Scalar form (lists of scalars, :mod:`jaxvcs.model.smallmat`) so the closed loop's hot
path uses them as it uses the kinematics; :func:`exp`, :func:`log` are the array forms.
Every function is smooth at the identity (series below THETA_SMALL, so grad has no NaN
there); the logarithm needs the rotation angle below pi (a tracking error of pi rad is
a failure anyway, and the rotation vector is not unique there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.model.smallmat import from_list, mmul, smul, ssum, to_list, vdot

# below this squared angle (rad^2) the series replace the closed forms, whose 0/0 would
# give a NaN value or gradient; the series' truncation error there is below 1e-16
THETA_SMALL2 = 1e-6


def hat_sf(v: list) -> list:
    """The skew matrix v^ (3x3 list) with v^ w = v x w."""
    return [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]


def vee_sf(a: list) -> list:
    """(a - a^T) / 2 as a vector: the inverse of hat_sf on skew matrices."""
    return [0.5 * (a[2][1] - a[1][2]), 0.5 * (a[0][2] - a[2][0]), 0.5 * (a[1][0] - a[0][1])]


def _safe(theta2, closed, series):
    """closed(theta2) away from 0, series(theta2) near it, with no NaN in either branch."""
    small = theta2 < THETA_SMALL2
    return jnp.where(small, series(theta2), closed(jnp.where(small, 1.0, theta2)))


def _combine(a, b, v: list, sign: float) -> list:
    """I + sign a v^ + b v^ v^ (3x3 list)."""
    h = hat_sf(v)
    h2 = mmul(h, h)
    eye = lambda i, j: 1.0 if i == j else 0.0
    return [[eye(i, j) + smul(sign * a, h[i][j]) + smul(b, h2[i][j]) for j in range(3)]
            for i in range(3)]


def exp_sf(r: list) -> list:
    """Rotation matrix exp(r^) of the rotation vector r (rad), Rodrigues' formula."""
    t2 = vdot(r, r)
    a = _safe(t2, lambda s: jnp.sin(jnp.sqrt(s)) / jnp.sqrt(s), lambda s: 1.0 - s / 6.0)
    b = _safe(t2, lambda s: (1.0 - jnp.cos(jnp.sqrt(s))) / s, lambda s: 0.5 - s / 24.0)
    return _combine(a, b, r, 1.0)


def log_sf(rot: list) -> list:
    """Rotation vector (rad) of a rotation matrix with angle < pi: log(R)^vee."""
    w = vee_sf(rot)                                   # sin(theta) * axis
    s2 = vdot(w, w)
    c = 0.5 * (ssum([rot[0][0], rot[1][1], rot[2][2]]) - 1.0)   # cos(theta)
    # theta / sin(theta) from (sin^2, cos): atan2 keeps it accurate at small and large angles
    # (the series only near the identity, c > 0: near pi, sin theta -> 0 too)
    small = (s2 < THETA_SMALL2) & (c > 0)
    s_safe = jnp.where(small, 1.0, s2)
    f = jnp.where(small, 1.0 + s2 / 6.0,
                  jnp.arctan2(jnp.sqrt(s_safe), c) / jnp.sqrt(s_safe))
    return [smul(f, v) for v in w]


def _inv_jacobian_coeff(t2):
    """1/theta^2 - (1 + cos theta) / (2 theta sin theta), its series 1/12 + theta^2/720.
    Computed once, before the nine entries that read it (XLA's default fusion only,
    jaxvcs.model.fusion: its tangent was copied into each)."""
    def closed(s):
        th = jnp.sqrt(s)
        return 1.0 / s - (1.0 + jnp.cos(th)) / (2.0 * th * jnp.sin(th))
    return materialize_for_default_fusion(
        _safe(t2, closed, lambda s: 1.0 / 12.0 + s / 720.0))


def left_jacobian_inverse_sf(e: list) -> list:
    """J_l(e)^-1 = I - e^/2 + k e^ e^ (3x3 list): d/dt log(R) = J_l^-1 omega for
    dR/dt = omega^ R (omega in the fixed frame, rad/s)."""
    return _combine(0.5, _inv_jacobian_coeff(vdot(e, e)), e, -1.0)


def right_jacobian_inverse_sf(e: list) -> list:
    """J_r(e)^-1 = I + e^/2 + k e^ e^ (3x3 list): d/dt log(R) = J_r^-1 omega_b for
    dR/dt = R omega_b^ (omega_b in the moving frame); J_r^-1 = J_l^-1 exp(e^). Computed
    once, before every entry of a pose task's Jacobian reads it (XLA's default fusion
    only; J_l^-1, read by the three entries of Xd_dot, made more kernels materialized)."""
    return materialize_for_default_fusion(
        _combine(0.5, _inv_jacobian_coeff(vdot(e, e)), e, 1.0))


def exp(r: jax.Array) -> jax.Array:
    """Array form of :func:`exp_sf`: (3,) rad -> (3, 3)."""
    r = jnp.asarray(r)
    return from_list(exp_sf(to_list(r)), r.dtype)


def log(rot: jax.Array) -> jax.Array:
    """Array form of :func:`log_sf`: (3, 3) -> (3,) rad."""
    rot = jnp.asarray(rot)
    return from_list(log_sf(to_list(rot)), rot.dtype)
