"""What reverse mode will store, known before anything is compiled (docs/differentiating.md).

``jax.grad`` keeps every intermediate of the forward pass that the backward pass reads
(the residuals of ``jax.vjp``). For a closed loop scanned over N steps that is N times a
step's intermediates: a 2 s own loop of the Panda stored 11 GB (issue 28), and XLA took
minutes to compile it. :func:`reverse_mode_bytes` counts those residuals from a trace
alone (seconds, no XLA); :func:`check_reverse_memory` warns when they pass a budget and
names the cheap ways: forward mode (``jax.jacfwd``, nothing stored) for a few
parameters, or checkpoints (``jax.checkpoint`` on the step and a scan over segments, as
``jaxvcs.cost(..., checkpoint_segment=...)`` does) for many.
"""

from __future__ import annotations

import math
import warnings

import jax

REVERSE_BUDGET_BYTES = 2e9   # the default budget of check_reverse_memory, bytes


def reverse_mode_bytes(fun, *args) -> int:
    """Bytes of the residuals ``jax.vjp(fun, *args)`` keeps for the backward pass (what
    ``jax.grad`` stores), from tracing only. Residuals inside a ``jax.checkpoint`` are
    recomputed, not stored, and are not counted."""
    closed = jax.make_jaxpr(lambda *a: jax.vjp(fun, *a)[1])(*args)
    return int(sum(math.prod(v.aval.shape) * v.aval.dtype.itemsize
                   for v in closed.jaxpr.outvars if hasattr(v.aval, "shape")))


def check_reverse_memory(fun, *args, budget_bytes: float = REVERSE_BUDGET_BYTES) -> int:
    """:func:`reverse_mode_bytes` of fun at args; a ``UserWarning`` when it passes
    budget_bytes (default 2 GB), naming the cheaper ways. Returns the byte count."""
    n = reverse_mode_bytes(fun, *args)
    if n > budget_bytes:
        warnings.warn(
            f"reverse mode (jax.grad / jax.vjp) of {getattr(fun, '__name__', 'this function')}"
            f" would store {n / 1e6:.1f} MB of forward-pass intermediates (budget "
            f"{budget_bytes / 1e6:.1f} MB): for a few parameters use forward mode "
            "(jax.jacfwd, nothing stored); for many, checkpoint the scanned step "
            "(jax.checkpoint, segments of ~sqrt(n_steps) steps; jaxvcs.cost takes "
            "checkpoint_segment=jaxvcs.sim.closed_loop.checkpoint_segment(n_steps)); "
            "docs/differentiating.md", stacklevel=2)
    return n


__all__ = ["REVERSE_BUDGET_BYTES", "check_reverse_memory", "reverse_mode_bytes"]
