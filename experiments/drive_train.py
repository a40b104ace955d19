"""How do the three controllers cope with a real drive train? Friction (none -> the
Puma-560-like level) and a driver current limit.

    python -m experiments.drive_train [--n 16] [--out FOLDER | --publish] [--quick]

For the conventional (Sim 1), Legendre (Sim 2) and adaptive Jacobian (Sim 3)
controllers, each with its paper gains, the same N scenarios of the
``paper_neighbourhood`` preset (jaxvcs.studies.scenarios: the paper's task with small
uncertainty) are run (jaxvcs.studies.montecarlo.run_batch, the paper's 6 s horizon, each
controller on ``jaxvcs montecarlo``'s grid, jaxvcs.studies.montecarlo.auto_grid) with the drive
train's smoothed Stribeck friction (jaxvcs.model.drive_train, motor side, on every joint) at
LEVELS of the Puma-like level (Coulomb FC, static FS, Stribeck velocity VS, smoothing
EPS) and with the current-limited driver at LIMITS (A; 1000 A: none; the stall current
v_max / R is 32 A). Per setting: Cf mean over the non-failed scenarios, the steady error
(the task error at 6 s, mean), the failure rate (jaxvcs.studies.montecarlo.FailureCriteria). And
the smoothing's effect on Cf: the Legendre controller at the full level without a limit,
for smoothing velocities SMOOTHING (Cf -> the non-smoothed law's as eps -> 0).

Writes drive_train.json, .md and .png into a new runs/drive_train-<UTC time>/ (or --out
FOLDER); --publish writes the committed results/ (--force to replace them).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

CONTROLLERS = ("conventional", "legendre", "adaptive_jacobian")
HORIZON = 6.0
# Puma 560 joint 1: Coulomb ~25 N m, static ~33 N m at the link; x r = 0.01 at the motor
FC, FS, VS, EPS = 0.25, 0.33, 10.0, 1.0      # N m, N m, rad/s, rad/s (motor side)
LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
LIMITS = (1000.0, 15.0, 7.5)                  # A
SMOOTHING = (2.0, 1.0, 0.5, 0.25)             # rad/s
EFFECTS = ("stribeck", "current_limit")


def _with(sc, n, **fields):
    return sc._replace(**{k: np.full((n, 3), float(v)) for k, v in fields.items()})


def _concat(batches):
    import jax
    return jax.tree_util.tree_map(lambda *leaves: np.concatenate([np.asarray(x) for x in leaves]),
                                  *batches)


def run_study(n: int, seed: int, quick: bool, controllers, dtype_name: str, progress=print):
    import jax.numpy as jnp

    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies.paper import paper_params, paper_scenario
    from jaxvcs.sim.params import Config
    from jaxvcs.studies.scenarios import sample_scenarios

    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    base = sample_scenarios("paper_neighbourhood", n, seed=seed)
    levels = (0.0, 1.0) if quick else LEVELS
    limits = LIMITS[:2] if quick else LIMITS
    grid = [(lv, lim) for lv in levels for lim in limits]
    rows, smoothing = [], []
    for name in controllers:
        cfg = Config(controller=name, horizon=HORIZON, record="summary", drive_train=EFFECTS,
                     **mc.auto_grid(name, HORIZON))
        template = paper_params(cfg, dtype=dtype, scenario=paper_scenario())
        batch = _concat([_with(base, n, fric_coulomb=lv * FC, fric_static=lv * FS,
                               fric_stribeck=VS, fric_smooth=EPS, current_limit=lim)
                         for lv, lim in grid])
        t0 = time.perf_counter()
        res = mc.run_batch(template, batch, cfg, chunk_size=n * len(limits))
        wall = time.perf_counter() - t0
        progress(f"{name}: {len(grid)} settings x {n} scenarios in {wall:.0f} s")
        cf = np.asarray(res.metrics["cf"], float)
        fin = np.asarray(res.metrics["final_error"], float)
        vpk = np.asarray(res.metrics["v_cmd_peak"], float)
        for g, (lv, lim) in enumerate(grid):
            s = slice(g * n, (g + 1) * n)
            ok = ~res.failed[s]
            rows.append(dict(controller=name, level=lv, fric_coulomb=lv * FC,
                             fric_static=lv * FS, current_limit=lim, n=n,
                             failure_rate=float(np.mean(res.failed[s])),
                             cf_mean=float(np.mean(cf[s][ok])) if ok.any() else None,
                             cf_max=float(np.max(cf[s][ok])) if ok.any() else None,
                             final_error_mean=float(np.mean(fin[s][ok])) if ok.any() else None,
                             v_cmd_peak_max=float(np.max(vpk[s])),
                             grid=mc.auto_grid(name, HORIZON), wall_s=wall / len(grid)))
        if name == "legendre":
            eps = SMOOTHING[:2] if quick else SMOOTHING
            batch = _concat([_with(base, n, fric_coulomb=FC, fric_static=FS,
                                   fric_stribeck=VS, fric_smooth=e, current_limit=1000.0)
                             for e in eps])
            res = mc.run_batch(template, batch, cfg, chunk_size=n * len(limits))
            cf = np.asarray(res.metrics["cf"], float)
            for k, e in enumerate(eps):
                s = slice(k * n, (k + 1) * n)
                smoothing.append(dict(fric_smooth=e, cf_mean=float(np.nanmean(cf[s])),
                                      failure_rate=float(np.mean(res.failed[s]))))
            progress(f"legendre: smoothing {eps} done")
    return rows, smoothing


def markdown(rows, smoothing, meta) -> str:
    lines = [f"# Drive train: friction and current limit (`{meta['command']}`)", "",
             f"{meta['n']} scenarios of `paper_neighbourhood` (seed {meta['seed']}), "
             f"{meta['dtype']}, horizon {HORIZON:g} s, paper gains; smoothed Stribeck "
             f"friction on every joint at the motor (level 1 = Coulomb {FC} N m, static "
             f"{FS} N m, Stribeck velocity {VS} rad/s, smoothing {EPS} rad/s: the Puma "
             "560's joint-1 level at the link x r = 0.01), current-limited driver "
             "(1000 A = none; stall current 32 A). Steady error = task error at 6 s. "
             f"Wall time {meta['wall_s']:.0f} s.", "",
             "| controller | friction level | current limit (A) | failed | Cf mean (m s) "
             "| Cf max | steady error mean (mm) | peak v_cmd (V) |",
             "|---|---|---|---|---|---|---|---|"]
    fmt = lambda v, f: "-" if v is None else format(v, f)
    for r in rows:
        lim = "none" if r["current_limit"] >= 1000 else f"{r['current_limit']:g}"
        fe = None if r["final_error_mean"] is None else 1e3 * r["final_error_mean"]
        lines.append(f"| {r['controller']} | {r['level']:g} | {lim} | "
                     f"{100 * r['failure_rate']:.0f} % | {fmt(r['cf_mean'], '.5f')} | "
                     f"{fmt(r['cf_max'], '.5f')} | {fmt(fe, '.3f')} | "
                     f"{r['v_cmd_peak_max']:.1f} |")
    lines += ["", "Smoothing of the Coulomb / static law, tau = g(omega) tanh(omega / eps) "
              "(Legendre, level 1, no current limit): Cf against the smoothing velocity eps "
              "(motor side):", "", "| eps (rad/s) | Cf mean (m s) | change vs the smallest "
              "eps |", "|---|---|---|"]
    ref = smoothing[-1]["cf_mean"] if smoothing else None
    for s in smoothing:
        lines.append(f"| {s['fric_smooth']:g} | {s['cf_mean']:.6f} | "
                     f"{100 * (s['cf_mean'] - ref) / ref:+.3f} % |")
    return "\n".join(lines) + "\n"


def figure(rows, path: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxvcs.jobs.io import atomic_save_figure

    fig = Figure(figsize=(13, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    styles = {lim: ls for lim, ls in zip(LIMITS, ("-", "--", ":"))}
    for i, name in enumerate(dict.fromkeys(r["controller"] for r in rows)):
        for lim in dict.fromkeys(r["current_limit"] for r in rows):
            sel = sorted((r for r in rows if r["controller"] == name
                          and r["current_limit"] == lim), key=lambda r: r["level"])
            x = [r["level"] for r in sel]
            lab = f"{name}, " + ("no limit" if lim >= 1000 else f"{lim:g} A")
            kw = dict(color=f"C{i}", ls=styles.get(lim, "-"), marker="o", label=lab)
            axes[0].plot(x, [np.nan if r["cf_mean"] is None else r["cf_mean"] for r in sel], **kw)
            axes[1].plot(x, [np.nan if r["final_error_mean"] is None
                             else 1e3 * r["final_error_mean"] for r in sel], **kw)
            axes[2].plot(x, [100 * r["failure_rate"] for r in sel], **kw)
    axes[0].set(xlabel="friction level (1 = Puma-like)", ylabel="Cf mean (m s)",
                title="Cf against friction")
    axes[1].set(xlabel="friction level (1 = Puma-like)", ylabel="task error at 6 s (mm)",
                title="Steady error against friction")
    axes[2].set(xlabel="friction level (1 = Puma-like)", ylabel="failed scenarios (%)",
                title="Failure rate")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    atomic_save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    from jaxvcs.jobs.run_folder import add_folder_options, folder_outputs
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16, help="scenarios per setting (default 16)")
    ap.add_argument("--seed", type=int, default=0, help="scenario seed")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    add_folder_options(ap, "drive_train")
    ap.add_argument("--quick", action="store_true",
                    help="two friction levels, two limits (a smoke test)")
    args = ap.parse_args(argv)
    if args.n < 2:
        ap.error("--n must be >= 2")
    paths = folder_outputs(ap, args, "drive_train")
    if paths is None:
        return 2
    from jaxvcs.jobs.xla_flags import use_host_devices
    use_host_devices(warn=False)    # one slice of each batch per core
    import jax
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from jaxvcs.control.controllers import get
    for name in args.controllers:
        get(name)
    from jaxvcs.jobs.io import atomic_write_json, atomic_write_text, provenance

    start = time.perf_counter()
    rows, smoothing = run_study(args.n, args.seed, args.quick, args.controllers, args.dtype,
                                progress=lambda m: print(
                                    f"[{time.perf_counter() - start:6.0f} s] {m}", flush=True))
    command = "python -m experiments.drive_train " + " ".join(argv if argv is not None
                                                              else sys.argv[1:])
    meta = dict(command=command.strip(), n=args.n, seed=args.seed, dtype=args.dtype,
                wall_s=time.perf_counter() - start)
    os.makedirs(args.out, exist_ok=True)
    atomic_write_json(paths["json"], dict(
        format="jaxvcs-drive-train/1", provenance=provenance(), **meta, horizon=HORIZON,
        scenarios="paper_neighbourhood", effects=list(EFFECTS),
        puma_level=dict(fric_coulomb=FC, fric_static=FS, fric_stribeck=VS, fric_smooth=EPS),
        rows=rows, smoothing=smoothing))
    text = markdown(rows, smoothing, meta)
    atomic_write_text(paths["md"], text)
    figure(rows, paths["png"])
    print(text)
    print(f"wrote {paths['json']}, {paths['md']}, {paths['png']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
