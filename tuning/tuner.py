"""The gradient tuner: projected Adam (optax) on z = log(gains), with gradient clipping.

One iteration evaluates the loss and its gradient at z_k (a user function, e.g.
:func:`tuning.objective.make_value_and_grad` bound to the training scenarios), records a
row of history (loss, gradient norm, gains, constraint), then steps

    z_{k+1} = project(z_k + s * adam(clip(grad_k)))

where ``s`` is a step scale (1 unless a rejection lowered it, see below). Bookkeeping:

* **Best iterate.** The result is the iterate of lowest loss among the *feasible* ones
  (no failed scenario, hard peak commanded voltage <= v_limit on the training batch),
  not the last one: Adam oscillates about the voltage constraint.
* **Early stop** when the best feasible loss has not improved by ``min_delta``
  (relative) for ``patience`` iterations.
* **Non-finite gradient or loss**: the step is *rejected*, reported (history row with
  ``rejected: true``, the reason naming the iteration and, for a gradient, the tuned
  parameters whose components are not finite (``non_finite_gains``), a progress line)
  and never applied: z and the Adam state are not touched by it. Since re-evaluating
  the same z would give the same non-finite value, the last accepted step is retaken at
  ``backoff`` times its length from the iterate it started from (z_{k-1} + backoff s
  u_{k-1}): the fall-back. With no earlier step to retake (the first iteration), or
  after ``max_rejections`` rejections in a row, the run *stops* with status
  ``non_finite`` and :attr:`TuneResult.stop_reason` says why: a numerical failure of
  the gradient, never a verdict on the gains' feasibility.
* **Checkpoint / resume.** Every ``checkpoint_every`` iterations the whole state
  (z, Adam state, step scale, last step, best, history, counters) is written atomically
  to a JSON file with a fingerprint of the inputs; :func:`tune` with the same
  ``checkpoint_path`` resumes from it (floats round-trip exactly through JSON, and the
  compiled objective is deterministic, so a resumed run equals an uninterrupted one).
  A checkpoint of other inputs (``steps`` included: it sets the learning-rate schedule)
  is refused (:class:`CheckpointMismatch`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxvcs.core.errors import InputError
from jaxvcs.jobs.io import atomic_write_json, jsonable
from jaxvcs.jobs.signals import deliver_pending
from tuning.params import GainSpace

CHECKPOINT_FORMAT = "jaxvcs-tune-checkpoint/1"
STATUSES = ("running", "converged", "early_stop", "max_steps", "non_finite")


@dataclasses.dataclass(frozen=True)
class TunerSettings:
    """Settings of :func:`tune`.

    Attributes:
      steps: maximum number of iterations (gradient evaluations, rejected ones included).
      learning_rate: Adam step in log-gain units (0.05 = about 5 % per step) at the start;
        it follows a cosine decay to ``lr_final * learning_rate`` at ``steps`` accepted
        steps (large moves first, then small ones that do not bounce off the voltage
        constraint).
      lr_final: the final fraction of the learning rate (1: constant).
      clip_norm: global norm the gradient is clipped to before Adam.
      b1, b2: Adam's moment decay rates.
      patience, min_delta: early stop (see module docs); patience 0 disables it.
      checkpoint_every: iterations between checkpoints (and a final one at the end).
      max_rejections: consecutive rejected steps before giving up.
      backoff: factor on the step scale after a rejection (and 1/backoff back towards 1
        after each accepted step).
      v_limit: the hard voltage limit an iterate must meet to be feasible, V.
      seed: seeds what is random in a run (the initial jitter, minibatch draws made by the
        caller from (seed, iteration)).
      init_jitter: std of a seeded normal perturbation of the initial z (log units).
    """

    steps: int = 40
    learning_rate: float = 0.05
    lr_final: float = 0.1
    clip_norm: float = 1.0
    b1: float = 0.9
    b2: float = 0.999
    patience: int = 10
    min_delta: float = 1e-4
    checkpoint_every: int = 5
    max_rejections: int = 5
    backoff: float = 0.5
    v_limit: float = 40.0
    seed: int = 0
    init_jitter: float = 0.0

    def __post_init__(self):
        ints = dict(steps=1, patience=0, checkpoint_every=1, max_rejections=0, seed=0)
        for name, low in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise InputError(f"TunerSettings.{name} = {v!r}: must be an int >= {low}")
        for name in ("learning_rate", "clip_norm", "v_limit"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"TunerSettings.{name} = {v}: must be finite and > 0")
        if not 0 < self.lr_final <= 1:
            raise InputError(f"TunerSettings.lr_final = {self.lr_final}: must be in (0, 1]")
        for name in ("b1", "b2", "backoff"):
            v = getattr(self, name)
            if not 0 < v < 1:
                raise InputError(f"TunerSettings.{name} = {v}: must be in (0, 1)")
        if not (math.isfinite(self.min_delta) and self.min_delta >= 0):
            raise InputError(f"TunerSettings.min_delta = {self.min_delta}: must be >= 0")
        if not (math.isfinite(self.init_jitter) and self.init_jitter >= 0):
            raise InputError(f"TunerSettings.init_jitter = {self.init_jitter}: must be >= 0")

    def replace(self, **changes) -> "TunerSettings":
        return dataclasses.replace(self, **changes)


class TuneResult(NamedTuple):
    """What :func:`tune` returns.

    z_best, gains_best: the best feasible iterate (the last accepted one if none was
      feasible; ``best_feasible`` says which). history: one dict per iteration.
    status: ``early_stop`` | ``max_steps`` | ``non_finite``. iterations: done.
    rejected: number of rejected steps. resumed_from: iteration the run resumed at (0).
    wall_s: time of the iterations computed in this call.
    stop_reason: with status ``non_finite``, the reason of the last rejected row (which
      iteration, which quantity, which parameters, why it stopped); else None.
    """

    z_best: np.ndarray
    gains_best: dict
    best_iteration: int | None
    best_loss: float | None
    best_feasible: bool
    z_last: np.ndarray
    history: list
    status: str
    iterations: int
    rejected: int
    resumed_from: int
    wall_s: float
    stop_reason: str | None = None


class CheckpointMismatch(ValueError):
    """The checkpoint file was written by a run with other inputs."""


def optimizer(settings: TunerSettings) -> optax.GradientTransformation:
    """clip_by_global_norm -> Adam moments -> -cosine-decayed learning rate (the step
    scale of a retaken step is applied outside)."""
    schedule = optax.cosine_decay_schedule(settings.learning_rate, settings.steps,
                                           alpha=settings.lr_final)
    return optax.chain(optax.clip_by_global_norm(settings.clip_norm),
                       optax.scale_by_adam(b1=settings.b1, b2=settings.b2),
                       optax.scale_by_learning_rate(schedule))


def fingerprint(*parts) -> str:
    """SHA-256 of the reprs / bytes of arrays and pytrees: what makes a run this run."""
    h = hashlib.sha256()
    for part in parts:
        leaves, tree = jax.tree_util.tree_flatten(part)
        h.update(str(tree).encode())
        for x in leaves:
            if isinstance(x, (np.ndarray, jax.Array, np.generic)):
                x = np.ascontiguousarray(np.asarray(x))
                h.update(f"{x.shape}{x.dtype}".encode())
                h.update(x.tobytes())
            else:
                h.update(repr(x).encode())
    return h.hexdigest()


def _settings_key(settings: TunerSettings) -> dict:
    return dataclasses.asdict(settings)   # steps too: it sets the learning-rate schedule


def _to_float(x) -> float:
    return float(np.asarray(x))


def _aux_row(aux: dict) -> dict:
    out = {}
    for k, v in aux.items():
        a = np.asarray(v)
        out[k] = a.item() if a.ndim == 0 else a.tolist()
    return out


def _is_feasible(aux: dict, v_limit: float) -> bool:
    c = float(np.asarray(aux.get("constraint", -np.inf)))
    return int(np.asarray(aux.get("n_failed", 0))) == 0 and c <= v_limit


def _checksum(body: dict) -> str:
    text = json.dumps(jsonable(body), sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _save(path, fp, state: dict) -> None:
    body = dict(format=CHECKPOINT_FORMAT, fingerprint=fp, **state)
    atomic_write_json(path, dict(body, sha256=_checksum(body)))


def _load(path: str, fp: str) -> dict | None:
    if not path or not os.path.exists(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointMismatch(f"checkpoint {path!r} cannot be read ({e}); delete it to "
                                 "start afresh") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointMismatch(f"checkpoint {path!r} is not a jaxvcs tuner checkpoint; "
                                 "delete it or rerun with --no-resume")
    if data.get("fingerprint") != fp:
        raise CheckpointMismatch(f"checkpoint {path!r} was written by a run with other "
                                 "inputs (controller, gains, bounds, objective, scenarios, "
                                 "settings or dtype); delete it or use another --out")
    body = {k: v for k, v in data.items() if k != "sha256"}
    if data.get("sha256") != _checksum(body):
        raise CheckpointMismatch(f"checkpoint {path!r} does not match its checksum (edited "
                                 "or damaged); nothing from it is used: delete it or rerun "
                                 "with --no-resume")
    return data


def _tree_to_lists(tree) -> list:
    return [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(tree)]


def _tree_from_lists(template, lists):
    leaves, tree = jax.tree_util.tree_flatten(template)
    if len(leaves) != len(lists):
        raise CheckpointMismatch("checkpoint optimizer state does not match the optimizer")
    return jax.tree_util.tree_unflatten(
        tree, [jnp.asarray(np.asarray(v, dtype=np.asarray(ref).dtype).reshape(np.shape(ref)))
               for ref, v in zip(leaves, lists)])


def _float_or_str(x: float):
    return x if math.isfinite(x) else str(x)


class Best(NamedTuple):
    """The best feasible iterate so far: z (list), its iteration (from 1) and loss."""

    z: list
    iteration: int
    loss: float


class TunerState(NamedTuple):
    """The whole state of the gradient tuner between two iterations (what a checkpoint
    holds): z (the iterate, jnp), opt_state (optax's), iteration (done), step_scale (the
    fall-back's factor on a step), prev_z / prev_update (the last accepted step's start
    and update, lists; None before the first), best (:class:`Best` or None), stale
    (iterations without improvement), consecutive_rejections, rejected (all),
    history (tuple of row dicts), status (:data:`STATUSES`). :func:`update` makes the
    next one; nothing mutates a state."""

    z: Any
    opt_state: Any
    iteration: int = 0
    step_scale: float = 1.0
    prev_z: list | None = None
    prev_update: list | None = None
    best: Best | None = None
    stale: int = 0
    consecutive_rejections: int = 0
    rejected: int = 0
    history: tuple = ()
    status: str = "running"


# the checkpoint's keys besides z and opt_state (its layout: jaxvcs-tune-checkpoint/1)
_COUNTERS = ("iteration", "step_scale", "prev_z", "prev_update", "best", "stale",
             "consecutive_rejections", "rejected", "history", "status")


def init_state(z0, space: GainSpace, settings: TunerSettings, tx=None) -> TunerState:
    """The state before iteration 1: z0 projected into the box (and jittered by
    ``init_jitter``, seeded), Adam's state at it."""
    tx = optimizer(settings) if tx is None else tx
    dtype = jnp.result_type(float)
    z = jnp.asarray(space.project(np.asarray(z0, float)), dtype)
    if settings.init_jitter > 0:
        rng = np.random.default_rng([settings.seed, 7])
        z = jnp.asarray(space.project(np.asarray(z, float) + settings.init_jitter
                                      * rng.standard_normal(space.size)), dtype)
    return TunerState(z=z, opt_state=tx.init(z))


def update(state: TunerState, loss, grad, aux: dict, space: GainSpace,
           settings: TunerSettings, tx=None, seconds: float | None = None) -> TunerState:
    """The next state from the loss, gradient and aux (dict of scalars) at ``state.z``:
    a pure function (as an optax update). An accepted step moves z by the step scale
    times Adam's clipped update (projected into the box); a non-finite loss or gradient
    is rejected: z and Adam's state are untouched, and the last accepted step is retaken
    shorter, or the run stops (status ``non_finite``). The iteration's history row (with
    ``seconds``, the caller's timing) is the new state's ``history[-1]``."""
    tx = optimizer(settings) if tx is None else tx
    dtype = jnp.result_type(float)
    it, z = state.iteration, state.z
    loss_f = _to_float(loss)
    grad_np = np.asarray(grad, float)
    gnorm = float(np.sqrt(np.sum(grad_np ** 2))) if np.all(np.isfinite(grad_np)) \
        else float("nan")
    aux = _aux_row(aux)
    finite = math.isfinite(loss_f) and bool(np.all(np.isfinite(grad_np)))
    row = dict(iteration=it + 1, loss=_float_or_str(loss_f), grad_norm=_float_or_str(gnorm),
               grad=[_float_or_str(float(g)) for g in grad_np],
               z=np.asarray(z, float).tolist(), gains=space.as_dict(np.asarray(z)),
               step_scale=state.step_scale, rejected=not finite, reason=None,
               feasible=None, seconds=None, **{f"aux_{k}": v for k, v in aux.items()})
    new = dict(iteration=it + 1)
    if not finite:
        if not math.isfinite(loss_f):
            row["reason"] = (f"non-finite loss ({loss_f}) at iteration {it + 1}: step "
                             "rejected, not applied")
        else:
            bad = [n for n, g in zip(space.names, grad_np) if not math.isfinite(g)]
            row["non_finite_gains"] = bad
            row["reason"] = (f"non-finite gradient at iteration {it + 1} (d loss / d "
                             f"log {', '.join(bad)}; the loss {loss_f:.6g} is finite): "
                             "step rejected, not applied")
        in_a_row = state.consecutive_rejections + 1
        new.update(rejected=state.rejected + 1, consecutive_rejections=in_a_row)
        if state.prev_z is None or in_a_row > settings.max_rejections:
            row["reason"] += "; no earlier step to retake: stopping" \
                if state.prev_z is None else f"; {in_a_row} in a row: stopping"
            new["status"] = "non_finite"
        else:
            # retake the last accepted step, shorter, from where it started
            scale = state.step_scale * settings.backoff
            row["reason"] += (f"; falling back: the last accepted step retaken at "
                              f"{scale:g} of its length")
            new.update(step_scale=scale, z=jnp.asarray(space.project(
                np.asarray(state.prev_z, float) + scale
                * np.asarray(state.prev_update, float)), dtype))
    else:
        feasible = _is_feasible(aux, settings.v_limit)
        row["feasible"] = feasible
        best = state.best
        if feasible and (best is None or loss_f < best.loss
                         - settings.min_delta * abs(best.loss)):
            best, stale = Best(z=np.asarray(z, float).tolist(), iteration=it + 1,
                               loss=loss_f), 0
        else:
            stale = state.stale + 1
        updates, opt_state = tx.update(jnp.asarray(grad, dtype), state.opt_state, z)
        new.update(consecutive_rejections=0, best=best, stale=stale, opt_state=opt_state,
                   prev_z=np.asarray(z, float).tolist(),
                   prev_update=np.asarray(updates, float).tolist(),
                   z=jnp.asarray(space.project(np.asarray(z, float) + state.step_scale
                                               * np.asarray(updates, float)), dtype),
                   step_scale=min(1.0, state.step_scale / settings.backoff))
        if settings.patience and stale >= settings.patience and best is not None:
            new["status"] = "early_stop"
    row["seconds"] = seconds
    return state._replace(history=state.history + (row,), **new)


def checkpoint_body(state: TunerState) -> dict:
    """The checkpoint's fields of a state (JSON: lists and numbers)."""
    body = {k: getattr(state, k) for k in _COUNTERS}
    body.update(best=None if state.best is None else state.best._asdict(),
                history=list(state.history), z=np.asarray(state.z).tolist(),
                opt_state=_tree_to_lists(state.opt_state))
    return body


def from_checkpoint(data: dict, like: TunerState) -> TunerState:
    """The state a checkpoint holds, shaped like ``like`` (KeyError / TypeError /
    ValueError when a field is missing or malformed)."""
    dtype = jnp.result_type(float)
    fields = {k: data[k] for k in _COUNTERS}
    best = fields["best"]
    fields.update(best=None if best is None else Best(**best),
                  history=tuple(fields["history"]))
    return TunerState(z=jnp.asarray(np.asarray(data["z"], float).reshape(np.shape(like.z)),
                                    dtype),
                      opt_state=_tree_from_lists(like.opt_state, data["opt_state"]),
                      **fields)


def result_of(state: TunerState, space: GainSpace, resumed_from: int, wall_s: float,
              status: str | None = None) -> TuneResult:
    """The :class:`TuneResult` of a state (status: that of the state unless given)."""
    status = state.status if status is None else status
    if state.best is not None:
        zb, it_b, loss_b, feas = np.asarray(state.best.z, float), state.best.iteration, \
            state.best.loss, True
    else:
        accepted = [h for h in state.history if not h["rejected"]]
        zb = np.asarray(accepted[-1]["z"], float) if accepted else np.asarray(state.z, float)
        it_b = accepted[-1]["iteration"] if accepted else None
        loss_b = accepted[-1]["loss"] if accepted else None
        feas = False
    stop = None
    if status == "non_finite" and state.history and state.history[-1]["rejected"]:
        stop = state.history[-1]["reason"]
    return TuneResult(z_best=zb, gains_best=space.as_dict(zb), best_iteration=it_b,
                      best_loss=loss_b, best_feasible=feas, z_last=np.asarray(state.z, float),
                      history=list(state.history), status=status,
                      iterations=state.iteration, rejected=state.rejected,
                      resumed_from=resumed_from, wall_s=wall_s, stop_reason=stop)


def tune(value_and_grad: Callable[[Any, int], tuple], z0, space: GainSpace,
         settings: TunerSettings = TunerSettings(), *, checkpoint_path: str | None = None,
         run_fingerprint: str = "", progress: Callable[[dict], None] | None = None,
         on_checkpoint: Callable[[TuneResult], None] | None = None,
         max_iterations: int | None = None) -> TuneResult:
    """Minimize the loss over z with projected, clipped Adam: :func:`update` of a
    :class:`TunerState` once per iteration, with checkpoints.

    Args:
      value_and_grad: ``f(z, iteration) -> (loss, grad, aux)``; aux is a dict of scalars
        (``constraint`` (V) and ``n_failed`` decide feasibility when present).
      z0: initial z (e.g. ``space.encode(paper_gains())``); projected into the box.
      space: the :class:`~tuning.params.GainSpace` (box and names).
      settings: :class:`TunerSettings`.
      checkpoint_path: JSON file to checkpoint to and resume from (None: none).
      run_fingerprint: identifies the inputs value_and_grad is bound to (scenarios,
        config, objective): a checkpoint of other inputs is refused.
      progress: called with each history row as it is made.
      on_checkpoint: called with the partial :class:`TuneResult` after each checkpoint.
      max_iterations: compute at most this many iterations in this call, then checkpoint
        and return (status ``running``): an interruption on purpose.

    Returns:
      :class:`TuneResult`.
    """
    tx = optimizer(settings)
    fp = fingerprint(run_fingerprint, repr(_settings_key(settings)), space.to_json(),
                     np.asarray(z0, float))
    state = init_state(z0, space, settings, tx)
    loaded = _load(checkpoint_path, fp) if checkpoint_path else None
    if loaded is not None:
        try:
            state = from_checkpoint(loaded, state)
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointMismatch(f"checkpoint {checkpoint_path!r} is damaged "
                                     f"({type(e).__name__}: {e}); nothing from it is used: "
                                     "delete it or rerun with --no-resume") from None
    resumed_from = state.iteration
    t_start = time.perf_counter()

    def result(status=None) -> TuneResult:
        return result_of(state, space, resumed_from, time.perf_counter() - t_start, status)

    def checkpoint():
        if checkpoint_path:
            _save(checkpoint_path, fp, checkpoint_body(state))
        if on_checkpoint is not None:
            on_checkpoint(result("running"))

    if state.status != "running":
        return result()
    done_here = 0
    while state.iteration < settings.steps:
        if max_iterations is not None and done_here >= max_iterations:
            checkpoint()
            return result("running")
        t0 = time.perf_counter()
        loss, grad, aux = value_and_grad(state.z, state.iteration)
        state = update(state, loss, grad, aux, space, settings, tx,
                       seconds=time.perf_counter() - t0)
        done_here += 1
        if progress is not None:
            progress(state.history[-1])
        if state.status != "running":
            break
        if state.iteration % settings.checkpoint_every == 0:
            checkpoint()
        deliver_pending()   # a Ctrl-C or SIGTERM whose exception was lost stops here
    if state.status == "running":
        state = state._replace(status="max_steps")
    checkpoint()
    return result()


def format_row(row: dict, space: GainSpace, steps: int) -> str:
    """One progress line of a history row."""
    gains = " ".join(f"{n}={row['gains'][n]:.4g}" for n in space.names)

    def num(key, spec):
        v = row.get(key)
        return "n/a" if v is None or isinstance(v, str) else format(v, spec)
    head = f"iter {row['iteration']:>3}/{steps}"
    if row["rejected"]:
        return f"{head} | REJECTED: {row['reason']} | {gains}"
    return (f"{head} | loss {num('loss', '.5g')} | Cf {num('aux_risk_cf', '.5g')} m s | "
            f"|g| {num('grad_norm', '.3g')} | peak v_cmd {num('aux_constraint', '.4g')} V "
            f"(soft {num('aux_soft_constraint', '.4g')}) | failed {row.get('aux_n_failed', 0)}"
            f"{'' if row['feasible'] else ' | INFEASIBLE'} | {gains} | {row['seconds']:.1f} s")


__all__ = ["Best", "CHECKPOINT_FORMAT", "CheckpointMismatch", "TuneResult", "TunerSettings",
           "TunerState", "checkpoint_body", "fingerprint", "format_row", "from_checkpoint",
           "init_state", "optimizer", "result_of", "tune", "update"]
