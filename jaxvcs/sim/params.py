"""The pytrees of a closed-loop simulation: static Config, traced Params and State.

Rule: everything a study varies (gains, uncertainty scenario, initial state, tables) is
an array leaf of :class:`Params` and is traced, so a new value never recompiles and can
be vmapped or differentiated; everything structural (which controller, basis, number of
terms, step, horizon, integrator) lives in the frozen, hashable :class:`Config` (by concern: :mod:`jaxvcs.sim.config`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control import controllers
from jaxvcs.model.motor import Motors
from jaxvcs.model.robot import Robot

# The static structure by concern (Config, Grid, Graded, Sampling, Guard) and its
# choices and bounds, re-exported here where they always were: jaxvcs.sim.config.
from jaxvcs.sim.config import (  # noqa: F401  (re-exported)
    DEFAULT_IA_DOT_ITERATIONS, DIVERGENCE_CURRENT, DIVERGENCE_ERROR, GRADED, IA_DOT_MODES,
    IA_DOT_SOLVERS, INTEGRATORS, KINEMATIC_BOUNDS, MAX_CONTROL_DELAY, RECORDS,
    STAGE_CARRIES, Config, Graded, Grid, Guard, Sampling, sampled_data_refusal)


class _DefaultDt(Mapping):
    """{controller: default integration step, s}, read from the controller registry
    (each controller's ``default_dt``; experiments/convergence.py measured the built-in
    ones: legendre / none 1 ms, conventional 0.5 ms)."""

    def __getitem__(self, name):
        return controllers.get(name).default_dt

    def __iter__(self):
        return iter(controllers.names())

    def __len__(self):
        return len(controllers.names())


DEFAULT_DT = _DefaultDt()


# Default step of the exponential integrator (Config(integrator="etdrk4")), s: the
# largest step of 2, 3, 4, 5 ms at which Cf stays within 0.1 % of a converged RK4
# reference on the paper's Legendre / no-robust-term / adaptive-Jacobian cases and on
# 256 robustness scenarios with L down to 0.25 of Table 3 (worst 7.9e-4; 4 ms: 1.2e-3;
# experiments/stiff_step.py). The conventional controller's fast mode is not the
# motors' -R/L (its bound feeds dIa/dt back into v), so it keeps its RK4 step.
class _DefaultDtEtdrk4(_DefaultDt):
    """{controller: default step with Config(integrator="etdrk4"), s}: each controller's
    ``default_dt_etdrk4`` (3 ms for the Legendre-type ones; 0.5 ms for the conventional
    one, whose fast mode is not the motors' -R/L)."""

    def __getitem__(self, name):
        return controllers.get(name).default_dt_etdrk4


DEFAULT_DT_ETDRK4 = _DefaultDtEtdrk4()


# One uncertainty scenario: sub-pytrees by concern (jaxvcs.sim.scenario), with today's
# flat names through one table (Scenario.from_flat, sc.<flat name>, _replace).
from jaxvcs.sim.scenario import Scenario  # noqa: E402  (re-exported here, as always)


class Params(NamedTuple):
    """Everything numeric of one closed-loop simulation.

    robot, motors: the nominal tables (the true plant is these modified by scenario).
    task: the desired path, any trajectory pytree with ``evaluate(t) -> (xd, xd_dot,
    xd_ddot)`` (:mod:`jaxvcs.control.reference`). gains: the controller's own gains pytree
    (``controllers.get(name).default_gains(robot, motors)``; e.g.
    :class:`~jaxvcs.control.controllers.LegendreGains`). scenario: as above. q0: (n,) nominal
    initial joint position (the plant starts at rest, Ia = 0). p0: (n_terms,) initial
    basis coefficients P(0) (read by the basis controllers only).
    kp: None (Kp(t) is the controller's own ``gains.kp``) or a schedule pytree with
    evaluate(t), 1/s (e.g. :class:`jaxvcs.control.schedules.MonotoneSpline`) that replaces it:
    issue 14's override, used by ``jaxvcs tune --schedule spline:M``. evaluate(t) is a
    scalar (Kp = k I) or an (m,) array, the diagonal of a per-task-axis Kp
    (``--schedule spline:M:axis``).
    """

    robot: Robot
    motors: Motors
    task: Any
    gains: Any
    scenario: Scenario
    q0: jax.Array
    p0: jax.Array
    kp: Any = None   # [issue 14] a Kp(t) schedule pytree replacing gains.kp; None: gains.kp


class Stats(NamedTuple):
    """Running metrics, accumulated at the start of every step."""

    v_cmd_peak: jax.Array     # max |commanded voltage| over time and motors, V
    v_peak: jax.Array         # max |applied voltage|, V
    saturated_steps: jax.Array  # steps with any motor saturated (in steps of Config.dt)
    err_peak: jax.Array       # max ||X~||, m
    det_min: jax.Array        # min |det J(q)| seen (n != 3: sqrt det(J J^T)), m^2
    failed: jax.Array         # 1.0 once the state went non-finite (then frozen), else 0.0
    fail_time: jax.Array      # time of the first non-finite step, s (inf if none)


class State(NamedTuple):
    """Closed-loop state at t_k.

    q, qd, ia: plant state Z = (q, qdot, Ia). ctrl: continuous controller state (e.g.
    the basis coefficients P). cf: running cost int ||X~|| dt, m s. ia_dot_meas: the last
    measured dIa/dt (for the ``previous_step`` choice), A/s. k: step index. sampled:
    what the sampled-data controller holds between its samples
    (:class:`jaxvcs.sim.sampled.Held`: the held command, the delay line of measurements);
    ``()`` for continuous control.
    """

    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    ctrl: Any
    cf: jax.Array
    ia_dot_meas: jax.Array
    k: jax.Array
    stats: Stats
    sampled: Any = ()
    drive: Any = ()   # [issue 23] jaxvcs.model.drive_train.DriveState; () when none is modelled


def tree_astype(tree, dtype):
    """Cast every floating leaf of a pytree to dtype (keys and ints untouched)."""
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    return jax.tree_util.tree_map(cast, tree)
