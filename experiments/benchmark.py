"""Benchmark suite: speed of the closed loop against the targets of issue 6, accuracy first.

    python -m experiments.benchmark [--quick] [--no-mof] [--devices N] [--out FILE | --publish]

In one run, on this machine:

* a single 6 s rollout (float64, the paper's Legendre and conventional cases): run time;
* batched Monte-Carlo throughput (``jit(vmap(rollout))``, the kernel of
  :func:`jaxvcs.studies.montecarlo.run_batch`) for B = 1, 64, 1024 robustness scenarios in float32
  and float64 (on a GPU also 4096, 16384 and 65536; ``--batch-sizes`` to choose:
  :mod:`experiments.devices`): scenario-runs/s and scenario-steps/s;
* the compile time of each program;
* the gradient of the batch-mean Cf with respect to all gains (``jax.jacfwd``, and reverse
  mode with two-level checkpointing): run time as a ratio to the forward pass of the same
  batch, XLA's temporary-buffer size and the process's peak resident memory while it runs,
  at two horizons (memory independent of the horizon or not);
* the NumPy/SciPy baseline (:mod:`experiments.scipy_baseline`, LSODA rtol 1e-6) on the
  paper's cases: its time per scenario and its Cf against jaxvcs (must agree to 1e-4);
* for every timed configuration its Cf error against a converged reference (RK4, float64,
  a quarter of the step; each Monte-Carlo size on its first 64 scenarios): only
  configurations within 0.1 % count.

Times are CPU seconds of this process (``time.process_time``) and wall seconds, the best
of ``--repeat`` runs (the machine is shared: wall includes other users' load). It writes
``results/benchmark.json`` atomically and prints a table with each target met or its
shortfall.

``--no-mof``: by default the XLA:CPU multi-output fusion pass is switched on for this
process (:func:`jaxvcs.jobs.xla_flags.use_multi_output_fusion`, i.e. ``XLA_FLAGS=
--xla_backend_extra_options=xla_cpu_use_multi_output_fusion`` before JAX starts; it
cannot be set per program): it lets one kernel compute the shared
subexpressions of many outputs, the remedy for the scalar-form closed loop's duplicated
work (experiments/PERFORMANCE.md). ``--devices N`` splits each batch over N host devices
(``--xla_force_host_platform_device_count``), one per core.

It runs on JAX's default backend: a GPU where JAX sees one, else the CPU. The results,
each section's provenance and each batch row name the device that gave the figures
(:func:`experiments.devices.device_record`).
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

CONVERGED_FRACTION = 4          # reference step = default step / this
ACCURACY_LIMIT = 1e-3           # 0.1 %
SCIPY_AGREEMENT = 1e-4
GRAD_BATCH = 64                 # gradient target rows at B = 64 and (full run) 256
GRAD_BATCH_LARGE = 256          # jaxvcs tune's default --train
MEMORY_GROWTH_LIMIT = 1.10      # "independent of the horizon": < 10 % more at 2x horizon
SECTIONS = ("stiff", "cli", "tune_compile", "conventional",   # issue 13 (--sections)
            "dof", "tune_panda",                                # issue 22
            "plugin_speed",                                     # issue 21
            "drive_train",                                      # issue 23
            "sensitivity",                                      # issue 31
            "compile_scaling",                                  # issue 28
            "startup")                                          # issue 28
TARGETS = dict(batch_wall_s=5.0, runs_per_s=200.0, scipy_speedup=300.0, single_s=0.1,
               grad_ratio=4.0, compile_forward_s=10.0, compile_grad_s=20.0)


def _set_xla_flags(mof: bool, devices: int) -> None:
    if mof:
        from jaxvcs.jobs.xla_flags import use_multi_output_fusion
        use_multi_output_fusion()
    flags = os.environ.get("XLA_FLAGS", "")
    if devices > 1 and "xla_force_host_platform_device_count" not in flags:
        flags += f" --xla_force_host_platform_device_count={devices}"
    os.environ["XLA_FLAGS"] = flags.strip()


class PeakRSS:
    """Peak resident memory of this process while the block runs, sampled every 5 ms."""

    def __enter__(self):
        self.base = self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())

    def _sample(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, self._rss())

    @staticmethod
    def _rss() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    @property
    def delta_mb(self) -> float:
        return (self.peak - self.base) / 1e6


def main(argv=None):
    from jaxvcs.jobs.run_folder import add_script_options, script_output  # JAX flags set below
    ap = argparse.ArgumentParser(
        prog="python -m experiments.benchmark",
        description="Time single rollouts, batches, gradients, compile times and the SciPy "
                    "baseline on this machine; check every Cf against a converged reference.")
    ap.add_argument("--quick", action="store_true", help="fewer repeats and cases (~2 min)")
    ap.add_argument("--no-mof", action="store_true", help="XLA's default CPU fusion")
    ap.add_argument("--devices", type=int, default=None,
                    help="host devices to shard the batches over (default: the cores this "
                         "process may use; batches also run on one device)")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per config")
    ap.add_argument("--batch-sizes", default=None, metavar="LIST",
                    help="the Monte-Carlo batch sizes to time (comma-separated, at most "
                         "65536; default 1,64,1024 on a CPU, up to 65536 on a GPU)")
    add_script_options(ap, "benchmark", "benchmark.json")
    ap.add_argument("--sections", default=None, metavar="LIST",
                    help="run only these of the sections (comma-separated: "
                         f"{','.join(SECTIONS)}) and add them to --out, keeping its other "
                         "entries")
    ap.add_argument("--compile-cases", default=None, metavar="LIST",
                    help="compile_scaling: only these ARM:SPACE:PROGRAM (comma-separated, "
                         "e.g. scara:position:forward,panda:pose:jacfwd; default all)")
    ap.add_argument("--compile-timeout", type=float, default=1800.0, metavar="S",
                    help="compile_scaling: seconds one measurement may take (default 1800; "
                         "one past it is recorded as such)")
    ap.add_argument("--compile-label", default="after", metavar="NAME",
                    help="compile_scaling: the key of this run's rows (e.g. before / after: "
                         "rows under other labels in --out are kept)")
    ap.add_argument("--table", metavar="JSON", default=None,
                    help="only print the table of a finished run's JSON (and refresh its "
                         "table entry), running nothing")
    args = ap.parse_args(argv)
    if args.batch_sizes is not None:
        from experiments.devices import batch_sizes
        try:
            batch_sizes("cpu", given=args.batch_sizes)
        except ValueError as e:
            ap.error(str(e))
    if args.table:
        import json
        from jaxvcs.jobs.io import atomic_write_json
        with open(args.table) as f:
            results = json.load(f)
        bench = _Bench.__new__(_Bench)
        bench.results = results
        bench.summarize()
        atomic_write_json(args.table, results)
        return
    args.out = script_output(args, "benchmark", "benchmark.json")
    if args.devices is None:
        args.devices = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
            else (os.cpu_count() or 1)
    _set_xla_flags(not args.no_mof, args.devices)

    import jax
    jax.config.update("jax_enable_x64", True)
    bench = _Bench(args)
    if args.sections:
        bench.run_sections([s.strip() for s in args.sections.split(",") if s.strip()])
    else:
        bench.run()


class _Bench:
    def __init__(self, args):
        import jax
        from experiments.devices import device_record
        self.args = args
        self.quick = args.quick
        self.repeat = args.repeat or (2 if args.quick else 3)
        self.device = device_record()
        self.results: dict = dict(targets=TARGETS, quick=self.quick, mof=not args.no_mof,
                                  devices=len(jax.devices()), device=self.device,
                                  xla_flags=os.environ["XLA_FLAGS"])
        self.t_start = time.perf_counter()

    # ------------------------------------------------------------------ helpers
    def log(self, msg):
        print(f"[{time.perf_counter() - self.t_start:6.1f}s] {msg}", flush=True)

    def compile(self, fn, *a):
        c0, w0 = time.process_time(), time.perf_counter()
        comp = fn.lower(*a).compile()
        return comp, dict(cpu=time.process_time() - c0, wall=time.perf_counter() - w0)

    def timed(self, comp, *a, repeat=None):
        import jax
        out = jax.block_until_ready(comp(*a))   # warm-up (first-call allocations)
        cpu, wall = [], []
        for _ in range(repeat or self.repeat):
            c0, w0 = time.process_time(), time.perf_counter()
            out = jax.block_until_ready(comp(*a))
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
        return out, dict(cpu=min(cpu), wall=min(wall), cpu_median=statistics.median(cpu),
                         wall_median=statistics.median(wall))

    # ------------------------------------------------------------------ sections
    def run_sections(self, names):
        """Only the named issue-13 sections, merged into the existing --out file."""
        import json
        from jaxvcs.jobs.io import atomic_write_json, provenance
        unknown = set(names) - set(SECTIONS)
        if unknown:
            raise SystemExit(f"--sections: unknown {sorted(unknown)}; known {SECTIONS}")
        for name in names:
            getattr(self, name)()
        old = {}
        if os.path.exists(self.args.out):   # read now: another --sections run may have written
            with open(self.args.out) as f:
                old = json.load(f)
        merged = dict(old)
        for name in names:
            merged[name] = self.results[name]
            merged[name]["provenance"] = provenance(
                command=f"python -m experiments.benchmark --sections {','.join(names)}",
                seconds=time.perf_counter() - self.t_start, device=self.device)
        atomic_write_json(self.args.out, merged)
        self.log(f"wrote {self.args.out} ({', '.join(names)})")

    def stiff(self):
        """The exponential integrator: the largest step holding 0.1 % (float64, paper
        cases + 256 small-L robustness scenarios, experiments/stiff_step.py) and its
        B = 1024 float32 throughput on every device against RK4 at 1 ms, same run."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios
        from experiments.stiff_step import accuracy

        self.log("exponential integrator vs RK4 (B = 1024 robustness, f32, all devices)")
        n_dev = len(jax.devices())
        B = 1024
        all_sc = sample_scenarios("robustness", B, seed=0)
        rk = jaxvcs.Config(controller="legendre", record="summary")
        ex = rk.replace(integrator="etdrk4", dt=None)
        n_ref = 64
        tpl64 = jaxvcs.paper_params(rk, dtype=jnp.float64)
        sc_ref = jax.tree_util.tree_map(lambda x: jnp.asarray(x[:n_ref]), all_sc)
        g_ref = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_ref,)), tpl64.gains)
        ref = np.asarray(self._batch_fn(rk.replace(dt=rk.dt / CONVERGED_FRACTION), 1)(
            tpl64, g_ref, sc_ref))
        tpl = jaxvcs.paper_params(rk, dtype=jnp.float32)
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(all_sc, jnp.float32))
        g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
        rows = []
        for cfg in (rk, ex):
            comp, ct = self.compile(self._batch_fn(cfg, n_dev), tpl, g, sc)
            cf, rt = self.timed(comp, tpl, g, sc)
            cf = np.asarray(cf, float)
            err = float(np.max(np.abs(cf[:n_ref] / ref - 1)))
            rows.append(dict(integrator=cfg.integrator, dt=cfg.dt, n_steps=cfg.n_steps,
                             batch=B, devices=n_dev, compile=ct, run=rt,
                             runs_per_s=B / rt["wall"], cf_max_error=err))
            self.log(f"  {cfg.integrator:7s} dt = {cfg.dt:g} s: {rt['wall']:.3f} wall-s "
                     f"({B / rt['wall']:.0f} runs/s), compile {ct['wall']:.1f} s, max Cf "
                     f"error {err:.1e} (first {n_ref} vs RK4 f64 at dt/4)")
        speedup = rows[0]["run"]["wall"] / rows[1]["run"]["wall"]
        self.log(f"  etdrk4 / rk4 speed-up {speedup:.2f}x")
        self.log("  accuracy sweep (float64) at 3 and 4 ms")
        acc = accuracy([3e-3, 4e-3], 256, log=lambda m: self.log("  " + m.strip()))
        for r in acc["rows"]:
            for v in r["sets"].values():
                v.pop("errors", None)
        self.results["stiff"] = dict(throughput=rows, speedup_vs_rk4=speedup, accuracy=acc)

    def drive_train(self):
        """Issue 23: the batch cost of the drive train. The same B = 1024 float32
        scenarios (the ``friction`` preset: smoothed Stribeck friction up to the Puma-like
        level and a 10-30 A current limit), Legendre controller on its montecarlo grid
        (etdrk4 3 ms, 6 s), every device, with Config.drive_train off (the paper's motor:
        the friction fields are ignored), with ('stribeck', 'current_limit') and with
        ('lugre', 'current_limit') (sigma0 = 20 N m/rad); best of the repeats,
        interleaved. Goal: friction + current limit <= 1.3 x off."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.studies.montecarlo import auto_grid
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios

        self.log("drive train: batch cost with friction + current limit on vs off")
        n_dev = len(jax.devices())
        B = 1024
        all_sc = sample_scenarios("friction", B, seed=0)
        all_sc = all_sc._replace(lugre_stiffness=np.full_like(all_sc.lugre_stiffness, 20.0),
                                 lugre_damping=np.full_like(all_sc.lugre_damping, 0.01))
        base = jaxvcs.Config(controller="legendre", record="summary",
                             **auto_grid("legendre", 6.0))
        cfgs = {"off": base, "stribeck+current_limit": base.replace(
                    drive_train=("stribeck", "current_limit")),
                "lugre+current_limit": base.replace(drive_train=("lugre", "current_limit"))}
        tpl = jaxvcs.paper_params(base, dtype=jnp.float32)
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(all_sc, jnp.float32))
        g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
        comps, walls, compile_s, cf = {}, {k: [] for k in cfgs}, {}, {}
        for k, cfg in cfgs.items():
            comps[k], compile_s[k] = self.compile(self._batch_fn(cfg, n_dev), tpl, g, sc)
            cf[k] = np.asarray(jax.block_until_ready(comps[k](tpl, g, sc)), float)
        for _ in range(self.repeat):      # interleaved: the machine's load hits all alike
            for k in cfgs:
                w0 = time.perf_counter()
                jax.block_until_ready(comps[k](tpl, g, sc))
                walls[k].append(time.perf_counter() - w0)
        rows = {}
        for k, cfg in cfgs.items():
            best = min(walls[k])
            rows[k] = dict(drive_train=list(cfg.drive_train), integrator=cfg.integrator,
                           dt=cfg.dt, batch=B, devices=n_dev, compile=compile_s[k],
                           wall_s=best, walls=walls[k], runs_per_s=B / best,
                           ratio_vs_off=best / min(walls["off"]),
                           cf_mean=float(np.nanmean(cf[k])),
                           failed=int(np.sum(~np.isfinite(cf[k]))))
            self.log(f"  {k:24s} {best:.3f} wall-s ({B / best:.0f} runs/s), "
                     f"{rows[k]['ratio_vs_off']:.2f} x off, compile "
                     f"{compile_s[k]['wall']:.1f} s, Cf mean {rows[k]['cf_mean']:.5f}")
        self.results["drive_train"] = dict(rows=rows, goal_ratio=1.3)

    def sensitivity(self):
        """Issue 31: the cost of ``jaxvcs montecarlo --sensitivity``. The paper's
        robustness preset (the default scenarios), B = 256 float32, Legendre controller on
        its montecarlo grid at 1 s, every device: the plain study (run_batch) and the same
        scenarios' dCf/dtheta for every drawn parameter (run_sensitivity, forward and
        reverse mode), best of the repeats, interleaved. The command with --sensitivity
        runs both, so its cost is (plain + sensitivity) / plain. Goal: <= 3x."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.studies import montecarlo as mc
        from jaxvcs.studies import sensitivity as sens
        from jaxvcs.studies.scenarios import sample_scenarios

        B, horizon = 256, 1.0
        self.log(f"sensitivity: B = {B} robustness, {horizon:g} s, float32, plain study vs "
                 "+ dCf/dtheta")
        n_dev = len(jax.devices())
        sc = sample_scenarios("robustness", B, seed=0)
        cfg = jaxvcs.Config(controller="legendre", horizon=horizon, record="summary",
                            **mc.auto_grid("legendre", horizon))
        tpl = jaxvcs.paper_params(cfg, dtype=jnp.float32)
        runs = {"plain": lambda: mc.run_batch(tpl, sc, cfg, B)}
        for mode in sens.MODES:
            runs[mode] = lambda mode=mode: sens.run_sensitivity(tpl, sc, cfg, B, mode=mode)
        compile_s, walls, out = {}, {k: [] for k in runs}, {}
        for k, fn in runs.items():       # first call: compiles (timed apart)
            out[k] = fn()
            compile_s[k] = out[k].timing["compile_s"]
        for _ in range(self.repeat):      # interleaved: the machine's load hits all alike
            for k, fn in runs.items():
                walls[k].append(fn().timing["run_s"])
        best = {k: min(v) for k, v in walls.items()}
        rows = {}
        for k in runs:
            rows[k] = dict(batch=B, horizon=horizon, devices=n_dev, compile_s=compile_s[k],
                           run_s=best[k], walls=walls[k],
                           study_ratio=(best[k] + (best["plain"] if k != "plain" else 0))
                           / best["plain"])
            self.log(f"  {k:8s} run {best[k]:.3f} s, compile {compile_s[k]:.1f} s, study "
                     f"with it {rows[k]['study_ratio']:.2f} x plain")
        a, b = out["forward"].dcf, out["reverse"].dcf
        agree = float(np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(a)))
        self.log(f"  forward vs reverse dCf/dtheta: max difference {agree:.1e} of the "
                 "largest")
        self.results["sensitivity"] = dict(
            rows=rows, goal_ratio=3.0, modes_agree=agree,
            parameters=[p.name for p in out["forward"].parameters])

    def _command(self, argv, env):
        """Wall time of a jaxvcs command in a fresh process, and its stderr."""
        import subprocess
        import sys
        w0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "jaxvcs", *argv], capture_output=True,
                           text=True, env=env, timeout=1800)
        wall = time.perf_counter() - w0
        if r.returncode != 0:
            raise RuntimeError(f"jaxvcs {' '.join(argv)} failed: {r.stderr[-2000:]}")
        return wall, r.stderr

    def cli(self):
        """``jaxvcs montecarlo`` as users run it: whole-process time at n = 1024 and
        3072 (defaults; compile cache warm), marginal cost per scenario, second-run
        compile time, a --compare conventional run, the conventional controller alone
        on its montecarlo grid and on RK4 0.5 ms (its previous default), and SciPy LSODA
        timed here."""
        import json
        import tempfile
        import jax
        from experiments import scipy_baseline as sb

        self.log("jaxvcs montecarlo in fresh processes (defaults)")
        tmp = tempfile.mkdtemp(prefix="jaxvcs-bench-")
        env = dict(os.environ, JAXVCS_COMPILE_CACHE=os.path.join(tmp, "cache"),
                   PYTHONPATH=os.getcwd())
        env.pop("XLA_FLAGS", None)       # the command sets its own, as for a user

        def run(n, tag, extra=()):
            out = os.path.join(tmp, f"{tag}.json")
            wall, err = self._command(["montecarlo", "--n", str(n), "--no-figure",
                                       "--no-resume", "--out", out, *extra], env)
            with open(out) as f:
                body = json.load(f)
            t = {k: v["timing"] for k, v in body["controllers"].items()}
            self.log(f"  n = {n:5d} {tag:12s} {wall:6.1f} s whole process; " + "; ".join(
                f"{k}: compile {v['compile_s']:.2f} s, {v['scenarios_per_s']:.0f} "
                f"scenarios/s, chunk {v['chunk_size']}" for k, v in t.items()))
            return dict(n=n, wall_s=wall, timing=t, stderr_tail=err[-600:],
                        integrators={k: v["config"]["integrator"]
                                     for k, v in body["controllers"].items()},
                        dt={k: v["config"]["dt"] for k, v in body["controllers"].items()})

        cold = run(1024, "first")
        warm = run(1024, "second")
        big = run(3072, "n3072")
        marginal = (big["wall_s"] - warm["wall_s"]) / 2048
        run(1024, "rk4_warmup", ("--integrator", "rk4"))   # its compile, not timed
        rk_1024 = run(1024, "rk4", ("--integrator", "rk4"))
        rk_3072 = run(3072, "rk4_3072", ("--integrator", "rk4"))
        marginal_rk = (rk_3072["wall_s"] - rk_1024["wall_s"]) / 2048
        compare_first = run(512, "compare", ("--compare", "conventional"))
        compare = run(512, "compare2", ("--compare", "conventional"))
        # the conventional controller alone: its montecarlo grid (auto: RK4 0.5 ms to
        # 0.5 s, then etdrk4 3 ms) against its previous default, RK4 0.5 ms throughout
        # (marginal cost per scenario, whole process: n = 3072 minus n = 1024, each the
        # best of three rounds that interleave the two grids, so that a slow spell of
        # this shared machine hits both)
        grids = dict(auto=("--controller", "conventional"),
                     rk4=("--controller", "conventional", "--integrator", "rk4"))
        for tag, extra in grids.items():
            run(1024, f"conventional_{tag}_warmup", extra)
        walls = {(tag, n): [] for tag in grids for n in (1024, 3072)}
        conv_runs = {}
        for r in range(3):
            for tag, extra in grids.items():
                for n in (1024, 3072):
                    res = run(n, f"conventional_{tag}_{n}_{r}", extra)
                    walls[(tag, n)].append(res["wall_s"])
                    conv_runs[f"{tag}_{n}_{r}"] = res
        conv_marginal = {tag: (min(walls[(tag, 3072)]) - min(walls[(tag, 1024)])) / 2048
                         for tag in grids}
        conv_speed = {k: 1.0 / v for k, v in conv_marginal.items()}
        c0, w0 = time.process_time(), time.perf_counter()
        sb.simulate("legendre")
        scipy_wall = time.perf_counter() - w0
        scipy_cpu = time.process_time() - c0
        self.log(f"  SciPy LSODA, paper Legendre case: {scipy_wall:.2f} wall-s")
        self.log(f"  marginal per scenario: {1e3 * marginal:.3f} ms (etdrk4 default), "
                 f"{1e3 * marginal_rk:.3f} ms (rk4 1 ms); vs SciPy {scipy_wall / marginal:.0f}x "
                 f"and {scipy_wall / marginal_rk:.0f}x")
        leg, conv = (compare["timing"][k]["scenarios_per_s"] for k in ("legendre", "conventional"))
        self.log(f"  --compare conventional: legendre {leg:.0f}, conventional {conv:.0f} "
                 f"scenarios/s")
        self.log(f"  conventional alone, marginal per scenario: auto grid "
                 f"{1e3 * conv_marginal['auto']:.3f} ms, RK4 0.5 ms "
                 f"{1e3 * conv_marginal['rk4']:.3f} ms "
                 f"({conv_speed['auto'] / conv_speed['rk4']:.2f}x); whole process at "
                 f"n = 3072 (best of 3) {min(walls[('auto', 3072)]):.1f} s against "
                 f"{min(walls[('rk4', 3072)]):.1f} s")
        self.results["cli"] = dict(
            devices=len(jax.devices()), runs=dict(first=cold, second=warm, n3072=big,
                                                 rk4_1024=rk_1024, rk4_3072=rk_3072,
                                                 compare_first=compare_first,
                                                 compare_second=compare,
                                                 **{f"conventional_{k}": v
                                                    for k, v in conv_runs.items()}),
            conventional_walls_s={f"{tag}_{n}": v for (tag, n), v in walls.items()},
            conventional_marginal_s_per_scenario=conv_marginal,
            conventional_auto_vs_rk4=conv_speed["auto"] / conv_speed["rk4"],
            marginal_s_per_scenario=marginal, marginal_rk4_s_per_scenario=marginal_rk,
            scipy_wall_s=scipy_wall, scipy_cpu_s=scipy_cpu,
            ratio_to_scipy=scipy_wall / marginal, ratio_to_scipy_rk4=scipy_wall / marginal_rk,
            second_run_compile_s={k: v["compile_s"] for k, v in warm["timing"].items()},
            second_run_compile_compare_s={k: v["compile_s"]
                                          for k, v in compare["timing"].items()},
            first_run_compile_s={k: v["compile_s"] for k, v in cold["timing"].items()},
            compare_scenarios_per_s=dict(legendre=leg, conventional=conv))

    def conventional(self):
        """The conventional controller's cost split, in-process, same run, B = 1024
        robustness scenarios, f32, all devices: its default (RK4 at 0.5 ms, 30
        fixed-point iterations of the dIa/dt loop), the same step with the loop solved
        directly (Config.ia_dot_solver = "direct") and with one fixed-point iteration
        (what the loop costs: the rest of the step is the same), etdrk4 at 3 ms with the
        direct solve (the largest step holding 0.1 % on Simulation 1, not on the
        robustness scenarios: experiments/stiff_step.py --controller conventional; not a
        default), the graded grid montecarlo uses for it (RK4 0.5 ms for the first
        0.5 s, then etdrk4 at 3 ms: Conventional.montecarlo_steps), and the Legendre
        controller at its montecarlo default (etdrk4, 3 ms). Cf of the first 64 against
        a quarter of the default step, f64, direct solve."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.studies.montecarlo import auto_grid
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios

        self.log("conventional controller: cost of the dIa/dt loop, direct solve, etdrk4 "
                 "(B = 1024)")
        n_dev = len(jax.devices())
        B, n_ref = 1024, 64
        all_sc = sample_scenarios("robustness", B, seed=0)
        default = jaxvcs.Config(controller="conventional", record="summary")
        direct = dict(ia_dot_solver="direct", ia_dot_iterations=None)
        configs = dict(default=default, default_step_direct=default.replace(**direct),
                       default_step_one_iteration=default.replace(ia_dot_iterations=1),
                       etdrk4_3ms_direct=default.replace(integrator="etdrk4", dt=3e-3,
                                                         **direct),
                       graded_montecarlo_default=default.replace(**auto_grid(
                           default.controller, default.horizon)),
                       legendre_montecarlo_default=jaxvcs.Config(
                           controller="legendre", record="summary", integrator="etdrk4"))
        sc_ref = jax.tree_util.tree_map(lambda x: jnp.asarray(x[:n_ref]), all_sc)
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(all_sc, jnp.float32))
        refs, rows, compiled = {}, {}, {}
        for name, cfg in configs.items():
            ctrl = cfg.controller
            if ctrl not in refs:
                base = jaxvcs.Config(controller=ctrl, record="summary")
                ref_cfg = base.replace(dt=base.dt / 4, **(direct if ctrl == "conventional"
                                                          else {}))
                tpl64 = jaxvcs.paper_params(ref_cfg, dtype=jnp.float64)
                g_ref = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_ref,)),
                                               tpl64.gains)
                refs[ctrl] = np.asarray(self._batch_fn(ref_cfg, 1)(tpl64, g_ref, sc_ref))
            tpl = jaxvcs.paper_params(cfg, dtype=jnp.float32)
            g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
            comp, ct = self.compile(self._batch_fn(cfg, n_dev), tpl, g, sc)
            cf = np.asarray(jax.block_until_ready(comp(tpl, g, sc)), float)
            compiled[name] = (comp, tpl, g)
            rows[name] = dict(controller=ctrl, integrator=cfg.integrator, dt=cfg.dt,
                              ia_dot_solver=cfg.ia_dot_solver,
                              ia_dot_iterations=cfg.ia_dot_iterations, batch=B,
                              devices=n_dev, compile=ct,
                              cf_max_error=float(np.max(np.abs(cf[:n_ref] / refs[ctrl] - 1))))
        # timed in interleaved rounds, best of each: on a shared machine a slow spell
        # then hits every configuration, not the one that happened to run in it
        walls = {name: [] for name in configs}
        for _ in range(self.repeat):
            for name, (comp, tpl, g) in compiled.items():
                w0 = time.perf_counter()
                jax.block_until_ready(comp(tpl, g, sc))
                walls[name].append(time.perf_counter() - w0)
        for name, cfg in configs.items():
            rt = dict(wall=min(walls[name]), wall_median=statistics.median(walls[name]))
            rows[name].update(run=rt, runs_per_s=B / rt["wall"])
            self.log(f"  {name:28s} {cfg.integrator:6s} dt = {cfg.dt:g} s: {rt['wall']:.3f} "
                     f"wall-s ({B / rt['wall']:.0f} runs/s), max Cf error "
                     f"{rows[name]['cf_max_error']:.1e}")
        w = {k: v["run"]["wall"] for k, v in rows.items()}
        ratios = dict(direct_vs_fixed_point=w["default"] / w["default_step_direct"],
                      loop_share_of_step=1 - w["default_step_one_iteration"] / w["default"],
                      etdrk4_3ms_vs_default=w["default"] / w["etdrk4_3ms_direct"],
                      graded_vs_default=w["default"] / w["graded_montecarlo_default"],
                      legendre_vs_default=w["default"] / w["legendre_montecarlo_default"])
        self.log("  " + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
        self.results["conventional"] = dict(rows=rows, ratios=ratios)

    def dof(self):
        """Cost of a batch as the joint count grows (issue 22): the Legendre controller at
        its montecarlo default (etdrk4, 3 ms, 6 s), B = 256 paper_neighbourhood scenarios,
        f32, all devices, each robot on its own task: the SCARA (3 DOF, DH), the SCARA
        written with general joint frames (3, the frames' own cost), the Puma 560 as DH
        and from its URDF (6), the UR5e (6, URDF) and the Panda (7, URDF). Seconds per
        scenario-step, timed in interleaved rounds (best of each), ratios to the SCARA."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.studies.loaders import load_robot, load_task
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.model.robot import as_joint_frames
        from jaxvcs.studies.scenarios import sample_scenarios

        self.log("cost per scenario-step against the joint count (B = 256, f32)")
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        rob = lambda f: os.path.join(root, "examples", "robots", f)
        tsk = lambda f: os.path.join(root, "examples", "tasks", f)
        cases = dict(scara=("scara", None), scara_joint_frames=("scara", None),
                     puma560_dh=("puma560", tsk("puma_circle.toml")),
                     puma560_urdf=(rob("puma560.urdf"), tsk("puma_circle.toml")),
                     ur5e_urdf=(rob("ur5e.urdf"), tsk("ur5e_circle.toml")),
                     panda_urdf=(rob("panda.urdf"), tsk("panda_circle.toml")))
        cfg = jaxvcs.Config(controller="legendre", record="summary", integrator="etdrk4")
        n_dev = len(jax.devices())
        B = 256
        compiled, rows = {}, {}
        for name, (spec, task) in cases.items():
            robot, motors, q_guess = load_robot(spec)
            if name == "scara_joint_frames":
                robot = as_joint_frames(robot)
            kw = {} if task is None else dict(task=load_task(task), q_guess=q_guess)
            tpl = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float32,
                                      **kw)
            base = jaxvcs.paper_scenario(robot.n_links, robot.n_dof)
            sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(
                sample_scenarios("paper_neighbourhood", B, seed=0, base=base), jnp.float32))
            g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
            comp, ct = self.compile(self._batch_fn(cfg, n_dev), tpl, g, sc)
            cf = np.asarray(jax.block_until_ready(comp(tpl, g, sc)), float)
            compiled[name] = (comp, tpl, g, sc)
            rows[name] = dict(n_dof=robot.n_dof, general_frames=not robot.is_dh, batch=B,
                              devices=n_dev, n_steps=cfg.n_steps, compile=ct,
                              cf_mean=float(cf.mean()), cf_finite=bool(np.all(np.isfinite(cf))))
        walls = {name: [] for name in cases}
        for _ in range(self.repeat):
            for name, (comp, tpl, g, sc) in compiled.items():
                w0 = time.perf_counter()
                jax.block_until_ready(comp(tpl, g, sc))
                walls[name].append(time.perf_counter() - w0)
        for name in cases:
            wall = min(walls[name])
            per = wall / (B * cfg.n_steps)
            rows[name].update(run=dict(wall=wall, wall_median=statistics.median(walls[name])),
                              s_per_scenario_step=per)
        base_cost = rows["scara"]["s_per_scenario_step"]
        for name, row in rows.items():
            row["vs_scara"] = row["s_per_scenario_step"] / base_cost
            self.log(f"  {name:20s} {row['n_dof']} DOF: {row['run']['wall']:.3f} wall-s, "
                     f"{row['s_per_scenario_step'] * 1e9:.0f} ns per scenario-step "
                     f"({row['vs_scara']:.2f}x the SCARA), compile "
                     f"{row['compile']['wall']:.1f} s, Cf mean {row['cf_mean']:.5f}")
        self.results["dof"] = dict(rows=rows, config=dict(controller="legendre",
                                                          integrator="etdrk4", dt=cfg.dt,
                                                          horizon=cfg.horizon))

    def plugin_speed(self):
        """A user's law and own plant loop against the built-in ones, same run, float32,
        one device (experiments/plugin_speed.py): the task-space PD of
        examples/task_pd.py applying Jhat^-1 through jnp.linalg.pinv, jnp.linalg.solve
        and the public jaxvcs.model.linalg.solve, and the built-in Legendre law, on the same 64
        robustness scenarios x 6 s (RK4, 1 ms); the open-loop plant under a constant
        voltage, B = 1024 x 6 s (--quick: 256), through the public jaxvcs.plant_step
        (prep built once, without it, and the packed layout it had under vmap) and the
        internal plant.step_sf with the tree layout. Every program compiled and called
        once first; then the best of interleaved rounds (a shared machine's slow spell
        hits every row), wall and CPU seconds; ratios to the Legendre law and to the
        internal step."""
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios
        from experiments import plugin_speed as ps

        B, b_plant = 64, 256 if self.quick else 1024
        dtype = jnp.float32
        self.log(f"plug-in law speed (B = {B} x 6 s) and plant_step (B = {b_plant} x 6 s), "
                 "f32, one device")
        sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(
            sample_scenarios("robustness", b_plant, seed=0), dtype))
        sc_law = jax.tree_util.tree_map(lambda x: x[:B], sc)
        programs, compile_s, outs = {}, {}, {}
        for key, name in ps.CONTROLLERS.items():
            cfg = jaxvcs.Config(controller=name, record="summary")
            tpl = jaxvcs.paper_params(cfg, dtype=dtype)
            g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
            comp, ct = self.compile(self._batch_fn(cfg, 1), tpl, g, sc_law)
            programs[f"law_{key}"] = (comp, (tpl, g, sc_law))
            compile_s[f"law_{key}"] = ct
        for key, fn in ps.plant_programs(6.0, dtype).items():
            comp, ct = self.compile(fn, sc)
            programs[f"plant_{key}"] = (comp, (sc,))
            compile_s[f"plant_{key}"] = ct
        for key, (comp, args) in programs.items():
            outs[key] = np.asarray(jax.block_until_ready(comp(*args)), float)
        walls = {k: [] for k in programs}
        cpus = {k: [] for k in programs}
        for _ in range(max(3, self.repeat)):
            for key, (comp, args) in programs.items():
                c0, w0 = time.process_time(), time.perf_counter()
                jax.block_until_ready(comp(*args))
                walls[key].append(time.perf_counter() - w0)
                cpus[key].append(time.process_time() - c0)
        rows = {k: dict(wall=min(walls[k]), cpu=min(cpus[k]),
                        wall_median=statistics.median(walls[k]), walls=walls[k],
                        compile=compile_s[k]) for k in programs}
        for k, r in rows.items():
            base = rows["law_legendre" if k.startswith("law_") else "plant_internal_tree"]
            r.update(ratio_wall=r["wall"] / base["wall"], ratio_cpu=r["cpu"] / base["cpu"])
        ref = outs["law_linalg"]
        pd_agree = {k: float(np.nanmax(np.abs(outs[f"law_{k}"] / ref - 1)))
                    for k in ("pinv", "jnp_solve")}
        plant_agree = {k[6:]: float(np.max(np.abs(outs[k] - outs["plant_internal_tree"])))
                       for k in programs if k.startswith("plant_")}
        cf_mean = {k[4:]: float(np.nanmean(outs[k])) for k in programs if k.startswith("law_")}
        for k, r in rows.items():
            self.log(f"  {k:22s} {r['wall']:7.3f} wall-s {r['cpu']:7.3f} cpu-s  "
                     f"x{r['ratio_wall']:.2f} wall, x{r['ratio_cpu']:.2f} cpu (of "
                     f"{'legendre' if k.startswith('law_') else 'internal step'})"
                     + (f"  Cf mean {cf_mean[k[4:]]:.5f}" if k.startswith("law_") else ""))
        self.log(f"  PD variants' Cf against the jaxvcs.model.linalg one: max rel "
                 f"{max(pd_agree.values()):.1e}; plant q against the internal step: max abs "
                 f"{max(plant_agree.values()):.1e}")
        goal = dict(public_helper_vs_legendre=1.5, plant_step_vs_internal=1.1)
        self.results["plugin_speed"] = dict(
            batch_law=B, batch_plant=b_plant, horizon_s=6.0, dtype="float32", devices=1,
            rows=rows, cf_mean=cf_mean, pd_cf_max_rel_diff=pd_agree,
            plant_q_max_abs_diff=plant_agree, goals=goal,
            met=dict(public_helper_vs_legendre=rows["law_linalg"]["ratio_wall"]
                     <= goal["public_helper_vs_legendre"],
                     plant_step_vs_internal=rows["plant_public_prep"]["ratio_wall"]
                     <= goal["plant_step_vs_internal"]))

    def tune_compile(self):
        """``jaxvcs tune`` twice in fresh processes with one cache: the compile line of
        its gradient (first evaluation included) in each."""
        import re
        import tempfile
        self.log("jaxvcs tune compile, first and second run")
        tmp = tempfile.mkdtemp(prefix="jaxvcs-bench-tune-")
        env = dict(os.environ, JAXVCS_COMPILE_CACHE=os.path.join(tmp, "cache"),
                   PYTHONPATH=os.getcwd())
        env.pop("XLA_FLAGS", None)
        rows = []
        for k in range(2):
            wall, err = self._command(["tune", "--train", "16", "--holdout", "16", "--steps",
                                       "2", "--baseline", "none", "--no-figure", "--no-resume",
                                       "--out", os.path.join(tmp, f"t{k}.json")], env)
            lines = [l for l in err.splitlines() if l.startswith("compiled")]
            grad = next((l for l in lines if "gradient" in l), "")
            m = re.search(r" in ([0-9.]+) s \(trace ([0-9.]+) s, lower ([0-9.]+) s", grad)
            rows.append(dict(run=k + 1, wall_s=wall, compile_lines=lines,
                             gradient_compile_s=float(m.group(1)) if m else None,
                             trace_s=float(m.group(2)) if m else None))
            self.log(f"  run {k + 1}: {wall:.1f} s whole process; {grad}")
        self.results["tune_compile"] = dict(runs=rows)

    def compile_scaling(self):
        """Compile cost against the arm (issue 28): for the SCARA, Puma 560, UR5e and Panda
        (position, and pose where a pose task ships), the forward ``jaxvcs.cost``, its
        ``jax.jacfwd`` and checkpointed ``jax.grad`` as a user writes it (forward mode
        under it: jaxvcs.core.forward_rule; f64, legendre, etdrk4, 3 ms, 1.2 s),
        each in a fresh process (:mod:`experiments.compile_scaling`, compile cache off):
        trace + lower s, XLA compile s, StableHLO ops, run s, peak RSS, LAPACK custom
        calls, platform; ratios to the SCARA's same program of the same run. Then
        ``jaxvcs montecarlo --n 16 --horizon 1 --no-figure`` on the SCARA and the Panda's
        pose task, cold (an empty compile cache) and warm (the same cache again).

        Rows are stored under ``--compile-label`` (default ``after``), so a baseline run
        (``--compile-label before``) and a later one sit side by side in the same file."""
        import json
        import subprocess
        import sys
        import tempfile
        from experiments.compile_scaling import ARMS, BENCHMARK_PROGRAMS
        cases = [(a, sp, pr) for a in ARMS for sp in ARMS[a][1] for pr in BENCHMARK_PROGRAMS]
        if self.args.compile_cases:
            cases = [tuple(c.split(":")) for c in self.args.compile_cases.split(",") if c]
        label = self.args.compile_label
        self.log(f"compile scaling ({label}): {len(cases)} programs, one process each")
        load_start = os.getloadavg()[0]   # the machine is shared: each run says how loaded
        env = dict(os.environ, JAXVCS_COMPILE_CACHE="off", PYTHONPATH=os.getcwd())
        env.pop("XLA_FLAGS", None)   # the CLI's own flags, as a user runs it
        rows = {}
        for arm, space, prog in cases:
            key = f"{arm}:{space}:{prog}"
            w0 = time.perf_counter()
            try:
                r = subprocess.run([sys.executable, "-m", "experiments.compile_scaling",
                                    "--arm", arm, "--space", space, "--program", prog],
                                   capture_output=True, text=True, env=env,
                                   timeout=self.args.compile_timeout)
                row = (json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0
                       else dict(error=r.stderr[-1500:]))
            except subprocess.TimeoutExpired:
                row = dict(timeout_s=self.args.compile_timeout)
            row["process_wall_s"] = time.perf_counter() - w0
            rows[key] = row
            if "compile_s" in row:
                self.log(f"  {key:24s} lower {row['lower_s']:6.1f} s, compile "
                         f"{row['compile_s']:7.1f} s, {row['hlo_ops']:6d} ops, run "
                         f"{row['run_s']:.3f} s, peak {row['peak_rss_mb']:7.0f} MB "
                         f"({row['platform']})")
            else:
                self.log(f"  {key:24s} {'timed out' if 'timeout_s' in row else 'failed'}")
        for key, row in rows.items():
            base = rows.get(f"scara:position:{key.split(':')[2]}")
            if base and "compile_s" in row and "compile_s" in base:
                row["vs_scara"] = {k: row[k] / base[k] for k in
                                   ("lower_s", "compile_s", "hlo_ops", "run_s", "peak_rss_mb")}
        mc = {}
        if not self.args.compile_cases:
            root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
            panda = ["--robot", os.path.join(root, "examples", "robots", "panda.urdf"),
                     "--task", os.path.join(root, "examples", "tasks",
                                            "panda_pose_circle.toml")]
            for name, extra in (("scara", []), ("panda_pose", panda)):
                cache = tempfile.mkdtemp(prefix="jaxvcs-bench-cs-cache-")
                env_mc = dict(env, JAXVCS_COMPILE_CACHE=cache)
                for run in ("cold", "warm"):
                    out = os.path.join(cache, f"{run}.json")
                    wall, _ = self._command(["montecarlo", *extra, "--n", "16", "--horizon",
                                             "1", "--no-figure", "--out", out], env_mc)
                    mc[f"{name}:{run}"] = dict(wall_s=wall)
                    self.log(f"  montecarlo {name:10s} {run}: {wall:6.1f} s whole process")
        import jax
        old = self.results.get("compile_scaling") or {}
        if os.path.exists(self.args.out):
            with open(self.args.out) as f:
                old = json.load(f).get("compile_scaling", {})
        runs = dict(old.get("runs", {}))
        # each labelled run keeps its own provenance: the section's (run_sections) names
        # only the latest run, and a before / after pair comes from two trees
        runs[label] = dict(rows=rows, montecarlo=mc, platform=jax.devices()[0].platform,
                           device=self.device,
                           utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                           load_average_1min=dict(start=load_start, end=os.getloadavg()[0]),
                           command=" ".join(["python -m experiments.benchmark", *sys.argv[1:]]))
        self.results["compile_scaling"] = dict(
            runs=runs, config=dict(controller="legendre", integrator="etdrk4", dt=3e-3,
                                   horizon=1.2, dtype="float64", compile_cache="off"))

    def startup(self):
        """What every command pays before its first program: the wall time of a fresh
        Python process that imports numpy, ml_dtypes, jax, and of ``python -m jaxvcs
        --version`` (best of 7 each, interleaved), against the bare interpreter measured
        in the same run, with the versions that gave them (ml_dtypes 0.7.0 registers its
        ufunc loops in 0.8 s on this machine against 0.1 s for 0.6.0, which is why
        pyproject.toml leaves it out)."""
        import subprocess
        import sys
        from importlib.metadata import version
        self.log("start-up: fresh processes, best of 7, interleaved")
        env = dict(os.environ, JAXVCS_COMPILE_CACHE="off")
        env.pop("XLA_FLAGS", None)
        cases = {"python -c pass": ["-c", "pass"],
                 "import numpy": ["-c", "import numpy"],
                 "import ml_dtypes": ["-c", "import ml_dtypes"],
                 "import jax": ["-c", "import jax"],
                 "jaxvcs --version": ["-m", "jaxvcs", "--version"]}
        walls = {k: [] for k in cases}
        for _ in range(7):
            for name, argv in cases.items():
                w0 = time.perf_counter()
                subprocess.run([sys.executable, *argv], env=env, check=True,
                               capture_output=True, timeout=120)
                walls[name].append(time.perf_counter() - w0)
        base = min(walls["python -c pass"])
        rows = {k: dict(wall_s=min(v), vs_interpreter=min(v) / base) for k, v in walls.items()}
        for k, r in rows.items():
            self.log(f"  {k:18s} {r['wall_s']:6.3f} s ({r['vs_interpreter']:5.1f}x the bare "
                     "interpreter)")
        self.results["startup"] = dict(
            rows=rows, versions={m: version(m) for m in ("numpy", "ml_dtypes", "jax",
                                                          "jaxlib")})

    def tune_panda(self):
        """``jaxvcs tune`` on the Panda's pose task (7 DOF, URDF, m = 6) as a user runs it,
        a short run (8 training, 16 held-out scenarios, 5 steps, 1 s horizon, no
        gradient-free baseline), next to the same command on the paper's SCARA circle:
        whole-process wall time (start-up and compile included, compile cache off) and
        the held-out Cf of the paper's and the tuned gains from each run's JSON."""
        import json
        import tempfile
        self.log("jaxvcs tune: the Panda's pose task against the paper's SCARA, same run")
        tmp = tempfile.mkdtemp(prefix="jaxvcs-bench-tune-panda-")
        env = dict(os.environ, JAXVCS_COMPILE_CACHE="off", PYTHONPATH=os.getcwd())
        env.pop("XLA_FLAGS", None)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        panda = ["--robot", os.path.join(root, "examples", "robots", "panda.urdf"),
                 "--task", os.path.join(root, "examples", "tasks", "panda_pose_circle.toml")]
        short = ["--train", "8", "--holdout", "16", "--steps", "5", "--horizon", "1.0",
                 "--baseline", "none", "--no-figure", "--no-resume"]
        rows = {}
        for name, extra in (("scara_paper", []), ("panda_pose", panda)):
            out = os.path.join(tmp, f"{name}.json")
            wall, _ = self._command(["tune", *extra, *short, "--out", out], env)
            body = json.load(open(out))
            val = body["validation"]
            rows[name] = dict(
                wall_s=wall, command="jaxvcs tune " + " ".join(
                    [os.path.relpath(a, root) if os.path.isabs(a) else a
                     for a in extra + short]),
                feasible=body["answer"]["feasible"],
                heldout={k: dict(cf_mean=v["summary"]["cf"]["mean"],
                                 cf_p95=v["summary"]["cf"]["p95"],
                                 n_failed=v["summary"]["n_failed"],
                                 v_cmd_peak=v["summary"]["v_cmd_peak"]["max"])
                         for k, v in val.items()})
            h = rows[name]["heldout"]
            self.log(f"  {name:12s} {wall:6.1f} s whole process; held-out Cf mean paper "
                     f"{h['paper']['cf_mean']:.5f} -> tuned {h['tuned']['cf_mean']:.5f} "
                     f"(peak v_cmd {h['tuned']['v_cmd_peak']:.1f} V, failed "
                     f"{h['tuned']['n_failed']})")
        rows["panda_pose"]["wall_vs_scara"] = (rows["panda_pose"]["wall_s"]
                                               / rows["scara_paper"]["wall_s"])
        self.log(f"  Panda / SCARA whole-process time: {rows['panda_pose']['wall_vs_scara']:.2f}x")
        self.results["tune_panda"] = dict(rows=rows)

    def run(self):
        from jaxvcs.jobs.io import atomic_write_json, provenance
        self.single()
        self.batches()
        self.gradients()
        self.scipy()
        self.summarize()
        self.results["provenance"] = provenance(
            command="python -m experiments.benchmark" + (" --quick" if self.quick else "")
            + (" --no-mof" if self.args.no_mof else "")
            + (f" --devices {self.args.devices}" if self.args.devices > 1 else "")
            + (f" --batch-sizes {self.args.batch_sizes}" if self.args.batch_sizes else ""),
            seconds=time.perf_counter() - self.t_start, device=self.device)
        atomic_write_json(self.args.out, self.results)
        self.log(f"wrote {self.args.out}")

    def reference_cf(self, cfg, params):
        """Cf of the same case at a quarter of the step, float64 (the converged value)."""
        import jax
        import jaxvcs
        ref_cfg = cfg.replace(dt=cfg.dt / CONVERGED_FRACTION, record="summary")
        return float(jax.jit(lambda p: jaxvcs.cost(p, ref_cfg))(params))

    def single(self):
        import jax
        import jaxvcs
        self.log("single 6 s rollouts (float64)")
        rows = []
        for controller in ("legendre", "conventional"):
            cfg = jaxvcs.Config(controller=controller, record="summary")
            p = jaxvcs.paper_params(cfg)
            comp, ct = self.compile(jax.jit(lambda p, cfg=cfg: jaxvcs.cost(p, cfg)), p)
            cf, rt = self.timed(comp, p, repeat=self.repeat + 2)
            ref = self.reference_cf(cfg, p)
            rows.append(dict(controller=controller, dt=cfg.dt, n_steps=cfg.n_steps,
                             compile=ct, run=rt, cf=float(cf), cf_reference=ref,
                             cf_error=float(cf) / ref - 1))
            self.log(f"  {controller:12s} run {rt['cpu']:.3f} cpu-s / {rt['wall']:.3f} wall-s, "
                     f"compile {ct['cpu']:.1f} s, Cf {float(cf):.8f} (error {float(cf) / ref - 1:+.1e})")
        self.results["single"] = rows

    def _batch_fn(self, cfg, n_dev):
        import jax
        from jax.sharding import Mesh, PartitionSpec as P
        import numpy as np
        from jaxvcs.studies.montecarlo import batch_config, pair_metrics

        cfg = batch_config(cfg)   # the Monte-Carlo kernel's dynamics form (auto: unrolled)
        fn = jax.vmap(lambda p, g, s: pair_metrics(p, g, s, cfg).cf, in_axes=(None, 0, 0))
        if n_dev > 1:
            mesh = Mesh(np.array(jax.devices()[:n_dev]), ("s",))
            fn = jax.shard_map(fn, mesh=mesh, in_specs=(P(), P("s"), P("s")),
                               out_specs=P("s"), check_vma=False)
        return jax.jit(fn)

    def batches(self):
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios
        from experiments.devices import batch_sizes

        sizes = batch_sizes(self.device["platform"], self.quick, self.args.batch_sizes)
        self.log(f"batched Monte-Carlo throughput (robustness scenarios, Legendre), B = "
                 f"{', '.join(map(str, sizes))} on {self.device['count']} "
                 f"{self.device['platform']} device(s) ({self.device['device_kind']})")
        cfg = jaxvcs.Config(controller="legendre", record="summary")
        n_ref = 64
        all_sc = sample_scenarios("robustness", max(max(sizes), n_ref), seed=0)
        # converged reference of the first n_ref scenarios (float64, step / 4)
        ref_cfg = cfg.replace(dt=cfg.dt / CONVERGED_FRACTION)
        tpl64 = jaxvcs.paper_params(cfg, dtype=jnp.float64)
        sc_ref = jax.tree_util.tree_map(lambda x: jnp.asarray(x[:n_ref]), all_sc)
        g_ref = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_ref,)), tpl64.gains)
        ref = np.asarray(self._batch_fn(ref_cfg, 1)(tpl64, g_ref, sc_ref))
        rows = []
        n_all = len(jax.devices())
        runs = [(dtype, B, n_dev) for dtype in (jnp.float32, jnp.float64) for B in sizes
                for n_dev in sorted({1, n_all if B >= 64 and B % n_all == 0 else 1})
                if not (self.quick and dtype == jnp.float64 and B >= 1024)]
        for dtype, B, n_dev in runs:
            tpl = jaxvcs.paper_params(cfg, dtype=dtype)
            sc = jax.tree_util.tree_map(jnp.asarray,
                                        tree_astype(jax.tree_util.tree_map(
                                            lambda x: x[:B], all_sc), dtype))
            g = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,)), tpl.gains)
            comp, ct = self.compile(self._batch_fn(cfg, n_dev), tpl, g, sc)
            cf, rt = self.timed(comp, tpl, g, sc, repeat=self.repeat if B > 64 else
                                self.repeat + 2)
            cf = np.asarray(cf, float)
            k = min(B, n_ref)
            err = float(np.max(np.abs(cf[:k] / ref[:k] - 1)))
            name = f"{np.dtype(dtype).name} B={B}" + (f" x{n_dev}dev" if n_dev > 1 else "")
            row = dict(name=name, dtype=np.dtype(dtype).name, batch=B, devices=n_dev,
                       platform=self.device["platform"],
                       device_kind=self.device["device_kind"],
                       n_steps=cfg.n_steps, compile=ct, run=rt,
                       runs_per_s=B / rt["wall"], runs_per_cpu_s=B / rt["cpu"],
                       steps_per_s=B * cfg.n_steps / rt["wall"],
                       steps_per_cpu_s=B * cfg.n_steps / rt["cpu"],
                       cf_max_error=err, cf_error_scenarios=k, accurate=err < ACCURACY_LIMIT)
            rows.append(row)
            self.log(f"  {name:14s} run {rt['cpu']:7.3f} cpu-s / {rt['wall']:7.3f} wall-s  "
                     f"{row['runs_per_s']:8.1f} runs/s  {row['steps_per_s']:9.3g} steps/s  "
                     f"compile {ct['cpu']:5.1f} s  max Cf error {err:.1e}")
        self.results["batches"] = rows

    def gradients(self):
        import jax
        import jax.numpy as jnp
        import numpy as np
        import jaxvcs
        from jaxvcs.sim.closed_loop import batched, checkpoint_segment
        from jaxvcs.core.autodiff import value_and_jacfwd
        from jaxvcs.core.named import leaf_names, named_leaves, replace_named
        from jaxvcs.sim.params import tree_astype
        from jaxvcs.studies.scenarios import sample_scenarios
        from tuning.params import default_tuned
        all_names = leaf_names(jaxvcs.paper_gains("legendre"))

        # (batch, horizon s, timed?): the 3 s programs are compiled only, for memory vs
        # horizon; B = 256 is the tuner's default batch, where the forward pass is no
        # longer dominated by per-step overhead (the ratio grows with B).
        cases = [(GRAD_BATCH, 6.0, True)] if self.quick else [
            (GRAD_BATCH, 3.0, False), (GRAD_BATCH, 6.0, True), (GRAD_BATCH_LARGE, 6.0, True)]
        self.log(f"gradient of the batch-mean Cf w.r.t. all {len(all_names)} gains "
                 f"(float32)")
        dtype = jnp.float32
        rows = []
        for B, horizon, run_it in cases:
            sc = jax.tree_util.tree_map(jnp.asarray, tree_astype(
                sample_scenarios("robustness", B, seed=0), dtype))
            cfg = batched(jaxvcs.Config(controller="legendre", horizon=horizon,
                                        record="summary"))
            tpl = jaxvcs.paper_params(cfg, dtype=dtype)
            leaves = named_leaves(tpl.gains)
            g0 = jnp.stack([leaves[f] for f in all_names])
            segment = checkpoint_segment(cfg.n_steps)

            def loss(gv, names=all_names, segment=None, cfg=cfg, tpl=tpl, sc=sc):
                p = tpl._replace(gains=replace_named(tpl.gains, dict(zip(names, gv))))
                return jnp.mean(jax.vmap(
                    # forward_max=0: each mode itself (jaxvcs.cost's forward rule
                    # would make the reverse row a forward Jacobian)
                    lambda s: jaxvcs.cost(p._replace(scenario=s), cfg, segment,
                                          forward_max=0))(sc))

            tuned = default_tuned("legendre")
            sub = jnp.stack([leaves[f] for f in tuned])
            programs = dict(
                forward=(jax.jit(loss), g0),
                # the tuner's gradient: its 6 gains, forward mode (one group)
                jacfwd_tuned=(jax.jit(lambda g: value_and_jacfwd(
                    lambda z: loss(z, tuned), g)), sub),
                # every gain of the controller, forward mode in groups of <= 6 directions
                jacfwd_all=(jax.jit(lambda g: value_and_jacfwd(loss, g)), g0),
                reverse_checkpointed=(jax.jit(jax.value_and_grad(
                    lambda g: loss(g, segment=segment))), g0))
            timing, grads, here = {}, {}, []
            for mode, (fn, arg) in programs.items():
                comp, ct = self.compile(fn, arg)
                ma = comp.memory_analysis()
                temp = int(getattr(ma, "temp_size_in_bytes", 0) or 0)
                row = dict(mode=mode, horizon=horizon, batch=B, compile=ct, n_gains=int(arg.shape[0]),
                           xla_temp_mb=temp / 1e6, segment=segment if "reverse" in mode else None)
                if run_it:
                    with PeakRSS() as mem:
                        out, rt = self.timed(comp, arg, repeat=max(1, self.repeat - 1))
                    row.update(run=rt, peak_rss_delta_mb=mem.delta_mb,
                               n_gains=int(arg.shape[0]))
                    timing[mode] = rt
                    if mode != "forward":
                        grads[mode] = np.asarray(out[1])
                here.append(row)
                self.log(f"  B={B:4d} T={horizon:.0f} s {mode:22s} compile {ct['cpu']:5.1f} s  "
                         f"XLA temp {temp / 1e6:7.2f} MB" + (
                             f"  run {rt['cpu']:.2f} cpu-s / {rt['wall']:.2f} wall-s"
                             if run_it else ""))
            for row in here:
                if "run" in row:
                    row["ratio_to_forward"] = dict(
                        cpu=row["run"]["cpu"] / timing["forward"]["cpu"],
                        wall=row["run"]["wall"] / timing["forward"]["wall"])
            if len(grads) == 3:
                a, b = grads["jacfwd_all"], grads["reverse_checkpointed"]
                agree = float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))
                self.log(f"  forward vs reverse gradient: max difference {agree:.1e} of the "
                         "largest component")
                for row in here:
                    row["modes_agree"] = agree
            rows += here
        self.results["gradients"] = rows

    def scipy(self):
        import jax
        import jaxvcs
        from experiments import scipy_baseline as sb

        self.log("SciPy baseline (solve_ivp LSODA, rtol 1e-6) on the paper's cases")
        cases = sb.SCENARIOS if not self.quick else [c for c in sb.SCENARIOS
                                                     if c[0].startswith(("conv", "legendre 11"))]
        rows = []
        for name, controller, kw, paper in cases:
            c0, w0 = time.process_time(), time.perf_counter()
            r = sb.simulate(controller, **kw)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            cfg = jaxvcs.Config(controller=controller, record="summary")
            gains = jaxvcs.paper_gains(controller, **{k: v for k, v in kw.items()
                                                      if k == "gamma"})
            scen = jaxvcs.paper_scenario(**{k: v for k, v in kw.items()
                                            if k in ("jhat_scale", "krhat_scale")})
            p = jaxvcs.paper_params(cfg, gains=gains, scenario=scen)
            ref = self.reference_cf(cfg, p)
            cf_default = float(jax.jit(lambda p, cfg=cfg: jaxvcs.cost(p, cfg))(p))
            rel = r["cf"] / ref - 1
            rows.append(dict(case=name, controller=controller, cf_scipy=r["cf"],
                             cf_jaxvcs_reference=ref, cf_jaxvcs_default_dt=cf_default,
                             rel_diff=rel, agrees=abs(rel) <= SCIPY_AGREEMENT, cpu_s=cpu,
                             wall_s=wall, n_rhs=r["n_rhs"]))
            self.log(f"  {name:26s} SciPy Cf {r['cf']:.8f}  jaxvcs {ref:.8f}  rel {rel:+.1e} "
                     f"({'agrees' if abs(rel) <= SCIPY_AGREEMENT else 'DISAGREES'})  "
                     f"{wall:.2f} wall-s / {cpu:.2f} cpu-s")
        self.results["scipy"] = rows

    # ------------------------------------------------------------------ table
    def summarize(self):
        R = self.results
        sp = R["scipy"]
        scipy_wall = statistics.mean(r["wall_s"] for r in sp)
        scipy_cpu = statistics.mean(r["cpu_s"] for r in sp)
        big1 = next(r for r in R["batches"] if r["name"] == "float32 B=1024")
        big = max((r for r in R["batches"] if r["dtype"] == "float32" and r["batch"] == 1024),
                  key=lambda r: r["runs_per_s"])   # on all cores if that is faster
        where = f"{big['devices']} device(s)"
        leg = next(r for r in R["single"] if r["controller"] == "legendre")
        fwd = [r for r in R["gradients"] if r["horizon"] == 6.0 and r["batch"] == GRAD_BATCH]
        jf = next(r for r in fwd if r["mode"] == "jacfwd_tuned")
        ja = next(r for r in fwd if r["mode"] == "jacfwd_all")
        rv = next(r for r in fwd if r["mode"] == "reverse_checkpointed")
        grad_rows = []
        for r in R["gradients"]:
            if "ratio_to_forward" not in r or r["mode"] == "forward":
                continue
            what = {"jacfwd_tuned": "6 tuned gains, jacfwd", "jacfwd_all": "all gains, jacfwd",
                    "reverse_checkpointed": "all gains, reverse"}[r["mode"]]
            ratio = r["ratio_to_forward"]
            grad_rows.append((f"grad {what}, B={r['batch']} / fwd",
                              f"<= {TARGETS['grad_ratio']:g}x", ratio["wall"], ratio["cpu"],
                              ratio["wall"] <= TARGETS["grad_ratio"], "x"))
        by_h = {}
        for r in R["gradients"]:
            if r["batch"] == GRAD_BATCH:
                by_h.setdefault(r["mode"], {})[r["horizon"]] = r["xla_temp_mb"]
        speedup = big["runs_per_s"] * scipy_wall
        speedup_cpu = big["runs_per_cpu_s"] * scipy_cpu
        accurate = all(r["accurate"] for r in R["batches"]) and all(
            abs(r["cf_error"]) < ACCURACY_LIMIT for r in R["single"])

        def mem_flat(mode):
            h = by_h.get(mode, {})
            if len(h) < 2:
                return None
            lo, hi = min(h), max(h)
            return h[hi] <= MEMORY_GROWTH_LIMIT * h[lo]

        rows = [
            ("1024 x 6 s, f32, 1 device", f"<= {TARGETS['batch_wall_s']:g} s wall",
             big1["run"]["wall"], big1["run"]["cpu"],
             big1["run"]["wall"] <= TARGETS["batch_wall_s"], "s"),
            (f"1024 x 6 s, f32, {where}", f"<= {TARGETS['batch_wall_s']:g} s wall",
             big["run"]["wall"], big["run"]["cpu"], big["run"]["wall"] <= TARGETS["batch_wall_s"],
             "s"),
            (f"scenario-runs/s (B=1024 f32, {big['devices']} dev)", f">= {TARGETS['runs_per_s']:g}",
             big["runs_per_s"], big["runs_per_cpu_s"], big["runs_per_s"] >= TARGETS["runs_per_s"],
             "/s"),
            ("speed-up vs SciPy (runs/s)", f">= {TARGETS['scipy_speedup']:g}x", speedup,
             speedup_cpu, speedup >= TARGETS["scipy_speedup"], "x"),
            ("single 6 s rollout, f64 Legendre", f"<= {TARGETS['single_s']:g} s",
             leg["run"]["wall"], leg["run"]["cpu"], leg["run"]["wall"] <= TARGETS["single_s"], "s"),
            *grad_rows,
            (f"compile batched forward (B=1024, {big['devices']} dev)",
             f"<= {TARGETS['compile_forward_s']:g} s",
             big["compile"]["wall"], big["compile"]["cpu"],
             big["compile"]["wall"] <= TARGETS["compile_forward_s"], "s"),
            ("compile gradient (jacfwd, tuned)", f"<= {TARGETS['compile_grad_s']:g} s",
             jf["compile"]["wall"], jf["compile"]["cpu"],
             jf["compile"]["wall"] <= TARGETS["compile_grad_s"], "s"),
            ("compile gradient (jacfwd, all)", f"<= {TARGETS['compile_grad_s']:g} s",
             ja["compile"]["wall"], ja["compile"]["cpu"],
             ja["compile"]["wall"] <= TARGETS["compile_grad_s"], "s"),
            ("compile gradient (reverse, ckpt)", f"<= {TARGETS['compile_grad_s']:g} s",
             rv["compile"]["wall"], rv["compile"]["cpu"],
             rv["compile"]["wall"] <= TARGETS["compile_grad_s"], "s"),
        ]
        table = []
        print("\n" + "=" * 100)
        print(f"{'target':38s} {'goal':>14s} {'wall':>10s} {'cpu':>10s}  status")
        print("-" * 100)
        for name, goal, wall, cpu, ok, unit in rows:
            if ok:
                status = "met"
            else:
                lim = float(goal.split()[1].rstrip("sx"))
                status = (f"SHORT: {wall / lim:.2f}x the limit" if goal.startswith("<=")
                          else f"SHORT: {wall / lim:.2f} of the goal")
            table.append(dict(target=name, goal=goal, wall=wall, cpu=cpu, met=bool(ok),
                              status=status))
            print(f"{name:38s} {goal:>14s} {wall:10.3g} {cpu:10.3g}  {status}")
        for mode in ("jacfwd_tuned", "jacfwd_all", "reverse_checkpointed"):
            flat = mem_flat(mode)
            h = by_h.get(mode, {})
            desc = ", ".join(f"{v:.2f} MB at {k:g} s" for k, v in sorted(h.items()))
            if len(h) == 2:
                desc += f" (x{h[max(h)] / h[min(h)]:.2f})"
            status = ("met" if flat else "NOT met") if flat is not None else "not measured (--quick)"
            table.append(dict(target=f"gradient memory vs horizon ({mode})", goal="independent",
                              detail=desc, met=flat, status=status))
            print(f"{'memory vs horizon (' + mode + ')':38s} {'independent':>14s} {desc:>34s}  "
                  f"{status}")
        scipy_ok = all(r["agrees"] for r in sp)
        worst = max(abs(r["rel_diff"]) for r in sp)
        print(f"{'SciPy agrees with jaxvcs':38s} {'<= 1e-4 rel':>14s} {worst:21.1e}  "
              f"{'met' if scipy_ok else 'NOT met'}")
        print(f"{'every timed config within 0.1 %':38s} {'< 1e-3':>14s} "
              f"{max(r['cf_max_error'] for r in R['batches']):21.1e}  "
              f"{'met' if accurate else 'NOT met'}")
        for r in R["gradients"]:
            if r["mode"] == "forward" and "run" in r:
                print(f"  forward pass of the gradient rows, B={r['batch']}: "
                      f"{r['run']['wall']:.2f} wall-s ({r['batch'] / r['run']['wall']:.0f} runs/s)")
        print("-" * 100)
        print(f"SciPy baseline: {scipy_wall:.2f} wall-s ({scipy_cpu:.2f} cpu-s) per scenario; "
              f"jaxvcs B=1024 f32: {big['steps_per_s']:.3g} scenario-steps/s wall, "
              f"{big['steps_per_cpu_s']:.3g} per cpu-s")
        print("=" * 100)
        table.append(dict(target="SciPy agrees with jaxvcs", goal="<= 1e-4", worst=worst,
                          met=scipy_ok))
        table.append(dict(target="every timed config within 0.1 %", goal="< 1e-3", met=accurate))
        R["table"] = table
        R["scipy_per_scenario"] = dict(wall_s=scipy_wall, cpu_s=scipy_cpu)
        R["speedup_vs_scipy"] = dict(wall=speedup, cpu=speedup_cpu)


if __name__ == "__main__":
    main()
