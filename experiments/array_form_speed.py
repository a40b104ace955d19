"""Run time of the link-stacked dynamics against the unrolled one, same process, same run
(issue 28: not more than 10 % slower per scenario-step on the ``dof`` table's setting).

    python -m experiments.array_form_speed [--batch 256] [--horizon 0.6] [--rounds 5]

For the Puma 560 (URDF), the UR5e and the Panda (position tasks, and the Panda's pose
task) it compiles the Monte-Carlo kernel of the ``dof`` benchmark section (legendre,
etdrk4 3 ms, f32, paper_neighbourhood scenarios) twice: with the stacked forms --stacked names
(``dynamics``: RNEA / mass matrix, ``Config(dynamics="stacked")``;
``integrator``: the ETDRK4 coefficients,
``jaxvcs.sim.integrators.STACKED_COEFFICIENTS_MIN_LEAVES`` = 5) and with neither (the
unrolled forms, ``Config(dynamics="unrolled")``), a fresh trace for each (jax.clear_caches,
for the integrator's threshold, read at trace time); then times both in interleaved rounds
(best of each) and prints seconds per scenario-step and the ratio stacked / unrolled.
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.array_form_speed")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizon", type=float, default=0.6, help="s (default 0.6)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--arms", default="puma560,ur5e,panda,panda_pose")
    ap.add_argument("--stacked", default="dynamics,integrator",
                    help="which stacked forms the 'stacked' program has (comma-separated: "
                         "dynamics, integrator); the other program has none")
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp
    import jaxvcs
    from jaxvcs.sim import integrators
    from jaxvcs.sim.params import tree_astype
    from jaxvcs.studies.loaders import load_robot, load_task
    from jaxvcs.studies.montecarlo import pair_metrics
    from jaxvcs.studies.scenarios import sample_scenarios
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cases = dict(puma560=("puma560.urdf", "puma_circle.toml"),
                 ur5e=("ur5e.urdf", "ur5e_circle.toml"),
                 panda=("panda.urdf", "panda_circle.toml"),
                 panda_pose=("panda.urdf", "panda_pose_circle.toml"))
    cfg = jaxvcs.Config(controller="legendre", record="summary", integrator="etdrk4",
                        horizon=args.horizon)
    B = args.batch
    programs = {}
    shipped = integrators.STACKED_COEFFICIENTS_MIN_LEAVES
    which = args.stacked.split(",")
    on = ("stacked" if "dynamics" in which else "unrolled",
          5 if "integrator" in which else 10 ** 6)
    for name in args.arms.split(","):
        rob, task = cases[name]
        robot, motors, q_guess = load_robot(os.path.join(root, "examples", "robots", rob))
        tpl = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float32,
                                  task=load_task(os.path.join(root, "examples", "tasks",
                                                              task)), q_guess=q_guess)
        base = jaxvcs.paper_scenario(robot.n_links, robot.n_dof)
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(
            sample_scenarios("paper_neighbourhood", B, seed=0, base=base), jnp.float32))
        g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
        for form, (dyn, leaves) in (("stacked", on), ("unrolled", ("unrolled", 10 ** 6))):
            integrators.STACKED_COEFFICIENTS_MIN_LEAVES = leaves
            # a new jit per form and no cached traces: the integrator's threshold is read
            # at trace time, and a trace cache (ours or an inner jit's) would hand the
            # second form the first one's program (the dynamics' form is the Config's)
            jax.clear_caches()
            fn = jax.jit(jax.vmap(lambda p, g, s, c=cfg.replace(dynamics=dyn):
                                  pair_metrics(p, g, s, c).cf, in_axes=(None, 0, 0)))
            t0 = time.perf_counter()
            comp = fn.lower(tpl, g, sc).compile()
            ct = time.perf_counter() - t0
            cf = jax.block_until_ready(comp(tpl, g, sc))
            programs[(name, form)] = (comp, (tpl, g, sc), cf, ct)
        integrators.STACKED_COEFFICIENTS_MIN_LEAVES = shipped
    walls = {k: [] for k in programs}
    for _ in range(args.rounds):
        for k, (comp, a, _, _) in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(comp(*a))
            walls[k].append(time.perf_counter() - t0)
    steps = B * cfg.n_steps
    for name in args.arms.split(","):
        s, u = min(walls[(name, "stacked")]), min(walls[(name, "unrolled")])
        cs, cu = programs[(name, "stacked")][2], programs[(name, "unrolled")][2]
        diff = float(jnp.nanmax(jnp.abs(cs - cu) / jnp.abs(cu)))
        print(f"{name:10s} stacked {s / steps * 1e9:7.0f} ns/scenario-step, unrolled "
              f"{u / steps * 1e9:7.0f} ns: ratio {s / u:.3f}; compile "
              f"{programs[(name, 'stacked')][3]:.1f} s vs {programs[(name, 'unrolled')][3]:.1f}"
              f" s; max rel. Cf difference {diff:.1e} ({jax.devices()[0].platform}, B={B})",
              flush=True)


if __name__ == "__main__":
    main()
