"""The paper's setting (docs/model.md, sections 3-4) as ready-made Params and Config.

Numbers: Table 3 motors, the circle (45) of radius 0.1 m around (0.75, 0.75, 0) m in 6 s,
Kp smoothstep k0 = 5, k1 = 200, T = 2 s (46), lambda = beta = 1, gamma = 1000,
omega = 2 rad/s, bounds ||R|| = 1.3, ||L|| = 0.002, ||phi|| = 2, disturbance 1 V at 4 s,
Jhat = 0.8 J, Krhat = 0.9 Kr. [choice] The robot starts at rest at the circle's centre,
elbow branch theta2 > 0. [choice] P(0) ~ U[0, 1) with a given seed.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.errors import InputError
from jaxvcs.kinematics import inverse_kinematics
from jaxvcs.motor import make_motors
from jaxvcs.params import Config, Gains, Params, Scenario, tree_astype
from jaxvcs.reference import Circle
from jaxvcs.robots.scara import scara

CENTER = (0.75, 0.75, 0.0)
RADIUS = 0.1
PATH_RATE = math.pi / 3.0
Q_GUESS = (-0.5, 1.8, -0.05)  # selects the elbow branch theta2 > 0


def paper_gains(**overrides) -> Gains:
    values = dict(k0=5.0, k1=200.0, T=2.0, lam=1.0, beta=1.0, gamma=1000.0, omega=2.0,
                  r_bound=1.3, l_bound=0.002, phi_bound=2.0)
    unknown = set(overrides) - set(values)
    if unknown:
        raise InputError(f"unknown gains {sorted(unknown)}: known are {sorted(values)}")
    values.update(overrides)
    for name, v in values.items():
        if not np.all(np.asarray(v) > 0):
            raise InputError(f"gain {name} = {v}: must be > 0")
    return Gains(**{k: jnp.asarray(v, float) for k, v in values.items()})


def paper_scenario(n_links: int = 4, n_dof: int = 3, seed: int = 0, **overrides) -> Scenario:
    values = dict(jhat_scale=0.8, krhat_scale=0.9, link_scale=np.ones(n_links),
                  r_scale=1.0, l_scale=1.0, km_scale=1.0, payload=0.0, dist_amp=1.0,
                  dist_onset=4.0, q0_offset=np.zeros(n_dof), noise_x=0.0, noise_xd=0.0,
                  noise_ia=0.0, noise_ia_dot=0.0)
    unknown = set(overrides) - set(values)
    if unknown:
        raise InputError(f"unknown scenario fields {sorted(unknown)}: known are {sorted(values)}")
    values.update(overrides)
    out = {k: jnp.asarray(v, float) for k, v in values.items()}
    return Scenario(**out, key=jax.random.key_data(jax.random.PRNGKey(seed)))


def random_p0(n_terms: int, seed: int = 0, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """[choice] P(0) 'selected randomly': a seeded uniform draw on [low, high)."""
    return np.random.default_rng(seed).uniform(low, high, n_terms)


def paper_params(config: Config = Config(), *, p0=None, p0_seed: int = 0, dtype=None,
                 gains: Gains | None = None, scenario: Scenario | None = None,
                 ctrl=None) -> Params:
    """Params of the paper's Simulations 1-2 (override gains / scenario / P(0))."""
    robot = scara()
    q0 = inverse_kinematics(robot, CENTER, Q_GUESS)
    if p0 is None:
        p0 = random_p0(config.n_terms, p0_seed)
    p0 = np.asarray(p0, float)
    if p0.shape != (config.n_terms,):
        raise InputError(f"p0 has shape {p0.shape}: expected ({config.n_terms},) = "
                         "(Config.n_terms,)")
    if ctrl is None:
        if config.controller == "adaptive_jacobian":
            from jaxvcs.controllers import adaptive_jacobian
            ctrl = adaptive_jacobian.default_params(robot)
        else:
            ctrl = ()
    params = Params(robot=robot, motors=make_motors(robot.n_dof),
                    task=Circle(center=jnp.asarray(CENTER), radius=jnp.asarray(RADIUS),
                                rate=jnp.asarray(PATH_RATE)),
                    gains=gains if gains is not None else paper_gains(),
                    scenario=scenario if scenario is not None
                    else paper_scenario(robot.n_links, robot.n_dof),
                    q0=jnp.asarray(q0), p0=jnp.asarray(p0), ctrl=ctrl)
    return tree_astype(params, dtype or jnp.result_type(float))
