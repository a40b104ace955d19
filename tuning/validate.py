"""Held-out validation: gain sets on scenarios the tuners never saw, same Monte-Carlo summary.

Each gain set (the paper's, the gradient tuner's, the gradient-free baseline's) is rolled
out on the same held-out batch with :func:`jaxvcs.studies.montecarlo.run_batch` (the plain
rollout, the validation step ``dt``, hard ``clip`` saturation, no soft surrogate) and
summarized by :func:`jaxvcs.studies.montecarlo.summarize`: Cf mean / std / percentiles / worst /
CVaR95, failures, saturation and the peak commanded voltage. The held-out set also
gates what a tuner returns (:func:`first_feasible_on_holdout`): gains that exceed the
limit or fail on a held-out scenario are never the answer. :func:`verdict` compares the
answer with the paper's gains (mean Cf at least ``min_reduction`` below, held-out max
|v_cmd| <= v_limit, no failure).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from jaxvcs.studies.montecarlo import FailureCriteria, run_batch
from jaxvcs.core.named import replace_named
from jaxvcs.sim.params import Config, Params, Scenario


def evaluate_gain_sets(template: Params, scenarios: Scenario, config: Config,
                       gain_sets: Mapping, *, chunk_size: int = 256,
                       criteria: FailureCriteria = FailureCriteria(),
                       progress=None) -> dict:
    """{name: dict(summary, metrics, failed, timing)} for each gain set on scenarios."""
    out = {}
    for name, gains in gain_sets.items():
        res = run_batch(template, scenarios, config, chunk_size, gains=gains,
                        criteria=criteria, progress=progress)
        out[name] = dict(summary=res.summary, metrics=res.metrics, failed=res.failed,
                         timing=res.timing)
    return out


def feasible_candidates(history: list, k: int) -> list:
    """The k training-feasible rows of a tuner's history of lowest loss (distinct z)."""
    rows = [h for h in history if h.get("feasible") and isinstance(h.get("loss"), float)]
    out, seen = [], set()
    for h in sorted(rows, key=lambda h: h["loss"]):
        key = tuple(np.round(np.asarray(h["z"], float), 12))
        if key not in seen:
            seen.add(key)
            out.append(h)
        if len(out) == k:
            break
    return out


def within_limits(summary: dict, v_limit: float, per_joint: bool = False) -> bool:
    """A held-out summary keeps the motors' limit: peak |v_cmd| <= v_limit when every
    joint has that limit; where the joints' limits differ (per_joint), no step of any
    scenario has a joint saturated, |v_cmd,j| > v_max_j (the closed loop counts that per
    joint against the motors' own v_max: Stats.saturated_steps), since the peak is a max
    over the joints and cannot tell which one it was."""
    if per_joint:
        sat = summary["saturation"]["max_fraction"]
        return sat is not None and sat == 0
    peak = summary["v_cmd_peak"]["max"]
    return peak is not None and peak <= v_limit


def first_feasible_on_holdout(template: Params, scenarios: Scenario, config: Config,
                              candidates: list, *, v_limit: float = 40.0,
                              per_joint: bool = False, chunk_size: int = 256,
                              criteria: FailureCriteria = FailureCriteria()) -> dict:
    """Check candidates (label, Gains, history row) in order on the held-out scenarios
    and stop at the first with peak |v_cmd| <= v_limit and no failure (per_joint: the
    joints' limits differ, v_limit is the tightest; the rule is :func:`within_limits`).

    The held-out set only *gates* (a yes / no on the voltage limit and failures, in the
    order the training loss gave); it never ranks the candidates by their held-out Cf.

    candidates: (label, Gains or Params, history row) in the order to check.
    Returns dict(chosen: index into checks or None, gains: {name: value} of the chosen
    one (None), result: its validation (or the first candidate's when none passed,
    None without candidates), checks: [dict(label, peak_v_cmd, n_failed, feasible,
    miss_v)], why: None, or the sentence saying why no candidate passed).
    """
    checks, first = [], None
    for label, cand, row in candidates:
        # a candidate is Gains, or whole Params (gains and a Kp schedule)
        tpl = cand if isinstance(cand, Params) else template._replace(gains=cand)
        r = evaluate_gain_sets(tpl, scenarios, config, {label: tpl.gains},
                               chunk_size=chunk_size, criteria=criteria)[label]
        first = first or r
        s = r["summary"]
        peak = s["v_cmd_peak"]["max"]
        ok = within_limits(s, v_limit, per_joint) and s["n_failed"] == 0
        checks.append(dict(label=label, peak_v_cmd=peak, n_failed=s["n_failed"],
                           feasible=bool(ok), training_loss=row.get("loss"),
                           saturated_fraction=s["saturation"]["mean_fraction"],
                           miss_v=None if peak is None or per_joint
                           else max(0.0, peak - v_limit)))
        if ok:
            return dict(chosen=len(checks) - 1, gains=dict(row["gains"]), result=r,
                        checks=checks, why=None)
    if not checks:
        why = ("no iterate was feasible on the training scenarios (peak v_cmd within the "
               "margin below the limit, no failure)")
    else:
        best = min(checks, key=lambda c: (c["n_failed"], c["miss_v"] if c["miss_v"]
                                          is not None else float("inf")))
        if per_joint:
            why = (f"none of the {len(checks)} best training-feasible iterates keeps every "
                   f"joint within its own v_max with no failure on the held-out scenarios; "
                   f"the closest, {best['label']}, saturates "
                   f"{_fmt(best['saturated_fraction'])} of the time with "
                   f"{best['n_failed']} failed")
        else:
            why = (f"none of the {len(checks)} best training-feasible iterates meets the "
                   f"{v_limit:g} V limit with no failure on the held-out scenarios; the "
                   f"closest, {best['label']}, peaks at {_fmt(best['peak_v_cmd'])} V ("
                   f"{_fmt(best['miss_v'])} V over) with {best['n_failed']} failed")
    return dict(chosen=None, gains=None, result=first, checks=checks, why=why)


def _fmt(x):
    return "n/a" if x is None else f"{x:.4g}"


def verdict(results: Mapping[str, dict], reference: str = "paper", candidate: str = "tuned",
            v_limit: float = 40.0, min_reduction: float = 0.25,
            per_joint: bool = False) -> dict:
    """Pass / fail of the target: mean Cf reduction vs reference and the voltage limit
    (:func:`within_limits`)."""
    ref = results[reference]["summary"]
    cand = results[candidate]["summary"]
    ref_cf, cand_cf = ref["cf"]["mean"], cand["cf"]["mean"]
    reduction = None if ref_cf is None or cand_cf is None else 1.0 - cand_cf / ref_cf
    peak = cand["v_cmd_peak"]["max"]
    ok = (reduction is not None and reduction >= min_reduction
          and within_limits(cand, v_limit, per_joint) and cand["n_failed"] == 0)
    return dict(reference=reference, candidate=candidate, mean_cf_reduction=reduction,
                min_reduction=min_reduction, peak_v_cmd=peak, v_limit=v_limit,
                saturated_fraction=cand["saturation"]["mean_fraction"],
                n_failed=cand["n_failed"], passed=bool(ok))


def table(results: Mapping[str, dict], reference: str = "paper") -> str:
    """Printed side-by-side table (Cf in m s, voltages in V)."""
    w = max([14] + [len(name) + 1 for name in results])
    head = (f"{'gains':<{w}}{'n':>5}{'failed':>7}{'Cf mean':>11}{'vs ' + reference:>11}"
            f"{'p50':>10}{'p95':>10}{'worst':>10}{'CVaR95':>10}{'Vcmd max':>10}"
            f"{'Vcmd p50':>10}{'sat.frac':>10}")
    rows = [head, "-" * len(head)]
    ref = results[reference]["summary"]["cf"]["mean"] if reference in results else None

    def f(x, spec=".5g"):
        return "n/a" if x is None else format(x, spec)
    for name, r in results.items():
        s = r["summary"]
        cf = s["cf"]
        rel = None if ref is None or cf["mean"] is None else cf["mean"] / ref - 1.0
        rows.append(f"{name:<{w}}{s['n']:>5}{s['n_failed']:>7}{f(cf['mean']):>11}"
                    f"{'n/a' if rel is None else format(100 * rel, '+.1f') + ' %':>11}"
                    f"{f(cf['p50']):>10}{f(cf['p95']):>10}{f(cf['worst']):>10}"
                    f"{f(cf['cvar95']):>10}{f(s['v_cmd_peak']['max'], '.4g'):>10}"
                    f"{f(s['v_cmd_peak']['p50'], '.4g'):>10}"
                    f"{f(s['saturation']['mean_fraction'], '.3g'):>10}")
    return "\n".join(rows)


def gains_from_dict(base, values: Mapping[str, float]):
    """base (a controller's gains pytree) with the named leaves replaced (host floats)."""
    return replace_named(base, {k: np.asarray(v, float) for k, v in values.items()})


__all__ = ["evaluate_gain_sets", "feasible_candidates", "first_feasible_on_holdout",
           "gains_from_dict", "table", "verdict", "within_limits"]
