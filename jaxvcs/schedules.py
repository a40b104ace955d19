"""Time schedules of a controller gain: pytrees with ``evaluate(t) -> k``.

A schedule is part of a controller's gains (e.g. ``LegendreGains.kp``), so its numbers
are traced leaves: a Monte-Carlo over them never recompiles and the tuner differentiates
through them. Any pytree with an ``evaluate(t)`` method returning a scalar works.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


def kp_schedule(k0, k1, T, t):
    """Smoothstep gain k(t) = k0 + (k1 - k0)(3 s^2 - 2 s^3), s = min(t/T, 1), 1/s.

    With k0 = 5, k1 = 200, T = 2 this is the paper's (46):
    5 + 146.25 t^2 - 48.75 t^3 for t <= 2, 200 after.
    """
    s = jnp.clip(t / T, 0.0, 1.0)
    return k0 + (k1 - k0) * s * s * (3.0 - 2.0 * s)


class Smoothstep(NamedTuple):
    """k(t) rising smoothly from k0 to k1 (both 1/s) over T seconds, then constant.

    Its leaves are addressed by name in gains files and the tuner: ``k0``, ``k1``, ``T``.
    """

    k0: jax.Array
    k1: jax.Array
    T: jax.Array

    def evaluate(self, t) -> jax.Array:
        """k(t), 1/s."""
        return kp_schedule(self.k0, self.k1, self.T, t)


class Constant(NamedTuple):
    """k(t) = k (1/s) at all times."""

    k: jax.Array

    def evaluate(self, t) -> jax.Array:
        return self.k + jnp.zeros_like(t)
