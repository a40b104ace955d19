"""What differentiating the README's own loop costs on the Panda (docs/differentiating.md).

    python -m experiments.own_loop_memory [--horizon 2.0] [--dt 2e-3] [--compile]

The README's "Your own control loop" (a task-space PD through jaxvcs.measure /
controller_model / plant_step in a lax.scan) on the Panda's position task
(examples/robots/panda.urdf, examples/tasks/panda_circle.toml; Jhat^+ by
jaxvcs.model.linalg.dpinv), Cf as a function of (kp1, kd). Prints the bytes reverse mode
would store (jaxvcs.core.reverse_memory, from a trace: no compile) for jax.grad plain and
with a checkpointed step in sqrt(N)-step segments; with --compile also the compile
seconds and peak memory of jax.jacfwd and of the checkpointed jax.grad (minutes).
"""

from __future__ import annotations

import argparse
import os
import resource
import time


def build(horizon: float, dt: float, checkpoint: bool):
    import jax
    import jax.numpy as jnp
    import jaxvcs
    from jaxvcs.model.linalg import dpinv
    from jaxvcs.sim.closed_loop import checkpoint_segment
    from jaxvcs.studies.loaders import load_robot, load_task
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    robot, motors, q_guess = load_robot(os.path.join(root, "examples/robots/panda.urdf"))
    task = load_task(os.path.join(root, "examples/tasks/panda_circle.toml"))
    cfg = jaxvcs.Config(horizon=horizon, dt=dt)
    params = jaxvcs.paper_params(cfg, robot=robot, motors=motors, task=task, q_guess=q_guess)
    prep = jaxvcs.prepare(params)
    n = robot.n_dof

    def cf(gains):
        kp1, kd = gains[0], gains[1]
        kp = jaxvcs.Smoothstep(k0=3.0, k1=kp1, T=2.0)

        def body(carry, k):
            plant, v = carry
            t = k * cfg.dt
            m = jaxvcs.measure(params, plant, v, t, cfg, prep=prep)
            model = jaxvcs.controller_model(params, m, prep)
            w = model.xd_dot + kp.evaluate(t) * (model.xd - m.x) + kd * (model.xd_dot - m.x_dot)
            v = model.krhat * (dpinv(model.jhat, 1e-3) @ w)
            plant = jaxvcs.plant_step(params, plant, v, t, cfg, prep)
            return (plant, v), jnp.linalg.norm(model.xd - m.x)

        plant0 = jaxvcs.PlantState(q=params.q0, qd=jnp.zeros(n), ia=jnp.zeros(n))
        ks = jnp.arange(cfg.n_steps)
        carry0 = (plant0, jnp.zeros(n))
        if not checkpoint:
            _, err = jax.lax.scan(body, carry0, ks)
            return err.sum() * cfg.dt
        seg = checkpoint_segment(cfg.n_steps)
        step = jax.checkpoint(body)
        outer = jax.checkpoint(lambda c, kk: jax.lax.scan(step, c, kk))
        _, err = jax.lax.scan(outer, carry0, ks.reshape(-1, seg))
        return err.sum() * cfg.dt
    return cf, jnp.asarray([200.0, 0.2]), cfg


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.own_loop_memory")
    ap.add_argument("--horizon", type=float, default=2.0)
    ap.add_argument("--dt", type=float, default=2e-3)
    ap.add_argument("--compile", action="store_true")
    args = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    from jaxvcs.core.reverse_memory import reverse_mode_bytes
    for ck in (False, True):
        cf, g0, cfg = build(args.horizon, args.dt, ck)
        t0 = time.perf_counter()
        nb = reverse_mode_bytes(cf, g0)
        print(f"grad {'checkpointed' if ck else 'plain':12s}: reverse mode stores "
              f"{nb / 1e6:9.1f} MB ({cfg.n_steps} steps; counted in "
              f"{time.perf_counter() - t0:.1f} s, no compile)", flush=True)
    if args.compile:
        for name, ck, fn in (("jacfwd", False, jax.jacfwd), ("grad checkpointed", True,
                                                               jax.grad)):
            cf, g0, _ = build(args.horizon, args.dt, ck)
            t0 = time.perf_counter()
            comp = jax.jit(fn(cf)).lower(g0).compile()
            ct = time.perf_counter() - t0
            jax.block_until_ready(comp(g0))
            print(f"{name:18s}: lower+compile {ct:.1f} s, peak RSS so far "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB",
                  flush=True)


if __name__ == "__main__":
    main()
