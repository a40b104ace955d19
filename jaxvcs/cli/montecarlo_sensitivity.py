"""``jaxvcs montecarlo --sensitivity``: the option, its check, its run and its printout
(the computation is :mod:`jaxvcs.studies.sensitivity`, the figure
:mod:`jaxvcs.studies.sensitivity_figure`); kept apart so the command's own module only
calls these."""

from __future__ import annotations

import os
import time

from jaxvcs.cli.common import fmt, positive_int

ALL = -1   # --sensitivity without N: every scenario
PRINTED_ROWS = 10
# reverse: measured 3x faster than forward mode for the robustness preset's 14
# parameters (B = 64, 1 s, float32: 4.2-5.3 s against 13.6-18.9 s forward in groups of 6,
# plain study 0.42-0.53 s; experiments/benchmark.py --sections sensitivity)
DEFAULT_MODE = "reverse"


def add_option(p) -> None:
    p.add_argument("--sensitivity", type=positive_int, nargs="?", const=ALL, default=None,
                   metavar="N",
                   help="after the batch, roll the scenarios out once more and "
                        "differentiate each one's Cf with respect to every drawn parameter "
                        "of the distribution (each drawn element of link_scale, q0_offset, "
                        "a per-joint friction ...; --sensitivity-mode), and "
                        "rank the parameters by effect = mean |dCf/dtheta| x std(theta) (m "
                        "s) per controller: printed, in the results file (keys "
                        "'sensitivity', 'sensitivity_info') and in a figure "
                        "OUT_STEM.sensitivity.png (jaxvcs.studies.sensitivity). N: only "
                        "the first N scenarios (default: all). One more compile per "
                        "controller")
    p.add_argument("--sensitivity-mode", choices=("forward", "reverse"), default=DEFAULT_MODE,
                   help="how --sensitivity differentiates: forward, one tangent per "
                        "parameter (its cost grows with their number), or reverse, one "
                        "backward pass with two-level checkpointing whatever their number; "
                        "the same derivatives")


def check(args, scenarios) -> None:
    """ValueError (before any compilation) where --sensitivity has nothing to rank."""
    if getattr(args, "sensitivity", None) is None:
        return
    from jaxvcs.studies.sensitivity import drawn_parameters
    from jaxvcs.studies.scenarios import take
    n = scenarios.jhat_scale.shape[0]
    k = n if args.sensitivity == ALL else min(args.sensitivity, n)
    params, _, skipped = drawn_parameters(take(scenarios, slice(0, k)))
    if not params:
        raise ValueError(f"--sensitivity: the first {k} scenario(s) draw no parameter that "
                         "can be differentiated"
                         + (f" ({', '.join(skipped)}: not differentiable)" if skipped else "")
                         + "; use a distribution with uniform / normal fields and n >= 2")


def figure_path(figure: str | None) -> str | None:
    """The sensitivity figure beside the study's: STEM.sensitivity.EXT (None: none)."""
    if not figure:
        return None
    stem, ext = os.path.splitext(figure)
    return f"{stem}.sensitivity{ext}"


def run(args, setup, results, chunk) -> dict | None:
    """{"sensitivity": {controller: rows}, "sensitivity_info": {controller: info},
    "seconds": s} for every controller of results (None without --sensitivity)."""
    if getattr(args, "sensitivity", None) is None:
        return None
    import numpy as np

    from jaxvcs.studies import sensitivity as sens
    from jaxvcs.studies.scenarios import take

    t0 = time.perf_counter()
    n = len(next(iter(results.values())).failed)
    k = n if args.sensitivity == ALL else min(args.sensitivity, n)
    scenarios = take(setup["scenarios"], slice(0, k))
    table, infos = {}, {}
    for name, r in results.items():
        run_ = setup["runs"][name]
        res = sens.run_sensitivity(run_["template"], scenarios, run_["config"],
                                   min(chunk, k), criteria=setup["criteria"],
                                   mode=args.sensitivity_mode)
        failed = np.asarray(r.failed[:k], bool)
        rows = sens.result_ranking(res, failed)
        cf = np.asarray(r.metrics["cf"][:k], float)
        ok = ~failed & np.isfinite(cf)
        cf_std = float(np.std(cf[ok], ddof=1)) if ok.sum() > 1 else None
        entry = sens.info(res, rows, cf_std)
        # the forward-mode pass's own Cf against the study's: the same rollouts
        both = ok & np.isfinite(res.metrics["cf"])
        entry["cf_max_rel_diff_vs_study"] = (
            float(np.max(np.abs(res.metrics["cf"][both] / cf[both] - 1))) if both.any()
            else None)
        table[name], infos[name] = rows, entry
    return dict(sensitivity=table, sensitivity_info=infos, seconds=time.perf_counter() - t0)


def lines(out: dict) -> list[str]:
    """The printout: per controller its top rows, what was left out, and the cost."""
    text = []
    for name, rows in out["sensitivity"].items():
        i = out["sensitivity_info"][name]
        t = i["timing"]
        text.append(f"[{name}] sensitivity on {i['n']} scenarios ({i['n_parameters']} "
                    f"parameters, {t['mode']} mode, "
                    f"compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s): effect = "
                    "mean |dCf/dtheta| x std(theta), m s; first-order std of Cf "
                    f"{fmt(i['linear_cf_std'], '.3g')} m s (study {fmt(i['cf_std'], '.3g')})")
        text.append(f"  {'parameter':<18}{'std':>11}{'mean|dCf|':>12}{'mean dCf':>12}"
                    f"{'effect':>11}")
        for r in rows[:PRINTED_ROWS]:
            text.append(f"  {r['parameter']:<18}{fmt(r['spread'], '.3g'):>11}"
                        f"{fmt(r['mean_dcf'], '.3g'):>12}{fmt(r['mean_signed_dcf'], '.3g'):>12}"
                        f"{fmt(r['effect'], '.3g'):>11}")
        if len(rows) > PRINTED_ROWS:
            text.append(f"  ({len(rows) - PRINTED_ROWS} more in the results file)")
    first = next(iter(out["sensitivity_info"].values()))
    if first["not_differentiated"]:
        text.append("sensitivity: not differentiated: " + "; ".join(
            f"{k} ({v})" for k, v in first["not_differentiated"].items()))
    if first["not_drawn"]:
        text.append("sensitivity: not drawn (fixed in every scenario): "
                    + ", ".join(first["not_drawn"]))
    return text


def draw(path: str, body: dict) -> None:
    """The sensitivity figure of a results dict at path (and a .pdf beside a .png)."""
    from jaxvcs.studies.figure_style import save
    from jaxvcs.studies.sensitivity_figure import sensitivity_figure
    save(sensitivity_figure(body), path)
