"""What ``jaxvcs tune`` says and writes about a run: its lines (the tuner's result, the
voltage limit, why a stopped run has no gains), its gains file, and the nominal scenario's
bound Cf* and comparison. Shared by :mod:`jaxvcs.cli.tune` (the check phase reads the
bound) and :mod:`jaxvcs.cli.tune_run` (the run)."""

from __future__ import annotations

import os


BOUND_KEYS = ("cf", "cf_first", "first_window", "horizon")


def result_line(res, v_limit: float) -> str:
    """The line after the gradient tuner: its best training-feasible iterate, or, when no
    iterate was feasible, that (and the last accepted one), never the two at once."""
    head = f"tune: {res.status} after {res.iterations} iterations ({res.rejected} rejected)"
    if getattr(res, "stop_reason", None):
        # a numerical failure of the gradient, said as such (never as infeasibility)
        head += f"; stopped on a numerical failure, not on the gains: {res.stop_reason}"
    rule = f"peak v_cmd <= {v_limit:g} V on every training scenario"
    if res.best_feasible:
        return (f"{head}, best training-feasible iterate {res.best_iteration} ({rule}): "
                f"{res.gains_best}")
    last = "none" if res.best_iteration is None else res.best_iteration
    return (f"{head}: no iterate was training-feasible ({rule}); the last accepted one, "
            f"iterate {last}: {res.gains_best}")


def gains_file_body(args, gains: dict, space, template, spec=None) -> dict:
    """The answer as a gains file that ``jaxvcs montecarlo --gains`` reads: a table for
    the controller with its gains, the schedule's knots (``kp_spline``), the
    nominal cap when used and the motors' limit the gains were tuned under (``v_max``,
    V, per joint; a record: montecarlo takes the limit from the robot's motors)."""
    import jax.numpy as jnp
    import numpy as np
    table = {k: v for k, v in gains.items() if "." not in k}
    if template.kp is not None:
        p = space.apply(jnp.asarray(np.log([gains[n] for n in space.names])), template)
        table["kp_spline"] = dict(knots=np.asarray(p.kp.knots, float).tolist(),
                                  T=float(np.asarray(p.kp.T)))
    if args.nominal_cap is not None:
        table["nominal_cap"] = args.nominal_cap
    if spec is not None:
        table["v_max"] = list(spec.joint_limits or (spec.v_limit,) * template.robot.n_dof)
    # the table is named by the controller's run name (jaxvcs/studies/run_names.py), which
    # montecarlo matches however the plug-in's path is spelled there
    from jaxvcs.studies.run_names import controller_name
    return {controller_name(args.controller): table}


def limit_line(spec) -> str:
    """The voltage limit of the run in words: the robot's v_max (per joint where the
    joints differ), the penalty's target and the training margin."""
    if spec.joint_limits is None:
        return f"voltage limit: v_max = {spec.v_limit:g} V (the robot's motors)"
    return (f"voltage limit: v_max = {list(spec.joint_limits)} V per joint (the robot's "
            f"motors; voltages scaled to the tightest, {spec.v_limit:g} V)")


def nominal_bound(source: str, horizon: float) -> dict:
    """Cf* of the nominal scenario (the paper's Simulation 2 case) on ``horizon`` s for the
    ratios of a tune run: ``source`` is a ``jaxvcs bound`` JSON, or ``auto``: the
    repository's committed results/bound.json when it is that case on that horizon.

    Returns dict(path, source, cf, cf_first, first_window) or, where no bound is at hand
    (auto only), dict(path=None, why=...) saying what to run. A given file that cannot be
    used raises ValueError naming the file, what is wrong and what to do (read before the
    run starts, so a finished run never ends on a bad bound file). The bound is never
    computed here: ``jaxvcs bound`` takes minutes (a subprocess that did so once reported
    a failure as "jaxvcs bound failed: " with nothing after it, when the solver process
    ended without an error message; the exit status was not reported)."""
    import json
    import math
    given = source != "auto"
    if given:
        path = source
    else:
        import jaxvcs
        path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(
            jaxvcs.__file__))), "results", "bound.json")
    make = f"run `jaxvcs bound --horizon {horizon:g}` (minutes) and pass --bound FILE"
    if not os.path.isfile(path):
        if given:
            raise ValueError(f"--bound {source!r}: not a file; give the JSON written by "
                             f"'jaxvcs bound', auto or none")
        return dict(path=None, why=f"no committed bound file {path}: {make}, or --bound none")
    try:
        with open(path, encoding="utf-8") as f:
            b = json.load(f)
    except (OSError, ValueError) as e:
        what = f"--bound {source!r}" if given else f"committed bound file {path}"
        raise ValueError(f"{what}: cannot be read as JSON ({e}); {make}, or --bound none") \
            from None
    where = f"--bound {source!r}" if given else f"committed bound file {path}"
    missing = [k for k in BOUND_KEYS if not isinstance(b, dict) or not isinstance(
        b.get(k), (int, float)) or isinstance(b.get(k), bool)]
    if missing or not str(b.get("format", "")).startswith("jaxvcs-bound/"):
        raise ValueError(f"{where}: not a 'jaxvcs bound' result (format jaxvcs-bound/1 with "
                         f"numbers {list(BOUND_KEYS)}; missing or not numbers: {missing}); "
                         f"{make}, or --bound none")
    bad = [k for k in ("cf", "cf_first", "horizon") if not (math.isfinite(b[k]) and b[k] > 0)]
    if bad or not (math.isfinite(b["first_window"]) and b["first_window"] > 0):
        raise ValueError(f"{where}: {', '.join(bad) or 'first_window'} = "
                         f"{[b[k] for k in bad] or b['first_window']} must be finite and > 0; "
                         f"{make}, or --bound none")
    options = b.get("options", {})
    # a bound of another robot or task (jaxvcs bound --robot / --task / --motors)
    plant = {k: options[k] for k in ("robot", "task", "motors") if options.get(k)}
    nominal = b.get("index") == 0 and options.get("scenarios") == "paper" and not plant
    same_horizon = abs(b["horizon"] - horizon) < 1e-9
    if not (nominal and same_horizon):
        other = "".join(f" --{k} {v}" for k, v in plant.items())
        why = (f"it is the bound of {options.get('scenarios')!r} scenario "
               f"{b.get('index')}{other and ' with' + other} on a {b['horizon']:g} s horizon, "
               f"the ratios need the nominal case (--scenarios paper --index 0, the paper's "
               f"robot and task) on {horizon:g} s")
        if given:
            raise ValueError(f"{where}: {why}; {make}, or --bound none")
        return dict(path=None, why=f"the committed results/bound.json does not fit: {why}; "
                                   f"{make}")
    return dict(path=path, source="given" if given else "committed results/bound.json",
                cf=float(b["cf"]), cf_first=float(b["cf_first"]),
                first_window=float(b["first_window"]))


def nominal_comparison(args, bound, template, cfg, dtype, base_gains, gates, space,
                       reference="paper"):
    """Cf of the paper's and the tuned gains on the nominal scenario (the paper's
    Simulation 2 case) against its bound Cf* (:func:`nominal_bound`), and where the gap
    lies (first 0.5 s vs the rest)."""
    import jax.numpy as jnp
    import numpy as np

    import jaxvcs
    if bound["path"] is None:
        return dict(text=f"nominal scenario: no Cf* ({bound['why']})", bound=None)
    source = bound["source"]
    cf_star, cf_star_first, w = bound["cf"], bound["cf_first"], bound["first_window"]
    cfg_full = cfg.replace(record="full")
    paper = jaxvcs.paper_params(cfg_full, dtype=dtype, gains=base_gains, p0_seed=args.p0_seed)
    sets = {reference: (paper, cfg_full.replace(nominal_cap=None))}
    for name, gate in gates.items():
        if gate["chosen"] is not None:
            z = np.log([gate["gains"][n] for n in space.names])
            sets[name] = (space.apply(jnp.asarray(z), template._replace(p0=paper.p0)), cfg_full)
    rows, lines = {}, [f"nominal scenario (paper's Simulation 2 case), horizon "
                       f"{args.horizon:g} s: Cf* = {cf_star:.5g} m s ({source}; first {w:g} s "
                       f"{cf_star_first:.5g}, rest {cf_star - cf_star_first:.3g})"]
    for name, (p, c) in sets.items():
        r = jaxvcs.rollout(p, c)
        cf_t = np.asarray(r.trajectory.cf, float)
        k = int(round(w / cfg.dt))
        cf, first = float(r.cf), float(cf_t[k]) if k < len(cf_t) else float(r.cf)
        gap = cf - cf_star
        gap_first = first - cf_star_first
        rows[name] = dict(cf=cf, ratio=cf / cf_star, cf_first=first, gap=gap,
                          gap_first=gap_first, gap_rest=gap - gap_first,
                          v_cmd_peak=float(r.stats.v_cmd_peak))
        lines.append(f"  {name:<10} Cf {cf:.5g} = {cf / cf_star:.2f} x Cf*; gap {gap:.4g}: "
                     f"{gap_first:.4g} in the first {w:g} s "
                     f"({100 * gap_first / gap if gap > 0 else float('nan'):.0f} %), "
                     f"{gap - gap_first:.3g} after; peak v_cmd {float(r.stats.v_cmd_peak):.4g} V")
    return dict(text="\n".join(lines), bound=dict(file=bound["path"], source=source,
                                                  cf=cf_star, cf_first=cf_star_first,
                                                  first_window=w),
                gains=rows)


def non_finite_why(res) -> str:
    """Why a run whose gradient tuner stopped on a non-finite value has no tuned gains:
    the failure, the iteration and the parameters (from :attr:`TuneResult.stop_reason`)
    and the training numbers of the iterate it was evaluated at, which are finite: it is
    not a verdict on the gains' feasibility."""
    last = res.history[-1] if res.history else {}
    peak, failed = last.get("aux_constraint"), last.get("aux_n_failed")
    at = ("" if not isinstance(peak, (int, float)) else
          f"; at that iterate the training peak v_cmd is {peak:.4g} V with {failed} "
          "failed")
    return (f"the gradient tuner stopped before any training-feasible accepted iterate: "
            f"{res.stop_reason}{at}. A numerical failure of the gradient, not an "
            "infeasibility of the gains: no tuned gains are returned")
