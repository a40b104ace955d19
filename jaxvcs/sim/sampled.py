"""Sampled-data control: the controller runs on a computer at a fixed rate.

Chosen by ``Config.control_period = N`` (integration steps per control period, T = N dt;
0, the default, is the paper's continuous-time loop). Every study that runs the closed
loop (``rollout``, Monte-Carlo ``run_batch``, the tuner) then runs this one. At each
sample instant t_j = j T (the steps k with k mod N = 0):

1. **Sense.** The sensors read the plant at t_j: the encoders quantized
   (``Scenario.encoder_counts`` per motor revolution, 0 = ideal), qdot, Ia, and dIa/dt as the
   plant has it at t_j under the voltage held *before* the sample (a causal reading: no
   algebraic loop, so ``Config.ia_dot`` is not used), measurement noise of that step
   when ``Config.noise`` is on.
2. **Delay.** The reading enters a delay line of ``Config.control_delay = K`` samples:
   the law at t_j sees the reading of t_{j-K} (before the first K samples, the reading
   of t = 0). The reference Xd, its rates and the law's clock are those of t_j.
3. **Control.** The law (``controller.control_sf``) gives v_cmd and the time derivative
   of its adaptive state (Legendre P, the adaptive Jacobian's estimates); the state is
   advanced by one forward-Euler step over the period: P_{j+1} = P_j + T Pdot_j.
4. **Hold.** v = clip(v_cmd, +-v_max) is held (zero-order hold) for the N integration
   steps of the period while :func:`jaxvcs.sim.plant.step_sf` integrates the plant and Cf
   (``Config.integrator``; the disturbance phi at each step's midpoint).

**Task spaces** (docs/task_spaces.md). One path for every space: the delay line holds
the joint-side reading (:class:`Reading`: quantized q, qdot, Ia, dIa/dt) and the m-sized
noise samples of X and its rate drawn with it; at t_j the law's inputs are built from that
reading against Xd(t_j) by the builder every loop uses (:mod:`jaxvcs.sim.law_inputs`):
a position's X and J are the kinematics at the (possibly old) reading; for the pose the
error e = log(R_d(t_j) R(q_{j-K})^T), the Jacobian [J_v; J_r(e)^-1 J_w] and Xd_dot =
(p_d_dot, J_l(e)^-1 omega_d) all take the current reference and that reading. The
plant's running cost is ||X~|| of the space and det_j the task Jacobian's measure
(:func:`jaxvcs.sim.plant.flow_rhs_sf`); the record holds the natural coordinates
(a pose's (p, log R) and (p_d, r_d)), as the continuous loop's does.

**Drive train** (``Config.drive_train``, docs/drive_train.md): a plant property, so
between samples the plant is the continuous loop's: friction torque, the driver's
current limit and the winding's heating are integrated with q, qdot, Ia by
:func:`jaxvcs.sim.plant.step_sf` under the held voltage, the drive state
(``State.drive``) carried from step to step; the reading's dIa/dt is the limited plant's
(:func:`jaxvcs.sim.plant.drive_current_rate_sf`) and the record's v the bridge voltage,
as in the continuous loop (``tests/test_sampled_drive_train.py``). What sampled-data
control does not compose with: :func:`jaxvcs.sim.params.sampled_data_refusal`.

As T -> dt -> 0 this converges to the continuous loop at first order in T (the hold,
the Euler step of the controller state and the one-sample-old dIa/dt are all O(T));
``tests/test_sampled.py`` checks it for the position task, and
``tests/test_sampled_task_spaces.py`` for a planar task (the 2-link arm) and a pose task
(the UR5e, there with a one-sample delay, also O(T)).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control import controllers
from jaxvcs.model.motor import saturate_sf
from jaxvcs.sim.params import Config, Params
from jaxvcs.model.task_space import task_space
from jaxvcs.sim.law_inputs import law_inputs_sf
from jaxvcs.sim.plant import Flow, drive_current_rate_sf, kinematics_sf, quantize_sf, step_sf
from jaxvcs.sim.nominal_cap import effective_params
from jaxvcs.model.scalar_form import to_list, to_sf
from jaxvcs.model.smallmat import materialize_clock


class Reading(NamedTuple):
    """One sample of the sensors, in any task space: the joint-side reading q (n,)
    encoder reading, qd (n,), ia (n,) A, ia_dot (n,) A/s (their noise included), and the
    task-sized noise samples of x and x_dot (m,) drawn at the reading (zeros with
    Config.noise off). Its task terms are built when the law uses it, at the sample
    instant t_j, against Xd(t_j) (:mod:`jaxvcs.sim.law_inputs`): a pose's Jacobian and
    Xd_dot depend on the error against the current reference, not the one of the
    reading's time; a position's X and J are the kinematics at the reading."""

    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    ia_dot: jax.Array
    noise_x: jax.Array
    noise_x_dot: jax.Array


TaskReading = Reading   # the name of before for a planar / pose task's reading


class Held(NamedTuple):
    """What the controller holds between samples (``State.sampled``).

    v_cmd (n,): the commanded voltage held since the last sample, V. eta: its bound
    (estimate), V. line: the delay line, ``Config.control_delay + 1`` readings
    (:class:`Reading` for the position task, :class:`TaskReading` for the others),
    newest first; the law uses the last one.
    """

    v_cmd: jax.Array
    eta: jax.Array
    line: tuple


def period_steps(rate_hz: float, dt: float) -> int:
    """Integration steps per control period for a control rate (Hz) and step dt (s);
    ValueError if 1 / rate is not a whole number (>= 1) of steps."""
    if not (rate_hz > 0 and dt > 0):
        raise ValueError(f"control rate {rate_hz} Hz, dt {dt} s: both must be > 0")
    steps = 1.0 / (rate_hz * dt)
    n = round(steps)
    if n < 1 or abs(steps - n) > 1e-6 * steps:
        raise ValueError(f"control rate {rate_hz:g} Hz with dt = {dt:g} s: the period "
                         f"1 / rate = {steps:g} steps must be a whole number >= 1 (pick a "
                         f"rate dividing {1.0 / dt:g} Hz, or another dt)")
    return n


def init(config: Config, params: Params):
    """``State.sampled`` at t = 0: () for continuous control, else a :class:`Held` of
    zeros (the first sample, at t = 0, fills the whole delay line)."""
    if not config.control_period:
        return ()
    q = jnp.asarray(params.q0)
    n, dtype = q.shape[0], q.dtype
    z = lambda m: jnp.zeros(m, dtype)
    m = task_space(params.task).dim
    reading = Reading(q=z(n), qd=z(n), ia=z(n), ia_dot=z(n), noise_x=z(m), noise_x_dot=z(m))
    return Held(v_cmd=z(n), eta=z(()), line=(reading,) * (config.control_delay + 1))


def _read(params, prep, state, ia_dot, noise, dtype, m_task: int) -> Reading:
    """The joint-side sensors at t_j and the task-sized noise samples of that step
    (:func:`jaxvcs.sim.prepare.noise_samples`; zeros without noise)."""
    q_meas = quantize_sf(prep, state.q, params.scenario.encoder_counts)
    n_x, n_xd, n_ia, n_iad = noise if noise is not None else ([0.0] * m_task,) * 2 + (None,) * 2
    plus = lambda a, b: a if b is None else [u + w for u, w in zip(a, b)]
    return to_sf(Reading(q=q_meas, qd=state.qd, ia=plus(state.ia, n_ia),
                         ia_dot=plus(ia_dot, n_iad), noise_x=n_x, noise_x_dot=n_xd), dtype)


def advance_sf(config: Config, params: Params, prep, state, t, noise, phi: list,
               stage_carry: str = "packed"):
    """One integration step of the sampled-data loop (scalar form).

    state: the closed loop's scalar-form State at step k = state.k, time t (s). noise:
    the step's measurement noise samples (or None). phi: the step's disturbance.
    Returns (Flow at t + dt, controller state, samples at t, Held).
    """
    controller = controllers.get(config.controller)
    dtype = jnp.result_type(state.cf)
    held = state.sampled
    period = config.control_period * config.dt
    space = task_space(params.task)

    def sample(_):
        with materialize_clock(t):
            v_before = saturate_sf(held.v_cmd, prep.v_max)
            ia_dot, _ = drive_current_rate_sf(config, params, prep, state.q, state.qd,
                                              state.ia, state.drive, v_before, phi)
            new = _read(params, prep, state, ia_dot, noise, dtype, space.dim)
            # The first sample has no past: it fills the whole line.
            first = state.k == 0
            older = tuple(jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), new, r)
                          for r in held.line[:-1])
            line = (new,) + older
            seen = line[-1]
            # the law's inputs from the seen reading against the reference at t_j, as
            # every loop builds them (jaxvcs.sim.law_inputs), its noise added to X, X_dot
            ref = [to_list(v) for v in params.task.evaluate(t)]
            kin = kinematics_sf(prep, seen.q, seen.qd)
            noise_law = (seen.noise_x, seen.noise_x_dot, None, None) if config.noise else None
            m, model, _ = law_inputs_sf(params, prep, space, kin, t, seen.q, seen.qd,
                                        seen.ia, seen.ia_dot, ref, noise_law)
            law_params = effective_params(config, params, model, m.x, t)
            v_cmd, ctrl_dot, aux = controller.control_sf(config, law_params, state.ctrl, m,
                                                         model)
            # forward Euler of the controller's ODE over one period
            ctrl = jax.tree_util.tree_map(lambda c, d: c + period * d, state.ctrl, ctrl_dot)
            return to_sf((Held(v_cmd=v_cmd, eta=aux.get("eta", 0.0), line=line), ctrl),
                           dtype)

    def hold(_):
        return to_sf((held, state.ctrl), dtype)

    held, ctrl = jax.lax.cond(state.k % config.control_period == 0, sample, hold, None)
    v = saturate_sf(held.v_cmd, prep.v_max)
    # the drive train is the plant's (friction, current limit, heating integrated with
    # the rest between samples): its state is carried and stepped like q, qdot, Ia
    x = Flow(q=state.q, qd=state.qd, ia=state.ia, cf=state.cf, drive=state.drive)
    x_next, s = step_sf(config, params, prep, x, v, t, phi, stage_carry)
    if config.drive_train:   # recorded: the bridge's voltage at t, as the continuous loop's
        _, v = drive_current_rate_sf(config, params, prep, state.q, state.qd, state.ia,
                                     state.drive, v, phi)
    s = dict(s, v_cmd=held.v_cmd, v=to_sf(v, dtype), eta=held.eta)
    return x_next, ctrl, s, held


__all__ = ["Held", "Reading", "TaskReading", "advance_sf", "init", "period_steps"]
