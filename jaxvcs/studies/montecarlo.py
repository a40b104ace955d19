"""Batched Monte-Carlo robustness studies: many uncertain robots at once, on every device.

:func:`run_batch` runs ``jax.vmap`` of the closed-loop rollout over a batch of scenarios
(:mod:`jaxvcs.studies.scenarios`), :func:`run_grid` over every (gains, scenario) pair of a gain grid.
The batch goes through in chunks of a fixed shape, so one program is compiled (the last
chunk is padded by repeating its last scenario and the padding dropped). Each scenario
returns Cf (m s), the peak commanded and applied voltage (V), the saturated fraction of
steps, the final and peak task error (m), min |det J| (m^2), the first non-finite time (s),
the core's freeze code (``frozen``: 0 ran through, 1 non-finite, 2 diverged; a frozen
scenario's Cf is NaN) and a failure flag with its reasons:

* ``non_finite``: a step went non-finite (the core freezes the state and flags it),
* ``diverged``: a step went past a divergence bound of the Config (task error or motor
  current; the core freezes it there, :mod:`jaxvcs.sim.freeze`),
* ``singular_jacobian``: min |det J(q)| < ``FailureCriteria.det_threshold``,
* ``error_bound``: max ||X~|| > ``FailureCriteria.err_bound``.

With ``trace_points`` (``run_batch``), the batch also returns per-step traces of each
scenario decimated in the batch (error, voltage, current, time at the limits:
:mod:`jaxvcs.studies.montecarlo_traces`; the same rollout scanned in segments, the same
metrics), kept in host memory, not in the resume file.

Statistics (:func:`summarize`) are taken over the scenarios that did not fail, and are
``None`` (never NaN) when none is left; the failure rate is over all of them.

Devices. With ``jax.device_count() > 1`` every chunk is sharded over a 1-D
:class:`jax.sharding.Mesh` on the scenario axis (``jax.shard_map``: each device runs the
same vmapped rollout on its slice, so the results equal one device's); the chunk size is
rounded up to a multiple of the device count. On a CPU, ``XLA_FLAGS=
--xla_force_host_platform_device_count=N`` (set before JAX starts) makes N devices.

Several hosts. The same code runs on a multi-process JAX cluster: start one process per
host (or per accelerator) and have each call ``jax.distributed.initialize()`` before
anything else touches JAX; the CLI's ``--distributed`` does it::

    # on SLURM, Open MPI, Kubernetes or Cloud TPU the settings are detected:
    srun -N 4 jaxvcs montecarlo --distributed --n 100000 --seed 0 --chunk 4096
    # elsewhere, on host i of N (same command, same seed, on every host):
    jaxvcs montecarlo --distributed --coordinator host0:1234 --num-processes N \
        --process-id i --n 100000 --seed 0 --chunk 4096
    # from Python:
    jax.distributed.initialize("host0:1234", num_processes=N, process_id=i)
    res = run_batch(template, sample_scenarios("robustness", 100000, seed=0), config, 4096)

Every process samples the same scenarios (same config and seed), the mesh spans
``jax.devices()`` (all hosts), each process feeds only its addressable shards
(``jax.make_array_from_callback``), results are gathered with
``multihost_utils.process_allgather``, and only process 0 writes the resume and results
files. Use a chunk size that is a multiple of the global device count.

Checkpointing. With ``resume_path``, each finished chunk's metrics are appended as one
checksummed line to a log (:mod:`jaxvcs.jobs.resume_store`: O(chunk) per chunk, fsynced); a
run stopped half way (Ctrl-C, ``max_chunks``, a kill, a lost machine) restarts where it
left off, bit-identical. The log carries a fingerprint of the config, parameters, gains,
scenarios and chunk size, and every chunk its scenario range and checksum: a file from a
different run, or one whose contents are inconsistent, is refused
(:class:`ResumeMismatch`) rather than mixed in. A chunk that cannot be written (disk
full, permissions) is kept in memory and retried after the next chunk, with a
:class:`ResumeWriteWarning`; ``timing["unsaved_chunks"]`` counts those still unwritten.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import os
import time
import warnings
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxvcs.jobs import compile_cache
from jaxvcs.core.errors import InputError
from jaxvcs.sim.closed_loop import batched, rollout
from jaxvcs.sim.freeze import FAILED_DIVERGED, FAILED_NON_FINITE
from jaxvcs.jobs.io import atomic_write_text, jsonable
from jaxvcs.core.named import leaf_names, named_leaves, replace_named
from jaxvcs.sim.params import Config, Params, Scenario, tree_astype
from jaxvcs.jobs.signals import deliver_pending
from jaxvcs.jobs.resume_store import FORMAT as RESUME_LOG_FORMAT, ResumeLog, ResumeMismatch
from jaxvcs.studies.scenarios import batch_size, has_noise
# the per-scenario record: its columns (METRICS) are the results, resume files' and
# BatchResult.metrics'
from jaxvcs.studies.metrics import METRICS, Metrics, from_final
from jaxvcs.control import controllers

AXIS = "scenario"
REASONS = ("non_finite", "diverged", "singular_jacobian", "error_bound")
RESUME_FORMAT = RESUME_LOG_FORMAT


@dataclasses.dataclass(frozen=True)
class FailureCriteria:
    """When a finished scenario counts as failed (applied on the host: no recompile).

    det_threshold: min |det J(q)| below this (m^2) = near-singular Jacobian. For the
      SCARA |det J| = a1 a2 |sin theta2| = 0.661 |sin theta2|; 1e-2 is theta2 within
      0.9 deg of a fold.
    err_bound: max ||X~|| above this (m) = the error grew past any tracking sense (the
      paper's case starts at 0.1 m on a circle of radius 0.1 m).
    """

    det_threshold: float = 1e-2
    err_bound: float = 0.5

    def __post_init__(self):
        if not (self.det_threshold >= 0 and math.isfinite(self.det_threshold)):
            raise InputError(f"FailureCriteria.det_threshold = {self.det_threshold}: "
                             "must be finite and >= 0")
        if not self.err_bound > 0:
            raise InputError(f"FailureCriteria.err_bound = {self.err_bound}: must be > 0")


class Progress(NamedTuple):
    """What a progress callback of :func:`run_batch` gets: once with ``phase =
    "compiling"`` before each chunk starts (the first one compiles: the long wait), and
    once with ``phase = "chunk_done"`` after it. :func:`jaxvcs.jobs.progress.batch_printer`
    shows them on a live line (``run_batch(..., progress=True)``).

    Fields: chunks_done (finished chunks, resumed ones included), n_chunks,
    scenarios_done, n_scenarios, resumed_chunks (read from the resume file), compile_s
    (time spent compiling so far, s; 0 if cached), elapsed_s (run time of the chunks
    computed in this call, s), rate (scenarios / s over them), eta_s (estimated time to
    finish, s; inf before the first chunk), phase.
    """

    chunks_done: int
    n_chunks: int
    scenarios_done: int
    n_scenarios: int
    resumed_chunks: int
    compile_s: float
    elapsed_s: float
    rate: float
    eta_s: float
    phase: str = "chunk_done"


class BatchResult(NamedTuple):
    """Per-scenario metrics (arrays of length n, or (G, S) for a grid) and statistics.

    metrics: {name: array} for :data:`METRICS` (saturated_fraction = saturated steps /
      steps; frozen 0 / 1 non-finite / 2 diverged, where Cf is NaN). failed: bool array. reasons: {reason: bool array}.
    summary: :func:`summarize` of them (None while ``complete`` is False), for a grid a
      list of one summary per gain. complete: False when stopped by max_chunks.
    timing: compile_s, run_s, scenarios_per_s, scenario_steps_per_s, chunk_size,
      n_chunks, chunks_done, n_devices, resumed_chunks, computed_scenarios.
    traces: with ``trace_points``, {name: array with a leading scenario axis} of
      :func:`jaxvcs.studies.montecarlo_traces.traced_metrics` (names without ``trace_``)
      and ``scenario``, the indices of the scenarios they cover: those computed in this
      call (a resumed chunk's traces are not kept in the resume file); None without.
    """

    metrics: dict
    failed: np.ndarray
    reasons: dict
    summary: Any
    complete: bool
    timing: dict
    traces: dict | None = None


class ResumeWriteWarning(UserWarning):
    """A chunk could not be added to the resume file (disk full, permissions, folder
    removed): the run goes on with it in memory and retries with the next chunk."""


# ----------------------------------------------------------------------------- kernel

def pair_metrics(template: Params, gains, scenario: Scenario, config: Config,
                 checkpoint_segment: int | None = None) -> Metrics:
    """The per-scenario :class:`~jaxvcs.studies.metrics.Metrics` (its METRICS) of one
    rollout of template with gains and scenario replaced: the kernel every batch vmaps
    (public for benchmarks).
    checkpoint_segment: for reverse mode (:data:`jaxvcs.sim.closed_loop.rollout`)."""
    # batched(): the RK4 stage layout that is fast under vmap (same numbers)
    r = rollout(template._replace(gains=gains, scenario=scenario), batched(config),
                checkpoint_segment)
    return from_final(r.cf, r.final_error, r.stats, config.steps_of_dt)


# A Monte-Carlo run of at most this many scenario-steps (scenarios x steps) is compile
# dominated: a study resolves ``auto`` to the link-stacked form for it on chains of
# STACKED_FROM_LINKS links or more (jaxvcs.studies.spec.study_dynamics). Break-even,
# measured on the Panda's pose task (f32, multi-output fusion, 2-core machine): the
# stacked batch kernel compiles 2.5-7 s faster (12.6-13.2 s against 15.1-20.2 s, cold
# ``jaxvcs montecarlo --n 16 --horizon 1``) and runs ~5 us more per scenario-step
# (9922 against 4850 ns at B = 256), so it pays up to ~0.5-1.4 million scenario-steps;
# the lower end is taken. The default run (1024 scenarios over 6 s: 2 million) stays
# unrolled.
SMALL_BATCH_STEPS = 500_000


def batch_config(config: Config) -> Config:
    """The Config a batched Monte-Carlo kernel is traced with: ``Config.dynamics`` ``auto``
    resolved to ``unrolled`` (a batch is run-time dominated: a B = 256 batch step of a
    7-joint arm runs 2.05x slower in the link-stacked form, whose smaller program pays
    off where it is compiled once and run a few times, not here); an explicit form is
    kept. Applied to the program, not to the run's fingerprint (the resume key hashes
    the Config as given)."""
    return config.replace(dynamics="unrolled") if config.dynamics == "auto" else config


_COMPILED: dict = {}   # (config, mesh, tree structure, avals) -> compiled chunk program


def _mesh(devices) -> Mesh | None:
    devices = list(jax.devices() if devices is None else devices)
    if len(devices) == 1:
        return None
    return Mesh(np.array(devices), (AXIS,))


def _chunk_program(config: Config, mesh: Mesh | None, args, trace_points: int | None = None):
    """The compiled (template, gains chunk, scenario chunk) -> metrics program, cached
    (with trace_points: :func:`jaxvcs.studies.montecarlo_traces.traced_metrics`'s).
    Traced with :func:`batch_config`'s Config, which the key holds (its repr names the
    dynamics' form, Config.dynamics, wherever it is not auto)."""
    config = batch_config(config)
    leaves, tree = jax.tree_util.tree_flatten(args)
    mesh_key = None if mesh is None else tuple(d.id for d in mesh.devices.flat)
    key = (config, mesh_key, tree, tuple((x.shape, str(x.dtype)) for x in leaves))
    if trace_points:
        key = key + (("trace_points", int(trace_points)),)
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    if trace_points:
        from jaxvcs.studies.montecarlo_traces import traced_metrics
        kernel = lambda p, g, s: traced_metrics(p, g, s, config, trace_points)
    else:
        kernel = lambda p, g, s: pair_metrics(p, g, s, config)
    fn = jax.vmap(kernel, in_axes=(None, 0, 0))
    if mesh is not None:
        fn = jax.shard_map(fn, mesh=mesh,
                           in_specs=(PartitionSpec(), PartitionSpec(AXIS), PartitionSpec(AXIS)),
                           out_specs=PartitionSpec(AXIS),
                           # the scan carry mixes replicated template leaves and sharded
                           # scenario leaves; every device's work is independent.
                           check_vma=False)
    t0 = time.perf_counter()
    chunk = jax.tree_util.tree_leaves(args[2])[0].shape[0]
    # progress lines if the CLI asks; the traced program is reused from disk if cached
    # the controller's code is traced into the program (a plug-in's is not saved)
    compiled = compile_cache.compile_traced(fn, args, repr(key),
                                            f"{config.controller}, chunk {chunk}",
                                            code=(controllers.get(config.controller),))
    _COMPILED[key] = compiled
    return compiled, time.perf_counter() - t0


CHUNK_PER_DEVICE = 512          # scenarios per device and call (see default_chunk_size)
BYTES_PER_SCENARIO = 1 << 20    # generous bound of one scenario's device memory in a call


def default_chunk_size(n_devices: int | None = None) -> int:
    """Scenarios per compiled call: 512 per device, fewer if a device's memory is small.

    Why 512: per scenario the call's fixed costs (dispatch, the loop's per-step overhead,
    gathering) shrink with the chunk; measured on 2 host devices the command ran 484
    scenarios/s with chunk 1024 against about half that with 256. Memory: a summary-mode
    scenario needs a few kB of state and XLA buffers, far below BYTES_PER_SCENARIO; the
    chunk is capped so that it takes at most a quarter of the smallest device memory
    (``memory_stats``; on a CPU the host's physical memory shared by its devices).
    """
    devices = jax.devices() if n_devices is None else jax.devices()[:n_devices]
    n = max(1, len(devices) if n_devices is None else n_devices)
    limits = []
    for d in devices:
        try:
            stats = d.memory_stats() or {}
        except Exception:   # backends without memory statistics
            stats = {}
        if stats.get("bytes_limit"):
            limits.append(int(stats["bytes_limit"]))
    if not limits and hasattr(os, "sysconf"):
        try:
            limits.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // n)
        except (ValueError, OSError):
            pass
    per_device = CHUNK_PER_DEVICE
    if limits:
        per_device = max(1, min(per_device, min(limits) // 4 // BYTES_PER_SCENARIO))
    return per_device * n


def _put(tree, mesh: Mesh | None, spec: PartitionSpec):
    """Host arrays -> device arrays (sharded by spec on the mesh; multi-host safe)."""
    if mesh is None:
        return jax.tree_util.tree_map(jnp.asarray, tree)
    sharding = NamedSharding(mesh, spec)

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])
    return jax.tree_util.tree_map(put, tree)


def _fetch(tree) -> dict:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        tree = multihost_utils.process_allgather(tree, tiled=True)
    return jax.tree_util.tree_map(np.asarray, tree)


# ----------------------------------------------------------------------------- batches

def _cast_host(tree, dtype):
    """Cast floating leaves of a host pytree (NumPy) to dtype; ints / keys unchanged."""
    def cast(x):
        x = np.asarray(x)
        return x.astype(dtype) if np.issubdtype(x.dtype, np.floating) else x
    return jax.tree_util.tree_map(cast, tree)


def _fingerprint(config, chunk, template, gains, scenarios) -> str:
    h = hashlib.sha256()
    h.update(repr(config).encode())
    h.update(f"{chunk} x64={bool(jax.config.jax_enable_x64)}".encode())
    for part in (template, gains, scenarios):
        leaves, tree = jax.tree_util.tree_flatten(part)
        h.update(str(tree).encode())
        for x in leaves:
            x = np.ascontiguousarray(np.asarray(x))
            h.update(f"{x.shape}{x.dtype}".encode())
            h.update(x.tobytes())
    return h.hexdigest()


def _save_chunks(log: ResumeLog, done: dict, pending: list, failing: bool):
    """Append the pending chunks to the log in order. Returns (chunks still unsaved,
    whether the last write failed): the first failure warns, the retries (after each
    later chunk) are quiet until one succeeds, which warns again with the count."""
    for k, i in enumerate(pending):
        try:
            log.append(i, done[i])
        except OSError as e:
            left = pending[k:]
            if not failing:
                warnings.warn(f"cannot add chunk {i} to the resume file {log.path!r}: "
                              f"{e.strerror}; finished chunks are held in memory and the "
                              "write is retried after each chunk", ResumeWriteWarning,
                              stacklevel=4)
            return left, True
    if failing:
        warnings.warn(f"resume file {log.path!r} is writable again: {len(pending)} held "
                      "chunk(s) written", ResumeWriteWarning, stacklevel=4)
    return [], False


def _run_pairs(template: Params, gains, scenarios: Scenario, config: Config,
               chunk_size: int, criteria: FailureCriteria, resume_path: str | None,
               max_chunks: int | None, progress: Callable | None, devices,
               trace_points: int | None = None) -> BatchResult:
    config = config.replace(record="summary")
    if trace_points is not None and (not isinstance(trace_points, (int, np.integer))
                                     or isinstance(trace_points, bool) or trace_points < 2):
        raise InputError(f"trace_points = {trace_points!r}: must be an int >= 2 (samples "
                         "over the horizon), or None for no traces")
    if progress is True:
        from jaxvcs.jobs.progress import batch_printer
        progress = batch_printer()
    elif progress is False:
        progress = None
    if has_noise(scenarios) and not config.noise:
        raise InputError("scenarios have non-zero noise levels but Config.noise is False: "
                         "pass config.replace(noise=True)")
    if not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise InputError(f"chunk_size = {chunk_size!r}: must be an int >= 1")
    if max_chunks is not None and max_chunks < 0:
        raise InputError(f"max_chunks = {max_chunks!r}: must be >= 0")
    dtype = np.dtype(jnp.asarray(template.q0).dtype)
    template = tree_astype(template, dtype)
    template_host = jax.tree_util.tree_map(np.asarray, template)
    gains = _cast_host(gains, dtype)
    scenarios = _cast_host(scenarios, dtype)
    n = batch_size(scenarios)
    n_dev = len(jax.devices() if devices is None else devices)
    chunk = -(-min(int(chunk_size), n) // n_dev) * n_dev
    n_chunks = -(-n // chunk)
    mesh = _mesh(devices)

    fingerprint = _fingerprint(config, chunk, template_host, gains, scenarios)
    if trace_points:   # the traced kernel is another program: its chunks are its own
        fingerprint = hashlib.sha256(f"{fingerprint} traces {int(trace_points)}".encode()
                                     ).hexdigest()
    log = ResumeLog(resume_path, fingerprint, n, chunk, METRICS) if resume_path else None
    done = log.load() if log else {}
    if log and log.dropped_tail:
        warnings.warn(f"resume file {resume_path!r}: its last record was cut short by a "
                      "stopped write; that chunk is computed again", ResumeWriteWarning,
                      stacklevel=3)
    resumed = len(done)
    writer = log is not None and jax.process_index() == 0
    unsaved: list = []   # chunks a failed write could not add yet (retried each chunk)
    failing = False

    def chunk_args(i):
        idx = np.arange(i * chunk, (i + 1) * chunk).clip(max=n - 1)   # pad: repeat last
        take = lambda tree: jax.tree_util.tree_map(lambda x: x[idx], tree)
        return (_put(template_host, mesh, PartitionSpec()),
                _put(take(gains), mesh, PartitionSpec(AXIS)),
                _put(take(scenarios), mesh, PartitionSpec(AXIS)))

    todo = [i for i in range(n_chunks) if i not in done]
    traced: dict = {}   # chunk -> its traces (host memory only; not in the resume file)
    if max_chunks is not None:
        todo = todo[:max_chunks]
    compile_s = run_s = 0.0
    computed = 0

    def dispatched():
        """(i, device outputs, dispatch time) per chunk, the next chunk dispatched
        before the previous one is fetched: the devices compute chunk i + 1 while the
        host gathers, checks and writes chunk i (JAX dispatch is asynchronous)."""
        nonlocal compile_s
        pending = None
        for i in todo:
            if progress is not None:
                n_done = sum(len(c["cf"]) for c in done.values())
                # the chunk still computing counts as done here: this one is the next
                # (else the display names chunk 1 twice)
                progress(Progress(chunks_done=len(done) + (pending is not None),
                                  n_chunks=n_chunks,
                                  scenarios_done=n_done, n_scenarios=n,
                                  resumed_chunks=resumed, compile_s=compile_s,
                                  elapsed_s=run_s,
                                  rate=computed / run_s if run_s > 0 else 0.0,
                                  eta_s=float("inf"), phase="compiling"))
            args = chunk_args(i)
            program, c = _chunk_program(config, mesh, args, trace_points)
            compile_s += c
            if pending is None:   # a Ctrl-C lost during this compile (nothing computed waits)
                deliver_pending()
            launched = (i, program(*args), time.perf_counter())
            if pending is not None:
                yield pending
            pending = launched
        if pending is not None:
            yield pending

    t_prev = None
    for i, out_dev, t0 in dispatched():
        out = _fetch(out_dev)
        if isinstance(out, Metrics):   # the plain kernel's record; the traced one's columns
            out = out.columns()
        t1 = time.perf_counter()
        # device time of this chunk: from its dispatch, or from the previous chunk's
        # fetch if it was queued behind it
        run_s += t1 - (t0 if t_prev is None else max(t0, t_prev))
        t_prev = t1
        valid = min(chunk, n - i * chunk)
        done[i] = {m: out[m][:valid] for m in METRICS}
        if trace_points:
            traced[i] = {k[len("trace_"):]: out[k][:valid] for k in out
                         if k.startswith("trace_")}
            traced[i]["scenario"] = np.arange(i * chunk, i * chunk + valid)
        computed += valid
        if writer:
            unsaved, failing = _save_chunks(log, done, unsaved + [i], failing)
        if progress is not None:
            n_done = sum(len(c["cf"]) for c in done.values())
            rate = computed / run_s if run_s > 0 else float("inf")
            progress(Progress(chunks_done=len(done), n_chunks=n_chunks, scenarios_done=n_done,
                              n_scenarios=n, resumed_chunks=resumed, compile_s=compile_s,
                              elapsed_s=run_s, rate=rate,
                              eta_s=(n - n_done) / rate if rate > 0 else float("inf")))
        deliver_pending()   # a lost Ctrl-C or SIGTERM stops here, this chunk kept

    complete = len(done) == n_chunks
    order = sorted(done)
    metrics = {m: np.concatenate([done[i][m] for i in order]) if order
               else np.zeros(0, dtype) for m in METRICS}
    failed, reasons = failure_reasons(metrics, criteria)
    timing = dict(compile_s=compile_s, run_s=run_s,
                  scenarios_per_s=computed / run_s if run_s > 0 else None,
                  scenario_steps_per_s=computed * config.n_steps / run_s if run_s > 0 else None,
                  chunk_size=chunk, n_chunks=n_chunks, n_devices=n_dev,
                  chunks_done=len(done), resumed_chunks=resumed, computed_scenarios=computed,
                  unsaved_chunks=len(unsaved))
    traces = None
    if trace_points:
        keys = sorted(traced)
        traces = {k: np.concatenate([traced[i][k] for i in keys]) for k in traced[keys[0]]} \
            if keys else {"scenario": np.zeros(0, int)}
    return BatchResult(metrics=metrics, failed=failed, reasons=reasons,
                       summary=summarize(metrics, failed, reasons) if complete else None,
                       complete=complete, timing=timing, traces=traces)


def _broadcast_gains(gains, n: int):
    return jax.tree_util.tree_map(
        lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), gains)


def run_batch(params_template: Params, scenarios: Scenario, config: Config,
              chunk_size: int = 256, *, gains=None,
              criteria: FailureCriteria = FailureCriteria(), resume_path: str | None = None,
              max_chunks: int | None = None,
              progress: Callable[[Progress], None] | bool | None = None,
              devices: Sequence | None = None,
              trace_points: int | None = None) -> BatchResult:
    """Roll out every scenario of a batch with the same gains.

    Args:
      params_template: :class:`~jaxvcs.sim.params.Params` (its dtype is the batch's; its
        scenario is replaced by each of ``scenarios``).
      scenarios: a :class:`~jaxvcs.sim.params.Scenario` with a leading batch axis n (NumPy or
        JAX leaves; e.g. :func:`jaxvcs.studies.scenarios.sample_scenarios`).
      config: static :class:`~jaxvcs.sim.params.Config` (``record`` is forced to "summary").
      chunk_size: scenarios per compiled call (rounded up to a multiple of the devices).
      gains: overrides ``params_template.gains``.
      criteria: :class:`FailureCriteria`.
      resume_path: JSON checkpoint file (see module docs); None for none.
      max_chunks: compute at most this many new chunks, then return (complete=False).
      progress: called with a :class:`Progress` before and after each chunk; True for
        the default display (:func:`jaxvcs.jobs.progress.batch_printer`: a live line on a
        terminal, a line per chunk otherwise); None for none.
      devices: the devices to shard over (default ``jax.devices()``).
      trace_points: also keep per-step traces decimated to about this many samples over
        the horizon (:mod:`jaxvcs.studies.montecarlo_traces`; the same rollout, scanned
        in segments) in ``BatchResult.traces``; None (default) for none.

    Returns:
      :class:`BatchResult`.

    Example:
      >>> cfg = Config(controller="legendre")
      >>> res = run_batch(paper_params(cfg, dtype=jnp.float32),
      ...                 sample_scenarios("robustness", 1024, seed=0), cfg)
      >>> res.summary["cf"]["p95"]
    """
    n = batch_size(scenarios)
    g = _broadcast_gains(params_template.gains if gains is None else gains, n)
    return _run_pairs(params_template, g, scenarios, config, chunk_size, criteria,
                      resume_path, max_chunks, progress, devices, trace_points)


def gains_grid(base, **axes: Sequence[float]):
    """The Cartesian product of gain values: (base's gains pytree with leading axis G on
    every leaf, G dicts). Axes are gain names (:func:`jaxvcs.core.named.leaf_names` of base).

    Example: ``gains_grid(paper_gains(), gamma=[1e3, 8e3], k1=[100., 200.])`` -> G = 4.
    """
    known = leaf_names(base)
    unknown = set(axes) - set(known)
    if unknown:
        raise ValueError(f"unknown gains {sorted(unknown)}: known are {list(known)}")
    names = list(axes)
    points = [dict(zip(names, vals)) for vals in itertools.product(*(axes[k] for k in names))]
    if not points:
        raise ValueError("gains_grid: every axis needs at least one value")
    cols = {f: np.asarray([p.get(f, np.asarray(v)) for p in points], float)
            for f, v in named_leaves(base).items()}
    return replace_named(base, cols), points


def run_grid(params_template: Params, gains, scenarios: Scenario, config: Config,
             chunk_size: int = 256, **kwargs) -> BatchResult:
    """Every (gains, scenario) pair of a gain grid (a gains pytree with leading axis G) and a batch
    of S scenarios: vmapped together, chunked like :func:`run_batch` (same kwargs).

    Returns a :class:`BatchResult` whose metrics / failed / reasons have shape (G, S) and
    whose summary is a list of G summaries (one per gain point).
    """
    g_count = int(np.shape(np.asarray(jax.tree_util.tree_leaves(gains)[0]))[0])
    s_count = batch_size(scenarios)
    pair_g = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), s_count, axis=0), gains)
    pair_s = jax.tree_util.tree_map(
        lambda x: np.tile(np.asarray(x), (g_count,) + (1,) * (np.ndim(x) - 1)), scenarios)
    res = _run_pairs(params_template, pair_g, pair_s, config, chunk_size,
                     kwargs.pop("criteria", FailureCriteria()), kwargs.pop("resume_path", None),
                     kwargs.pop("max_chunks", None), kwargs.pop("progress", None),
                     kwargs.pop("devices", None))
    if kwargs:
        raise TypeError(f"run_grid: unexpected arguments {sorted(kwargs)}")
    if not res.complete:
        return res
    shape = (g_count, s_count)
    metrics = {m: v.reshape(shape) for m, v in res.metrics.items()}
    failed = res.failed.reshape(shape)
    reasons = {r: v.reshape(shape) for r, v in res.reasons.items()}
    summary = [summarize({m: v[i] for m, v in metrics.items()}, failed[i],
                         {r: v[i] for r, v in reasons.items()}) for i in range(g_count)]
    return res._replace(metrics=metrics, failed=failed, reasons=reasons, summary=summary)


# ----------------------------------------------------------------------------- statistics

def failure_reasons(metrics: dict, criteria: FailureCriteria = FailureCriteria()):
    """(failed bool array, {reason: bool array}) from per-scenario metrics ({name:
    array}, or a :class:`~jaxvcs.studies.metrics.Metrics`; the flag's old name
    ``non_finite`` is read as ``frozen``)."""
    m = metrics if isinstance(metrics, Metrics) else Metrics.from_columns(metrics)
    cf = np.asarray(m.cf)
    frozen = np.asarray(m.frozen)
    diverged = frozen == FAILED_DIVERGED
    non_finite = (frozen == FAILED_NON_FINITE) | (~np.isfinite(cf) & ~diverged)
    det = np.asarray(m.det_min)
    singular = np.isfinite(det) & (det < criteria.det_threshold)
    err = np.asarray(m.err_peak)
    err_bound = ~np.isfinite(err) | (err > criteria.err_bound)
    reasons = dict(non_finite=non_finite, diverged=diverged, singular_jacobian=singular,
                   error_bound=err_bound)
    return non_finite | diverged | singular | err_bound, reasons


def cvar(values: np.ndarray, level: float = 0.95) -> float:
    """Conditional value at risk: the mean of the worst ceil((1 - level) n) values."""
    v = np.sort(np.asarray(values, float))
    k = max(1, int(math.ceil((1.0 - level) * len(v) - 1e-9)))
    return float(np.mean(v[-k:]))


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summarize(metrics: dict, failed: np.ndarray, reasons: dict | None = None) -> dict:
    """Statistics over the scenarios that did not fail (None where none is left).

    cf: mean, std (ddof = 1; 0 for one scenario), p50, p95, p99 (linear interpolation),
    worst (max), cvar95 (:func:`cvar`), m s. saturation: mean and max saturated fraction
    of steps, and the fraction of scenarios that saturated at all. Failure rate and the
    count of each reason are over all scenarios.
    """
    failed = np.asarray(failed, bool)
    n = int(failed.size)
    ok = ~failed
    n_ok = int(ok.sum())
    cf = np.asarray(metrics["cf"], float)[ok]
    sat = np.asarray(metrics["saturated_fraction"], float)[ok]

    def stats(v):
        if n_ok == 0:
            return dict.fromkeys(("mean", "std", "p50", "p95", "p99", "worst", "cvar95"))
        return dict(mean=_f(np.mean(v)), std=_f(np.std(v, ddof=1)) if n_ok > 1 else 0.0,
                    p50=_f(np.percentile(v, 50)), p95=_f(np.percentile(v, 95)),
                    p99=_f(np.percentile(v, 99)), worst=_f(np.max(v)), cvar95=_f(cvar(v)))

    def peak(name):
        v = np.asarray(metrics[name], float)[ok]
        return dict(p50=_f(np.percentile(v, 50)), max=_f(np.max(v))) if n_ok else \
            dict(p50=None, max=None)

    return dict(
        n=n, n_ok=n_ok, n_failed=n - n_ok, failure_rate=(n - n_ok) / n if n else None,
        failures={r: int(np.sum(v)) for r, v in (reasons or {}).items()},
        cf=stats(cf),
        saturation=dict(mean_fraction=_f(np.mean(sat)) if n_ok else None,
                        max_fraction=_f(np.max(sat)) if n_ok else None,
                        scenarios_saturated=_f(np.mean(sat > 0)) if n_ok else None),
        v_cmd_peak=peak("v_cmd_peak"), v_peak=peak("v_peak"),
        final_error=peak("final_error"), err_peak=peak("err_peak"))


# ----------------------------------------------------------------------------- precision

def precision_check(params_template: Params, scenarios: Scenario, config: Config,
                    chunk_size: int = 256, *, low=jnp.float32, high=jnp.float64,
                    gains=None, low_result: BatchResult | None = None,
                    devices=None) -> dict:
    """Cf in ``low`` minus Cf in ``high`` precision on the same scenarios.

    Needs float64 on (``jax.config.update("jax_enable_x64", True)``). ``low_result``
    reuses an already computed low-precision run of these scenarios.

    Returns: n, n_compared (not failed in either), max_abs, mean_abs, max_rel (of Cf in
    high precision) differences, and failed_mismatch (scenarios failed in one only).
    """
    if not jax.config.jax_enable_x64:
        raise RuntimeError("precision_check needs float64: call "
                           "jax.config.update('jax_enable_x64', True) first")
    kw = dict(gains=gains, devices=devices)
    lo = low_result or run_batch(tree_astype(params_template, low), scenarios, config,
                                 chunk_size, **kw)
    hi = run_batch(tree_astype(params_template, high), scenarios, config, chunk_size, **kw)
    both = ~lo.failed & ~hi.failed
    d = np.asarray(lo.metrics["cf"], float)[both] - np.asarray(hi.metrics["cf"], float)[both]
    ref = np.abs(np.asarray(hi.metrics["cf"], float)[both])
    return dict(n=int(both.size), n_compared=int(both.sum()),
                max_abs=_f(np.max(np.abs(d))) if d.size else None,
                mean_abs=_f(np.mean(np.abs(d))) if d.size else None,
                max_rel=_f(np.max(np.abs(d) / np.maximum(ref, 1e-300))) if d.size else None,
                mean_signed=_f(np.mean(d)) if d.size else None,
                failed_mismatch=int(np.sum(lo.failed != hi.failed)),
                low=str(np.dtype(low)), high=str(np.dtype(high)))


def fitted_step(span: float, dt: float) -> float:
    """The longest step <= dt (s) that divides span (s) into a whole number of steps."""
    return span / math.ceil(span / dt - 1e-9)


def auto_grid(controller: str, horizon: float, *, integrator: str = "auto",
              dt: float | None = None, sampled: bool = False) -> dict:
    """The Config fields of the grid ``jaxvcs montecarlo`` uses (its --integrator, --dt
    and --control-rate), with ``auto`` resolved for ``controller`` at ``horizon`` (s).

    Sampled-data control (``sampled``): rk4 (a period is a whole number of steps of one
    grid). Without dt: the controller's ``montecarlo_steps`` where it declares them (the
    conventional law: RK4 0.5 ms for the first 0.5 s, then etdrk4 at 3 ms), else etdrk4
    at its own step where that is longer than its RK4 step (the exact -R/L pays), else
    rk4; an etdrk4 step is fitted to the time it covers (:func:`fitted_step`). With dt:
    etdrk4 or rk4 by the same rule, on one grid.
    """
    step = {} if dt is None else dict(dt=dt)
    if integrator != "auto":
        return dict(integrator=integrator, **step)
    from jaxvcs.control import controllers
    ctrl = controllers.get(controller)
    if sampled:
        return dict(integrator="rk4", **step)
    graded = ctrl.montecarlo_steps
    if dt is None and graded:
        t = graded.get("transient_time", 0.0)
        if t and horizon <= t:    # all of it is the transient: its grid alone
            rest = {k: v for k, v in graded.items()
                    if not k.startswith("transient") and k not in ("integrator", "dt")}
            return dict(rest, integrator=graded["transient_integrator"],
                        dt=graded["transient_dt"])
        out = dict(graded)
        if out.get("integrator") == "etdrk4":
            out["dt"] = fitted_step(horizon - t, out["dt"])
        return out
    if ctrl.default_dt_etdrk4 > ctrl.default_dt:
        return dict(integrator="etdrk4",
                    **(step or dict(dt=fitted_step(horizon, ctrl.default_dt_etdrk4))))
    return dict(integrator="rk4", **step)


# Relative change of Cf under step halving above which step_check counts a scenario
# (the accuracy the default steps are chosen to hold: experiments/stiff_step.py).
STEP_CHECK_LIMIT = 1e-3


def step_check(params_template: Params, scenarios: Scenario, config: Config,
               chunk_size: int = 256, *, gains=None, coarse_result: BatchResult | None = None,
               devices=None, limit: float = STEP_CHECK_LIMIT) -> dict:
    """How much Cf moves when the integration step is halved, on the same scenarios.

    The default steps are chosen on the presets (experiments/stiff_step.py): about 0.1 %
    of a converged reference there. Another distribution, robot or gains can need a smaller
    step, and nothing in the run itself would show it (a too-long step rarely diverges;
    it is just off: the conventional controller at its 0.5 ms on scenarios with a
    quarter of the paper's inductance is up to 87 % off, experiments/PERFORMANCE.md).
    Cf at dt and at dt / 2 differ by about the error of Cf at dt (exactly for a
    first-order error, 16/15 of it for a fourth-order one), so the change is the
    estimate of the reported Cf's discretization error.

    ``coarse_result`` reuses the run at config.dt of these scenarios. The run at dt / 2
    keeps everything else (dtype, scheme, control period: a whole number of steps stays
    one); on a graded grid (Config.transient_time) both steps are halved.

    Returns: n, n_compared (not failed at either step), dt, dt_half, transient_dt (None
    on one grid), shortest_half (the shortest halved step), rel_change (per
    scenario, |Cf(dt) / Cf(dt / 2) - 1|, None where either failed), max_rel, worst (its
    index in ``scenarios``), median_rel, limit, n_above (scenarios whose change exceeds
    ``limit``), failed_mismatch (failed at one step only).
    """
    if not (isinstance(limit, (int, float)) and limit > 0):
        raise ValueError(f"step_check limit = {limit!r}: must be a number > 0")
    kw = dict(gains=gains, devices=devices)
    coarse = coarse_result or run_batch(params_template, scenarios, config, chunk_size, **kw)
    halved = dict(dt=config.dt / 2)
    if config.transient_time:   # a graded grid: both of its steps
        halved["transient_dt"] = config.transient_dt / 2
    fine = run_batch(params_template, scenarios, config.replace(**halved), chunk_size, **kw)
    both = ~coarse.failed & ~fine.failed
    cf_c = np.asarray(coarse.metrics["cf"], float)
    cf_f = np.asarray(fine.metrics["cf"], float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(cf_c / cf_f - 1.0)
    rel = np.where(both, rel, np.nan)
    ok = both & np.isfinite(rel)
    worst = int(np.nanargmax(np.where(ok, rel, -1.0))) if ok.any() else None
    return dict(n=int(both.size), n_compared=int(ok.sum()), dt=float(config.dt),
                dt_half=float(config.dt) / 2,
                transient_dt=float(config.transient_dt) if config.transient_time else None,
                shortest_half=min(halved.values()),
                rel_change=[_f(r) if k else None for r, k in zip(rel, ok)],
                max_rel=_f(rel[worst]) if worst is not None else None, worst=worst,
                median_rel=_f(np.median(rel[ok])) if ok.any() else None,
                limit=float(limit), n_above=int(np.sum(rel[ok] > limit)),
                failed_mismatch=int(np.sum(coarse.failed != fine.failed)))


to_jsonable = jsonable  # kept as this module's name for it


__all__ = ["BatchResult", "FailureCriteria", "METRICS", "Progress", "REASONS",
           "ResumeMismatch", "ResumeWriteWarning", "SMALL_BATCH_STEPS", "atomic_write_text", "auto_grid", "batch_config", "cvar",
           "default_chunk_size", "failure_reasons", "fitted_step", "gains_grid", "precision_check", "run_batch", "run_grid", "step_check", "STEP_CHECK_LIMIT",
           "summarize", "to_jsonable"]
