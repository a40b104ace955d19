"""Which uncertainty costs most: per scenario, dCf / dtheta for every drawn parameter.

A scenario batch (:func:`jaxvcs.studies.scenarios.sample_scenarios`) draws some of the
:class:`~jaxvcs.sim.params.Scenario` fields' elements (link scales, payload, motor
constants, Jacobian and gain knowledge, friction, current limit, noise levels ...) and
holds the rest fixed. :func:`drawn_parameters` finds the drawn ones from the batch itself
(an element whose values are not all equal), one scalar parameter per element
(``link_scale[2]``, ``current_limit[0]``); :func:`run_sensitivity` differentiates every
scenario's Cf with respect to the flat vector theta of the drawn elements (mapped back
into the Scenario), vmapped and chunked like the plain study
(:func:`jaxvcs.studies.montecarlo.run_batch`; one compiled program, sharded over the
devices), and returns the metrics of the same rollouts with dCf / dtheta (m s per unit of
the parameter). Two modes, the same derivatives (to rounding):

* ``forward``: one rollout carrying k tangents (:func:`jaxvcs.core.autodiff.value_and_jacfwd`;
  all k in one pass by default): nothing stored along the horizon, a cost that grows
  with k;
* ``reverse``: one rollout and one backward pass per scenario (``jax.value_and_grad``)
  with checkpointing (``segment``: two-level, about sqrt(n_steps) steps, by default),
  whatever k: cheaper than forward mode from a few parameters on (experiments/
  benchmark.py, section ``sensitivity``).

:func:`ranking` turns that into one table per controller, sorted by

    effect = mean |dCf / dtheta| x std(theta)   (m s),

the change of Cf a one-standard-deviation move of theta makes, on average over the
non-failed scenarios. Why the standard deviation: it exists for every distribution the
scenario files allow (a normal has no p5-p95 span that bounds it, a uniform's std is its
width / sqrt(12)), and with it the effects are the terms of the first-order variance of
Cf: Var(Cf) ~ sum_i E[(dCf / dtheta_i)^2] var(theta_i) for independent draws
(``linear_std`` of each row is sqrt(E[(dCf / dtheta)^2]) x std, and
:func:`ranking`'s companion :func:`linear_cf_std` their root sum of squares, to set
beside the study's own Cf std).

Not differentiated (listed, never silently dropped): ``dist_onset`` (the disturbance is a
step at t >= onset: its forward-mode derivative is zero while Cf moves with it) and
``encoder_counts`` (a quantizer: derivative zero almost everywhere). ``key`` is the
noise's seed, not a number.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

from jaxvcs.control import controllers
from jaxvcs.core.autodiff import value_and_jacfwd
from jaxvcs.core.errors import InputError
from jaxvcs.jobs import compile_cache
from jaxvcs.sim.closed_loop import checkpoint_segment
from jaxvcs.sim.params import Config, Params, Scenario, tree_astype
from jaxvcs.studies import montecarlo as mc
from jaxvcs.studies.scenarios import FIELDS, batch_size, has_noise

# Fields whose forward-mode derivative is not their effect on Cf, with the reason.
NOT_DIFFERENTIABLE = {
    "dist_onset": "a step in time (phi = amp for t >= onset): its derivative is zero "
                  "while Cf moves with the onset",
    "encoder_counts": "a quantizer: its derivative is zero almost everywhere",
}
MEASURE = ("effect = mean |dCf/dtheta| over the non-failed scenarios x std(theta) over "
           "the drawn scenarios (m s): the change of Cf a one-std move of theta makes; "
           "linear_std = rms(dCf/dtheta) x std(theta), whose root sum of squares is the "
           "first-order std of Cf")


# The form of the dynamics the kernel is traced in (Config.dynamics auto; a study sets
# stacked for a batch of at most montecarlo.SMALL_BATCH_STEPS, jaxvcs.studies.spec).
# Measured on the Panda's pose task (`jaxvcs montecarlo --robot panda.urdf --task
# panda_pose_circle.toml --n 64 --horizon 1 --sensitivity --sensitivity-mode M --dynamics
# stacked|unrolled`, 21 parameters, cache off, 2-core machine), stacked / unrolled:
# forward mode compiles in 43.8 / 60.5 s and runs 3.8 / 1.3 s per 64000 scenario-steps
# (break-even ~430000, so the plain batch's rule: auto is unrolled); reverse mode
# compiles in 120.0 / 233.5 s and runs 1.6 / 1.0 s (break-even ~12 million: auto stays
# stacked on a long chain up to this many scenario-steps, the lower end taken).
REVERSE_STACKED_STEPS = 10_000_000


def sensitivity_config(config: Config, mode: str, scenario_steps: int) -> Config:
    """The Config the sensitivity kernel is traced with, for a batch of scenario_steps
    (scenarios x steps): an explicit ``Config.dynamics`` as given; ``auto`` unrolled in
    forward mode (as the plain batch's kernel, montecarlo.batch_config), and in reverse
    mode above REVERSE_STACKED_STEPS; else auto (the link-stacked form on a chain of 5
    links or more: the reverse-mode program compiles twice as long unrolled)."""
    if mode == "forward" or scenario_steps > REVERSE_STACKED_STEPS:
        return mc.batch_config(config)
    return config


class Parameter(NamedTuple):
    """One drawn scalar: a Scenario field and the element index in it (None: a scalar
    field). name: ``field`` or ``field[i]``."""

    field: str
    index: int | None

    @property
    def name(self) -> str:
        return self.field if self.index is None else f"{self.field}[{self.index}]"


class SensitivityResult(NamedTuple):
    """parameters: the drawn, differentiated Parameters (k). theta: (n, k) their values.
    dcf: (n, k) dCf / dtheta (m s per unit of theta). metrics: {name: (n,)} of
    :data:`jaxvcs.studies.montecarlo.METRICS` from the same rollouts. failed: (n,) bool.
    not_drawn: names of the fields (or elements) held fixed over the batch.
    not_differentiated: {name: reason} of drawn elements left out (NOT_DIFFERENTIABLE).
    timing: compile_s, run_s, chunk_size, n_chunks, n_devices, mode, group (forward
    mode's tangents per pass), n_parameters."""

    parameters: tuple
    theta: np.ndarray
    dcf: np.ndarray
    metrics: dict
    failed: np.ndarray
    not_drawn: list
    not_differentiated: dict
    timing: dict


def drawn_parameters(scenarios: Scenario) -> tuple[tuple, list, dict]:
    """(differentiated Parameters, names not drawn, {name: reason} not differentiated)
    of a scenario batch: an element is drawn where its values over the batch are not all
    equal (a field's elements are listed one by one only where some are drawn)."""
    params, not_drawn, skipped = [], [], {}
    for field in FIELDS:
        values = np.asarray(getattr(scenarios, field), float)
        flat = values.reshape(values.shape[0], -1)
        varies = np.ptp(flat, axis=0) > 0 if flat.shape[0] > 1 else np.zeros(flat.shape[1], bool)
        if not varies.any():
            not_drawn.append(field)
            continue
        for i in range(flat.shape[1]):
            p = Parameter(field, None if values.ndim == 1 else i)
            if not varies[i]:
                not_drawn.append(p.name)
            elif field in NOT_DIFFERENTIABLE:
                skipped[p.name] = NOT_DIFFERENTIABLE[field]
            else:
                params.append(p)
    return tuple(params), not_drawn, skipped


def _with_theta(scenario: Scenario, parameters: tuple, theta) -> Scenario:
    """scenario (one, unbatched) with the parameters' elements replaced by theta (k,)."""
    fields = {}
    for j, p in enumerate(parameters):
        leaf = fields.get(p.field, getattr(scenario, p.field))
        fields[p.field] = theta[j] if p.index is None else leaf.at[p.index].set(theta[j])
    return scenario._replace(**fields)


def theta_of(scenario: Scenario, parameters: tuple):
    """The parameters' values in one (unbatched) scenario, a (k,) vector."""
    return jnp.stack([jnp.asarray(getattr(scenario, p.field)) if p.index is None
                      else jnp.asarray(getattr(scenario, p.field))[p.index]
                      for p in parameters])


def cf_and_dcf(template: Params, gains, scenario: Scenario, config: Config,
               parameters: tuple, group: int | None = None):
    """(metrics, dCf / dtheta (k,)) of one scenario: one forward-mode rollout with the k
    parameters' tangents (in passes of ``group`` tangents; None: all at once)."""
    theta = theta_of(scenario, parameters)

    def cf(t):
        m = mc.pair_metrics(template, gains, _with_theta(scenario, parameters, t), config)
        return m.cf, m

    (_, metrics), dcf = value_and_jacfwd(cf, theta, group or len(parameters), has_aux=True)
    return metrics, dcf


_COMPILED: dict = {}   # key -> compiled chunk program (one per config and shapes)


def cf_and_grad(template: Params, gains, scenario: Scenario, config: Config,
                parameters: tuple, segment: int):
    """(metrics, dCf / dtheta (k,)) of one scenario by reverse mode: one rollout and
    one backward pass with two-level checkpointing (``segment`` steps, see
    :data:`jaxvcs.sim.closed_loop.rollout`), whatever k."""
    def cf(t):
        m = mc.pair_metrics(template, gains, _with_theta(scenario, parameters, t), config,
                            segment)
        return m.cf, m

    (_, metrics), dcf = jax.value_and_grad(cf, has_aux=True)(theta_of(scenario, parameters))
    return metrics, dcf


MODES = ("forward", "reverse")


def _kernel(config, parameters, mode, group, segment=None):
    if mode == "reverse":
        segment = segment or checkpoint_segment(config.n_steps)
        return lambda p, g, s: cf_and_grad(p, g, s, config, parameters, segment)
    return lambda p, g, s: cf_and_dcf(p, g, s, config, parameters, group)


def _program(config, mesh, parameters, group, args, mode="forward", segment=None):
    """The compiled (template, gains chunk, scenario chunk) -> (metrics, dcf) program,
    cached in this process."""
    fn = jax.vmap(_kernel(config, parameters, mode, group, segment), in_axes=(None, 0, 0))
    if mesh is not None:
        fn = jax.shard_map(fn, mesh=mesh,
                           in_specs=(PartitionSpec(), PartitionSpec(mc.AXIS),
                                     PartitionSpec(mc.AXIS)),
                           out_specs=PartitionSpec(mc.AXIS), check_vma=False)
    leaves, tree = jax.tree_util.tree_flatten(args)
    mesh_key = None if mesh is None else tuple(d.id for d in mesh.devices.flat)
    key = ("sensitivity", mode, segment, config, mesh_key, parameters, group, tree,
           tuple((x.shape, str(x.dtype)) for x in leaves))
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    chunk = jax.tree_util.tree_leaves(args[2])[0].shape[0]
    t0 = time.perf_counter()
    compiled = compile_cache.compile_traced(
        fn, args, repr(key), f"{config.controller}, dCf/dtheta ({mode} mode, "
        f"{len(parameters)} parameters), chunk {chunk}", code=(controllers.get(config.controller),))
    _COMPILED[key] = compiled
    return compiled, time.perf_counter() - t0


def run_sensitivity(params_template: Params, scenarios: Scenario, config: Config,
                    chunk_size: int = 256, *, gains=None,
                    criteria: mc.FailureCriteria = mc.FailureCriteria(),
                    group: int | None = None, mode: str = "forward",
                    segment: int | None = None, devices=None) -> SensitivityResult:
    """Metrics and dCf / dtheta of every scenario, for every drawn parameter.

    Args: as :func:`jaxvcs.studies.montecarlo.run_batch` (template, scenarios with a
      leading batch axis n, config with ``record`` forced to "summary", chunk_size,
      gains, criteria, devices); mode: ``forward`` or ``reverse`` (module docs);
      group: forward mode's tangents per pass (None: all k in one; a smaller group
      recomputes the primal once per group, see :mod:`jaxvcs.core.autodiff`); segment:
      reverse mode's checkpoint segment in steps (None: about sqrt(n_steps), two-level;
      >= n_steps: every step checkpointed, one level, the carry of every step stored).

    Raises InputError where the batch draws nothing that can be differentiated.
    """
    config = config.replace(record="summary")
    if mode not in MODES:
        raise InputError(f"sensitivity mode {mode!r}: must be one of {MODES}")
    if has_noise(scenarios) and not config.noise:
        raise InputError("scenarios have non-zero noise levels but Config.noise is False: "
                         "pass config.replace(noise=True)")
    if not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise InputError(f"chunk_size = {chunk_size!r}: must be an int >= 1")
    if group is not None and not (isinstance(group, (int, np.integer)) and group >= 1):
        raise InputError(f"group = {group!r}: must be an int >= 1 (or None: all tangents "
                         "in one pass)")
    parameters, not_drawn, skipped = drawn_parameters(scenarios)
    if not parameters:
        raise InputError("sensitivity: the scenarios draw no parameter that can be "
                         "differentiated (every field is held fixed"
                         + (f"; {', '.join(skipped)} not differentiable" if skipped else "")
                         + "): give a distribution with a uniform or normal field")
    dtype = np.dtype(jnp.asarray(params_template.q0).dtype)
    template_host = jax.tree_util.tree_map(np.asarray, tree_astype(params_template, dtype))
    n = batch_size(scenarios)
    g = jax.tree_util.tree_map(
        lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)),
        params_template.gains if gains is None else gains)
    g = mc._cast_host(g, dtype)
    sc = mc._cast_host(scenarios, dtype)
    n_dev = len(jax.devices() if devices is None else devices)
    chunk = -(-min(int(chunk_size), n) // n_dev) * n_dev
    n_chunks = -(-n // chunk)
    mesh = mc._mesh(devices)
    compile_s = run_s = 0.0
    metrics_parts, dcf_parts = [], []
    for i in range(n_chunks):
        idx = np.arange(i * chunk, (i + 1) * chunk).clip(max=n - 1)   # pad: repeat last
        take = lambda tree: jax.tree_util.tree_map(lambda x: x[idx], tree)
        args = (mc._put(template_host, mesh, PartitionSpec()),
                mc._put(take(g), mesh, PartitionSpec(mc.AXIS)),
                mc._put(take(sc), mesh, PartitionSpec(mc.AXIS)))
        if i == 0:
            program, compile_s = _program(
                sensitivity_config(config, mode, n * config.n_steps), mesh, parameters,
                group, args, mode, segment)
        t0 = time.perf_counter()
        m, d = mc._fetch(program(*args))
        run_s += time.perf_counter() - t0
        valid = min(chunk, n - i * chunk)
        metrics_parts.append({k: v[:valid] for k, v in m.columns().items()})
        dcf_parts.append(np.asarray(d)[:valid])
    metrics = {k: np.concatenate([p[k] for p in metrics_parts]) for k in mc.METRICS}
    failed, _ = mc.failure_reasons(metrics, criteria)
    theta = np.stack([np.asarray(getattr(scenarios, p.field), float) if p.index is None
                      else np.asarray(getattr(scenarios, p.field), float)[:, p.index]
                      for p in parameters], axis=1)
    timing = dict(compile_s=compile_s, run_s=run_s, chunk_size=chunk, n_chunks=n_chunks,
                  n_devices=n_dev, mode=mode,
                  group=(group or len(parameters)) if mode == "forward" else None,
                  n_parameters=len(parameters))
    return SensitivityResult(parameters=parameters, theta=theta,
                             dcf=np.concatenate(dcf_parts).astype(float), metrics=metrics,
                             failed=failed, not_drawn=not_drawn,
                             not_differentiated=skipped, timing=timing)


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def ranking(names, theta: np.ndarray, dcf: np.ndarray, failed: np.ndarray | None = None
            ) -> list[dict]:
    """The table of one controller, sorted by effect (largest first).

    names: k parameter names; theta: (n, k) their drawn values (the spread is over all n
    scenarios: the distribution as drawn); dcf: (n, k) dCf / dtheta; failed: (n,) bool,
    whose scenarios (and any with a non-finite derivative) are left out of the
    derivative's statistics. Each row: parameter, spread (std of theta, ddof = 1), mean_dcf
    (mean |dCf / dtheta|), mean_signed_dcf, effect (mean_dcf x spread, m s), linear_std
    (rms(dCf / dtheta) x spread, m s), n_used.
    """
    theta = np.asarray(theta, float)
    dcf = np.asarray(dcf, float)
    if theta.shape != dcf.shape or theta.ndim != 2 or len(names) != theta.shape[1]:
        raise InputError(f"ranking: theta {theta.shape}, dcf {dcf.shape} and "
                         f"{len(names)} names do not match")
    ok = np.ones(len(theta), bool) if failed is None else ~np.asarray(failed, bool)
    rows = []
    for j, name in enumerate(names):
        use = ok & np.isfinite(dcf[:, j])
        spread = float(np.std(theta[:, j], ddof=1)) if len(theta) > 1 else 0.0
        d = dcf[use, j]
        mean_abs = float(np.mean(np.abs(d))) if d.size else math.nan
        rms = float(np.sqrt(np.mean(d ** 2))) if d.size else math.nan
        rows.append(dict(parameter=name, spread=spread, mean_dcf=_finite(mean_abs),
                         mean_signed_dcf=_finite(np.mean(d)) if d.size else None,
                         effect=_finite(mean_abs * spread),
                         linear_std=_finite(rms * spread), n_used=int(use.sum())))
    return sorted(rows, key=lambda r: -1.0 if r["effect"] is None else r["effect"],
                  reverse=True)


def linear_cf_std(rows: list[dict]) -> float | None:
    """The first-order std of Cf, sqrt(sum linear_std^2) over a ranking's rows (m s)."""
    v = [r["linear_std"] for r in rows if r["linear_std"] is not None]
    return _finite(math.sqrt(sum(x * x for x in v))) if v else None


def result_ranking(res: SensitivityResult, failed: np.ndarray | None = None) -> list[dict]:
    """:func:`ranking` of a :class:`SensitivityResult` (failed: the study's own flags of
    these scenarios; default the sensitivity run's)."""
    return ranking([p.name for p in res.parameters], res.theta, res.dcf,
                   res.failed if failed is None else failed)


def info(res: SensitivityResult, rows: list[dict], cf_std: float | None = None) -> dict:
    """The results file's ``sensitivity_info`` entry of one controller."""
    return dict(measure=MEASURE, n=int(len(res.failed)), n_parameters=len(res.parameters),
                not_drawn=list(res.not_drawn), not_differentiated=dict(res.not_differentiated),
                linear_cf_std=linear_cf_std(rows), cf_std=cf_std,
                timing=dict(res.timing))


__all__ = ["MEASURE", "NOT_DIFFERENTIABLE", "Parameter", "REVERSE_STACKED_STEPS",
           "SensitivityResult", "cf_and_dcf", "drawn_parameters", "info", "linear_cf_std",
           "ranking", "result_ranking", "run_sensitivity", "sensitivity_config", "theta_of"]
