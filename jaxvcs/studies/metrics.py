"""The per-scenario metrics of a study: one type for Monte Carlo and tuning.

A rollout of one scenario ends in a final state whose statistics
(:class:`jaxvcs.sim.params.Stats`) :func:`from_final` reads into a :class:`Metrics`.
``jaxvcs montecarlo`` (:func:`jaxvcs.studies.montecarlo.pair_metrics`, and with traces
:func:`jaxvcs.studies.montecarlo_traces.traced_metrics`) and the tuner's objective
(:func:`tuning.objective.scenario_metrics`, which adds the soft voltage peak) build the
same record; results files keep it as columns, ``{name: list}`` (:meth:`Metrics.columns`).

The failure flag is ``frozen``, the core's freeze code (:mod:`jaxvcs.sim.freeze`: 0 ran
through, 1 non-finite, 2 diverged); the tuner called it ``non_finite`` before, and
:meth:`Metrics.from_columns` still reads that name.
"""

from __future__ import annotations

from typing import Any, NamedTuple

# the name the failure flag had in the tuner's metrics before it was ``frozen``
OLD_NAMES = {"non_finite": "frozen"}


class Metrics(NamedTuple):
    """Per-scenario results of one rollout (scalars; a leading axis when batched).

    cf: Cf, m s (NaN for a frozen scenario where the caller marks it). v_cmd_peak: max
    |v_cmd|, V. v_peak: max |v| applied, V. saturated_fraction: steps with a motor
    saturated / steps. final_error: ||X~(horizon)||, m. err_peak: max ||X~||, m. det_min:
    min |det J|, m^2. fail_time: the first non-finite or diverged time, s. frozen: the
    core's freeze code (0 ran through, 1 non-finite, 2 diverged).
    The tuner's objective adds v_soft (the soft peak of |v_cmd|, V, >= v_cmd_peak) and
    v_limit_peak (max v_limit |v_cmd_j| / v_max_j, V; = v_cmd_peak where the joints share
    one limit); None (no leaf) elsewhere.
    """

    cf: Any
    v_cmd_peak: Any
    v_peak: Any
    saturated_fraction: Any
    final_error: Any
    err_peak: Any
    det_min: Any
    fail_time: Any
    frozen: Any
    v_soft: Any = None
    v_limit_peak: Any = None

    def columns(self) -> dict:
        """{name: value} of the fields that are set: a results file's ``metrics``."""
        return {k: v for k, v in zip(self._fields, self) if v is not None}

    @classmethod
    def from_columns(cls, columns) -> "Metrics":
        """The record of a ``{name: value}`` mapping (a results file's ``metrics``, or a
        program's output); reads the old name ``non_finite`` of the flag as ``frozen``."""
        cols = {OLD_NAMES.get(k, k): v for k, v in columns.items()}
        return cls(**{k: cols.get(k) for k in cls._fields})


# The metrics every rollout returns (the results file's and resume file's columns).
METRICS = tuple(f for f in Metrics._fields if Metrics._field_defaults.get(f, 0) is not None)


def from_final(cf, final_error, stats, steps_of_dt, **extra) -> Metrics:
    """The :class:`Metrics` of a finished rollout: its cf (m s) and final error (m) as the
    caller computed them, the rest from its :class:`~jaxvcs.sim.params.Stats`; steps_of_dt
    counts the steps (the saturated fraction's denominator); extra: v_soft, v_limit_peak."""
    return Metrics(cf=cf, v_cmd_peak=stats.v_cmd_peak, v_peak=stats.v_peak,
                   saturated_fraction=stats.saturated_steps / steps_of_dt,
                   final_error=final_error, err_peak=stats.err_peak, det_min=stats.det_min,
                   fail_time=stats.fail_time, frozen=stats.failed, **extra)


__all__ = ["METRICS", "Metrics", "OLD_NAMES", "from_final"]
