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

from jaxvcs.core.errors import InputError
from jaxvcs.core.host_arrays import host_array
from jaxvcs.model.joint_limits import start_inside_limits
from jaxvcs.model.task_space import check_joints, space_of
from jaxvcs.model.motor import make_motors
from jaxvcs.control import controllers
from jaxvcs.core.named import leaf_names, replace_named
from jaxvcs.sim.params import Config, Params, Scenario, tree_astype
from jaxvcs.control.reference import Circle, as_trajectory
from jaxvcs.model.robots.scara import scara

CENTER = (0.75, 0.75, 0.0)
RADIUS = 0.1
PATH_RATE = math.pi / 3.0
Q_GUESS = (-0.5, 1.8, -0.05)  # selects the elbow branch theta2 > 0


def paper_gains(controller: str = "legendre", robot=None, motors=None, **overrides):
    """The paper's gains of a controller (its own gains pytree), with named overrides.

    legendre / conventional / none: Kp = Smoothstep(5, 200, 2) (46), lambda = beta = 1,
    gamma = 1000, omega = 2 (legendre), ||R|| = 1.3, ||L|| = 0.002, ||phi|| = 2
    (conventional). Other controllers: their ``default_gains(robot, motors)`` (robot
    defaults to the SCARA). overrides: leaf names (``k1=100``, ``gamma=8000``), each
    > 0; a wrong name raises InputError listing the controller's gains.
    """
    from jaxvcs.sim.pieces import check_gains_leaves, piece_label
    ctrl = controllers.get(controller)
    if robot is None:
        robot = scara()
    where = f"controller {piece_label(ctrl)}"
    try:
        gains = ctrl.default_gains(robot, motors if motors is not None
                                   else make_motors(robot.n_dof))
    except NotImplementedError:
        raise InputError(f"{where}: has no method default_gains(robot, motors) -> its gains "
                         "pytree; define it") from None
    except Exception as e:  # noqa: BLE001 - the user's code: one line
        raise InputError(f"{where}: default_gains(robot, motors) raised "
                         f"{type(e).__name__}: {e}") from None
    check_gains_leaves(gains, f"{where}: default_gains(robot, motors)")
    if overrides:
        names = leaf_names(gains)
        unknown = sorted(set(overrides) - set(names)
                         - {n for n in overrides if "." in n})
        if unknown:
            raise InputError(f"unknown gains {unknown} for controller {controller!r}: its "
                             f"gains are {list(names)}")
        for name, v in overrides.items():
            if isinstance(v, (bool, str)) or np.asarray(v).dtype.kind not in "fiu":
                raise InputError(f"gain {name} = {v!r}: must be a number")
            if not np.all(np.isfinite(np.asarray(v, float))):
                raise InputError(f"gain {name} = {v}: must be finite")
            if not np.all(np.asarray(v) > 0):
                raise InputError(f"gain {name} = {v}: must be > 0")
        gains = replace_named(gains, overrides, what=f"{controller} gains")
    return tree_astype(gains, jnp.result_type(float))


def paper_scenario(n_links: int = 4, n_dof: int = 3, seed: int = 0, **overrides) -> Scenario:
    values = dict(jhat_scale=0.8, krhat_scale=0.9, link_scale=np.ones(n_links),
                  r_scale=1.0, l_scale=1.0, km_scale=1.0, payload=0.0, dist_amp=1.0,
                  dist_onset=4.0, q0_offset=np.zeros(n_dof), noise_x=0.0, noise_xd=0.0,
                  noise_ia=0.0, noise_ia_dot=0.0, encoder_counts=0.0)
    unknown = set(overrides) - set(values)
    if unknown:
        raise InputError(f"unknown scenario fields {sorted(unknown)}: known are {sorted(values)}")
    values.update(overrides)
    out = {k: host_array(v, float) for k, v in values.items()}   # no compiled conversions
    return Scenario(**out, key=jax.random.key_data(jax.random.PRNGKey(seed)))


def random_p0(n_terms: int, seed: int = 0, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """[choice] P(0) 'selected randomly': a seeded uniform draw on [low, high)."""
    return np.random.default_rng(seed).uniform(low, high, n_terms)


def paper_circle() -> Circle:
    """The paper's path (45): radius 0.1 m around (0.75, 0.75, 0) m, once in 6 s."""
    return Circle(center=jnp.asarray(CENTER), radius=jnp.asarray(RADIUS),
                  rate=jnp.asarray(PATH_RATE))


def paper_params(config: Config = Config(), *, p0=None, p0_seed: int = 0, dtype=None,
                 gains=None, scenario: Scenario | None = None, task=None, robot=None,
                 motors=None, q0=None, q_guess=None) -> Params:
    """Params of the paper's Simulations 1-3, or the paper's setting with parts swapped.

    gains: the controller's gains pytree, or a dict of named overrides of
    :func:`paper_gains` (e.g. ``{"gamma": 8000}``); None: the paper's. task: any
    trajectory (or a function t -> xd, wrapped by
    :class:`~jaxvcs.control.reference.FromFunction`); None: the paper's circle. robot, motors:
    another robot (None: the SCARA, Table 3 motors). q0: initial joint position; None:
    inverse kinematics of the start point from q_guess (the paper's circle: its centre,
    [choice] elbow branch theta2 > 0; another task: Xd(0)), inside the robot's joint
    limits (:func:`jaxvcs.model.joint_limits.start_inside_limits`: InputError naming the
    joint when no solution inside them is found).
    """
    robot = scara() if robot is None else robot
    motors = make_motors(robot.n_dof) if motors is None else motors
    given = task is not None
    if not given:
        task = paper_circle()
    else:
        try:
            task = as_trajectory(task)
        except TypeError as e:
            raise InputError(str(e)) from None

    def start():
        """The task's start Xd(0): the paper circle's centre, a given task's after its
        checks (before its numbers are used)."""
        if not given:
            return CENTER
        from jaxvcs.sim.pieces import check_trajectory
        check_trajectory(task, config.horizon)
        return np.asarray(task.evaluate(jnp.asarray(0.0))[0], float)

    def start_q0():
        xd = start()
        guess = q_guess if q_guess is not None else (Q_GUESS if robot.n_dof == 3
                                                      else np.zeros(robot.n_dof))
        space = space_of(task)
        check_joints(space, robot.n_dof, robot.name)
        # [issue 30] inside the robot's joint limits (unchanged where the plain solve
        # already is): wrapped by whole turns, else searched inside, else refused
        return start_inside_limits(robot, space, xd, guess)

    if q0 is None:
        # a second run of the same start reads its q0 (bits included) from the compile
        # cache, with the checks it passed, instead of tracing and running the inverse
        # kinematics' programs again (jaxvcs.jobs.compile_cache.remembered; off without
        # the cache, and for a plug-in's trajectory)
        from jaxvcs.jobs.compile_cache import remembered
        q0 = remembered(f"jaxvcs.studies.paper_params q0|given task {given}",
                        (robot, task, None if q_guess is None else np.asarray(q_guess, float),
                         np.float64(config.horizon)), start_q0)
    elif given:
        start()
    if p0 is None:
        p0 = random_p0(config.n_terms, p0_seed)
    p0 = np.asarray(p0, float)
    if p0.shape != (config.n_terms,):
        raise InputError(f"p0 has shape {p0.shape}: expected ({config.n_terms},) = "
                         "(Config.n_terms,)")
    if gains is None or isinstance(gains, dict):
        gains = paper_gains(config.controller, robot, motors, **(gains or {}))
    else:
        from jaxvcs.sim.pieces import check_gains_leaves
        check_gains_leaves(gains, "paper_params(gains=...)")
    params = Params(robot=robot, motors=motors, task=task, gains=gains,
                    scenario=scenario if scenario is not None
                    else paper_scenario(robot.n_links, robot.n_dof),
                    q0=host_array(q0), p0=host_array(p0))
    return tree_astype(params, dtype or jnp.result_type(float))
