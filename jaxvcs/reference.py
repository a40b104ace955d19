"""Desired task trajectory, disturbance and the proportional-gain schedule (docs/model.md, section 3, eqs. 45-46)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Circle(NamedTuple):
    """Xd(t) = center + radius (-cos(w t), -sin(w t), 0): the paper's path (45).

    center: (3,) m; radius: m; rate: w in rad/s (pi/3: one circle in 6 s).
    """

    center: jax.Array
    radius: jax.Array
    rate: jax.Array


def desired(task: Circle, t):
    """(Xd, Xd_dot) at time t, m and m/s."""
    c, s = jnp.cos(task.rate * t), jnp.sin(task.rate * t)
    zero = jnp.zeros_like(c)
    xd = task.center + task.radius * jnp.stack([-c, -s, zero])
    xd_dot = task.radius * task.rate * jnp.stack([s, -c, zero])
    return xd, xd_dot


def kp_schedule(k0, k1, T, t):
    """Smoothstep gain k(t) = k0 + (k1 - k0)(3 s^2 - 2 s^3), s = min(t/T, 1), 1/s.

    With k0 = 5, k1 = 200, T = 2 this is the paper's (46):
    5 + 146.25 t^2 - 48.75 t^3 for t <= 2, 200 after.
    """
    s = jnp.clip(t / T, 0.0, 1.0)
    return k0 + (k1 - k0) * s * s * (3.0 - 2.0 * s)


def disturbance(amplitude, onset, t, n: int):
    """phi(t): a step of `amplitude` volts on every motor from t >= onset, (n,)."""
    return jnp.where(t >= onset, amplitude, 0.0) * jnp.ones(n, jnp.result_type(t, amplitude))


def desired_sf(task: Circle, t):
    """(Xd, Xd_dot) at t as 3-lists (scalar form); the zero z-velocity is a literal."""
    c, s = jnp.cos(task.rate * t), jnp.sin(task.rate * t)
    rr = task.radius * task.rate
    xd = [task.center[0] + task.radius * -c, task.center[1] + task.radius * -s,
          task.center[2]]
    return xd, [rr * s, rr * -c, 0.0]


def disturbance_sf(amplitude, onset, t, n: int) -> list:
    """phi(t) as an n-list (the same scalar on every motor)."""
    return [jnp.where(t >= onset, amplitude, 0.0)] * n
