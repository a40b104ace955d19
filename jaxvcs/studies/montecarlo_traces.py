"""Per-step traces of a Monte-Carlo batch, decimated in the batch itself (issue 31).

The batch's plain kernel (:func:`jaxvcs.studies.montecarlo.pair_metrics`) keeps only
per-scenario scalars. :func:`traced_metrics` runs the same closed loop (the same
scalar-form step, :func:`jaxvcs.sim.closed_loop.step_scalar`, in the same order) as a
scan of ``n_seg`` segments of ``seg`` steps, and returns the same metrics plus, per
scenario:

* at the first step of every segment (times :func:`sample_times`, s): the task error
  norm ``err`` (m; a pose's m and rad together), for a pose task its translational
  ``err_trans`` (m) and rotational ``err_rot`` (rad, the angle of R_d R^T) parts, the
  applied voltage ``v`` (V) and the armature current ``ia`` (A) per joint;
* over every segment: the largest ``|v|`` (``v_absmax``, V) and ``|Ia|`` (``ia_absmax``,
  A) per joint, so the worst value between two samples is not missed;
* over the horizon: per joint the time at the voltage limit (``|v_cmd| > v_max``,
  ``vlim_steps``) and at the driver's current limit (the bridge applied less than the
  clipped command, ``ilim_steps``; 0 without ``current_limit``), in steps of Config.dt
  (a graded grid's steps weighted by their length, as Stats.saturated_steps), and the
  time any joint was at the current limit (``ilim_any_steps``; the voltage limit's is
  the batch's ``saturated_fraction``);
* for a pose task, ``cf_trans`` (m s) and ``cf_rot`` (rad s): left Riemann sums of the
  step samples of the two parts (each step's dt), the parts of Cf (which itself is the
  RK4-integrated ||X~||) shown apart.

The traces stay on the host (n x n_seg x joints numbers, small); the statistics over the
scenarios are taken there from all of them at once (:mod:`jaxvcs.studies.montecarlo_stats`),
so the quantiles are exact over the batch, never merged per chunk.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxvcs.model import orientation as so3
from jaxvcs.model.smallmat import from_list, mmul, mtrans, snorm, vsub
from jaxvcs.model.task_space import task_space
from jaxvcs.sim.closed_loop import (array_state, batched, final_error, grid_step, seed_state,
                                    initial_state, scalar_state, step_scalar)
from jaxvcs.sim.freeze import mark_failed
from jaxvcs.sim.params import Config, Params
from jaxvcs.sim.prepare import prepare
from jaxvcs.studies.metrics import from_final

TRACE_POINTS = 200   # samples over the horizon: smooth at figure size, small on the host
PER_JOINT = ("v", "ia", "v_absmax", "ia_absmax")
POSE_PARTS = ("err_trans", "err_rot")


def segments(n_steps: int, n_points: int = TRACE_POINTS) -> tuple[int, int]:
    """(seg, n_seg): steps per segment and segments. A divisor of n_steps near
    n_steps / n_points where there is one (no step is padded), else ceil: the last
    segment's steps past n_steps are masked (the state does not move)."""
    if n_points < 2:
        raise ValueError(f"trace points = {n_points}: must be >= 2")
    base = max(1, -(-n_steps // n_points))
    for seg in range(base, min(2 * base, n_steps) + 1):
        if n_steps % seg == 0:
            return seg, n_steps // seg
    return base, -(-n_steps // base)


def sample_times(config: Config, n_points: int = TRACE_POINTS):
    """The times (s, NumPy float64) of the samples: the start of each segment's first step."""
    import numpy as np

    seg, n_seg = segments(config.n_steps, n_points)
    ks = np.arange(n_seg) * seg
    if not config.transient_time:
        return ks * config.dt
    n1 = int(round(config.transient_time / config.transient_dt))
    return np.where(ks < n1, ks * config.transient_dt,
                    config.transient_time + (ks - n1) * config.dt)


def _rot_angle(x: list, xd: list):
    """|log(R_d R^T)| (rad) from the record's pose coordinates x = (p, r), xd = (p_d, r_d)."""
    rel = mmul(so3.exp_sf(xd[3:]), mtrans(so3.exp_sf(x[3:])))
    return snorm(so3.log_sf(rel))


def traced_metrics(template: Params, gains, scenario, config: Config,
                   n_points: int = TRACE_POINTS) -> dict:
    """The batch kernel's metrics (keys of ``montecarlo.METRICS``) and the traces of the
    module docstring (keys ``trace_*``), for one scenario: vmap it like ``pair_metrics``."""
    params = template._replace(gains=gains, scenario=scenario)
    config = batched(config)
    state0 = initial_state(params, config)
    dtype = state0.cf.dtype
    prep = prepare(params)
    n_steps = config.n_steps
    seg, n_seg = segments(n_steps, n_points)
    padded = seg * n_seg != n_steps
    pose = task_space(params.task).orientation
    limited = "current_limit" in config.drive_train
    n = len(prep.v_max)
    zeros = lambda: [jnp.zeros((), dtype) for _ in range(n)]

    def step(carry, i):
        state, acc, first, peak = carry
        k = state.k
        t, graded = grid_step(config, k, dtype)
        new, s = step_scalar(config, params, prep, state, t, graded)
        live = (k < n_steps) if padded else True
        if padded:
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), new, state)
        ok = (new.stats.failed == 0) & live
        dt = config.dt if graded is None else graded.dt
        w = (1.0 if graded is None else graded.weight) * ok
        vsat = [jnp.abs(v) > vm for v, vm in zip(s["v_cmd"], prep.v_max)]
        if limited:   # the driver's window applied another voltage than the clipped one
            clipped = [jnp.clip(v, -vm, vm) for v, vm in zip(s["v_cmd"], prep.v_max)]
            ilim = [c != v for c, v in zip(clipped, s["v"])]
        else:
            ilim = [False] * n
        any_ilim = functools.reduce(jnp.logical_or, ilim) if limited else False
        acc = dict(vlim=[a + w * b for a, b in zip(acc["vlim"], vsat)],
                   ilim=[a + w * b for a, b in zip(acc["ilim"], ilim)],
                   ilim_any=acc["ilim_any"] + w * any_ilim,
                   **({} if not pose else dict(
                       cf_trans=acc["cf_trans"] + ok * dt * snorm(vsub(s["xd"][:3], s["x"][:3])),
                       cf_rot=acc["cf_rot"] + ok * dt * _rot_angle(s["x"], s["xd"]))))
        sample = dict(err=s["err"], v=list(s["v"]), ia=list(state.ia),
                      **({} if not pose else dict(x=list(s["x"]), xd=list(s["xd"]))))
        at_start = i == 0
        first = jax.tree_util.tree_map(lambda a, b: jnp.where(at_start, a, b), sample, first)
        peak = dict(v=[jnp.maximum(p, jnp.abs(v) * ok) for p, v in zip(peak["v"], s["v"])],
                    ia=[jnp.maximum(p, jnp.abs(a) * ok) for p, a in zip(peak["ia"], state.ia)])
        return (new, acc, first, peak), None

    def segment(carry, _):
        state, acc = carry
        first = dict(err=jnp.zeros((), dtype), v=zeros(), ia=zeros(),
                     **({} if not pose else dict(x=[jnp.zeros((), dtype)] * 6,
                                                 xd=[jnp.zeros((), dtype)] * 6)))
        peak = dict(v=zeros(), ia=zeros())
        (state, acc, first, peak), _ = jax.lax.scan(step, (state, acc, first, peak),
                                                    jnp.arange(seg))
        out = dict(err=first["err"], v=from_list(first["v"], dtype),
                   ia=from_list(first["ia"], dtype), v_absmax=from_list(peak["v"], dtype),
                   ia_absmax=from_list(peak["ia"], dtype))
        if pose:
            out["err_trans"] = snorm(vsub(first["xd"][:3], first["x"][:3]))
            out["err_rot"] = _rot_angle(first["x"], first["xd"])
        return (state, acc), out

    acc0 = dict(vlim=zeros(), ilim=zeros(), ilim_any=jnp.zeros((), dtype),
                **({} if not pose else dict(cf_trans=jnp.zeros((), dtype),
                                            cf_rot=jnp.zeros((), dtype))))
    carry0 = (seed_state(scalar_state(state0), params), acc0)  # vmap traces the step once
    (final, acc), traces = jax.lax.scan(segment, carry0, None, length=n_seg)
    final = array_state(final, state0)
    st = final.stats
    out = from_final(mark_failed(final.cf, st.failed), final_error(params, config, final),
                     st, config.steps_of_dt).columns()
    out.update({f"trace_{k}": v for k, v in traces.items()})
    out["trace_vlim_steps"] = from_list(acc["vlim"], dtype)
    out["trace_ilim_steps"] = from_list(acc["ilim"], dtype)
    out["trace_ilim_any_steps"] = acc["ilim_any"]
    if pose:
        out["trace_cf_trans"] = acc["cf_trans"]
        out["trace_cf_rot"] = acc["cf_rot"]
    return out


def has_current_limit(config: Config) -> bool:
    """Whether the drive train has a current-limited driver (Config.drive_train)."""
    return "current_limit" in config.drive_train


def current_limits(scenarios, n_joints: int):
    """Each scenario's current limit per joint (A, NumPy (n, n_joints)): the batch's
    Scenario field ``current_limit``, (n,) or (n, n_joints), broadcast."""
    import numpy as np

    v = np.asarray(scenarios.current_limit, float)
    return np.broadcast_to(v[:, None] if v.ndim == 1 else v, (v.shape[0], n_joints))


__all__ = ["PER_JOINT", "POSE_PARTS", "TRACE_POINTS", "current_limits", "has_current_limit",
           "sample_times", "segments", "traced_metrics"]
