"""Which uncertainty of the paper's robustness preset costs most, with its finite-difference
check (issue 31, item 2).

    python -m experiments.uncertainty_ranking [--n 1024] [--horizon 6] [--fd 8]
        [--mode forward|reverse] [--out FILE.json | --publish]

1. The study as ``jaxvcs montecarlo --sensitivity`` runs it: n scenarios of the
   ``robustness`` preset, float32, the Legendre controller on its montecarlo grid,
   dCf/dtheta for every drawn parameter (:mod:`jaxvcs.studies.sensitivity`) and the
   ranking by mean |dCf/dtheta| x std(theta) over the non-failed scenarios.
2. The check, on the first ``--fd`` scenarios in float64: the derivative against central
   finite differences of Cf (step 1e-4 of each parameter's std), per parameter the
   largest |AD - FD| relative to the largest |FD| of that parameter; the ranking of these
   scenarios from AD and from FD (same order?); the float32 derivative of step 1 against
   the float64 one. ``dist_onset`` (not differentiated: a step in time) gets a finite
   difference with a step of 10 integration steps, reported apart as an estimate of its
   effect.

Writes a JSON (default a new runs/ folder; ``--publish``: results/uncertainty_ranking.json;
its ``sensitivity`` / ``sensitivity_info`` keys as the command writes them) and its figure
(:func:`jaxvcs.studies.sensitivity_figure.sensitivity_figure`, ``.png`` and ``.pdf``
beside it), and prints the table.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

FD_STEP = 1e-4        # of the parameter's std
ONSET_STEPS = 10      # dist_onset's finite-difference step, in integration steps


def shifted_batch(scenarios, parameters, steps):
    """The scenarios with each parameter moved by +step and -step: (k, 2, n) blocks."""
    cols = {f: np.asarray(getattr(scenarios, f)) for f in scenarios._fields}
    out = {f: [] for f in cols}
    for p, h in zip(parameters, steps):
        for sign in (1.0, -1.0):
            for f, v in cols.items():
                v = v.copy()
                if f == p.field:
                    if p.index is None:
                        v = v + sign * h
                    else:
                        v[:, p.index] += sign * h
                out[f].append(v)
    return scenarios._replace(**{f: np.concatenate(v) for f, v in out.items()})


def central_differences(template, scenarios, config, parameters, steps, chunk):
    """(n, k) central differences of Cf (and the (k, 2, n) Cf values)."""
    from jaxvcs.studies import montecarlo as mc
    n = len(np.asarray(scenarios.jhat_scale))
    cf = mc.run_batch(template, shifted_batch(scenarios, parameters, steps), config,
                      chunk).metrics["cf"]
    cf = np.asarray(cf, float).reshape(len(parameters), 2, n)
    return ((cf[:, 0] - cf[:, 1]) / (2 * np.asarray(steps)[:, None])).T


def main(argv=None):
    from jaxvcs.jobs.run_folder import add_script_options, script_output
    ap = argparse.ArgumentParser(prog="python -m experiments.uncertainty_ranking",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1024, help="scenarios of the study")
    ap.add_argument("--horizon", type=float, default=6.0, help="s")
    ap.add_argument("--fd", type=int, default=8, help="scenarios of the float64 FD check")
    ap.add_argument("--mode", choices=("forward", "reverse"), default="forward")
    ap.add_argument("--controller", default="legendre")
    add_script_options(ap, "uncertainty_ranking", "uncertainty_ranking.json")
    args = ap.parse_args(argv)
    out = script_output(args, "uncertainty_ranking", "uncertainty_ranking.json")

    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxvcs
    from jaxvcs.jobs.io import atomic_write_json, provenance
    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies import sensitivity as sens
    from jaxvcs.studies.scenarios import sample_scenarios, take

    t_start = time.perf_counter()
    cfg = jaxvcs.Config(controller=args.controller, horizon=args.horizon, record="summary",
                        **mc.auto_grid(args.controller, args.horizon))
    scenarios = sample_scenarios("robustness", args.n, seed=0)
    chunk = min(args.n, mc.default_chunk_size())
    tpl32 = jaxvcs.paper_params(cfg, dtype=jnp.float32)
    study = mc.run_batch(tpl32, scenarios, cfg, chunk)
    res = sens.run_sensitivity(tpl32, scenarios, cfg, chunk, mode=args.mode)
    rows = sens.result_ranking(res, study.failed)
    cf = np.asarray(study.metrics["cf"], float)[~study.failed]
    print(f"{args.n} robustness scenarios, {args.controller}, {cfg.integrator} dt = "
          f"{cfg.dt:g} s, {args.horizon:g} s, float32; failed {int(study.failed.sum())}; "
          f"plain run {study.timing['run_s']:.1f} s (compile {study.timing['compile_s']:.1f}"
          f" s), sensitivity ({args.mode}) run {res.timing['run_s']:.1f} s (compile "
          f"{res.timing['compile_s']:.1f} s)")
    print(f"{'parameter':<16}{'std':>10}{'mean|dCf|':>12}{'mean dCf':>12}{'effect m s':>12}")
    for r in rows:
        print(f"{r['parameter']:<16}{r['spread']:>10.3g}{r['mean_dcf']:>12.3g}"
              f"{r['mean_signed_dcf']:>12.3g}{r['effect']:>12.3g}")
    lin = sens.linear_cf_std(rows)
    print(f"first-order std of Cf {lin:.3g} m s; the study's Cf std {np.std(cf, ddof=1):.3g}"
          " m s")

    # ---- the check: float64, first m scenarios
    m = min(args.fd, args.n)
    sub = take(scenarios, slice(0, m))
    tpl64 = jaxvcs.paper_params(cfg, dtype=jnp.float64)
    ad = sens.run_sensitivity(tpl64, sub, cfg, m, mode=args.mode)
    steps = FD_STEP * res.theta.std(axis=0, ddof=1)
    fd = central_differences(tpl64, sub, cfg, ad.parameters, steps, m)
    scale = np.max(np.abs(fd), axis=0)
    rel = np.max(np.abs(ad.dcf - fd), axis=0) / np.where(scale > 0, scale, 1.0)
    names = [p.name for p in ad.parameters]
    ad_rows = sens.result_ranking(ad)
    fd_rows = sens.ranking(names, ad.theta, fd, ad.failed)
    same_order = [r["parameter"] for r in ad_rows] == [r["parameter"] for r in fd_rows]
    d32 = res.dcf[:m]
    rel32 = np.max(np.abs(d32 - ad.dcf), axis=0) / np.where(
        np.max(np.abs(ad.dcf), axis=0) > 0, np.max(np.abs(ad.dcf), axis=0), 1.0)
    print(f"FD check on the first {m} scenarios (float64, step {FD_STEP:g} std): max |AD - "
          f"FD| / max |FD| per parameter: " + ", ".join(
              f"{n} {e:.1e}" for n, e in zip(names, rel)))
    print(f"ranking of these {m} from AD and from FD in the same order: {same_order}; "
          f"float32 vs float64 dCf/dtheta, max rel per parameter {np.max(rel32):.1e}")
    onset = None
    if "dist_onset" in res.not_differentiated:
        from jaxvcs.studies.sensitivity import Parameter
        h = ONSET_STEPS * cfg.dt
        d = central_differences(tpl64, sub, cfg, (Parameter("dist_onset", None),), [h], m)
        spread = float(np.std(np.asarray(scenarios.dist_onset), ddof=1))
        onset = dict(step_s=h, mean_abs_fd=float(np.mean(np.abs(d))), spread=spread,
                     effect_fd=float(np.mean(np.abs(d)) * spread), n=m)
        print(f"dist_onset (not differentiated): FD with a {h:g} s step on {m} scenarios: "
              f"mean |dCf/donset| {onset['mean_abs_fd']:.3g}, x std {spread:.3g} s = "
              f"{onset['effect_fd']:.3g} m s")
    body = dict(
        n=args.n, horizon=args.horizon, controller=args.controller, mode=args.mode,
        config=dict(integrator=cfg.integrator, dt=cfg.dt), measure=sens.MEASURE,
        failed=int(study.failed.sum()), ranking=rows, linear_cf_std=lin,
        cf_std=float(np.std(cf, ddof=1)),
        timing=dict(plain=study.timing, sensitivity=res.timing),
        not_drawn=res.not_drawn, not_differentiated=res.not_differentiated,
        fd_check=dict(n=m, step_of_std=FD_STEP, max_rel_error=dict(zip(names, rel.tolist())),
                      same_order=same_order, ad_ranking=ad_rows, fd_ranking=fd_rows,
                      float32_vs_float64_max_rel=float(np.max(rel32))),
        dist_onset_fd=onset)
    # the command's keys, so the figure (and a report) draws it as a montecarlo file
    body["sensitivity"] = {args.controller: rows}
    body["sensitivity_info"] = {args.controller: sens.info(res, rows, body["cf_std"])}
    body["provenance"] = provenance(
        command="python -m experiments.uncertainty_ranking " + " ".join(
            sys.argv[1:] if argv is None else argv),
        seconds=time.perf_counter() - t_start)
    atomic_write_json(out, mc.to_jsonable(body))
    from jaxvcs.studies.figure_style import save
    from jaxvcs.studies.sensitivity_figure import sensitivity_figure
    figure = out[:-5] + ".png"
    save(sensitivity_figure(body), figure)
    print(f"wrote {out} and {figure}")


if __name__ == "__main__":
    main()
