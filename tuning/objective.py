"""The tuning objective: a risk measure of Cf over a batch of scenarios, plus a smooth
penalty that keeps the peak *commanded* voltage under the motors' limit.

Per scenario the rollout (:func:`scenario_metrics`, the closed loop's own scalar-form
step in a ``lax.scan`` with two more scalars in the carry, so memory does not grow with
the horizon in forward mode) returns Cf and a *soft peak* of the commanded voltage,

    v_soft = (1 / kappa) log sum_{k, motor} exp(kappa |v_cmd,k|)          (V),

accumulated as a running log-sum-exp. It is smooth in the gains and never below the hard
peak max |v_cmd| (it exceeds it by at most log(n_steps n) / kappa, in practice by
log(number of samples within ~1/kappa V of the peak) / kappa, about 1 V at kappa = 4/V
and dt = 1 ms), so ``v_soft <= v_target`` implies ``peak <= v_target``.

Why the penalty is on the commanded, not the applied, voltage: the applied voltage is
``clip(v_cmd, +-v_max)``, whose derivative with respect to the gains is zero wherever it
saturates, so Cf alone would not tell the optimizer that a larger Kp asks for volts the
motor does not have. The commanded voltage keeps its full derivative.

    loss = risk(Cf_b) / cf_scale + penalty * sum_b relu(v_soft_b - v_target)^2

The limit is the robot's own (its motors' v_max; ``jaxvcs tune`` reads it from the
motors, :attr:`ObjectiveSpec.joint_limits` where the joints' limits differ).

``risk`` is the batch mean, the CVaR at ``cvar_level`` (mean of the worst
ceil((1 - level) B) values) or the worst case. A scenario that fails (non-finite, near a
singular Jacobian, or an error beyond ``err_bound``: the Monte-Carlo criteria) enters with
the constant Cf ``fail_cf_factor * cf_scale`` (no gradient: its frozen state carries
none), so failing is never cheaper than tracking, and it is counted in the aux outputs.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp

from jaxvcs.core.errors import InputError
from jaxvcs.core.autodiff import value_and_jacfwd
from jaxvcs.core.loop_seed import seeded
from jaxvcs.sim.closed_loop import (array_state, batched, checkpoint_segment, final_error,
                                    grid_step, initial_state, prepare, scalar_state, scan_steps,
                                    STATE_SEEDS, step_scalar)
from jaxvcs.sim.params import Config, Params, Scenario
from jaxvcs.studies import metrics as metrics_type
from tuning.params import GainSpace

RISKS = ("mean", "cvar", "worst")
GRAD_MODES = ("forward", "reverse")


@dataclasses.dataclass(frozen=True)
class ObjectiveSpec:
    """Static settings of the objective (hashable: part of the compiled program's key).

    Attributes:
      risk: ``mean`` | ``cvar`` | ``worst`` of Cf over the batch.
      cvar_level: level of the CVaR (0.9: mean of the worst 10 %).
      v_limit: the motors' limit v_max, V: the constraint reported (hard peak <= v_limit).
        Where the joints' limits differ, the tightest one, min_j v_max_j, and the
        voltages enter scaled (``joint_limits``).
      joint_limits: None when every motor has the limit v_limit, else (v_max_1, ...,
        v_max_n), V, per joint. The constraint is then the peak of the *scaled* voltage
        v_limit |v_cmd,j| / v_max_j, i.e. max_j peak(|v_cmd,j| / v_max_j) <= 1 written in
        volts of the tightest motor: one scalar constraint (one soft peak, one hinge,
        one margin) that holds exactly when |v_cmd,j| <= v_max_j for every joint, and
        that is the plain peak |v_cmd| when the limits are equal.
      v_target: where the penalty on the soft peak starts, V (a margin below v_limit
        for scenarios the tuner does not see).
      sharpness: kappa of the soft peak, 1/V.
      penalty: weight of the squared hinge per scenario, 1/V^2 (0.05: a 1 V excess in
        one scenario costs as much as 5 % of cf_scale; larger weights make the gradient
        jump by orders of magnitude at the boundary, which Adam's second moment then
        remembers as small steps).
      cf_scale: Cf normalization, m s (the paper gains' batch mean is a good value).
      fail_cf_factor: a failed scenario counts as Cf = fail_cf_factor * cf_scale.
      det_threshold (m^2), err_bound (m): failure criteria, as
        :class:`jaxvcs.studies.montecarlo.FailureCriteria`.
    """

    risk: str = "mean"
    cvar_level: float = 0.9
    v_limit: float = 40.0
    v_target: float = 38.0
    joint_limits: tuple | None = None
    sharpness: float = 4.0
    penalty: float = 0.05
    cf_scale: float = 0.04
    fail_cf_factor: float = 10.0
    det_threshold: float = 1e-2
    err_bound: float = 0.5

    def __post_init__(self):
        if self.risk not in RISKS:
            raise InputError(f"ObjectiveSpec.risk = {self.risk!r}: must be one of {RISKS}")
        if not 0.0 < self.cvar_level < 1.0:
            raise InputError(f"ObjectiveSpec.cvar_level = {self.cvar_level}: must be in (0, 1)")
        for name in ("v_limit", "v_target", "sharpness", "cf_scale", "fail_cf_factor",
                     "err_bound"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"ObjectiveSpec.{name} = {v}: must be finite and > 0")
        if not (math.isfinite(self.penalty) and self.penalty >= 0):
            raise InputError(f"ObjectiveSpec.penalty = {self.penalty}: must be finite, >= 0")
        if self.joint_limits is not None:
            lims = tuple(float(v) for v in self.joint_limits)
            if not lims or not all(math.isfinite(v) and v > 0 for v in lims):
                raise InputError(f"ObjectiveSpec.joint_limits = {self.joint_limits}: must be "
                                 "finite voltages > 0, one per joint")
            if min(lims) != self.v_limit:
                raise InputError(f"ObjectiveSpec.joint_limits = {lims}: v_limit = "
                                 f"{self.v_limit} must be their minimum (the tightest motor)")
            object.__setattr__(self, "joint_limits", lims)
        if self.v_target > self.v_limit:
            raise InputError(f"ObjectiveSpec.v_target = {self.v_target} V is above v_limit "
                             f"= {self.v_limit} V")

    def replace(self, **changes) -> "ObjectiveSpec":
        return dataclasses.replace(self, **changes)


# the per-scenario record of Monte Carlo and tuning (its flag ``frozen``, the core's freeze
# code, was ``non_finite`` here); the objective fills v_soft and v_limit_peak too
Metrics = metrics_type.Metrics


def voltage_weights(joint_limits: tuple | None, v_limit: float):
    """The per-joint factors v_limit / v_max_j of the scaled voltage (host floats), or
    None when the joints share one limit (then nothing is scaled: the program is the
    one of the plain peak)."""
    if joint_limits is None or all(v == v_limit for v in joint_limits):
        return None
    return tuple(v_limit / v for v in joint_limits)


def scenario_metrics(params: Params, config: Config, sharpness: float = 4.0,
                     remat: bool = False, weights: tuple | None = None) -> Metrics:
    """Roll out one scenario and return its :class:`Metrics` (traceable, not jitted).

    The scan is the one of :func:`jaxvcs.sim.closed_loop.rollout` (scalar-form state, the
    same step), plus the running log-sum-exp of |v_cmd| (of w_j |v_cmd,j| with weights
    w_j = v_limit / v_max_j where the joints' limits differ, :func:`voltage_weights`;
    then also their running max, the hard peak of the scaled voltage).
    remat: for reverse mode, two-level (sqrt N) checkpointing of the scan
      (:func:`jaxvcs.sim.closed_loop.checkpoint_segment`): the backward pass stores about
      2 sqrt(n_steps) carries and recomputes the steps.
    """
    state0 = initial_state(params, config)
    dtype = state0.cf.dtype
    kappa = jnp.asarray(sharpness, dtype)
    prep = prepare(params)

    def body(carry, k):
        state, m, s, h = carry
        t, step = grid_step(config, k, dtype)
        state, out = step_scalar(config, params, prep, state, t, step)
        if weights is None:
            a = [kappa * jnp.abs(v) for v in out["v_cmd"]]
        else:
            scaled = [w * jnp.abs(v) for w, v in zip(weights, out["v_cmd"])]
            h = functools.reduce(jnp.maximum, scaled, h)
            a = [kappa * x for x in scaled]
        m_new = functools.reduce(jnp.maximum, a, m)
        s = s * jnp.exp(m - m_new) + functools.reduce(jnp.add, [jnp.exp(x - m_new) for x in a])
        return (state, m_new, s, h), None

    zero = jnp.zeros((), dtype)
    # h, the scaled hard peak, is carried only where the limits differ (() is no leaf)
    h0 = () if weights is None else zero
    segment = checkpoint_segment(config.n_steps) if remat else None
    # seeded once (jaxvcs.core.loop_seed): jacfwd of the objective transforms the step once
    carry0 = seeded((scalar_state(state0), zero, zero, h0), params,
                    (STATE_SEEDS, True, True, True))
    carry, _ = scan_steps(body, carry0, config.n_steps, segment)
    final, m, s, h = carry
    final = array_state(final, state0)
    st = final.stats
    return metrics_type.from_final(final.cf, final_error(params, config, final), st,
                                   config.steps_of_dt, v_soft=(m + jnp.log(s)) / kappa,
                                   v_limit_peak=st.v_cmd_peak if weights is None else h)


def batch_metrics(z, space: GainSpace, template: Params, scenarios: Scenario,
                  config: Config, sharpness: float = 4.0, remat: bool = False,
                  weights: tuple | None = None) -> Metrics:
    """:class:`Metrics` of every scenario (leading axis B) with the gains decode(z)."""
    params = space.apply(z, template)
    config = batched(config)   # the RK4 stage layout that is fast under vmap
    return jax.vmap(lambda sc: scenario_metrics(params._replace(scenario=sc), config,
                                                sharpness, remat, weights))(scenarios)


def failed_mask(m: Metrics, spec: ObjectiveSpec) -> jax.Array:
    """The Monte-Carlo failure criteria, per scenario (bool)."""
    non_finite = (m.frozen > 0) | ~jnp.isfinite(m.cf) | ~jnp.isfinite(m.v_soft)
    singular = jnp.isfinite(m.det_min) & (m.det_min < spec.det_threshold)
    err = ~jnp.isfinite(m.err_peak) | (m.err_peak > spec.err_bound)
    return non_finite | singular | err


def risk_measure(values: jax.Array, spec: ObjectiveSpec) -> jax.Array:
    """mean / CVaR / worst of a (B,) vector (differentiable almost everywhere)."""
    if spec.risk == "mean":
        return jnp.mean(values)
    if spec.risk == "worst":
        return jnp.max(values)
    k = max(1, int(math.ceil((1.0 - spec.cvar_level) * values.shape[0] - 1e-9)))
    return jnp.mean(jnp.sort(values)[-k:])


def loss_from_metrics(m: Metrics, spec: ObjectiveSpec):
    """(loss, aux) from batch metrics; aux: risk_cf (m s), penalty, constraint (max hard
    peak over non-failed scenarios, V), soft_constraint (V), n_failed, violations (number
    of scenarios with v_soft above v_target)."""
    failed = failed_mask(m, spec)
    ok = ~failed
    dtype = m.cf.dtype
    fail_cf = jnp.asarray(spec.fail_cf_factor * spec.cf_scale, dtype)
    cf = jnp.where(ok, m.cf, fail_cf)
    risk_cf = risk_measure(cf, spec)
    excess = jnp.where(ok, jax.nn.relu(m.v_soft - spec.v_target), 0.0)
    penalty = spec.penalty * jnp.sum(excess * excess)
    loss = risk_cf / spec.cf_scale + penalty
    neg = jnp.asarray(-jnp.inf, dtype)
    aux = dict(risk_cf=risk_cf, mean_cf=jnp.mean(cf), penalty=penalty,
               constraint=jnp.max(jnp.where(ok, m.v_limit_peak, neg)),
               soft_constraint=jnp.max(jnp.where(ok, m.v_soft, neg)),
               n_failed=jnp.sum(failed.astype(jnp.int32)),
               violations=jnp.sum((excess > 0).astype(jnp.int32)))
    return loss, aux


def objective(z, space: GainSpace, template: Params, scenarios: Scenario, config: Config,
              spec: ObjectiveSpec, remat: bool = False):
    """(loss, aux) at z: traceable; compose with jit / jacfwd / grad."""
    m = batch_metrics(z, space, template, scenarios, config, spec.sharpness, remat,
                      voltage_weights(spec.joint_limits, spec.v_limit))
    return loss_from_metrics(m, spec)


def make_value_and_grad(space: GainSpace, template: Params, config: Config,
                        spec: ObjectiveSpec, mode: str = "forward"):
    """A jitted ``f(z, scenarios) -> (loss, grad, aux)``.

    mode ``forward``: ``jax.jacfwd`` pushes one tangent per tuned gain through the
    rollout alongside the primal; memory does not depend on the horizon.
    mode ``reverse``: ``jax.value_and_grad`` through a two-level checkpointed scan;
    memory grows with the square root of the horizon.
    """
    if mode not in GRAD_MODES:
        raise InputError(f"gradient mode {mode!r}: must be one of {GRAD_MODES}")
    config = config.replace(record="summary")

    def fun(z, scenarios):
        return objective(z, space, template, scenarios, config, spec, remat=mode == "reverse")

    if mode == "forward":
        def vg(z, scenarios):
            # groups of <= 6 tangent directions (jaxvcs.core.autodiff: faster beyond 6 gains)
            (loss, aux), grad = value_and_jacfwd(lambda zz: fun(zz, scenarios), z,
                                                 has_aux=True)
            return loss, grad, aux
    else:
        def vg(z, scenarios):
            (loss, aux), grad = jax.value_and_grad(fun, has_aux=True)(z, scenarios)
            return loss, grad, aux
    return jax.jit(vg)


def make_evaluator(space: GainSpace, template: Params, config: Config, spec: ObjectiveSpec):
    """A jitted ``f(z, scenarios) -> (loss, aux, metrics)`` (no gradient)."""
    config = config.replace(record="summary")

    @jax.jit
    def ev(z, scenarios):
        m = batch_metrics(z, space, template, scenarios, config, spec.sharpness,
                          weights=voltage_weights(spec.joint_limits, spec.v_limit))
        loss, aux = loss_from_metrics(m, spec)
        return loss, aux, m
    return ev


__all__ = ["GRAD_MODES", "Metrics", "ObjectiveSpec", "RISKS", "batch_metrics", "failed_mask",
           "loss_from_metrics", "make_evaluator", "make_value_and_grad", "objective",
           "risk_measure", "scenario_metrics", "voltage_weights"]
