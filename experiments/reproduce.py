"""Reproduce the paper: every case, the twelve figures, the Cf table, the sensitivity
of each result to the choices the paper left unstated, and the sensor-noise study.

    python -m experiments.reproduce [--out results] [--quick]

Writes results/reproduction.json, results/reproduction.md, results/fig01.png ...
fig12.png and results/noise.png. Float64 throughout (switched on here, by the caller).
"""

from __future__ import annotations

import argparse
import time

import jax

from experiments.cases import CASES, judge, run_case
from jaxvcs.params import DEFAULT_DT


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results", help="output folder (default results)")
    ap.add_argument("--quick", action="store_true",
                    help="skip the sensitivity and noise studies")
    args = ap.parse_args(argv)
    from jaxvcs.xla_flags import use_fast_compile
    use_fast_compile()  # 30-odd single rollouts: compile time is the run time here
    jax.config.update("jax_enable_x64", True)

    from experiments import figures, report
    from experiments.noise_study import noise_figure, noise_study
    from experiments.sensitivity import sensitivity
    from jaxvcs.io import atomic_write_json, atomic_write_text, provenance
    import os

    start = time.time()

    def progress(msg):
        print(f"[{time.time() - start:6.1f} s] {msg}", flush=True)

    results, trajectories = {}, {}
    for i, (name, case) in enumerate(CASES.items()):
        m, r = run_case(case)
        m["paper_cf"] = case.paper_cf
        results[name] = m
        trajectories[name] = r.trajectory
        progress(f"case {i + 1}/{len(CASES)} {name:28s} Cf {m['cf']:.5f} (paper "
                 f"{case.paper_cf}) peak |v_cmd| {m['v_cmd_peak']:.1f} V")
    for name, m in results.items():
        verdict, reason = judge(name, m, results)
        m["claim"], m["holds"], m["why"] = CASES[name].claim, verdict, reason

    os.makedirs(args.out, exist_ok=True)
    gains = CASES["sim1_conventional"].params(CASES["sim1_conventional"].config()).gains
    paths = figures.all_figures(args.out, trajectories, gains)
    progress(f"wrote {len(paths)} figures")

    from experiments.robust_term import robust_term_budget
    budget = {name: robust_term_budget(CASES[name].params(CASES[name].config()),
                                       trajectories[name])
              for name in ("sim2_legendre", "sim2_gamma_8000", "sim2_increased_uncertainty")}

    sens, noise = [], []
    if not args.quick:
        sens = sensitivity(results, progress)
        noise = noise_study(progress)
        noise_figure(noise, os.path.join(args.out, "noise.png"))

    data = dict(cases=results, robust_term=budget, sensitivity=sens, noise=noise,
                provenance=provenance(dt=dict(DEFAULT_DT), integrator="rk4", command="python -m "
                                      "experiments.reproduce", seconds=time.time() - start))
    atomic_write_json(os.path.join(args.out, "reproduction.json"), data)
    atomic_write_text(os.path.join(args.out, "reproduction.md"), report.markdown(data))
    progress(f"wrote {args.out}/reproduction.json and reproduction.md")
    print(report.cf_table(results))


if __name__ == "__main__":
    main()
