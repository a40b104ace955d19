"""Statistics over scenarios of a batch's per-step traces, for its results file and figure.

:func:`trace_statistics` turns one controller's
:attr:`jaxvcs.studies.montecarlo.BatchResult.traces` (decimated in the batch,
:mod:`jaxvcs.studies.montecarlo_traces`) into the results file's ``traces`` entry of that
controller::

    "traces": {
      "t": [...],                       # s, the sample times (P of them)
      "quantiles": "exact ...",         # how the bands were taken
      "n_traced": 1024, "n_ok": 1020,   # scenarios traced / traced and not failed
      "joints": ["q1", ...],
      "error": {"norm": {"unit": "m", "p05": [P], "p50": [P], "p95": [P]},
                "translational": {...}, "rotational": {...}},      # pose tasks only
      "voltage": {"unit": "V", "v_max": [J], "p05": [J][P], "p50": ..., "p95": ...,
                  "worst": [J][P]},     # worst: max over scenarios of the segment's max |v|
      "current": {"unit": "A", "limit": {"min": [J], "p50": [J], "max": [J]} | null, ...},
      "limits": {"voltage": {...}, "current": {...} | null},  # fractions of time
      "failed": {"n": k, "fail_time": [k], "shown": [{"scenario", "fail_time",
                 "fail_time_from", "reasons", "err": [P]}...]},
      "cf_parts": {"translational": {"unit": "m s", "values": [n]},
                   "rotational": {"unit": "rad s", "values": [n]}}   # pose tasks only
    }

Quantiles (5 %, median, 95 %, NumPy's linear interpolation) are taken at each sample time
over every traced scenario that did not fail, all at once on the host: exact over the
batch, not merged per chunk. Failed scenarios are left out of the bands and counted and
drawn apart: their error trace up to their time of failure (the core's freeze time where
it froze, else the first sample past the error bound; None for a near-singular Jacobian
alone, which has no time).
"""

from __future__ import annotations

import math

import numpy as np

from jaxvcs.model.task_space import resolve
from jaxvcs.studies.montecarlo_paths import compact

QUANTILES = (("p05", 5.0), ("p50", 50.0), ("p95", 95.0))
FAILED_SHOWN = 12    # failed scenarios whose error traces the file keeps
QUANTILE_NOTE = ("exact: NumPy linear-interpolation percentiles at each sample time over "
                 "every traced non-failed scenario, taken on the host after the batch")


def _list(a):
    """NumPy -> JSON-ready nested lists, NaN / inf as None, float32 shortest decimals."""
    a = compact(np.asarray(a))
    out = np.asarray(a, float).tolist()

    def clean(v):
        if isinstance(v, list):
            return [clean(u) for u in v]
        return v if math.isfinite(v) else None
    return clean(out)


def bands(x: np.ndarray, dtype=np.float64) -> dict:
    """{p05, p50, p95} over axis 0 of x (scenarios first; a 3-D x's joints first in the
    result), taken in float64 and written at the traces' own precision ``dtype`` (a
    float32 run's quantiles as the shortest decimals of their float32: half the JSON);
    None entries where x is empty."""
    if x.shape[0] == 0:
        return {k: None for k, _ in QUANTILES}
    x = np.asarray(x, float)
    return {k: _list((np.moveaxis(np.percentile(x, q, axis=0), -1, 0) if x.ndim == 3
                      else np.percentile(x, q, axis=0)).astype(dtype)) for k, q in QUANTILES}


def _fraction_stats(frac: np.ndarray) -> dict:
    """Mean and max over scenarios and the share of scenarios where it was ever > 0."""
    if frac.shape[0] == 0:
        return dict(mean=None, max=None, scenarios_active=None)
    return dict(mean=_list(frac.mean(axis=0)), max=_list(frac.max(axis=0)),
                scenarios_active=_list((frac > 0).mean(axis=0)))


def failure_time(fail_time: float, t: np.ndarray, err: np.ndarray, err_bound: float):
    """(time s, where it came from) of a failed scenario: the core's freeze time where
    finite, else the first sample whose error is past err_bound, else (None, None)."""
    if math.isfinite(fail_time):
        return float(fail_time), "freeze"
    past = np.flatnonzero(~np.isfinite(err) | (err > err_bound))
    if past.size:
        return float(t[past[0]]), "first sample past the error bound"
    return None, None


def trace_statistics(traces: dict, metrics: dict, failed, reasons: dict, config,
                     t: np.ndarray, v_max, current_limit: np.ndarray | None,
                     err_bound: float, space: str) -> dict:
    """The results file's ``traces`` entry of one controller (module docstring).

    traces: BatchResult.traces; metrics, failed, reasons: the batch's (all scenarios);
    config: its Config (steps_of_dt); t: sample times (s); v_max: per joint (V);
    current_limit: (n, J) per scenario and joint (A), None without a current limit;
    err_bound: the failure criterion (m); space: the task space.
    """
    idx = np.asarray(traces["scenario"], int)
    dtype = np.asarray(traces["err"]).dtype   # the batch's precision
    failed = np.asarray(failed, bool)
    f_t = failed[idx]
    ok = ~f_t
    err = np.asarray(traces["err"], float)
    v, ia = np.asarray(traces["v"], float), np.asarray(traces["ia"], float)
    n_j = v.shape[-1] if v.ndim == 3 else len(np.atleast_1d(v_max))
    steps = float(config.steps_of_dt)
    pose = resolve(space).orientation   # ||X~|| mixes m and rad
    error = dict(norm=dict(unit="m, rad (||X~|| of a pose)" if pose else "m",
                           **bands(err[ok], dtype)))
    if pose:
        error["translational"] = dict(unit="m", **bands(np.asarray(traces["err_trans"])[ok], dtype))
        error["rotational"] = dict(unit="rad", **bands(np.asarray(traces["err_rot"])[ok], dtype))
    vabs, iabs = np.asarray(traces["v_absmax"], float), np.asarray(traces["ia_absmax"], float)
    worst = lambda a: _list(a[ok].max(axis=0).T.astype(dtype)) if ok.any() else None
    voltage = dict(unit="V", v_max=_list(np.broadcast_to(np.asarray(v_max, float), (n_j,))),
                   **bands(v[ok], dtype), worst=worst(vabs))
    limit = None
    if current_limit is not None:
        lim = np.asarray(current_limit, float)[idx]
        limit = dict(min=_list(lim.min(axis=0)), p50=_list(np.median(lim, axis=0)),
                     max=_list(lim.max(axis=0))) if lim.size else None
    current = dict(unit="A", limit=limit, **bands(ia[ok], dtype), worst=worst(iabs))
    vfrac = np.asarray(traces["vlim_steps"], float)[ok] / steps
    sat_any = np.asarray(metrics["saturated_fraction"], float)[idx][ok]
    limits = dict(voltage=dict(per_joint=_fraction_stats(vfrac),
                               any_joint=_fraction_stats(sat_any[:, None])),
                  current=None)
    if current_limit is not None:
        ifrac = np.asarray(traces["ilim_steps"], float)[ok] / steps
        iany = np.asarray(traces["ilim_any_steps"], float)[ok] / steps
        limits["current"] = dict(per_joint=_fraction_stats(ifrac),
                                 any_joint=_fraction_stats(iany[:, None]))
    for block in limits.values():   # one number, not a list of one, for "any joint"
        if block is not None:
            block["any_joint"] = {k: (None if u is None else u[0])
                                  for k, u in block["any_joint"].items()}
    fail_time = np.asarray(metrics["fail_time"], float)
    shown, times = [], []
    names = [r for r in reasons]
    for k in np.flatnonzero(f_t):
        i = int(idx[k])
        when, source = failure_time(float(fail_time[i]), t, err[k], err_bound)
        times.append(when)
        if len(shown) < FAILED_SHOWN:
            e = err[k].copy()
            if source == "freeze":
                e[t > when] = np.nan   # frozen past it: no samples
            shown.append(dict(scenario=i, fail_time=when, fail_time_from=source,
                              reasons=[r for r in names if np.asarray(reasons[r])[i]],
                              err=_list(e.astype(dtype))))
    n_failed_all = int(failed.sum())
    out = dict(t=_list(t), points=int(len(t)), quantiles=QUANTILE_NOTE,
               n_scenarios=int(failed.size), n_traced=int(idx.size), n_ok=int(ok.sum()),
               joints=[f"q{j + 1}" for j in range(n_j)], space=space,
               error=error, voltage=voltage, current=current, limits=limits,
               failed=dict(n=int(f_t.sum()), n_all=n_failed_all, fail_time=times,
                           shown=shown))
    if pose:
        out["cf_parts"] = dict(
            translational=dict(unit="m s", values=_list(np.where(
                f_t, np.nan, np.asarray(traces["cf_trans"], float)).astype(dtype))),
            rotational=dict(unit="rad s", values=_list(np.where(
                f_t, np.nan, np.asarray(traces["cf_rot"], float)).astype(dtype))),
            note="left Riemann sums of the step samples (dt each) of ||p_d - p|| and "
                 "|log(R_d R^T)|; failed scenarios None")
    return out


__all__ = ["FAILED_SHOWN", "QUANTILES", "QUANTILE_NOTE", "bands", "failure_time",
           "trace_statistics"]
