"""What the per-step traces cost in a Monte-Carlo batch (docs/study_figure.md).

    python -m experiments.trace_cost [--n 256] [--repeats 3]

The SCARA paper case (legendre, the robustness preset, the montecarlo defaults: etdrk4
3 ms over 6 s, float32) run by ``run_batch`` without and with ``trace_points=200`` on the
same scenarios, alternately, ``repeats`` times each after one compiling call; prints the
run time of each (compile excluded) and their ratio, and checks that the metrics agree.
Writes nothing.
"""

from __future__ import annotations

import argparse
import time


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.trace_cost")
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    import jax.numpy as jnp
    import numpy as np

    from jaxvcs.sim.params import Config
    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies.montecarlo_traces import TRACE_POINTS
    from jaxvcs.studies.paper import paper_params
    from jaxvcs.studies.scenarios import sample_scenarios

    cfg = Config(controller="legendre", horizon=6.0, record="summary",
                 **mc.auto_grid("legendre", 6.0))
    template = paper_params(cfg, dtype=jnp.float32)
    scenarios = sample_scenarios("robustness", args.n, seed=0)
    chunk = mc.default_chunk_size()
    runs = dict(plain=None, traced=TRACE_POINTS)
    first = {k: mc.run_batch(template, scenarios, cfg, chunk, trace_points=p)
             for k, p in runs.items()}   # compiles
    for m in mc.METRICS:
        a, b = (np.nan_to_num(first[k].metrics[m]) for k in runs)
        assert np.array_equal(a, b), f"{m}: traced and plain batches differ"
    times = {k: [] for k in runs}
    for _ in range(args.repeats):
        for k, p in runs.items():
            t0 = time.perf_counter()
            mc.run_batch(template, scenarios, cfg, chunk, trace_points=p)
            times[k].append(time.perf_counter() - t0)
    best = {k: min(v) for k, v in times.items()}
    print(f"SCARA legendre, robustness, n = {args.n}, {cfg.integrator} dt = {cfg.dt:g} s, "
          f"6 s, float32, chunk {chunk}; best of {args.repeats} (s): plain "
          f"{best['plain']:.2f}, traced ({TRACE_POINTS} samples) {best['traced']:.2f}, ratio "
          f"{best['traced'] / best['plain']:.2f}; compile: plain "
          f"{first['plain'].timing['compile_s']:.1f} s, traced "
          f"{first['traced'].timing['compile_s']:.1f} s; metrics identical")


if __name__ == "__main__":
    main()
