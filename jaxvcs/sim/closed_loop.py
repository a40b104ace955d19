"""The whole closed loop as one pure step, and a rollout as one jitted ``lax.scan``.

    step(params, state, t, config) -> (state, outputs)

advances plant (rigid body + motors), controller and adaptation by one integration
step of ``config.dt``. Continuous states (q, qdot, Ia, the controller's adaptive
states and the cost Cf = int ||X~|| dt) are integrated together by the chosen scheme,
so Cf is as accurate as the trajectory. Discrete items held over a step: the measured
dIa/dt of the previous step (a [choice], docs/model.md section 4) and the measurement noise sample.

With ``Config.control_period > 0`` the controller is a sampled-data one instead
(:mod:`jaxvcs.sim.sampled`: sample, hold, delay; the plant then advances by
:func:`jaxvcs.sim.plant.step_sf` under the held voltage); the default is the loop above.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control import controllers
from jaxvcs.model import drive_train

from jaxvcs.sim import sampled
from jaxvcs.control.controllers.common import safe_norm
from jaxvcs.core.forward_rule import MAX_FORWARD_SCALARS, forward_jacobian_rule
from jaxvcs.core.loop_seed import seeded
from jaxvcs.sim.freeze import guard_step, mark_failed
from jaxvcs.model.task_space import task_space
from jaxvcs.model.motor import current_rate_sf, saturate_sf
from jaxvcs.sim.params import Config, Params, State, Stats
from jaxvcs.sim.law_inputs import law_inputs_sf
from jaxvcs.sim.plant import acceleration_sf, integrate, kinematics_sf
from jaxvcs.sim.prepare import Prepared, det_measure, noise_samples, prepare, true_plant
from jaxvcs.control.reference import desired, disturbance, disturbance_sf
from jaxvcs.sim.nominal_cap import effective_params
from jaxvcs.model.scalar_form import from_sf, to_list, to_sf
from jaxvcs.model.smallmat import materialize_clock, snorm, vadd, vsub


class Continuous(NamedTuple):
    """The integrated part of the state."""

    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    ctrl: Any
    cf: jax.Array
    drive: Any = ()   # [issue 23] drive-train states (jaxvcs.model.drive_train.DriveState)


class Outputs(NamedTuple):
    """Samples at the start of each step (one row per step)."""

    t: jax.Array        # s
    q: jax.Array        # (n,)
    qd: jax.Array       # (n,)
    ia: jax.Array       # (n,) A
    ia_dot: jax.Array   # (n,) A/s
    x: jax.Array        # (m,) task coordinates (the position's m; a pose's (p, log R))
    xd: jax.Array       # (m,) desired task coordinates (a pose's (p_d, r_d))
    v_cmd: jax.Array    # (n,) commanded voltage, V
    v: jax.Array        # (n,) applied (saturated) voltage, V
    eta: jax.Array      # uncertainty bound (conventional) or its estimate, V
    ctrl: Any           # controller state (e.g. basis coefficients P)
    cf: jax.Array       # running cost, m s


class Rollout(NamedTuple):
    """Result of :func:`rollout`. trajectory is None for Config.record = "summary"."""

    cf: jax.Array
    stats: Stats
    final_error: jax.Array   # ||X~(horizon)||, m
    final_state: State
    trajectory: Any


# ---------------------------------------------------------------------------------------
# Scalar form. The hot path below works on lists of scalars (jaxvcs.model.smallmat): under vmap
# every value is one length-B vector and XLA fuses whole expressions; arrays are built only
# at the public boundaries (step, derivatives, rollout outputs), by
# jaxvcs.model.scalar_form's to_sf / from_sf.
# ---------------------------------------------------------------------------------------

def _plus(v: list, noise) -> list:
    return v if noise is None else vadd(v, noise)


def _rhs_sf(config: Config, params: Params, prep: Prepared, x: Continuous, t,
            ia_dot_meas: list, noise, phi: list):
    """Time derivative of the continuous state and the samples at (x, t), scalar form."""
    with materialize_clock(t):
        return _rhs_sf_body(config, params, prep, x, t, ia_dot_meas, noise, phi)


def _rhs_sf_body(config, params, prep, x, t, ia_dot_meas, noise, phi):
    dtype = jnp.result_type(x.cf)
    controller = controllers.get(config.controller)
    kin = kinematics_sf(prep, x.q, x.qd)
    ref = [to_list(v) for v in params.task.evaluate(t)]
    sc = params.scenario
    n_x, n_xd, n_ia, n_iad = noise if noise is not None else (None,) * 4
    # the law's inputs in the task's space (jaxvcs.sim.law_inputs: one builder for every
    # loop); dIa/dt is filled in below, where the loop closes
    meas, model, task = law_inputs_sf(params, prep, task_space(params.task), kin, t, x.q,
                                      x.qd, x.ia, None, ref, (n_x, n_xd, n_ia, None))
    pos, j_true, xd = task.x, task.j_true, task.xd
    # a Kp schedule override (params.kp) and the saturation-aware nominal term
    # (Config.nominal_cap) act through the gains' schedule the controller reads
    params = effective_params(config, params, model, meas.x, t)
    m = prep.motors
    effects = config.drive_train
    if effects:   # [issue 23] friction, cogging, R(T): jaxvcs.model.drive_train
        drive = drive_train.terms_sf(effects, sc, m, x.q, x.qd, x.ia, x.drive)
        m = drive.motors

    def response(v_cmd):
        v = saturate_sf(v_cmd, prep.v_max)
        if effects:   # the driver's current limit
            v = drive_train.driver_sf(effects, sc, m, v, x.qd, phi)
        return v, current_rate_sf(m, x.ia, x.qd, v, phi)

    def close_loop(ia_dot_seen):
        ms = meas._replace(ia_dot=_plus(ia_dot_seen, n_iad))
        v_cmd, ctrl_dot, aux = controller.control_sf(config, params, x.ctrl, ms, model)
        v, ia_dot = response(v_cmd)
        return v_cmd, v, ctrl_dot, aux, ia_dot

    if config.ia_dot == "algebraic" and controller.needs_ia_dot:
        # dIa/dt depends on v, which depends on dIa/dt: the controller closes the loop
        # (warm-started from the previous step's value).
        v_cmd, v, ctrl_dot, aux, ia_dot = controller.solve_algebraic_sf(
            config, params, x.ctrl, meas, model, response, ia_dot_meas, n_iad)
    else:
        v_cmd, v, ctrl_dot, aux, ia_dot = close_loop(ia_dot_meas)

    qdd = acceleration_sf(prep, kin, x.qd, x.ia, drive.tau if effects else None,
                          config.dynamics)
    err = snorm(vsub(xd, pos))
    arr = lambda v: to_sf(v, dtype)
    x_dot_state = Continuous(q=arr(x.qd), qd=arr(qdd), ia=arr(ia_dot), ctrl=arr(ctrl_dot),
                             cf=arr(err), drive=arr(drive.drive_dot) if effects else ())
    samples = dict(x=arr(task.x_out), xd=arr(task.xd_out), v_cmd=arr(v_cmd), v=arr(v), ia_dot=arr(ia_dot),
                   err=arr(err), eta=arr(aux.get("eta", 0.0)), det_j=arr(det_measure(j_true)))
    return x_dot_state, samples


def derivatives(config: Config, params: Params, x: Continuous, t, ia_dot_meas, noise,
                plant=None, phi=None):
    """Time derivative of the continuous state and the samples at (x, t).

    plant: ``true_plant(params)``, passed in by the step so that it is built once per
    step, not once per stage. phi: the disturbance voltage (n,); by default phi(t).
    (Array form of the closed loop's scalar-form right-hand side.)
    """
    prep = prepare(params, plant)
    n = len(prep.kr_true)
    if phi is None:
        sc = params.scenario
        phi = disturbance(sc.dist_amp, sc.dist_onset, t, n)
    x_sf = Continuous(q=to_sf(x.q), qd=to_sf(x.qd), ia=to_sf(x.ia), ctrl=to_sf(x.ctrl),
                      cf=jnp.asarray(x.cf), drive=to_sf(getattr(x, "drive", ())))
    noise_sf = None if noise is None else to_sf(tuple(noise))
    xdot, s = _rhs_sf(config, params, prep, x_sf, t, to_sf(ia_dot_meas), noise_sf, to_sf(phi))
    xdot = Continuous(q=from_sf(xdot.q), qd=from_sf(xdot.qd), ia=from_sf(xdot.ia),
                      ctrl=from_sf(xdot.ctrl, like=x.ctrl), cf=xdot.cf,
                      drive=from_sf(xdot.drive, like=getattr(x, "drive", ())))
    return xdot, from_sf(s)


def initial_state(params: Params, config: Config = Config()) -> State:
    """At rest at q0 + offset with zero current, the controller at its initial state."""
    q = params.q0 + params.scenario.q0_offset
    dtype = q.dtype
    n = q.shape[0]
    ctrl = controllers.get(config.controller).init(config, params)
    zero = jnp.zeros((), dtype)
    stats = Stats(v_cmd_peak=zero, v_peak=zero, saturated_steps=zero, err_peak=zero,
                  det_min=jnp.asarray(jnp.inf, dtype), failed=zero,
                  fail_time=jnp.asarray(jnp.inf, dtype))
    return State(q=q, qd=jnp.zeros(n, dtype), ia=jnp.zeros(n, dtype), ctrl=ctrl, cf=zero,
                 ia_dot_meas=jnp.zeros(n, dtype), k=jnp.zeros((), jnp.int32), stats=stats,
                 sampled=sampled.init(config, params),
                 drive=drive_train.initial(config.drive_train, n, dtype))


def _state_sf(state: State) -> State:
    """State arrays -> scalar form (vectors become lists)."""
    return state._replace(q=to_sf(state.q), qd=to_sf(state.qd), ia=to_sf(state.ia),
                          ctrl=to_sf(state.ctrl), ia_dot_meas=to_sf(state.ia_dot_meas),
                          sampled=to_sf(state.sampled), drive=to_sf(state.drive))


def _state_arrays(state: State, like: State) -> State:
    return state._replace(q=from_sf(state.q), qd=from_sf(state.qd), ia=from_sf(state.ia),
                          ctrl=from_sf(state.ctrl, like=like.ctrl),
                          ia_dot_meas=from_sf(state.ia_dot_meas),
                          sampled=from_sf(state.sampled, like=like.sampled),
                          drive=from_sf(state.drive, like=like.drive))


def _max_abs(v: list):
    return functools.reduce(jnp.maximum, [jnp.abs(a) for a in v])


def _stage_carry(config: Config) -> str:
    """Config.stage_carry with ``auto`` resolved for an unbatched rollout (``packed``);
    batched callers (montecarlo, tuning) resolve it to ``tree`` via :func:`batched`."""
    return "packed" if config.stage_carry == "auto" else config.stage_carry


def batched(config: Config) -> Config:
    """config for use under ``jax.vmap``: ``stage_carry='auto'`` becomes ``tree``, the
    layout that is fast when every state scalar is a batch vector."""
    return config.replace(stage_carry="tree") if config.stage_carry == "auto" else config


def _step_sf(config: Config, params: Params, prep: Prepared, state: State, t,
             graded: GradedStep | None = None):
    """One step on a scalar-form State; returns (state, samples at t as lists).
    graded: the step of a graded grid (:func:`grid_step`), None on one grid."""
    n = len(state.q)
    dtype = jnp.result_type(state.cf)
    noise = noise_samples(config, params, state.k, n, dtype)
    x = Continuous(state.q, state.qd, state.ia, state.ctrl, state.cf, state.drive)
    # The step disturbance is sampled once per step, at its midpoint: every stage of a
    # step sees the same phi, so an onset on the time grid (the paper's 4 s) is exact
    # instead of a first-order error from stages straddling it (measured: Cf error
    # halved with dt instead of falling as dt^4).
    sc = params.scenario
    dt = config.dt if graded is None else graded.dt
    phi = disturbance_sf(sc.dist_amp, sc.dist_onset, t + 0.5 * dt, n)

    def f(x, t):
        return _rhs_sf(config, params, prep, x, t, state.ia_dot_meas, noise, phi)

    held = state.sampled
    if config.control_period:   # sampled-data control (jaxvcs.sim.sampled)
        flow, ctrl, s, held = sampled.advance_sf(config, params, prep, state, t, noise, phi,
                                                 _stage_carry(config))
        x_next = Continuous(flow.q, flow.qd, flow.ia, ctrl, flow.cf, flow.drive)
    else:   # one scheme dispatch for the closed and the open loop (etdrk4: exact -R/L)
        rates = drive_train.stiff_rates(config.drive_train, sc, prep.motors, state.qd,
                                        state.drive)   # [issue 23] LuGre's bristle
        x_next, s = integrate(config, f, x, t, _stage_carry(config), prep.motors, graded,
                              rates)
    v_max = prep.v_max
    saturated = functools.reduce(
        jnp.logical_or, [jnp.abs(v) > vm for v, vm in zip(s["v_cmd"], v_max)]).astype(dtype)
    # A step that goes non-finite or past a divergence bound is not taken: the state
    # freezes at its last accepted value and the failure is flagged, so neither NaN nor
    # a blow-up spreads into a batch's statistics or gradients (jaxvcs.sim.freeze).
    st = state.stats
    ok, x_next, s, failed, fail_time = guard_step(config, x, x_next, s, st.failed,
                                                  st.fail_time, prep.motors, t)
    held = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), held, state.sampled)
    stats = Stats(v_cmd_peak=jnp.maximum(st.v_cmd_peak, _max_abs(s["v_cmd"])),
                  v_peak=jnp.maximum(st.v_peak, _max_abs(s["v"])),
                  saturated_steps=st.saturated_steps + saturated * ok * (
                      1.0 if graded is None else graded.weight),
                  err_peak=jnp.maximum(st.err_peak, s["err"]),
                  det_min=jnp.where(ok, jnp.minimum(st.det_min, jnp.abs(s["det_j"])),
                                    st.det_min),
                  failed=failed, fail_time=fail_time)
    ia_dot_meas = [jnp.where(ok, a, b) for a, b in zip(s["ia_dot"], state.ia_dot_meas)]
    new = State(q=x_next.q, qd=x_next.qd, ia=x_next.ia, ctrl=x_next.ctrl, cf=x_next.cf,
                ia_dot_meas=ia_dot_meas, k=state.k + 1, stats=stats, sampled=held,
                drive=x_next.drive)
    return new, s


def _outputs(state: State, s: dict, t, like_ctrl) -> Outputs:
    """Samples of a step (scalar form) as the Outputs row (arrays)."""
    return Outputs(t=t, q=from_sf(state.q), qd=from_sf(state.qd), ia=from_sf(state.ia),
                   ia_dot=from_sf(s["ia_dot"]), x=from_sf(s["x"]), xd=from_sf(s["xd"]),
                   v_cmd=from_sf(s["v_cmd"]), v=from_sf(s["v"]), eta=s["eta"],
                   ctrl=from_sf(state.ctrl, like=like_ctrl), cf=state.cf)


def step(params: Params, state: State, t, config: Config = Config()):
    """Advance the closed loop by one step of config.dt from time t (s).

    Returns (next state, outputs sampled at t). Pure: jit, vmap, grad and jvp apply.
    """
    prep = prepare(params)
    s0 = _state_sf(state)
    new, s = _step_sf(config, params, prep, s0, t)
    return _state_arrays(new, state), _outputs(s0, s, t, state.ctrl)


def final_error(params: Params, config: Config, final: State) -> jax.Array:
    """||Xd(horizon) - X(q(horizon))||, m: the task error at the end of a rollout (a
    planar or pose task: the norm of its X~, docs/task_spaces.md)."""
    reference = lambda: desired(params.task, jnp.asarray(config.horizon, final.cf.dtype))[0]
    return safe_norm(task_space(params.task).error_against(lambda: true_plant(params)[0],
                                                           final.q, reference))


def checkpoint_segment(n_steps: int) -> int:
    """The divisor of n_steps closest to sqrt(n_steps): the segment length of two-level
    checkpointing with the least memory and no remainder scan (a remainder would compile
    the step once more)."""
    root = n_steps ** 0.5
    divisors = [d for d in range(1, int(root) + 1) if n_steps % d == 0]
    divisors += [n_steps // d for d in divisors]
    best = min(divisors, key=lambda d: (abs(d - root), d))
    return best if best >= root / 4 else max(1, round(root))  # few divisors: take a tail


# Which carries of the rollout gain a tangent / batch axis after a step (seeded at the
# start, jaxvcs.core.loop_seed: jacfwd and vmap then transform the step once). The step
# counter, the failure flag, its time and the saturated-step count never do.
STATE_SEEDS = State(q=True, qd=True, ia=True, ctrl=True, cf=True, ia_dot_meas=True, k=False,
                    stats=Stats(v_cmd_peak=True, v_peak=True, saturated_steps=False,
                                err_peak=True, det_min=True, failed=False, fail_time=False),
                    sampled=True, drive=True)


def seed_state(state: State, params: Params) -> State:
    """The rollout's initial (scalar-form) State given the dependence on ``params`` its
    later states have (:data:`STATE_SEEDS`, :mod:`jaxvcs.core.loop_seed`): no value
    changes; ``jax.jacfwd`` / ``jax.vmap`` of a scan from it transform the step once.
    Use it on the initial carry of your own scan of ``step_scalar``."""
    return seeded(state, params, STATE_SEEDS)


def _scan_steps(body, state0, n_steps: int, segment: int | None):
    """lax.scan of body over step indices 0..n_steps-1.

    segment: for reverse mode, checkpoint in two levels (Griewank's sqrt(N) scheme): an
    outer scan over segments of ``segment`` steps whose body is rematerialized, each step
    inside rematerialized too, so the backward pass stores about n_steps / segment + segment
    carries instead of every step's intermediates.
    """
    ks = jnp.arange(n_steps)
    if segment is None or segment >= n_steps:
        body_ = body if segment is None else jax.checkpoint(body)
        return jax.lax.scan(body_, state0, ks)
    n_seg, tail = divmod(n_steps, segment)
    step = jax.checkpoint(body)
    seg = jax.checkpoint(lambda st, kk: jax.lax.scan(step, st, kk))
    state, ys = jax.lax.scan(seg, state0, ks[:n_seg * segment].reshape(n_seg, segment))
    ys = jax.tree_util.tree_map(lambda y: y.reshape((n_seg * segment,) + y.shape[2:]), ys)
    if tail:
        state, ys_tail = jax.lax.scan(step, state, ks[n_seg * segment:])
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return state, ys


class GradedStep(NamedTuple):
    """One step of a graded grid (Config.transient_time), all traced: dt (s); exact (1:
    etdrk4's exact motor rate, 0: rate off, RK4's formulas); weight (dt / Config.dt, what
    the step counts in Stats.saturated_steps)."""

    dt: jax.Array
    exact: jax.Array
    weight: jax.Array


def grid_step(config: Config, k, dtype):
    """(t, step) of step index k (traced): on one grid (k dt, None); on a graded grid
    the time and the :class:`GradedStep` of k's part. One scan covers both parts, so the
    step is traced and compiled once: an rk4 step is etdrk4's with the motors' rate
    switched off (its formulas are then RK4's, to rounding)."""
    kf = k.astype(dtype)
    if not config.transient_time:
        return kf * config.dt, None
    n1 = int(round(config.transient_time / config.transient_dt))
    first = k < n1
    t = jnp.where(first, kf * config.transient_dt,
                  config.transient_time + (kf - n1) * config.dt)
    exact = {"rk4": 0.0, "etdrk4": 1.0}
    dt = jnp.where(first, config.transient_dt, config.dt).astype(dtype)
    step = GradedStep(dt=dt, exact=jnp.where(first, exact[config.transient_integrator],
                                             exact[config.integrator]).astype(dtype),
                      weight=dt / config.dt)
    return t, step


def _rollout(params: Params, config: Config, checkpoint_segment: int | None = None
             ) -> Rollout:
    state0 = initial_state(params, config)
    dtype = state0.cf.dtype
    prep = prepare(params)

    def body(state, k):
        t, step = grid_step(config, k, dtype)
        new, s = _step_sf(config, params, prep, state, t, step)
        return new, (_outputs(state, s, t, state0.ctrl) if config.record == "full" else None)

    final, traj = _scan_steps(body, seed_state(_state_sf(state0), params), config.n_steps,
                              checkpoint_segment)
    final = _state_arrays(final, state0)
    # a frozen scenario's Cf is NaN (its flag says why), never a partial sum that looks
    # like a result; final_state keeps the frozen values
    return Rollout(cf=mark_failed(final.cf, final.stats.failed), stats=final.stats,
                   final_error=final_error(params, config, final), final_state=final,
                   trajectory=traj)


# ---------------------------------------------------------------------------------------
# Public names of the scalar-form loop, for callers that scan it with their own carry
# (the tuner's objective, the benchmarks): prepare once, convert the state, step, convert
# back. Same functions as the rollout uses.
# ---------------------------------------------------------------------------------------

scalar_state = _state_sf
array_state = _state_arrays
step_scalar = _step_sf
rhs_scalar = _rhs_sf
step_scalar.__doc__ = """One step on a scalar-form State (``scalar_state``) from time t (s):
(next state, samples at t as lists: x, xd, v_cmd, v, ia_dot, err, eta, det_j). Arguments
(config, params, prep, state, t[, graded]) with prep = ``prepare(params)`` and, on a
graded grid (Config.transient_time), ``graded`` and t from ``grid_step(config, k, dtype)``."""
scan_steps = _scan_steps


rollout = jax.jit(_rollout, static_argnames=("config", "checkpoint_segment"))
rollout.__doc__ = """Simulate the closed loop over config.horizon: one jitted lax.scan.

Args:
  params: :class:`~jaxvcs.sim.params.Params` (all traced: a new gain never recompiles).
  config: static :class:`~jaxvcs.sim.params.Config`.
  checkpoint_segment: optional (static) segment length for reverse-mode
    differentiation with two-level checkpointing (memory ~ n_steps / segment + segment
    carries; about sqrt(n_steps) is best). None: plain scan (forward mode, no grad).

Returns:
  :class:`Rollout` with Cf (docs/model.md eq. 44, integrated as a state), running stats, the
  final error and, for record="full", the trajectory of :class:`Outputs`. A scenario
  that froze (``stats.failed`` > 0: non-finite or past a divergence bound, see
  :mod:`jaxvcs.sim.freeze`) has Cf = NaN; its gradient is zero, so mask it with
  ``jnp.where(stats.failed > 0, c, cf)`` in a batch objective.
"""


def cost(params: Params, config: Config, checkpoint_segment: int | None = None, *,
         forward_max: int = MAX_FORWARD_SCALARS) -> jax.Array:
    """Cf = int_0^T ||X~|| dt, m s (not jitted itself: compose with jit / grad / vmap);
    NaN for a scenario that froze (see :data:`rollout`).

    Differentiated with respect to at most ``forward_max`` scalars of params (default
    :data:`~jaxvcs.core.forward_rule.MAX_FORWARD_SCALARS`: a controller's gains), every
    mode, ``jax.grad`` included, runs forward mode
    (:func:`jaxvcs.core.forward_rule.forward_jacobian_rule`): nothing is stored along the
    horizon and the program is that of ``jax.jacfwd`` (on the Panda's pose task it
    compiles in a small fraction of the checkpointed reverse program's time). With
    respect to more, or with ``forward_max=0``, ``jax.grad`` is plain reverse mode;
    checkpoint_segment (see :data:`rollout`) then bounds its memory.
    """
    return forward_jacobian_rule(lambda p: _rollout(p, config, checkpoint_segment).cf,
                                 forward_max)(params)
