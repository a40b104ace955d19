"""A plug-in task-space PD law with static options of its own (tests/test_controller_options.py):
the options are fields of the (frozen, so hashable and a valid static Config entry)
dataclass, so nothing outside this file changes to add one.

    v = Krhat Jhat^-1 (Xd_dot + kp X~ [+ kd (Xd_dot - X_dot)])

``damping`` switches the kd term (structure: a different program), ``order`` raises
X~'s gain to kp * order (an option the law reads at trace time).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

import jaxvcs


class OptionsGains(NamedTuple):
    kp: jax.Array   # 1/s
    kd: jax.Array   # dimensionless


@dataclasses.dataclass(frozen=True)
class OptionsPD(jaxvcs.Controller):
    damping: bool = True
    order: int = 1
    tunable = ("kp", "kd")
    gain_bounds = dict(kp=(1.0, 500.0), kd=(1e-3, 10.0))

    def __post_init__(self):
        if not isinstance(self.order, int) or self.order < 1:
            raise ValueError(f"order = {self.order!r}: must be an int >= 1")

    def default_gains(self, robot, motors):
        return OptionsGains(kp=jnp.asarray(20.0), kd=jnp.asarray(0.2))

    def control(self, config, params, state, meas, model):
        g = params.gains
        w = model.xd_dot + self.order * g.kp * (model.xd - meas.x)
        if self.damping:
            w = w + g.kd * (model.xd_dot - meas.x_dot)
        return model.krhat * jnp.linalg.solve(model.jhat, w), (), {}
