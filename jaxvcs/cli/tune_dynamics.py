"""The form of the dynamics a tuning run traces (``jaxvcs tune --dynamics``): auto by the
run's size on a long chain. Shared by :mod:`jaxvcs.cli.tune` (which writes it into the
run's Configs) and :mod:`jaxvcs.cli.tune_run` (which says which form auto chose)."""

from __future__ import annotations

from jaxvcs.model.dynamics import STACKED_FROM_LINKS
from jaxvcs.studies.sensitivity import REVERSE_STACKED_STEPS

# --dynamics auto on a chain of STACKED_FROM_LINKS links or more: the link-stacked form
# (compiles faster) for a run of at most this many gradient scenario-steps (training
# scenarios x steps of the horizon x iterations), the unrolled one (runs faster) above.
# Measured, the Panda's pose task (`jaxvcs tune ... --train B --steps 4 --horizon 1
# --dynamics stacked|unrolled`, f32, dt 1 ms, cache off, 2-core machine): the gradient
# compiles 10-14 s faster stacked (25.4 / 33.6 s against 39.6 / 43.1 s) and the two
# held-out kernels 2-4 s faster, 12-18 s in all; an iteration of 1000 steps takes 3.1 /
# 2.85 s at B = 8 (stacked / unrolled) but 16.5 / 7.3 s at B = 64: ~0.14 ms more per
# scenario-step in a batch, which repays 18 s of compile after ~130000 scenario-steps
# (at B = 8, ~0.03 ms more, after ~600000). The default run (256 x 6000 x 40 = 61
# million) is unrolled; the benchmark's short run (8 x 1000 x 5) stacked.
SMALL_TUNE_STEPS = 200_000
# The same for --grad-mode reverse, whose checkpointed program compiles far longer, and
# twice as long unrolled: the limit measured on the reverse-mode program nearest to it,
# the Monte-Carlo sensitivity's dCf / dtheta (10 million; the figures are beside
# jaxvcs.studies.sensitivity.REVERSE_STACKED_STEPS).
SMALL_TUNE_STEPS_REVERSE = REVERSE_STACKED_STEPS


def gradient_steps(train: int, n_steps: int, iterations: int) -> int:
    """The gradient tuner's work in scenario-steps: training scenarios x steps of one
    rollout x iterations (the most it runs)."""
    return int(train) * int(n_steps) * int(iterations)


def small_run_limit(grad_mode: str) -> int:
    """The most gradient scenario-steps a run takes the link-stacked form for under
    ``auto``: SMALL_TUNE_STEPS (forward mode) or SMALL_TUNE_STEPS_REVERSE."""
    return SMALL_TUNE_STEPS_REVERSE if grad_mode == "reverse" else SMALL_TUNE_STEPS


def resolved_dynamics(dynamics: str, n_links: int, work: int,
                      grad_mode: str = "forward") -> str:
    """Config.dynamics of a tuning run's Configs: an explicit form as given; ``auto``
    stays auto (the link-stacked form on a chain of STACKED_FROM_LINKS links or more,
    jaxvcs.model.dynamics.stacked_form) for a run of at most :func:`small_run_limit`
    gradient scenario-steps (work, :func:`gradient_steps`), where the run is mostly
    compiling, and is ``unrolled`` on such a chain above it, where the run is mostly
    running. Resolved into the Configs, so the results file and the resume key name the
    form."""
    if (dynamics == "auto" and n_links >= STACKED_FROM_LINKS
            and work > small_run_limit(grad_mode)):
        return "unrolled"
    return dynamics


__all__ = ["SMALL_TUNE_STEPS", "SMALL_TUNE_STEPS_REVERSE", "gradient_steps",
           "resolved_dynamics", "small_run_limit"]
