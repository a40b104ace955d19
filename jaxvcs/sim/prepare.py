"""What a closed-loop or open-loop step needs that does not depend on the state, and the
pieces the plant and the loop share: the scenario's true plant, the prepared tables
(:class:`Prepared`, built once per rollout), the measurement-noise samples of a step and
the singularity measure.

Below both :mod:`jaxvcs.sim.plant` and :mod:`jaxvcs.sim.closed_loop` (the plant's public
step and measurement build the same preparation as the loop, with no import of the loop).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.model.dynamics import inertials_sf
from jaxvcs.model.kinematics import dh_table, scale_links, true_table
from jaxvcs.model.linalg import det_psd_lists
from jaxvcs.model.motor import Motors, motor_lists
from jaxvcs.model.robot import Robot, with_payload
from jaxvcs.model.smallmat import sdet3, sgram, to_list
from jaxvcs.model.task_space import dimension, space_of
from jaxvcs.sim.params import Params, Config


def true_plant(params: Params) -> tuple[Robot, Motors]:
    """The plant the scenario describes: link lengths, payload, motor constants.

    The closed loop's hot path (:func:`prepare`) relies on this changing only the link
    lengths (DH column a, or a general frame's translations fixed_xyz) of the kinematics:
    theta, d and the rotations stay the nominal ones, so the true and the nominal robot
    share one set of joint sines and cosines.
    """
    sc = params.scenario.plant
    robot = scale_links(params.robot, sc.link_scale)
    robot = with_payload(robot, sc.payload)
    m = params.motors
    motors = m._replace(R=m.R * sc.r_scale, L=m.L * sc.l_scale, Km=m.Km * sc.km_scale,
                        Kb=m.Kb * sc.km_scale)
    return robot, motors


class Prepared(NamedTuple):
    """What a step needs that does not depend on the state: built once per rollout."""

    joint_types: tuple
    table_true: list      # dh_table of the true robot
    table_nom: list       # dh_table of the nominal robot (the controller's Jhat)
    shared_trig: bool     # both tables share theta, d, alpha (true_plant changes only a)
    inertials: list       # true robot, payload included
    gravity: list
    motors: dict          # true motors, motor_lists
    kr_true: list
    krhat: list
    v_max: list


def prepare(params: Params, plant=None) -> Prepared:
    """What a step needs that does not depend on the state (true plant tables, motor
    lists, Krhat), built once per rollout: :class:`Prepared`. plant: an explicit
    (robot, motors) true plant; None: ``true_plant(params)``."""
    nominal = params.robot
    table_nom = dh_table(nominal)
    if plant is None:
        robot, motors = true_plant(params)
        # true_plant scales the link lengths and adds the payload; theta, d and the
        # rotations are the nominal ones, so both robots share one set of joint trig.
        table_true = true_table(nominal, robot)
        shared = True
    else:
        robot, motors = plant
        table_true, shared = dh_table(robot), False
    m = motor_lists(motors)
    kr_hat = params.scenario.knowledge.krhat_scale * params.motors.kr
    return Prepared(joint_types=robot.joint_types, table_true=table_true,
                     table_nom=table_nom, shared_trig=shared, inertials=inertials_sf(robot),
                     gravity=to_list(robot.gravity), motors=m, kr_true=m["kr"],
                     krhat=to_list(kr_hat), v_max=m["v_max"])


def noise_samples(config: Config, params: Params, k, n: int, dtype):
    """Measurement noise samples of step k as lists (None when Config.noise is off)."""
    if not config.noise:
        return None
    sc = params.scenario.sensors
    m = dimension(space_of(params.task))   # task coordinates (3: the paper's position)
    key = jax.random.fold_in(jax.random.wrap_key_data(sc.key), k)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    return tuple(to_list(v) for v in (
        sc.noise_x * jax.random.normal(k1, (m,), dtype),
        sc.noise_xd * jax.random.normal(k2, (m,), dtype),
        sc.noise_ia * jax.random.normal(k3, (n,), dtype),
        sc.noise_ia_dot * jax.random.normal(k4, (n,), dtype)))


def _gram(j: list) -> list:
    """J J^T (m x m lists) of an m x n J: unrolled for m <= 3; for a pose (m = 6) one
    contraction of the stacked J (36 dot products of n unrolled were ~460 traced
    operations of the Panda's step, issue 28)."""
    if len(j) <= 3:
        return sgram(j)
    shape = jnp.broadcast_shapes(*[jnp.shape(v) for row in j for v in row])
    a = jnp.stack([jnp.stack([jnp.broadcast_to(jnp.asarray(v), shape) for v in row])
                   for row in j])                       # (m, n, *S)
    g = jnp.einsum("ik...,jk...->ij...", a, a)
    return [[g[r, c] for c in range(len(j))] for r in range(len(j))]


def det_measure(j: list):
    """|det J| for n = 3 (m^2 for the SCARA); sqrt(det(J J^T)) otherwise (the
    manipulability, equal to |det J| when J is square): the distance to a singularity.
    A task of m != 3 coordinates (planar, pose): sqrt(det(J J^T)) of its m x n J, the
    Gram's determinant unrolled in scalar form (:func:`jaxvcs.model.linalg.det_psd_lists`,
    no pivoting: the Gram is positive semi-definite): no LAPACK call, so the program can
    be saved and reloaded (jaxvcs.jobs.compile_cache)."""
    if len(j) != 3:
        return jnp.sqrt(jnp.maximum(det_psd_lists(_gram(j)), 0.0))
    if len(j[0]) == len(j):
        return sdet3(j)
    return jnp.sqrt(jnp.maximum(sdet3(sgram(j)), 0.0))


__all__ = ["Prepared", "det_measure", "noise_samples", "prepare", "true_plant"]
