"""One compile measurement of one program, in this (fresh) process: the worker of the
benchmark section ``compile_scaling`` (``python -m experiments.benchmark --sections
compile_scaling``), which starts one process per measurement so that no program finds
another's traces, caches or memory.

    python -m experiments.compile_scaling --arm panda --space pose --program jacfwd

Programs, all of the built-in ``jaxvcs.cost`` (float64, ``Config(controller="legendre",
integrator="etdrk4", dt=3e-3)``, 1.2 s unless --horizon, ``Config.dynamics`` from
--dynamics: auto by default, the link-stacked form on the 6- and 7-joint arms) as
functions of every gain of the controller (a flat vector):

* ``forward``: Cf;
* ``jacfwd``: ``jax.jacfwd`` of Cf;
* ``grad``: ``jax.grad`` of Cf with two-level checkpointing
  (``checkpoint_segment(n_steps)``, :func:`jaxvcs.sim.closed_loop.checkpoint_segment`),
  as a user writes it: ``jaxvcs.cost`` takes the gradient of a few gains by forward mode
  (:mod:`jaxvcs.core.forward_rule`);
* ``grad_reverse``: the same with ``forward_max=0``: checkpointed reverse mode itself
  (what ``grad`` was before the forward rule).

It prints one JSON line: trace + lower seconds (``jax.jit(f).lower``), XLA compile seconds
(``.compile()``), the StableHLO op count of the lowered text, the run time of the compiled
program (best of 3 after one warm-up call), the process's peak resident memory
(``resource.getrusage``, MB) and the platform that ran it. XLA's persistent compile
cache is off (``JAXVCS_COMPILE_CACHE=off`` and no jax cache dir): every figure is a cold
compile.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import time

ARMS = {  # arm -> (robot spec, {space: task file or None for the paper's circle})
    "scara": ("scara", {"position": None}),
    "puma560": ("examples/robots/puma560.urdf", {"position": "examples/tasks/puma_circle.toml"}),
    "ur5e": ("examples/robots/ur5e.urdf", {"position": "examples/tasks/ur5e_circle.toml",
                                           "pose": "examples/tasks/ur5e_pose_circle.toml"}),
    "panda": ("examples/robots/panda.urdf", {"position": "examples/tasks/panda_circle.toml",
                                             "pose": "examples/tasks/panda_pose_circle.toml"}),
}
PROGRAMS = ("forward", "jacfwd", "grad", "grad_reverse")
# the benchmark section's own (grad_reverse of a 7-joint arm runs past its time limit;
# ask for it with --compile-cases)
BENCHMARK_PROGRAMS = ("forward", "jacfwd", "grad")
_OP = re.compile(r"=\s*\"?(stablehlo|chlo|mhlo)\.[a-z_]+|^\s*(stablehlo|chlo)\.[a-z_]+",
                 re.MULTILINE)


def hlo_ops(text: str) -> int:
    """Number of StableHLO / CHLO operations in a lowered module's text."""
    return len(_OP.findall(text))


def program(arm: str, space: str, kind: str, horizon: float, dynamics: str = "auto"):
    """(function of the flat gain vector, its argument) for one measurement; dynamics:
    Config.dynamics."""
    import jax
    import jax.numpy as jnp
    import jaxvcs
    from jaxvcs.core.forward_rule import MAX_FORWARD_SCALARS
    from jaxvcs.core.named import leaf_names, named_leaves, replace_named
    from jaxvcs.sim.closed_loop import checkpoint_segment
    from jaxvcs.studies.loaders import load_robot, load_task

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec, tasks = ARMS[arm]
    task = tasks[space]
    robot, motors, q_guess = load_robot(spec if spec == "scara" else os.path.join(root, spec))
    cfg = jaxvcs.Config(controller="legendre", integrator="etdrk4", dt=3e-3, horizon=horizon,
                        record="summary", dynamics=dynamics)
    kw = {} if task is None else dict(task=load_task(os.path.join(root, task)),
                                      q_guess=q_guess)
    tpl = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float64, **kw)
    names = leaf_names(tpl.gains)
    leaves = named_leaves(tpl.gains)
    g0 = jnp.stack([jnp.asarray(leaves[f], jnp.float64) for f in names])
    segment = checkpoint_segment(cfg.n_steps) if kind.startswith("grad") else None
    forward_max = 0 if kind == "grad_reverse" else MAX_FORWARD_SCALARS

    def cost(gv):
        p = tpl._replace(gains=replace_named(tpl.gains, dict(zip(names, gv))))
        return jaxvcs.cost(p, cfg, segment, forward_max=forward_max)

    fn = dict(forward=cost, jacfwd=jax.jacfwd(cost), grad=jax.grad(cost),
              grad_reverse=jax.grad(cost))[kind]
    return fn, g0, dict(n_dof=robot.n_dof, n_steps=cfg.n_steps, n_gains=int(g0.shape[0]),
                        segment=segment, dynamics=dynamics)


def measure(arm: str, space: str, kind: str, horizon: float,
            compiler_options: dict | None = None, dynamics: str = "auto") -> dict:
    """The figures of one program; compiler_options: XLA options of its compile only
    (``Lowered.compile(compiler_options=...)``, e.g. ``xla_cpu_use_fusion_emitters``);
    dynamics: Config.dynamics."""
    import jax
    jax.config.update("jax_enable_x64", True)
    fn, arg, info = program(arm, space, kind, horizon, dynamics)
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(arg)
    t_lower = time.perf_counter() - t0
    text = lowered.as_text()
    lapack = sorted({t for t in re.findall(r'custom_call\s*@([\w$.\-]+)', text)
                     if "lapack" in t.lower()})
    t0 = time.perf_counter()
    comp = lowered.compile(compiler_options=compiler_options or None)
    t_compile = time.perf_counter() - t0
    out = jax.block_until_ready(comp(arg))
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(comp(arg))
        runs.append(time.perf_counter() - t0)
    import numpy as np
    from experiments.devices import device_record
    device = device_record()
    return dict(arm=arm, space=space, program=kind, horizon=horizon, **info,
                lower_s=t_lower, compile_s=t_compile, hlo_ops=hlo_ops(text),
                run_s=min(runs), peak_rss_mb=resource.getrusage(
                    resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                finite=bool(np.all(np.isfinite(np.asarray(out)))), lapack_calls=lapack,
                platform=device["platform"], device_kind=device["device_kind"],
                xla_flags=os.environ.get("XLA_FLAGS", ""),
                compiler_options=dict(compiler_options or {}), value=_head(out))


def _head(out) -> list:
    """The first entries of a program's output (to compare two compiles of one program)."""
    import numpy as np
    return [float(v) for v in np.ravel(np.asarray(out))[:4]]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.compile_scaling",
                                 description="One compile measurement (one JSON line).")
    ap.add_argument("--arm", choices=sorted(ARMS), required=True)
    ap.add_argument("--space", choices=("position", "pose"), default="position")
    ap.add_argument("--program", choices=PROGRAMS, required=True)
    ap.add_argument("--horizon", type=float, default=1.2, help="s (default 1.2)")
    ap.add_argument("--xla-option", action="append", default=[], metavar="KEY=VALUE",
                    help="an XLA option of this program's compile only, e.g. "
                         "xla_cpu_use_fusion_emitters=false (repeatable)")
    ap.add_argument("--mof", action="store_true",
                    help="multi-output fusion on, as the commands run "
                         "(jaxvcs.jobs.xla_flags.use_multi_output_fusion)")
    from jaxvcs.model.dynamics import DYNAMICS_FORMS
    ap.add_argument("--dynamics", choices=DYNAMICS_FORMS, default="auto",
                    help="Config.dynamics: the form RNEA and the mass matrix are traced in "
                         "(auto, the default: link-stacked on chains of 5 links or more)")
    ap.add_argument("--stacked", dest="dynamics", action="store_const", const="stacked",
                    help="the same as --dynamics stacked")
    args = ap.parse_args(argv)
    if args.mof:
        from jaxvcs.jobs.xla_flags import use_multi_output_fusion
        use_multi_output_fusion()
    options = {}
    for item in args.xla_option:
        key, _, value = item.partition("=")
        options[key] = {"true": True, "false": False}.get(value.lower(), value)
    if args.space not in ARMS[args.arm][1]:
        raise SystemExit(f"compile_scaling: error: --arm {args.arm} has no shipped "
                         f"{args.space} task (has: {', '.join(ARMS[args.arm][1])})")
    print(json.dumps(measure(args.arm, args.space, args.program, args.horizon, options,
                             args.dynamics)), flush=True)


if __name__ == "__main__":
    main()
