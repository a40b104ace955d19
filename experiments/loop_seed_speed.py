"""What seeding the loops' carries (jaxvcs.core.loop_seed) saves, same process, same run.

    python -m experiments.loop_seed_speed [--arms scara,panda_pose] [--batch 256] [--rounds 5]

Per arm, with seeding off and on (``jaxvcs.core.loop_seed.SEED_LOOPS``, read at trace
time; ``jax.clear_caches`` between the two so neither finds the other's trace):

* ``jax.jit(jax.jacfwd(cost))`` of every gain (f64, legendre, etdrk4 3 ms, 1.2 s, the
  program of experiments/compile_scaling.py): trace + lower s, XLA compile s, StableHLO ops;
* the Monte-Carlo kernel of the ``dof`` benchmark section (vmap of the rollout over
  ``--batch`` paper_neighbourhood scenarios, f32, 0.6 s): trace + lower s, compile s, and
  the run time per scenario-step, timed in interleaved rounds (best of each), so the
  ratio on / off says whether the seeds cost run time.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.loop_seed_speed")
    ap.add_argument("--arms", default="scara,panda_pose")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import jaxvcs
    from experiments.compile_scaling import hlo_ops, program
    from jaxvcs.core import loop_seed
    from jaxvcs.sim.params import tree_astype
    from jaxvcs.studies.loaders import load_robot, load_task
    from jaxvcs.studies.montecarlo import pair_metrics
    from jaxvcs.studies.scenarios import sample_scenarios
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cases = dict(scara=("scara", None, None), panda_pose=(
        "panda", "pose", ("panda.urdf", "panda_pose_circle.toml")),
        panda=("panda", "position", ("panda.urdf", "panda_circle.toml")))
    B = args.batch
    rows, kernels = {}, {}
    for name in args.arms.split(","):
        arm, space, files = cases[name]
        cfg = jaxvcs.Config(controller="legendre", record="summary", integrator="etdrk4",
                            horizon=0.6)
        if files is None:
            robot, motors, kw = jaxvcs.scara(), None, {}
        else:
            robot, motors, q_guess = load_robot(os.path.join(root, "examples", "robots",
                                                             files[0]))
            kw = dict(task=load_task(os.path.join(root, "examples", "tasks", files[1])),
                      q_guess=q_guess)
        tpl = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float32, **kw)
        base = jaxvcs.paper_scenario(robot.n_links, robot.n_dof)
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(
            sample_scenarios("paper_neighbourhood", B, seed=0, base=base), jnp.float32))
        g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
        for seed in (False, True):
            loop_seed.SEED_LOOPS = seed
            jax.clear_caches()
            fn, g0, _ = program(arm, space or "position", "jacfwd", 1.2)
            t0 = time.perf_counter()
            low = jax.jit(fn).lower(g0)
            t_lower = time.perf_counter() - t0
            ops = hlo_ops(low.as_text())
            t0 = time.perf_counter()
            comp = low.compile()
            t_compile = time.perf_counter() - t0
            jac = jax.block_until_ready(comp(g0))
            jax.clear_caches()
            mc = jax.jit(jax.vmap(lambda p, g, s: pair_metrics(p, g, s, cfg).cf,
                                  in_axes=(None, 0, 0)))
            t0 = time.perf_counter()
            mlow = mc.lower(tpl, g, sc)
            m_lower = time.perf_counter() - t0
            t0 = time.perf_counter()
            mcomp = mlow.compile()
            m_compile = time.perf_counter() - t0
            cf = jax.block_until_ready(mcomp(tpl, g, sc))
            kernels[(name, seed)] = (mcomp, (tpl, g, sc), cfg.n_steps)
            rows[f"{name}/{'seeded' if seed else 'plain'}"] = dict(
                jacfwd=dict(lower_s=t_lower, compile_s=t_compile, hlo_ops=ops),
                montecarlo=dict(lower_s=m_lower, compile_s=m_compile),
                _values=(jac, cf))
            print(f"{name:10s} seed {'on ' if seed else 'off'}: jacfwd lower {t_lower:6.1f} s "
                  f"compile {t_compile:6.1f} s ops {ops}; Monte-Carlo kernel lower "
                  f"{m_lower:5.1f} s compile {m_compile:5.1f} s", flush=True)
        loop_seed.SEED_LOOPS = True
    walls = {k: [] for k in kernels}
    for _ in range(args.rounds):
        for k, (comp, a, _) in kernels.items():
            t0 = time.perf_counter()
            jax.block_until_ready(comp(*a))
            walls[k].append(time.perf_counter() - t0)
    import numpy as np
    for name in args.arms.split(","):
        off, on = rows[f"{name}/plain"], rows[f"{name}/seeded"]
        same_jac = bool(np.array_equal(np.asarray(off["_values"][0]), np.asarray(on["_values"][0])))
        same_cf = bool(np.array_equal(np.asarray(off["_values"][1]), np.asarray(on["_values"][1]),
                                      equal_nan=True))
        for tag, seed in (("plain", False), ("seeded", True)):
            r = rows[f"{name}/{tag}"]
            r.pop("_values")
            r["montecarlo"]["s_per_scenario_step"] = min(walls[(name, seed)]) / (
                B * kernels[(name, seed)][2])
        on["identical_values"] = dict(jacfwd=same_jac, montecarlo_cf=same_cf)
        run_ratio = (on["montecarlo"]["s_per_scenario_step"]
                     / off["montecarlo"]["s_per_scenario_step"])
        print(f"{name:10s} seeded / plain: jacfwd lower "
              f"{on['jacfwd']['lower_s'] / off['jacfwd']['lower_s']:.2f}x, compile "
              f"{on['jacfwd']['compile_s'] / off['jacfwd']['compile_s']:.2f}x; Monte-Carlo "
              f"lower {on['montecarlo']['lower_s'] / off['montecarlo']['lower_s']:.2f}x, run "
              f"{run_ratio:.3f}x"
              f"; values identical: jacfwd {same_jac}, Cf {same_cf}", flush=True)
    print(json.dumps(dict(batch=B, rounds=args.rounds, platform=jax.devices()[0].platform,
                          rows=rows)))


if __name__ == "__main__":
    main()
