"""``jaxvcs tune``: tune the gains on sampled training scenarios, compare on held-out ones.

    jaxvcs tune --controller legendre --train 256 --holdout 256 --steps 40 \
        --publish

1. Samples a training and a held-out batch from a scenario distribution (the
   ``robustness`` preset by default) with two different seeds.
2. Runs the gradient tuner (:mod:`tuning.tuner`: forward-mode gradients of
   :mod:`tuning.objective`), printing a progress line per iteration and checkpointing to
   ``OUT_STEM.ckpt.json`` (run the same command again to resume).
3. Runs a gradient-free baseline (:mod:`tuning.baseline`) with the same number of
   scenario rollouts on the same training batch.
4. Validates the paper's, the tuned and the baseline's gains on the held-out batch
   (:mod:`tuning.validate`) and prints the table and the verdict of issue 5.
5. Writes the history, the settings, the seeds and the validation to ``--out`` (atomic)
   and a convergence figure next to it.

Bad options end with exit code 2 and one line, before anything is compiled.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys
import time

from jaxvcs.cli import number_type as _type
from jaxvcs.cli import HelpFormatter, add_output_options, output_paths
from tuning.tuner import TunerSettings

CONTROLLERS = ("legendre", "conventional", "none")
BASELINES = ("auto", "cmaes", "random", "none")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "tune", help="gradient gain tuning under the voltage limit",
        description="Tune the controller gains by gradient descent (optax Adam, exact "
                    "forward-mode gradients of Cf through the rollout) on sampled "
                    "scenarios under the 40 V limit on the commanded voltage; compare with "
                    "a gradient-free tuner and the paper's gains on held-out scenarios.",
        formatter_class=HelpFormatter)
    p.add_argument("--controller", choices=CONTROLLERS, default="legendre",
                   help="controller whose gains are tuned")
    p.add_argument("--train", type=_type(int, 1), default=256,
                   help="training scenarios")
    p.add_argument("--holdout", type=_type(int, 1), default=256,
                   help="held-out scenarios (never seen by the tuners)")
    p.add_argument("--scenarios", default="robustness", metavar="FILE_OR_PRESET",
                   help="scenario distribution: a preset (paper, increased_uncertainty, "
                        "robustness) or a .json / .toml file")
    p.add_argument("--train-seed", type=_type(int, 0), default=1,
                   help="seed of the training scenarios")
    p.add_argument("--holdout-seed", type=_type(int, 0), default=2,
                   help="seed of the held-out scenarios (must differ from --train-seed)")
    p.add_argument("--steps", type=_type(int, 1), default=40,
                   help="maximum gradient iterations")
    p.add_argument("--gains", default=None, metavar="NAMES",
                   help="comma-separated gains to tune (default: k0,k1,T,lam,beta,gamma "
                        "for legendre)")
    p.add_argument("--bounds", default=None, metavar="FILE",
                   help="JSON / TOML {gain: [lower, upper]} overriding the default boxes")
    p.add_argument("--lr", type=_type(float, 0, strict=True),
                   default=TunerSettings.learning_rate,
                   help="Adam's initial step in log-gain units (0.05: about 5 %% per "
                        "step), as TunerSettings.learning_rate")
    p.add_argument("--lr-final", type=_type(float, 0, strict=True), default=0.1,
                   help="cosine decay of the learning rate to this fraction at --steps")
    p.add_argument("--clip", type=_type(float, 0, strict=True), default=1.0,
                   help="global gradient norm clip")
    p.add_argument("--patience", type=_type(int, 0), default=10,
                   help="early stop after this many iterations without improvement "
                        "(0: never)")
    p.add_argument("--checkpoint-every", type=_type(int, 1), default=5,
                   help="iterations between checkpoints of the tuner's state")
    p.add_argument("--risk", choices=("mean", "cvar", "worst"), default="mean",
                   help="what is minimized over the training batch: the mean Cf, the CVaR "
                        "of Cf at --cvar-level, or the worst Cf")
    p.add_argument("--cvar-level", type=_type(float, 0, strict=True), default=0.9,
                   help="with --risk cvar: the level, in (0, 1) (0.9: the mean of the worst "
                        "10 %%)")
    p.add_argument("--v-target", type=_type(float, 0, strict=True), default=38.0,
                   help="the penalty on the soft peak commanded voltage starts here, V")
    p.add_argument("--penalty", type=_type(float, 0), default=0.05,
                   help="penalty weight per V^2 of excess (per scenario)")
    p.add_argument("--sharpness", type=_type(float, 0, strict=True), default=4.0,
                   help="log-sum-exp sharpness of the soft peak, 1/V")
    p.add_argument("--dt", type=_type(float, 0, strict=True), default=None,
                   help="integration step while tuning, s (default: the controller's)")
    p.add_argument("--val-dt", type=_type(float, 0, strict=True), default=None,
                   help="integration step of the held-out validation, s (default: the "
                        "controller's)")
    p.add_argument("--horizon", type=_type(float, 0, strict=True), default=6.0,
                   help="simulated time of every rollout, s")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="floating point precision of the rollouts")
    p.add_argument("--grad-mode", choices=("forward", "reverse"), default="forward",
                   help="forward-mode gradients (one JVP per gain; fastest for the 6 "
                        "gains) or checkpointed reverse mode")
    p.add_argument("--baseline", choices=BASELINES, default="auto",
                   help="gradient-free tuner (auto: cmaes if the cma package is "
                        "installed, else random)")
    p.add_argument("--baseline-evals", type=_type(int, 1), default=None,
                   help="baseline loss evaluations (default: the gradient tuner's "
                        "iterations, i.e. the same number of rollouts)")
    p.add_argument("--seed", type=_type(int, 0), default=0,
                   help="seed of the tuner (initial jitter) and of the baseline")
    p.add_argument("--init-jitter", type=_type(float, 0), default=0.0,
                   help="std of a seeded perturbation of the initial log gains")
    p.add_argument("--p0-seed", type=_type(int, 0), default=0,
                   help="seed of the Legendre controller's random P(0)")
    p.add_argument("--chunk", type=_type(int, 1), default=256,
                   help="held-out scenarios per compiled call")
    add_output_options(p, "tune")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="checkpoint to OUT_STEM.ckpt.json and continue from it when the "
                        "same --out is given again")
    p.add_argument("--max-iterations", type=_type(int, 0), default=None, metavar="K",
                   help="stop after K iterations in this call (resume later)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress display (it is also off when stderr is not a "
                        "terminal; one line per iteration is printed instead)")
    return p


def _usage(message):
    from jaxvcs.cli import UsageError
    return UsageError(f"jaxvcs tune: error: {message}")


def _check_args(args):
    """Everything about the options that can be wrong, before JAX compiles anything."""
    from jaxvcs.params import Config
    from jaxvcs.scenarios import load_scenario_config, load_table
    from tuning.objective import ObjectiveSpec
    from tuning.params import DEFAULT_TUNED, GainSpace
    from tuning.tuner import TunerSettings

    if args.train_seed == args.holdout_seed:
        raise ValueError(f"--train-seed and --holdout-seed are both {args.train_seed}: the "
                         "held-out scenarios must differ from the training ones")
    figure = output_paths(args)
    if not 0 < args.cvar_level < 1:
        raise ValueError(f"--cvar-level {args.cvar_level}: must be in (0, 1)")
    bounds = None
    if args.bounds:
        raw = load_table(args.bounds, what="bounds")
        bounds = {}
        for k, v in raw.items():
            if (not isinstance(v, (list, tuple)) or len(v) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                               for x in v)):
                raise ValueError(f"bounds file {args.bounds!r}: {k} = {v!r} must be a pair "
                                 "[lower, upper] of numbers")
            bounds[k] = (float(v[0]), float(v[1]))
    names = (tuple(n.strip() for n in args.gains.split(",") if n.strip())
             if args.gains else DEFAULT_TUNED[args.controller])
    space = GainSpace.create(names, bounds)
    from jaxvcs.paper import paper_gains
    space.encode(paper_gains())   # the start must lie in the box
    if bounds:
        unknown = set(bounds) - set(space.names)
        if unknown:
            raise ValueError(f"bounds file {args.bounds!r}: {sorted(unknown)} are not tuned "
                             f"(tuned: {list(space.names)})")
    dist = load_scenario_config(args.scenarios)
    configs = {}
    for key, dt in (("train", args.dt), ("val", args.val_dt)):
        configs[key] = Config(controller=args.controller, dt=dt, horizon=args.horizon,
                              record="summary")
    spec = ObjectiveSpec(risk=args.risk, cvar_level=args.cvar_level, v_target=args.v_target,
                         penalty=args.penalty, sharpness=args.sharpness)
    settings = TunerSettings(steps=args.steps, learning_rate=args.lr, lr_final=args.lr_final,
                             clip_norm=args.clip,
                             patience=args.patience, checkpoint_every=args.checkpoint_every,
                             v_limit=spec.v_limit, seed=args.seed,
                             init_jitter=args.init_jitter)
    baseline = args.baseline
    if baseline == "cmaes":
        from tuning.baseline import available_methods
        if "cmaes" not in available_methods():
            raise ValueError("--baseline cmaes needs the cma package (pip install cma); or "
                             "use --baseline random")
    return dict(space=space, dist=dist, configs=configs, spec=spec, settings=settings,
                figure=figure, bounds=bounds)


def run(args) -> int:
    t_start = time.perf_counter()
    try:
        setup = _check_args(args)
    except ValueError as e:
        raise _usage(e) from None
    from jaxvcs.run_guard import RunRefused, guarded_run, interrupted_code, kept_line
    prog = "jaxvcs tune"
    ckpt = args.out[:-5] + ".ckpt.json"
    try:
        figure = setup["figure"]
        twin = [figure[:-4] + ".pdf"] if figure and figure.lower().endswith(".png") else []
        with guarded_run(prog, args.out, [figure, ckpt] + twin,
                         ["jaxvcs"] + list(getattr(args, "_argv", []))):
            try:
                return _run(args, setup, t_start)
            except KeyboardInterrupt as e:
                from jaxvcs.run_folder import continue_hint
                print(kept_line(prog, e, [ckpt if args.resume else None], continue_hint(args)),
                      file=sys.stderr)
                return interrupted_code(e)
            except OSError as e:   # a checkpoint or partial-results write
                kept = f"; the last checkpoint is kept in {ckpt}" \
                    if args.resume and os.path.exists(ckpt) else ""
                print(f"{prog}: error: cannot write {e.filename!r}: {e.strerror}{kept}",
                      file=sys.stderr)
                return 1
    except RunRefused as e:
        print(str(e), file=sys.stderr)
        return e.code


def _log(args, text):
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _live_display(args, label, total, unit, first_phase):
    """A live line (jaxvcs.progress) when stderr is a terminal and not --quiet, else None
    (then the plain per-row lines are printed)."""
    from jaxvcs.progress import ProgressDisplay
    display = ProgressDisplay(label, total, unit, quiet=args.quiet)
    if not display.live:
        display.close()
        return None
    display.phase(first_phase)
    return display


def _show_row(args, live, row, line):
    if live is None:
        _log(args, line)
        return
    done = row.get("iteration", row.get("evaluation", 0)) + 1
    loss = row["loss"]
    live.update(done, note=f"loss {loss if isinstance(loss, str) else format(loss, '.4g')}, "
                           f"peak v_cmd {row.get('aux_constraint', float('nan')):.3g} V")


def _run(args, setup, t_start) -> int:
    import jax
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import jaxvcs
    from jaxvcs.io import atomic_write_json, provenance
    from jaxvcs.paper import paper_gains, paper_params
    from jaxvcs.params import tree_astype
    from jaxvcs.scenarios import sample_scenarios
    from tuning import baseline as bl
    from tuning.objective import make_evaluator, make_value_and_grad
    from tuning.tuner import CheckpointMismatch, fingerprint, format_row, tune
    from tuning.validate import evaluate_gain_sets, table, verdict
    from jaxvcs.run_folder import continue_hint
    from jaxvcs.validate import validate
    from jaxvcs.compile_cache import first_call_reported

    space, spec, settings = setup["space"], setup["spec"], setup["settings"]
    cfg_train, cfg_val = setup["configs"]["train"], setup["configs"]["val"]
    dtype = jnp.float64 if args.dtype == "float64" else jnp.float32
    train = sample_scenarios(setup["dist"], args.train, seed=args.train_seed)
    holdout = sample_scenarios(setup["dist"], args.holdout, seed=args.holdout_seed)
    base_gains = paper_gains()
    template = paper_params(cfg_train, dtype=dtype, gains=base_gains, p0_seed=args.p0_seed)
    try:
        validate(template, cfg_train)  # tables, gains, path, step: before any compilation
    except ValueError as e:
        print(f"jaxvcs tune: error: {e}", file=sys.stderr)
        from jaxvcs.run_folder import remove_if_empty
        remove_if_empty(getattr(args, "_run_folder", None))
        return 2
    from jaxvcs.run_folder import announce
    announce(args)
    z0 = space.encode(base_gains)
    train_dev = jax.tree_util.tree_map(jnp.asarray, tree_astype(train, dtype))
    vg = make_value_and_grad(space, template, cfg_train, spec, args.grad_mode)
    ckpt = args.out[:-5] + ".ckpt.json" if args.resume else None
    run_fp = fingerprint(repr(cfg_train), repr(spec), args.grad_mode, args.p0_seed,
                         template, train)
    # the traced gradient program is saved and reused by an identical later run
    vg = first_call_reported(vg, f"the {args.grad_mode}-mode gradient, {args.train} "
                                 "scenarios", key=f"tune|{run_fp}|{space.to_json()}")
    _log(args, f"tune: {args.controller}, gains {list(space.names)}, {args.train} training "
               f"scenarios ({args.scenarios}, seed {args.train_seed}), {args.dtype}, dt = "
               f"{cfg_train.dt:g} s, horizon {cfg_train.horizon:g} s, {args.grad_mode}-mode "
               "gradients; compiling ...")

    options = {k: v for k, v in vars(args).items()
               if k != "command" and not k.startswith("_")}
    meta = dict(format="jaxvcs-tune/1",
                created=datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"),
                command=["jaxvcs"] + list(getattr(args, "_argv", [])),
                provenance=provenance(), options=options,
                seeds=dict(train=args.train_seed, holdout=args.holdout_seed, tuner=args.seed,
                           p0=args.p0_seed),
                scenario_distribution=setup["dist"], gain_space=space.to_json(),
                objective=dataclasses.asdict(spec),
                tuner_settings=dataclasses.asdict(settings),
                config_train=dataclasses.asdict(cfg_train),
                config_validation=dataclasses.asdict(cfg_val),
                paper_gains={f: float(np.asarray(getattr(base_gains, f)))
                             for f in jaxvcs.Gains._fields})

    def partial(res):
        atomic_write_json(args.out, dict(meta, status="running", tuner=_tuner_json(res)))

    try:
        live = _live_display(args, "tune", settings.steps, "iterations",
                             "compiling the gradient, then iteration 1")
        try:
            res = tune(lambda z, it: vg(z, train_dev), z0, space, settings,
                       checkpoint_path=ckpt, run_fingerprint=run_fp,
                       progress=lambda row: _show_row(args, live, row,
                                                      format_row(row, space, settings.steps)),
                       on_checkpoint=partial, max_iterations=args.max_iterations)
        finally:
            if live:
                live.close()   # end the live line before any message (Ctrl-C included)
    except CheckpointMismatch as e:
        raise _usage(f"{e} (or --no-resume)") from None
    if res.status == "running":
        _log(args, f"tune: stopped by --max-iterations after iteration {res.iterations}; "
                   f"state kept in {ckpt}; {continue_hint(args)}")
        return 0
    tuned = space.decode(jnp.asarray(res.z_best), base_gains)
    _log(args, f"tune: {res.status} after {res.iterations} iterations ({res.rejected} "
               f"rejected), best feasible iterate {res.best_iteration}: {res.gains_best}")

    gain_sets = {"paper": base_gains, "tuned": tuned}
    base_res = None
    method = args.baseline
    if method == "auto":
        method = bl.available_methods()[0]
    if method != "none":
        evals = args.baseline_evals or res.iterations
        ev = first_call_reported(make_evaluator(space, template, cfg_train, spec),
                                 f"the baseline's loss, {args.train} scenarios")
        _log(args, f"baseline: {method}, {evals} evaluations x {args.train} scenarios "
                   f"(= the tuner's {res.iterations} x {args.train} rollouts)")

        def evaluate(z):
            loss, aux, _ = ev(jnp.asarray(z, dtype), train_dev)
            return loss, aux

        live_b = _live_display(args, method, evals, "evaluations",
                               "compiling the loss, then evaluation 1")

        def show(row):
            _show_row(args, live_b, row,
                      f"baseline eval {row['evaluation'] + 1:>3}/{evals} | loss "
                      f"{row['loss'] if isinstance(row['loss'], str) else format(row['loss'], '.5g')}"
                      f" | Cf {row['aux_risk_cf']:.5g} | peak v_cmd "
                      f"{row['aux_constraint']:.4g} V{'' if row['feasible'] else ' | INFEASIBLE'}"
                      f" | {row['seconds']:.1f} s")
        try:
            base_res = bl.search(evaluate, z0, space, evals, method=method, seed=args.seed,
                                 v_limit=spec.v_limit, progress=show)
        finally:
            if live_b:
                live_b.close()
        gain_sets[method] = space.decode(jnp.asarray(base_res["z_best"]), base_gains)

    _log(args, f"validation: {len(gain_sets)} gain sets on {args.holdout} held-out scenarios "
               f"(seed {args.holdout_seed}), dt = {cfg_val.dt:g} s")
    val_template = paper_params(cfg_val, dtype=dtype, gains=base_gains, p0_seed=args.p0_seed)
    val = evaluate_gain_sets(val_template, holdout, cfg_val, gain_sets,
                             chunk_size=args.chunk)
    ver = verdict(val, v_limit=spec.v_limit)
    if base_res is not None:
        ver_base = verdict(val, candidate=method, v_limit=spec.v_limit)
    wall = time.perf_counter() - t_start

    print(f"held-out: {args.holdout} scenarios ({args.scenarios}, seed {args.holdout_seed}), "
          f"{args.dtype}, dt = {cfg_val.dt:g} s; Cf in m s, voltages in V")
    print(table(val))
    print(f"tuned gains: " + ", ".join(f"{k} = {v:.5g}" for k, v in res.gains_best.items()))
    if base_res is not None:
        print(f"{method} gains: " + ", ".join(f"{k} = {v:.5g}"
                                                for k, v in base_res["gains_best"].items()))
    red = ver["mean_cf_reduction"]
    print(f"target (mean Cf -25 % vs paper, held-out peak v_cmd <= {spec.v_limit:g} V, no "
          f"failure): {'PASSED' if ver['passed'] else 'NOT MET'}: mean Cf "
          f"{'n/a' if red is None else format(-100 * red, '+.1f') + ' %'}, peak v_cmd "
          f"{ver['peak_v_cmd']:.4g} V, failed {ver['n_failed']}")
    print(f"rollouts: gradient tuner {res.iterations} x {args.train} (wall "
          f"{res.wall_s:.0f} s in this call)" + (
              f", {method} {base_res['evaluations']} x {args.train} (wall "
              f"{base_res['wall_s']:.0f} s)" if base_res else "") + f"; total wall {wall:.0f} s")

    body = dict(meta, status=res.status, tuner=_tuner_json(res),
                baseline=base_res, validation={
                    k: dict(summary=v["summary"], timing=v["timing"],
                            cf=v["metrics"]["cf"], v_cmd_peak=v["metrics"]["v_cmd_peak"],
                            failed=v["failed"]) for k, v in val.items()},
                verdict=ver, verdict_baseline=ver_base if base_res else None, wall_s=wall)
    # figure first, results file last (the JSON is the record of the run)
    try:
        if setup["figure"]:
            from tuning.figure import convergence_figure
            convergence_figure(setup["figure"], res.history, base_res, space,
                               spec.v_limit, args.train, val)
        atomic_write_json(args.out, body)
    except OSError as e:
        kept = f"; the tuner's state is kept in {ckpt}" if ckpt and os.path.exists(ckpt) \
            else ""
        print(f"jaxvcs tune: error: cannot write {e.filename!r}: {e.strerror}{kept}",
              file=sys.stderr)
        return 1
    if ckpt and os.path.exists(ckpt):
        os.unlink(ckpt)
    print(f"wrote {args.out}" + (f" and {setup['figure']}" if setup["figure"] else ""))
    return 0


def _tuner_json(res) -> dict:
    return dict(status=res.status, iterations=res.iterations, rejected=res.rejected,
                resumed_from=res.resumed_from, best_iteration=res.best_iteration,
                best_loss=res.best_loss, best_feasible=res.best_feasible,
                gains_best=res.gains_best, z_best=res.z_best, history=res.history,
                wall_s=res.wall_s)
