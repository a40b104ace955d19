"""The plant on its own: rigid body + PMDC motors driven by a voltage you give.

    plant_step(params, plant_state, v, t, config) -> plant_state at t + config.dt
    measure(params, plant_state, v, t, config)    -> Measurement (what the sensors see)

``plant_step`` advances q, qdot, Ia by one integration step of ``config.dt`` with the
scheme ``config.integrator``, holding the applied voltage v constant over the step (a
zero-order hold at the integration step) and the disturbance phi at its value at the
step's midpoint, as the closed loop does. v is clipped to +-v_max like the closed loop's
command. The plant is the *true* one of the scenario (:func:`jaxvcs.sim.prepare.true_plant`:
scaled link lengths, payload, motor constants).

With these two and a ``lax.scan`` you can close the loop with your own law (README,
"Your own control loop"). The built-in closed loop does not call ``plant_step`` after
the controller: its continuous-time controller is integrated *with* the plant inside
each RK4 stage. It shares this module's scalar-form pieces (:func:`kinematics_sf`,
:func:`acceleration_sf`), so the two compute the same dynamics with the same operations;
the sampled-data loop (:mod:`jaxvcs.sim.sampled`) does call :func:`step_sf` after its
controller, exactly as a user's loop does.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.model import drive_train
from jaxvcs.control.controllers.common import Measurement, Model
from jaxvcs.model.dynamics import mass_matrix_and_bias_sf
from jaxvcs.model.fusion import CHAIN_BARRIER_MIN_LINKS, materialize_for_default_fusion
from jaxvcs.sim.integrators import SCHEMES, etdrk4
from jaxvcs.model.kinematics import jacobian_sf, joint_trig, origins_sf, rotations_sf
from jaxvcs.model.task_space import TaskTerms, resolve, task_space
from jaxvcs.sim.law_inputs import measurement_sf, model_sf, terms_sf
from jaxvcs.model.motor import acceleration_solve_sf, current_rate_sf, saturate_sf
from jaxvcs.sim.params import Config, Params
from jaxvcs.sim.prepare import det_measure, noise_samples, prepare
from jaxvcs.model.scalar_form import from_sf, to_list, to_sf
from jaxvcs.model.smallmat import materialize, materialize_clock, mvec, snorm, vsub
from jaxvcs.sim.vmap_layout import by_batching, split_static


class PlantState(NamedTuple):
    """Z = (q, qdot, Ia): joint positions (rad or m), rates (rad/s or m/s), motor
    currents (A), each (n,)."""

    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    # [issue 23] the drive train's states (jaxvcs.model.drive_train.DriveState of (n,) arrays,
    # drive_train.initial(effects, n, dtype) at rest); () when Config.drive_train has none
    drive: Any = ()


class Kinematics(NamedTuple):
    """Frames and Jacobians at q (scalar form): the true robot's rotations, origins,
    task position pos (m), Jacobian j_true and task velocity x_dot (m/s), and the
    nominal robot's Jacobian j_nom (the controller's Jhat before its scale)."""

    rots: list
    origins: list
    pos: list
    j_true: list
    x_dot: list
    j_nom: list


# ------------------------------------------------------------------ scalar-form pieces
# (lists of scalars, see jaxvcs.model.smallmat; prep is jaxvcs.sim.prepare.prepare(params))

def kinematics_sf(prep, q: list, qd: list) -> Kinematics:
    """Forward kinematics and Jacobians of the true and the nominal robot at q."""
    jt = prep.joint_types
    trig = materialize(joint_trig(jt, prep.table_nom, q))
    trig_true = trig if prep.shared_trig else joint_trig(jt, prep.table_true, q)
    # each frame once along a long chain (XLA's default fusion only), then all of them
    chain = (materialize_for_default_fusion
             if len(prep.table_true) >= CHAIN_BARRIER_MIN_LINKS else None)
    rots = rotations_sf(prep.table_true, trig_true, chain)
    origins = origins_sf(prep.table_true, trig_true, rots, chain)
    rots, origins = materialize((rots, origins))
    pos = origins[-1]
    j_true = jacobian_sf(jt, rots, origins)
    x_dot = mvec(j_true, qd)
    # The controller's Jacobian: nominal link lengths (rotations do not depend on them).
    rots_nom = rots if prep.shared_trig else rotations_sf(prep.table_nom, trig, chain)
    j_nom = jacobian_sf(jt, rots_nom, origins_sf(prep.table_nom, trig, rots_nom, chain))
    j_true, x_dot, j_nom = materialize((j_true, x_dot, j_nom))
    return Kinematics(rots=rots, origins=origins, pos=pos, j_true=j_true, x_dot=x_dot,
                      j_nom=j_nom)


def task_kinematics_sf(prep, space, kin: Kinematics, q: list, qd: list, xd: list,
                       xd_dot: list) -> TaskTerms:
    """The task terms of a space (a name or a :class:`~jaxvcs.model.task_space.TaskSpace`;
    :class:`TaskTerms`, m-sized) from the kinematics kin at q and qd against the
    trajectory's xd, xd_dot: :func:`jaxvcs.sim.law_inputs.terms_sf`."""
    return terms_sf(prep, resolve(space), kin, q, qd, xd, xd_dot)


def task_model_sf(params: Params, prep, task: TaskTerms, xd_ddot: list) -> Model:
    """The controller's :class:`Model` from a task's terms:
    :func:`jaxvcs.sim.law_inputs.model_sf`."""
    return model_sf(params, prep, task, xd_ddot)


def acceleration_sf(prep, kin: Kinematics, qd: list, ia: list, tau_load=None,
                    dynamics: str = "unrolled") -> list:
    """qddot of the motor-driven rigid body (10) for the currents ia, per joint (the
    symmetric form, :mod:`jaxvcs.model.motor`: right for unequal gear ratios).
    tau_load: None, or motor-side load torques (N m, per motor: friction, cogging;
    jaxvcs.model.drive_train) subtracted from Km Ia. dynamics: the traced form of the
    mass matrix and the bias forces (static; Config.dynamics,
    :func:`jaxvcs.model.dynamics.stacked_form`)."""
    jt = prep.joint_types
    m = prep.motors
    inertials = prep.inertials
    d, bias = mass_matrix_and_bias_sf(jt, inertials, kin.rots, kin.origins, qd,
                                      prep.gravity, dynamics, barrier=materialize,
                                      shared_barrier=materialize_for_default_fusion)
    return acceleration_solve_sf(m, d, ia, qd, bias, tau_load)


class Flow(NamedTuple):
    """The integrated part of the open loop: the plant state (:class:`PlantState`'s q, qd,
    ia, drive) and the running cost Cf = int ||X~|| dt against params.task, in its space
    (m s; a pose's m s and rad s, docs/task_spaces.md). Scalar form inside the loops;
    arrays in jaxvcs.studies.optimal_control (its ``PlantState``, the same type)."""

    q: list
    qd: list
    ia: list
    cf: jax.Array
    drive: Any = ()   # [issue 23] jaxvcs.model.drive_train.DriveState (lists), () when none


def flow_rhs_sf(params: Params, prep, x: Flow, t, v: list, phi: list, effects: tuple = (),
                dynamics: str = "unrolled"):
    """d/dt of :class:`Flow` under the applied voltage v (V, already clipped), and the
    samples at (x, t): x, xd (the task's natural coordinates, m-sized: a pose's (p, log R)
    and (p_d, r_d)), err = ||X~||, det_j (the closed loop's singularity measure, on the
    task Jacobian), ia_dot.
    effects: Config.drive_train (friction, current limit, ...: jaxvcs.model.drive_train).
    dynamics: Config.dynamics, the traced form of the rigid body (:func:`acceleration_sf`)."""
    with materialize_clock(t):
        dtype = jnp.result_type(x.cf)
        kin = kinematics_sf(prep, x.q, x.qd)
        m, tau, drive_dot = prep.motors, None, ()
        if effects:
            terms = drive_train.terms_sf(effects, params.scenario, m, x.q, x.qd, x.ia,
                                         x.drive)
            m, tau, drive_dot = terms
            v = drive_train.driver_sf(effects, params.scenario, m, v, x.qd, phi)
        ia_dot = current_rate_sf(m, x.ia, x.qd, v, phi)
        qdd = acceleration_sf(prep, kin, x.qd, x.ia, tau, dynamics)
        ref = params.task.evaluate(t)
        xd = to_list(ref[0])
        # X~ = xd - x of the space's terms (the pose: (p_d - p, e)), the record's natural
        # coordinates and the task Jacobian (the nominal half of the terms is not used
        # here: traced, then dropped; a position's terms are kin's own)
        task = terms_sf(prep, task_space(params.task), kin, x.q, x.qd, xd, to_list(ref[1]))
        err = snorm(vsub(task.xd, task.x))
        x_out, j_task = task.x_out, task.j_true
        arr = lambda u: to_sf(u, dtype)
        return (Flow(q=arr(x.qd), qd=arr(qdd), ia=arr(ia_dot), cf=arr(err), drive=arr(drive_dot)),
                dict(x=arr(x_out), xd=arr(xd), err=arr(err), ia_dot=arr(ia_dot),
                     det_j=arr(det_measure(j_task))))


def integrate(config: Config, f, x, t, stage_carry: str = "packed", motors=None,
              graded=None, drive_rates=None):
    """One step of config.integrator on f(x, t) -> (x_dot, samples).

    motors: the true motors' lists (``prepare(params).motors``), needed by ``etdrk4``,
    which integrates the stiff -R/L of the current equation exactly. graded: a step of a
    graded grid (jaxvcs.sim.closed_loop.GradedStep: traced dt and exact), integrated by
    etdrk4's formulas with the rate -R/L times exact (0: RK4's formulas).
    drive_rates: the drive state's stiff rates for etdrk4
    (:func:`jaxvcs.model.drive_train.stiff_rates`: the LuGre bristle's), None: none.
    """
    if graded is not None:
        lam = jax.tree_util.tree_map(lambda _: 0.0, x)._replace(
            ia=[graded.exact * (-r / l) for r, l in zip(motors["R"], motors["L"])])
        if drive_rates is not None:
            lam = lam._replace(drive=jax.tree_util.tree_map(lambda a: graded.exact * a,
                                                            drive_rates))
        return etdrk4(f, x, t, graded.dt, lam)
    if config.integrator == "rk4":
        return SCHEMES["rk4"](f, x, t, config.dt, carry=stage_carry)
    if config.integrator == "etdrk4":
        lam = jax.tree_util.tree_map(lambda _: 0.0, x)._replace(
            ia=[-r / l for r, l in zip(motors["R"], motors["L"])])
        if drive_rates is not None:
            lam = lam._replace(drive=drive_rates)
        return etdrk4(f, x, t, config.dt, lam)
    return SCHEMES[config.integrator](f, x, t, config.dt)


def step_sf(config: Config, params: Params, prep, x: Flow, v: list, t, phi: list,
            stage_carry: str = "packed"):
    """One integration step of the open loop with v held (scalar form):
    (Flow at t + dt, samples at t)."""
    rates = drive_train.stiff_rates(config.drive_train, params.scenario, prep.motors, x.qd,
                                    x.drive)
    return integrate(config, lambda x, t: flow_rhs_sf(params, prep, x, t, v, phi,
                                                      config.drive_train, config.dynamics),
                     x, t,
                     stage_carry, prep.motors, drive_rates=rates)


def drive_current_rate_sf(config: Config, params: Params, prep, q: list, qd: list,
                          ia: list, drive, v: list, phi: list):
    """(dIa/dt (A/s), the bridge voltage (V)) of the true plant at (q, qd, ia, drive)
    under the command v (V, already clipped to +-v_max) and phi (V): with
    Config.drive_train, the winding's R(T) and the driver's current limit
    (:mod:`jaxvcs.model.drive_train`) as the plant integrates them; else v itself and the
    paper's motor. What a current sensor's rate reads (jaxvcs.measure, the sampled loop)."""
    m = prep.motors
    if config.drive_train:   # [issue 23] the driver's limit and R(T) shape dIa/dt
        m = drive_train.terms_sf(config.drive_train, params.scenario, m, q, qd, ia,
                                 drive).motors
        v = drive_train.driver_sf(config.drive_train, params.scenario, m, v, qd, phi)
    return current_rate_sf(m, ia, qd, v, phi), v


def quantize_sf(prep, q: list, counts) -> list:
    """Encoder readings of q: encoders on the motor shafts with ``counts`` per motor
    revolution, so the joint resolution is 2 pi r / counts (rad, or m for a prismatic
    joint; r the gear ratio, q = r theta_motor); round to nearest, error <= half a
    count. counts = 0: ideal encoders (q itself)."""
    on = counts > 0
    safe = jnp.where(on, counts, 1.0)
    out = []
    for qi, r in zip(q, prep.motors["r"]):
        res = 2.0 * jnp.pi * r / safe
        out.append(jnp.where(on, jnp.round(qi / res) * res, qi))
    return out


# ------------------------------------------------------------------ public, array form

def _prepare(params: Params, prep):
    if prep is not None:
        return prep
    return prepare(params)


def _phi(params: Params, t, n: int):
    from jaxvcs.control.reference import disturbance_sf
    sc = params.scenario
    return disturbance_sf(sc.dist_amp, sc.dist_onset, t, n)


def check_shapes(fn: str, params: Params, plant_state, v, effects=()) -> None:
    """InputError unless q, qdot, Ia and the voltage v all have shape (n,), n the
    robot's joint count, and plant_state.drive is the drive state the effects need
    (jaxvcs.model.drive_train.initial's structure: () or a DriveState of (n,) arrays).
    Shapes are static, so this also holds under jit and vmap."""
    from jaxvcs.core.errors import InputError
    n = params.robot.n_dof
    check_drive_state(fn, plant_state, effects, n)
    named = [(f"plant_state.{k}", getattr(plant_state, k, None)) for k in ("q", "qd", "ia")]
    for name, x in named + [("v", v)]:
        if x is None:
            raise InputError(f"{fn}: {name} is missing; plant_state must be a "
                             "PlantState(q, qd, ia)")
        shape = jnp.shape(x)
        if shape != (n,):
            what = "one voltage per joint, V" if name == "v" else "one entry per joint"
            raise InputError(f"{fn}: {name} has shape {shape}; it must have shape ({n},) "
                             f"({what}, for the robot's {n} joints)")


def check_drive_state(fn: str, plant_state, effects, n: int) -> None:
    """InputError unless plant_state.drive has the states the effects need: a DriveState
    with z (lugre) / temp (thermal) of shape (n,). Without a stateful effect it is not
    read (any value passes)."""
    from jaxvcs.core.errors import InputError
    from jaxvcs.model.drive_train import DriveState, check_effects
    effects = check_effects(effects, where=f"{fn}: effects")
    drive = getattr(plant_state, "drive", ())
    wanted = {"z": "lugre" in effects, "temp": "thermal" in effects}
    hint = ("jaxvcs.drive_train.initial(effects, n, dtype) gives it at rest")
    empty = lambda x: isinstance(x, tuple) and not isinstance(x, DriveState) and len(x) == 0
    if not any(wanted.values()):
        return   # nothing stateful: a drive state given (e.g. the same state without the
        #          drive train, to compare) is not read
    if not isinstance(drive, DriveState):
        what = "()" if empty(drive) else f"a {type(drive).__name__} {quoted_shape(drive)}"
        raise InputError(f"{fn}: plant_state.drive is {what}: the drive train {effects} "
                         f"needs a jaxvcs.drive_train.DriveState of ({n},) arrays ({hint})")
    for field, need in wanted.items():
        value = getattr(drive, field)
        shape = None if empty(value) else jnp.shape(value)
        if need and shape != (n,):
            raise InputError(f"{fn}: plant_state.drive.{field} has shape "
                             f"{'()' if shape is None else shape}: the drive train "
                             f"{effects} needs shape ({n},), one per joint ({hint})")


def quoted_shape(x) -> str:
    """'of shape (k,)' for an array, '' otherwise (for messages)."""
    try:   # np.shape: an array's (or a tracer's) .shape, else of its nested lists
        return f"of shape {np.shape(x)}"
    except (TypeError, ValueError):
        return ""


def plant_derivatives(params: Params, plant_state: PlantState, v, t, phi=None,
                      prep=None, effects: tuple = (), dynamics: str = "auto") -> PlantState:
    """d/dt (q, qdot, Ia[, drive]) of the true plant under the applied voltage v (n,), V
    (clipped to +-v_max), at time t (s). phi: disturbance (n,), V; by default phi(t).
    prep: ``jaxvcs.sim.prepare.prepare(params)`` to reuse (built if None).
    effects: the drive-train effects (Config.drive_train; jaxvcs.model.drive_train).
    dynamics: the traced form of the rigid body (Config.dynamics; static)."""
    check_shapes("plant_derivatives", params, plant_state, v, effects)
    prep = _prepare(params, prep)
    q = jnp.asarray(plant_state.q)
    n = q.shape[0]
    phi = _phi(params, t, n) if phi is None else to_sf(jnp.asarray(phi))
    v = saturate_sf(to_sf(jnp.asarray(v)), prep.v_max)
    x = Flow(q=to_sf(q), qd=to_sf(jnp.asarray(plant_state.qd)),
             ia=to_sf(jnp.asarray(plant_state.ia)), cf=jnp.zeros((), q.dtype),
             drive=to_sf(plant_state.drive))
    d, _ = flow_rhs_sf(params, prep, x, t, v, phi, tuple(effects), dynamics)
    return PlantState(*from_sf((d.q, d.qd, d.ia, d.drive), q.dtype))


def _step_arrays(config: Config, params: Params, prep, plant_state: PlantState, v, t,
                 stage_carry: str) -> PlantState:
    q = jnp.asarray(plant_state.q)
    n = q.shape[0]
    x = Flow(q=to_sf(q), qd=to_sf(jnp.asarray(plant_state.qd)),
             ia=to_sf(jnp.asarray(plant_state.ia)), cf=jnp.zeros((), q.dtype),
             drive=to_sf(plant_state.drive))
    v = saturate_sf(to_sf(jnp.asarray(v)), prep.v_max)
    x_next, _ = step_sf(config, params, prep, x, v, t, _phi(params, t + 0.5 * config.dt, n),
                        stage_carry)
    return PlantState(*from_sf((x_next.q, x_next.qd, x_next.ia, x_next.drive),
                                q.dtype))


def plant_step(params: Params, plant_state: PlantState, v, t, config: Config = Config(),
               prep=None) -> PlantState:
    """Advance the true plant by one step of config.dt (s) from time t (s) under the
    voltage v (n,), V, held over the step (clipped to +-v_max; phi at the step's
    midpoint). Pure and jittable; jit, vmap, grad apply (config is static).

    Config.stage_carry (RK4 only) picks the stage loop's memory layout; ``auto`` (the
    default) takes the packed one alone and the tree one under ``jax.vmap``, also inside
    a scanned loop (:mod:`jaxvcs.sim.vmap_layout`): a vmapped loop of plant_step runs as fast
    as the closed loop's own batched step. InputError if v or a state vector is not of
    shape (n,).
    """
    check_shapes("plant_step", params, plant_state, v, config.drive_train)
    prep = _prepare(params, prep)
    carry = config.stage_carry
    if config.integrator != "rk4" or carry != "auto":
        return _step_arrays(config, params, prep, plant_state, v, t,
                            "packed" if carry == "auto" else carry)
    arrays, rebuild = split_static(prep)
    plant_state = jax.tree_util.tree_map(jnp.asarray, plant_state)
    step = lambda carry: (lambda p, s, u, tt, a: _step_arrays(config, p, rebuild(a), s, u,
                                                                tt, carry))
    return by_batching(step("packed"), step("tree"))(params, plant_state, jnp.asarray(v),
                                                       jnp.asarray(t), arrays)


def sense_sf(config: Config, params: Params, prep, q: list, qd: list, ia: list,
             ia_dot: list, noise, t) -> tuple[Measurement, Kinematics]:
    """What the sensors give at (q, qd, ia) with the current rate ia_dot (scalar form), in
    the task's space: encoders quantized (Scenario.encoder_counts), X and its rate (m,)
    from the true kinematics at the encoder reading against Xd(t)
    (:func:`jaxvcs.sim.law_inputs.measurement_sf`; the pose: x = (p, -e)), noise
    (``jaxvcs.sim.prepare.noise_samples`` or None) added to x, x_dot, ia, ia_dot.
    Returns (Measurement, Kinematics at the reading).
    """
    q_meas = quantize_sf(prep, q, params.scenario.encoder_counts)
    kin = kinematics_sf(prep, q_meas, qd)
    xd, xd_dot, _ = (to_list(v) for v in params.task.evaluate(t))
    task = terms_sf(prep, task_space(params.task), kin, q_meas, qd, xd, xd_dot)
    return measurement_sf(task, t, q_meas, qd, ia, ia_dot, noise), kin


def measure(params: Params, plant_state: PlantState, v, t, config: Config = Config(),
            k=None, prep=None) -> Measurement:
    """What the sensors see at time t (s) with the voltage v (n,), V, applied:
    :class:`~jaxvcs.control.controllers.common.Measurement` with q the encoder reading
    (quantized by Scenario.encoder_counts; 0 = ideal), qd the joint rates, x and x_dot
    the task position (m) and velocity (m/s) through the true kinematics at the encoder
    reading, ia the currents (A) and ia_dot their rate (A/s) under v and phi(t). A planar
    or pose task: x, x_dot (m,) in the task's coordinates as the law sees them (for the
    pose x = (p, -e), e = log(R_d(t) R^T), docs/task_spaces.md). With Config.noise on,
    the noise of step k (default round(t / config.dt)) is added, the same samples as the
    closed loop draws at that step. InputError if v or a state
    vector is not of shape (n,).
    """
    check_shapes("measure", params, plant_state, v, config.drive_train)
    prep = _prepare(params, prep)
    q = jnp.asarray(plant_state.q)
    n = q.shape[0]
    qd, ia = to_sf(jnp.asarray(plant_state.qd)), to_sf(jnp.asarray(plant_state.ia))
    v = saturate_sf(to_sf(jnp.asarray(v)), prep.v_max)
    phi = _phi(params, t, n)
    ia_dot, _ = drive_current_rate_sf(config, params, prep, to_sf(q), qd, ia,
                                      to_sf(plant_state.drive), v, phi)
    noise = None
    if config.noise:
        if k is None:
            k = jnp.round(jnp.asarray(t) / config.dt).astype(jnp.int32)
        noise = noise_samples(config, params, k, n, q.dtype)
    with materialize_clock(jnp.asarray(t, q.dtype)):
        meas, _ = sense_sf(config, params, prep, to_sf(q), qd, ia, ia_dot, noise, t)
    return from_sf(meas, q.dtype)


def task_measurement_sf(prep, space, q_meas: list, qd: list, ia: list, ia_dot: list, t,
                        xd: list, xd_dot: list, noise_x=None, noise_x_dot=None
                        ) -> tuple[Measurement, TaskTerms]:
    """What a law sees of a task (any space: a name or a space object) at a joint reading
    (scalar form): the kinematics at the encoder reading q_meas, its task terms against
    the reference xd, xd_dot (:func:`task_kinematics_sf`; the pose: x = (p, -e)), and the
    Measurement with the m-sized noise samples (or None) added to X and its rate; ia,
    ia_dot as read (A, A/s, their noise included). Returns (Measurement, TaskTerms)."""
    kin = kinematics_sf(prep, q_meas, qd)
    task = terms_sf(prep, resolve(space), kin, q_meas, qd, xd, xd_dot)
    return measurement_sf(task, t, q_meas, qd, ia, ia_dot, (noise_x, noise_x_dot, None, None)
                          ), task


__all__ = ["Flow", "Kinematics", "PlantState", "acceleration_sf", "check_shapes",
           "drive_current_rate_sf", "flow_rhs_sf", "integrate", "kinematics_sf", "measure", "plant_derivatives",
           "plant_step", "quantize_sf", "sense_sf", "step_sf", "task_kinematics_sf",
           "task_measurement_sf", "task_model_sf"]
