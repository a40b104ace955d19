"""Held-out validation: gain sets on scenarios the tuners never saw, same Monte-Carlo summary.

Each gain set (the paper's, the gradient tuner's, the gradient-free baseline's) is rolled
out on the same held-out batch with :func:`jaxvcs.montecarlo.run_batch` (the plain
rollout, the validation step ``dt``, hard ``clip`` saturation, no soft surrogate) and
summarized by :func:`jaxvcs.montecarlo.summarize`: Cf mean / std / percentiles / worst /
CVaR95, failures, saturation and the peak commanded voltage. The pass criteria of
issue 5 are evaluated here: mean Cf at least ``min_reduction`` below the paper's, and
held-out max |v_cmd| <= v_limit.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from jaxvcs.montecarlo import FailureCriteria, run_batch
from jaxvcs.named import replace_named
from jaxvcs.params import Config, Params, Scenario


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


def verdict(results: Mapping[str, dict], reference: str = "paper", candidate: str = "tuned",
            v_limit: float = 40.0, min_reduction: float = 0.25) -> dict:
    """Pass / fail of the target: mean Cf reduction vs reference and the voltage limit."""
    ref = results[reference]["summary"]
    cand = results[candidate]["summary"]
    ref_cf, cand_cf = ref["cf"]["mean"], cand["cf"]["mean"]
    reduction = None if ref_cf is None or cand_cf is None else 1.0 - cand_cf / ref_cf
    peak = cand["v_cmd_peak"]["max"]
    ok = (reduction is not None and reduction >= min_reduction and peak is not None
          and peak <= v_limit and cand["n_failed"] == 0)
    return dict(reference=reference, candidate=candidate, mean_cf_reduction=reduction,
                min_reduction=min_reduction, peak_v_cmd=peak, v_limit=v_limit,
                n_failed=cand["n_failed"], passed=bool(ok))


def table(results: Mapping[str, dict], reference: str = "paper") -> str:
    """Printed side-by-side table (Cf in m s, voltages in V)."""
    head = (f"{'gains':<14}{'n':>5}{'failed':>7}{'Cf mean':>11}{'vs ' + reference:>11}"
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
        rows.append(f"{name:<14}{s['n']:>5}{s['n_failed']:>7}{f(cf['mean']):>11}"
                    f"{'n/a' if rel is None else format(100 * rel, '+.1f') + ' %':>11}"
                    f"{f(cf['p50']):>10}{f(cf['p95']):>10}{f(cf['worst']):>10}"
                    f"{f(cf['cvar95']):>10}{f(s['v_cmd_peak']['max'], '.4g'):>10}"
                    f"{f(s['v_cmd_peak']['p50'], '.4g'):>10}"
                    f"{f(s['saturation']['mean_fraction'], '.3g'):>10}")
    return "\n".join(rows)


def gains_from_dict(base, values: Mapping[str, float]):
    """base (a controller's gains pytree) with the named leaves replaced (host floats)."""
    return replace_named(base, {k: np.asarray(v, float) for k, v in values.items()})


__all__ = ["evaluate_gain_sets", "gains_from_dict", "table", "verdict"]
