"""``jaxvcs bound``: the open-loop optimal-control lower bound Cf* of one scenario.

    jaxvcs bound                               # the paper's nominal case, 6 s
    jaxvcs bound --scenarios robustness --index 3 --horizon 2
    jaxvcs bound --robot examples/robots/planar2.urdf --task examples/tasks/planar2_circle.toml

Any robot and task space (--robot, --task: planar, position or pose,
docs/task_spaces.md): the cost is ||X~|| of the task's space.

Solves :func:`jaxvcs.studies.optimal_control.solve_bound` (float64), replays the optimal voltages
through the plant, repeats the solve with the knot spacing and the step halved (the
refinement check, ``--no-refine`` to skip), rolls out the controllers with the paper's
gains on the same scenario (``--compare CONTROLLER ...`` for others, a plug-in too;
``--no-compare`` to skip) and writes the optimal voltages,
the refinement and the comparison to ``--out`` (JSON) and a figure beside it.

Refused in one line (docs/refusals.md): a scenario with drive-train effects (the bound's
plant is the ideal motor) or measurement noise (the bound has no measurement; the compared
rollouts run without it).
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time

from jaxvcs.cli.common import (HelpFormatter, add_output_options, add_task_robot_options,
                               number_type, output_paths)

COMPARED = ("conventional", "legendre", "none")
# Largest --index: the scenario is draw number INDEX of the distribution, and the draws
# before it are made too (prefix-stable sampling), so an index of 1e12 would allocate TiB.
MAX_INDEX = 99_999


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "bound", help="optimal-control lower bound Cf* of a scenario (any controller's Cf "
                      "is above it)",
        description="Compute the smallest Cf any voltage signal |v| <= v_max reaches on a "
                    "scenario's true plant from the paper's start (open-loop optimal "
                    "control by stabilized single shooting and L-BFGS, float64), check it "
                    "on a grid twice as fine, and compare with the controllers. Any robot "
                    "and task space (--robot, --task: planar, position or pose): the cost "
                    "is ||X~|| of the task's space.",
        formatter_class=HelpFormatter)
    from jaxvcs.studies.scenarios import preset_names
    p.add_argument("--scenarios", default="paper", metavar="FILE_OR_PRESET",
                   help=f"scenario distribution (preset {preset_names()}, or .json / "
                        ".toml); the scenario is its draw number --index")
    add_task_robot_options(p)
    p.add_argument("--index", type=number_type(int, 0), default=0,
                   help=f"which sampled scenario, 0 to {MAX_INDEX}")
    p.add_argument("--seed", type=number_type(int, 0), default=None,
                   help="scenario seed (default: the distribution's)")
    p.add_argument("--horizon", type=number_type(float, 0, strict=True), default=6.0,
                   help="task duration, s")
    p.add_argument("--dt", type=number_type(float, 0, strict=True), default=1e-3,
                   help="integration step, s")
    p.add_argument("--knot-dt", type=number_type(float, 0, strict=True), default=5e-3,
                   help="spacing of the voltage knots, s (a multiple of --dt)")
    p.add_argument("--window", type=number_type(float, 0, strict=True), default=1.0,
                   help="optimize on [0, WINDOW] first, then polish on the horizon, s")
    p.add_argument("--iterations", type=number_type(int, 0), default=150,
                   help="L-BFGS iterations per smoothing stage")
    p.add_argument("--polish", type=number_type(int, 0), default=60,
                   help="L-BFGS iterations on the whole horizon after the window")
    p.add_argument("--feedback-gain", type=number_type(float, 0), default=50.0,
                   help="k_fb of the stabilizing term, 1/s (conditioning only)")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=True,
                   help="solve again with knot spacing and step halved and report the change")
    p.add_argument("--compare", nargs="*", default=None, metavar="CONTROLLER",
                   help="controllers rolled out with their default gains (the paper's for "
                        "the built-in ones) on the scenario, each a registered name or a "
                        "plug-in 'module:Class' / 'FILE.py:Class' (default, and --compare "
                        f"alone: {' '.join(COMPARED)})")
    p.add_argument("--no-compare", action="store_true", help="roll out no controller")
    add_output_options(p, "bound")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _log(args, text):
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def scenario_runs(args, controllers=("none",), dt=None, plant=None):
    """(Study, {run name: (spec, Config, Params)}) of controllers on draw --index of
    --scenarios (at --seed) on the robot / task of the options, each with its own default
    gains (the paper's for the built-in ones) and state: the options' StudySpec
    (:func:`jaxvcs.cli.study_options.study_spec`) on a grid of step dt (None: the
    controller's own), built (plant: an already loaded Plant) and its template's scenario
    replaced by the draw."""
    import jax
    import numpy as np

    from jaxvcs.cli.study_options import study_spec
    from jaxvcs.sim.params import tree_astype
    study = study_spec(args, controllers=tuple(controllers),
                       grids=(("run", dt),)).build(plant)
    draws = study.batches["scenario"]
    one = tree_astype(jax.tree_util.tree_map(lambda a: np.asarray(a)[args.index], draws),
                      study.dtype)
    return study, {name: (r.spec, r.config, r.template._replace(scenario=one))
                   for name, r in study.runs.items()}


def refuse_unmodelled(source, scenario) -> None:
    """ValueError (one line, naming --scenarios) if the scenario has what jaxvcs bound does
    not model (docs/refusals.md): drive-train effects (the open-loop plant is the ideal
    motor) or measurement noise (the bound has no measurement and its compared rollouts
    run without noise). Silently dropped, either would give another problem's numbers."""
    import numpy as np

    from jaxvcs.model import drive_train
    from jaxvcs.studies.optimal_control import DRIVE_TRAIN_REFUSAL
    from jaxvcs.studies.scenarios import NOISE_FIELDS
    effects = drive_train.effects_of(scenario)
    if effects:
        fields = [f for f in drive_train.FIELDS
                  if np.any(np.asarray(getattr(scenario, f)) != drive_train.DEFAULTS[f])]
        raise ValueError(f"--scenarios {source}: {DRIVE_TRAIN_REFUSAL}, and this scenario "
                         f"has {', '.join(effects)} ({', '.join(fields)}): choose a "
                         "distribution without them (e.g. --scenarios paper); jaxvcs "
                         "montecarlo and jaxvcs tune model the drive train")
    noisy = [f for f in NOISE_FIELDS if np.any(np.asarray(getattr(scenario, f)) != 0)]
    if noisy:
        raise ValueError(f"--scenarios {source}: measurement noise ({', '.join(noisy)}) is "
                         "not modelled by jaxvcs bound (the open-loop bound has no "
                         "measurement and its compared rollouts run without noise): drop the "
                         "noise fields; jaxvcs montecarlo models noise")


COMPARED_BUILTIN = ("conventional", "legendre", "none", "adaptive_jacobian")


def compared_runs(args, plant=None) -> dict:
    """{run name: (spec, Config, Params)} of the controllers ``--compare`` names, each with
    its own default gains (the paper's for the built-in ones) on the bound's scenario and
    plant (a loaded Plant of --robot / --task), checked before anything compiles."""
    if args.no_compare:
        return {}
    from jaxvcs.sim.validation import validate
    _, runs = scenario_runs(args, list(dict.fromkeys(args.compare or COMPARED)), plant=plant)
    for _, config, params in runs.values():
        validate(params, config)
    return runs


def run(args) -> int:
    from jaxvcs.cli.common import EXIT_FAILURE, UsageError
    t_start = time.perf_counter()
    try:
        if args.index > MAX_INDEX:
            raise ValueError(f"--index {args.index}: must be at most {MAX_INDEX} (the "
                             "scenario is that draw of the distribution, the draws before "
                             "it are made too)")
        if args.knot_dt > args.horizon:
            raise ValueError(f"--knot-dt {args.knot_dt:g}: must not be longer than --horizon "
                             f"{args.horizon:g} s")
        figure = output_paths(args)
        ratio = args.knot_dt / args.dt
        if abs(ratio - round(ratio)) > 1e-6 * ratio or ratio < 1:
            raise ValueError(f"--knot-dt {args.knot_dt} must be a whole multiple of --dt "
                             f"{args.dt}")
        import jax
        jax.config.update("jax_enable_x64", True)
        study, runs = scenario_runs(args, dt=args.dt)   # the controller none at --dt
        args._motors_source = study.plant.motors_source
        _, config, params = runs["none"]
        dist, seed = study.dist, study.seeds["scenario"]
        from jaxvcs.sim.validation import validate
        validate(params, config)
        refuse_unmodelled(args.scenarios, params.scenario)
        compared = compared_runs(args, study.plant)
    except ValueError as e:
        raise UsageError(f"jaxvcs bound: error: {e}") from None

    import numpy as np
    from jaxvcs.studies import optimal_control as oc
    from jaxvcs.jobs.io import atomic_write_json, provenance
    from jaxvcs.jobs.run_folder import announce
    announce(args)

    from jaxvcs.model.task_space import space_of
    space = space_of(params.task)
    _log(args, f"bound: {args.scenarios} scenario {args.index} (seed {seed}), {space} task, "
               f"horizon {args.horizon:g} s, dt {args.dt:g} s, knots {args.knot_dt:g} s, window "
               f"{args.window:g} s; compiling ...")

    def show(row):
        if row["iteration"] % 25 == 0:
            _log(args, f"iter {row['iteration']:>4} | stage {row['stage']} eps "
                       f"{row['eps']:.0e} m | loss {row['loss']:.7g} | {row['seconds']:.0f} s")
    kw = dict(knot_dt=args.knot_dt, feedback_gain=args.feedback_gain,
              iterations=args.iterations, window=args.window, polish_iterations=args.polish,
              progress=show)
    res = oc.solve_bound(params, config, **kw)
    _log(args, f"bound: Cf* = {res.cf:.7g} m s ({res.iterations} iterations, "
               f"{res.wall_s:.0f} s); start (exact-model feedback) {res.start_cf:.5g}")
    refinement = None
    if args.refine:
        _log(args, "refinement: knot spacing and step halved, warm-started ...")
        kw_f = dict(kw, window=None, iterations=args.polish, smoothing=oc.DEFAULT_SMOOTHING[-1:])
        kw_f.pop("knot_dt")
        ref = oc.refinement_check(params, config, res, **kw_f)
        refinement = {k: v for k, v in ref.items() if k != "fine_result"}
    compare = compare_rollouts(args, compared, res)
    wall = time.perf_counter() - t_start
    body = dict(
        format="jaxvcs-bound/1",
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        command=["jaxvcs"] + list(getattr(args, "_argv", [])), provenance=provenance(),
        options={k: v for k, v in vars(args).items() if k not in ("command", "_argv")},
        scenario_distribution=dist, seed=seed, index=args.index, task_space=space,
        v_max=np.asarray(params.motors.v_max, float).ravel().tolist(),
        method="stabilized single shooting, L-BFGS, smoothing continuation "
               f"{list(oc.DEFAULT_SMOOTHING)} m (jaxvcs.studies.optimal_control)",
        cf=res.cf, cf_policy=res.cf_policy, window=res.window, window_cf=res.window_cf,
        cf_first=res.cf_first, first_window=res.first_window, start_cf=res.start_cf,
        saturated_fraction=res.saturated_fraction, iterations=res.iterations,
        solve_wall_s=res.wall_s, dt=res.dt, knot_dt=res.knot_dt, horizon=res.horizon,
        feedback_gain=res.feedback_gain, refinement=refinement, controllers=compare,
        t=res.t, v=res.v, u=res.u, err=res.err, history=res.history, wall_s=wall)
    try:
        atomic_write_json(args.out, body)
        if figure:
            bound_figure(figure, body)
    except OSError as e:
        print(f"jaxvcs bound: error: cannot write results: {e}", file=sys.stderr)
        return EXIT_FAILURE
    print(summary(body))
    print(f"wrote {args.out}" + (f" and {figure}" if figure else ""))
    return 0


def compare_rollouts(args, compared: dict, res) -> dict:
    """The results file's ``controllers``: each compared run (:func:`compared_runs`)
    rolled out on the scenario, its Cf against the bound's (res, a BoundResult), the part
    in the first window, its peak voltage, and every 10th sample of its error norm."""
    import numpy as np

    import jaxvcs
    compare = {}
    for name, (spec, cfg, p) in compared.items():
        _log(args, f"rolling out {name} on the scenario ...")
        r = jaxvcs.rollout(p, cfg)
        cf_t = np.asarray(r.trajectory.cf)
        k = int(round(res.first_window / cfg.dt))
        compare[name] = dict(spec=spec, builtin=spec in COMPARED_BUILTIN,
                             cf=float(r.cf), ratio=float(r.cf) / res.cf,
                             cf_first=float(cf_t[k]) if k < len(cf_t) else float(r.cf),
                             dt=cfg.dt,
                             v_cmd_peak=float(r.stats.v_cmd_peak),
                             t=np.asarray(r.trajectory.t)[::10].tolist(),
                             err=_error_norms(p, cfg, r.trajectory)[::10].tolist())
    return compare


def _error_norms(params, config, trajectory):
    """||X~(t_k)|| of a closed-loop trajectory, (N,): the position task's |xd - x| as it
    always was; another space's from its q by the array-form task_error (a pose record's
    xd - x is a difference of rotation vectors, not the orientation error)."""
    import numpy as np
    from jaxvcs.model.task_space import space_of
    space = space_of(params.task)
    if space == "position":
        return np.linalg.norm(np.asarray(trajectory.xd) - np.asarray(trajectory.x), axis=1)
    import jax
    import jax.numpy as jnp
    from jaxvcs.model.task_space import task_error
    from jaxvcs.sim.prepare import true_plant
    robot = true_plant(params)[0]
    xd = jax.vmap(lambda t: params.task.evaluate(t)[0])(jnp.asarray(trajectory.t))
    err = jax.jit(jax.vmap(lambda q, x: jnp.linalg.norm(task_error(robot, q, space, x))))
    return np.asarray(err(jnp.asarray(trajectory.q), xd))


def summary(body: dict) -> str:
    """The printed result: Cf*, where it is spent, the refinement, the controllers."""
    lines = [f"Cf* = {body['cf']:.7g} m s on [0, {body['horizon']:g}] s (dt {body['dt']:g} s, "
             f"knots {body['knot_dt']:g} s); optimum on [0, {body['window']:g}] s alone "
             f"{body['window_cf']:.7g}; spent in the first {body['first_window']:g} s: "
             f"{body['cf_first']:.7g} ({100 * body['cf_first'] / body['cf']:.1f} %); "
             f"saturated {100 * body['saturated_fraction']:.1f} % of motor-steps"]
    ref = body.get("refinement")
    if ref:
        lines.append(f"refinement: dt {ref['coarse']['dt']:g} -> {ref['fine']['dt']:g} s, knots "
                     f"{ref['coarse']['knot_dt']:g} -> {ref['fine']['knot_dt']:g} s: Cf* "
                     f"{ref['coarse']['cf']:.7g} -> {ref['fine']['cf']:.7g} (change "
                     f"{ref['change']:+.2e} m s, {100 * ref['relative_change']:+.3f} %)")
    for name, c in body.get("controllers", {}).items():
        gains = "paper gains" if c.get("builtin", True) else "default gains"
        lines.append(f"{name:<13} {gains}: Cf {c['cf']:.5g} m s = {c['ratio']:.2f} x Cf*; "
                     f"first {body['first_window']:g} s {c['cf_first']:.5g}, rest "
                     f"{c['cf'] - c['cf_first']:.5g} (Cf*: {body['cf_first']:.5g}, "
                     f"{body['cf'] - body['cf_first']:.3g}); peak v_cmd {c['v_cmd_peak']:.4g} V")
    return "\n".join(lines)


def bound_figure(path: str, body: dict) -> None:
    """Optimal voltages over the window, task error (log) and running Cf vs the controllers."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxvcs.jobs.io import atomic_save_figure

    t, v, err = (np.asarray(body[k]) for k in ("t", "v", "err"))
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_v, ax_e, ax_c = fig.subplots(1, 3)
    w = t <= max(body["window"], 0.5) if body["window"] < body["horizon"] else t <= 1.0
    for i in range(v.shape[1]):
        ax_v.step(t[w], v[w, i], where="post", lw=1.0, label=f"motor {i + 1}")
    vmax = float(np.max(np.abs(v))) if v.size else 0.0
    limits = sorted(set(body.get("v_max", [40.0])))   # a result of before v_max: 40 V
    for lim in limits:
        for s in (1, -1):
            ax_v.axhline(s * lim, color="k", ls="--", lw=0.8,
                         label=f"±{lim:g} V limit" if s == 1 else None)
    ax_v.set(xlabel="t (s)", ylabel="applied voltage (V)",
             title=f"optimal voltages (peak {vmax:.1f} V)")
    ax_v.legend(fontsize=8, loc="lower right")
    ax_e.semilogy(t, np.maximum(err, 1e-12), "k", lw=1.2, label="optimum")
    dt = body["dt"]
    cum = np.concatenate([[0.0], np.cumsum(err[:-1]) * dt])
    ax_c.plot(t, cum, "k", lw=1.5, label=f"optimum, Cf* = {body['cf']:.4g}")
    for name, c in body.get("controllers", {}).items():
        tc, ec = np.asarray(c["t"]), np.asarray(c["err"])
        gains = "paper gains" if c.get("builtin", True) else "default gains"
        ax_e.semilogy(tc, np.maximum(ec, 1e-12), lw=0.9, label=f"{name} ({gains})")
        ax_c.plot(tc, np.concatenate([[0.0], np.cumsum(ec[:-1] * np.diff(tc))]), lw=0.9,
                  label=f"{name}: {c['cf']:.4g} ({c['ratio']:.2f}x)")
    from jaxvcs.model.task_space import resolve
    space = body.get("task_space", "position")
    pose = resolve(space).orientation   # its X~ = (p_d - p, e) mixes m and rad
    ax_e.set(xlabel="t (s)", ylabel="‖X̃‖ (m, rad)" if pose else "‖X̃‖ (m)",
             title="task error" if space == "position" else f"task error ({space})")
    ax_e.legend(fontsize=8)
    ax_c.set(xlabel="t (s)", title="running cost",
             ylabel="∫‖X̃‖dt (m·s, rad·s)" if pose else "∫‖X̃‖dt (m·s)")
    ax_c.legend(fontsize=8, loc="lower right")
    bound = f"{limits[0]:g} V" if len(limits) == 1 else "v_max"
    fig.suptitle(f"open-loop optimal control, |v| ≤ {bound}, dt {dt:g} s, knots "
                 f"{body['knot_dt']:g} s", fontsize=10)
    atomic_save_figure(fig, path, dpi=150)
