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

Bad options end with exit code 2 and one line, before anything is compiled. This module
has the options and the check phase (the options' StudySpec, :mod:`jaxvcs.studies.spec`);
the run's phases are in :mod:`jaxvcs.cli.tune_run`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from jaxvcs.cli.common import number_type as _type
from jaxvcs.cli.common import (HelpFormatter, add_output_options, add_progress_options,
                               deprecated, output_paths)
from jaxvcs.model.dynamics import STACKED_FROM_LINKS
from jaxvcs.cli.tune_dynamics import (SMALL_TUNE_STEPS, SMALL_TUNE_STEPS_REVERSE,
                                      gradient_steps, resolved_dynamics)
from tuning.tuner import TunerSettings
# the run's lines, its gains file and its nominal bound, shared with cli.tune_run (their
# public names stay here too)
from jaxvcs.cli.tune_report import (BOUND_KEYS, gains_file_body, limit_line,  # noqa: F401
                                    nominal_bound, nominal_comparison, non_finite_why,
                                    result_line)

BASELINES = ("auto", "cmaes", "random", "none")
# --schedule auto: this spline where the controller tunes the paper's smoothstep (46)
# (k0, k1, T among its tunable gains) and no --tuned list is given; else paper
AUTO_SCHEDULE = "spline:6"
SMOOTHSTEP = ("k0", "k1", "T")
# The voltages of the tuner are the robot's own: its motors' v_max (the tightest joint's
# where they differ; tuning.objective.ObjectiveSpec.joint_limits). The defaults below are
# written for the paper's SCARA, whose motors have v_max = 40 V, and scale with the
# limit (v_limit * x / 40), so the SCARA's tuning is exactly as before:
SCARA_LIMIT = 40.0
# --v-target: the penalty on the soft peak starts 2 V below 40 V
DEFAULT_V_TARGET = 38.0
# --v-margin: a training iterate must peak this far below the limit
DEFAULT_V_MARGIN = 2.0
# --nominal-cap auto with a spline schedule, V: the training limit (40 - --v-margin 2 =
# 38 V) less 3 V for the robust term u_r, which adds to the capped nominal voltage
AUTO_NOMINAL_CAP = 35.0


def scaled_to_limit(volts: float, v_limit: float) -> float:
    """A default written for the SCARA's 40 V, at the limit v_limit (V): volts * v_limit /
    40 (exactly volts at 40 V)."""
    return volts if v_limit == SCARA_LIMIT else volts * v_limit / SCARA_LIMIT


def _nominal_cap(text):
    """--nominal-cap: 'auto', 'none' or a voltage > 0 (float)."""
    if text in ("auto", "none"):
        return text
    return _type(float, 0, strict=True)(text)


def resolved_schedule(schedule: str, controller: str, gains) -> str:
    """--schedule with auto resolved: AUTO_SCHEDULE for a controller whose tunable gains
    include the smoothstep (46) when --tuned is not given, else paper (the controller's
    own gains: a plug-in's, the adaptive Jacobian's constant kp, or the user's list)."""
    from tuning.params import default_tuned, is_schedule_name
    if schedule == "auto":
        schedule = AUTO_SCHEDULE if gains is None and set(SMOOTHSTEP) <= set(
            default_tuned(controller)) else "paper"
    named = [n.strip() for n in (gains or "").split(",") if is_schedule_name(n.strip())]
    if named and schedule == "paper":
        raise ValueError(f"--tuned names the spline's parameters {named}: give --schedule "
                         "spline:M too")
    return schedule


def resolved_nominal_cap(nominal_cap, schedule: str, v_limit: float = SCARA_LIMIT):
    """The nominal cap in V (or None: off) of --nominal-cap and --schedule: auto is
    AUTO_NOMINAL_CAP at the robot's limit v_limit (35 V at the SCARA's 40 V, 7 V at 8 V)
    with a spline schedule and off with the paper's."""
    if nominal_cap == "auto":
        return None if schedule == "paper" else scaled_to_limit(AUTO_NOMINAL_CAP, v_limit)
    return None if nominal_cap == "none" else float(nominal_cap)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "tune", help="gradient gain tuning under the voltage limit",
        description="Tune the controller gains by gradient descent (optax Adam, exact "
                    "forward-mode gradients of Cf through the rollout) on sampled "
                    "scenarios under the motors' voltage limit v_max (the robot's own, "
                    "per joint; 40 V on the paper's SCARA) on the commanded voltage; "
                    "compare with "
                    "a gradient-free tuner and the starting gains (the paper's, a law's "
                    "default gains, or --init FILE) on held-out scenarios.",
        formatter_class=HelpFormatter)
    from jaxvcs.cli.common import CONTROLLER_HELP, add_task_robot_options
    p.add_argument("--controller", default="legendre", metavar="CONTROLLER",
                   help=CONTROLLER_HELP + "; the tuner varies the gains it declares "
                        "tunable (or --tuned)")
    add_task_robot_options(p)
    p.add_argument("--train", type=_type(int, 1), default=256,
                   help="training scenarios")
    p.add_argument("--holdout", type=_type(int, 1), default=256,
                   help="held-out scenarios (never seen by the tuners)")
    from jaxvcs.studies.scenarios import preset_names
    p.add_argument("--scenarios", default="robustness", metavar="FILE_OR_PRESET",
                   help=f"scenario distribution: a preset {preset_names()} (fitted to the "
                        "robot's joints) or a .json / .toml file")
    p.add_argument("--train-seed", type=_type(int, 0), default=1,
                   help="seed of the training scenarios")
    p.add_argument("--holdout-seed", type=_type(int, 0), default=2,
                   help="seed of the held-out scenarios (must differ from --train-seed)")
    _add_tuner_options(p)
    _add_objective_options(p)
    p.add_argument("--dt", type=_type(float, 0, strict=True), default=None,
                   help="integration step while tuning, s (default: the controller's)")
    p.add_argument("--val-dt", type=_type(float, 0, strict=True), default=None,
                   help="integration step of the held-out validation, s (default: the "
                        "controller's)")
    p.add_argument("--horizon", type=_type(float, 0, strict=True), default=6.0,
                   help="simulated time of every rollout, s")
    from jaxvcs.cli.common import add_sampling_options
    add_sampling_options(p)   # tune for a sampled-data controller (training and held-out)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="floating point precision of the rollouts")
    p.add_argument("--grad-mode", choices=("forward", "reverse"), default="forward",
                   help="forward-mode gradients (one JVP per gain; fastest for the 6 "
                        "gains) or checkpointed reverse mode")
    p.add_argument("--dynamics", choices=("auto", "unrolled", "stacked"), default="auto",
                   help="how RNEA and the mass matrix are traced: unrolled into scalars "
                        "(fastest to run) or link-stacked (the same forces to rounding; "
                        "on the Panda the gradient program compiles about 2x faster and a "
                        "batch of 64 scenarios runs 2.3x slower); auto: stacked on chains "
                        f"of {STACKED_FROM_LINKS} links or more for a run of at most "
                        f"{SMALL_TUNE_STEPS} gradient scenario-steps (--train x steps of "
                        f"--horizon x --steps; {SMALL_TUNE_STEPS_REVERSE} with --grad-mode "
                        "reverse), whose time is mostly compiling, unrolled above and on "
                        "shorter chains (Config.dynamics)")
    p.add_argument("--baseline", choices=BASELINES, default="auto",
                   help="gradient-free tuner (auto: cmaes, a dependency of jaxvcs; where "
                        "the cma package is missing, random search with a warning, named "
                        "in the results file)")
    p.add_argument("--baseline-evals", type=_type(int, 1), default=None,
                   help="baseline loss evaluations (default: the gradient tuner's "
                        "iterations, i.e. the same number of rollouts)")
    p.add_argument("--tuner-seed", dest="seed", type=_type(int, 0), default=0,
                   help="seed of the tuner (initial jitter) and of the baseline (the "
                        "scenarios' seeds are --train-seed and --holdout-seed; --seed, as "
                        "montecarlo and bound name a scenario seed, is the old spelling)")
    p.add_argument("--seed", dest="seed", type=_type(int, 0), default=argparse.SUPPRESS,
                   action=deprecated("--tuner-seed"), help=argparse.SUPPRESS)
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
    add_progress_options(p, "iteration")
    return p


def _add_tuner_options(p) -> None:
    """The gradient tuner's options: iterations, starting gains, tuned names, their
    boxes, Adam's step and its decay, clipping, early stop, checkpoints."""
    p.add_argument("--steps", type=_type(int, 1), default=40,
                   help="maximum gradient iterations")
    p.add_argument("--init", default=None, metavar="FILE",
                   help="starting gains: a JSON / TOML gains file as `jaxvcs montecarlo "
                        "--gains FILE` reads (overrides of the controller's gains by name; "
                        "a table named after a controller applies to it only), e.g. a "
                        "previous run's OUT_STEM.gains.json (default: the paper's gains of "
                        "a paper controller, else the law's default_gains)")
    p.add_argument("--gains", dest="tuned", default=argparse.SUPPRESS, metavar="NAMES",
                   action=deprecated("--tuned NAMES (the starting gains file is --init "
                                     "FILE)"), help=argparse.SUPPRESS)
    p.add_argument("--tuned", default=None, metavar="NAMES",
                   help="comma-separated names of the controller's gains to tune "
                        "(default: the controller's tunable ones with the --schedule's "
                        "parameters, e.g. kp.k0,kp.inc0,...,kp.inc5,kp.T,lam,beta,gamma for "
                        "legendre; k0,k1,T,lam,beta,gamma with --schedule paper)")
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


def _add_objective_options(p) -> None:
    """What is minimized and under which limits: the risk, the voltage target and
    margin, the held-out gate, the verdict's target, the schedule, the nominal cap, the
    bound and the penalty."""
    p.add_argument("--risk", choices=("mean", "cvar", "worst"), default="mean",
                   help="what is minimized over the training batch: the mean Cf, the CVaR "
                        "of Cf at --cvar-level, or the worst Cf")
    p.add_argument("--cvar-level", type=_type(float, 0, strict=True), default=0.9,
                   help="with --risk cvar: the level, in (0, 1) (0.9: the mean of the worst "
                        "10 %%)")
    p.add_argument("--v-target", type=_type(float, 0, strict=True), default=None,
                   help="the penalty on the soft peak commanded voltage starts here, V "
                        "(default: 95 %% of the robot's v_max: 38 V at the SCARA's 40 V; "
                        "where the joints' limits differ, voltages are scaled to the "
                        "tightest joint's v_max)")
    p.add_argument("--v-margin", type=_type(float, 0), default=None,
                   help="an iterate is feasible on the training batch only if its peak "
                        "commanded voltage over all training scenarios (the max) stays this "
                        "far below the robot's v_max, V: a margin for unseen scenarios "
                        "(default: 5 %% of v_max: 2 V at the SCARA's 40 V)")
    p.add_argument("--holdout-candidates", type=_type(int, 1), default=5, metavar="K",
                   help="the answer must also meet the robot's v_max with no failure on the "
                        "held-out scenarios: the K best training-feasible iterates are "
                        "checked in order of training loss and the first that passes is "
                        "returned (none passes: the run says so and returns no gains)")
    p.add_argument("--target", type=_type(float, 0, strict=True), default=None,
                   metavar="PERCENT",
                   help="print a verdict: held-out mean Cf at least PERCENT %% below the "
                        "starting gains (the paper's, the law's default or --init's) at <= "
                        "v_max with no failure; PERCENT in (0, 100) (default: no verdict)")
    p.add_argument("--schedule", default="auto", metavar="auto|paper|spline:M[:axis]",
                   help="Kp(t) searched by the tuner. spline:M: a monotone spline with M "
                        "intervals (jaxvcs.control.schedules.MonotoneSpline; tuning kp.k0, "
                        "kp.inc0..M-1, kp.T) started on the paper's smoothstep (46), which "
                        "it equals for M >= 3; spline:M:axis: one such spline per task "
                        "axis, diag(Kp(t)) (tuning kp.k0.x, kp.inc0.x, ..., kp.inc{M-1}.z "
                        "and one kp.T). paper: the smoothstep itself (tuning k0, k1, "
                        "T), or the controller's own gains. auto: "
                        f"{AUTO_SCHEDULE} for a controller tuning the smoothstep (legendre, "
                        "conventional, none) without --tuned, else paper. A simulation "
                        "keeps the paper's schedule; the tuner searches the richer curve "
                        "unless told otherwise, as the smoothstep's three numbers leave "
                        "most of the reachable Cf on the robustness preset unreached "
                        "under the 40 V limit (README, Gain tuning)")
    p.add_argument("--nominal-cap", type=_nominal_cap, default="auto",
                   metavar="V|auto|none",
                   help="saturation-aware nominal term, a documented extension of the "
                        "paper's controller: scale Kp X~ so the nominal voltage stays within "
                        f"V volts (Config.nominal_cap). auto: {AUTO_NOMINAL_CAP:g} / "
                        f"{SCARA_LIMIT:g} of the robot's (tightest) v_max with a spline "
                        f"schedule ({AUTO_NOMINAL_CAP:g} V at the SCARA's {SCARA_LIMIT:g} V: "
                        "3 V left below the training limit 38 V for the robust term), none "
                        "with --schedule paper (the paper's controller); none: off")
    p.add_argument("--bound", default="auto", metavar="FILE|auto|none",
                   help="Cf* of the nominal scenario for the ratios: a 'jaxvcs bound' JSON, "
                        "auto (the committed results/bound.json when its horizon matches) "
                        "or none")
    p.add_argument("--penalty", type=_type(float, 0), default=0.05,
                   help="penalty weight per V^2 of excess (per scenario)")
    p.add_argument("--sharpness", type=_type(float, 0, strict=True), default=4.0,
                   help="log-sum-exp sharpness of the soft peak, 1/V")


def reference_label(controller: str, init) -> str:
    """What the starting gains are called in the tables and the verdict: ``initial``
    (--init FILE), ``paper`` (a built-in controller of the paper: legendre,
    conventional, none, adaptive_jacobian) or ``default`` (a law's own default_gains)."""
    if init:
        return "initial"
    from jaxvcs.control import controllers
    return "paper" if type(controllers.get(controller)).__module__.startswith(
        "jaxvcs.") else "default"


def _usage(message):
    from jaxvcs.cli.common import UsageError
    return UsageError(f"jaxvcs tune: error: {message}")


def bounds_file(path) -> dict | None:
    """{gain: (lower, upper)} of a --bounds file (None without one; ValueError naming the
    entry that is not a pair of numbers)."""
    if not path:
        return None
    from jaxvcs.studies.scenarios import load_table
    bounds = {}
    for k, v in load_table(path, what="bounds").items():
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           for x in v)):
            raise ValueError(f"bounds file {path!r}: {k} = {v!r} must be a pair "
                             "[lower, upper] of numbers")
        bounds[k] = (float(v[0]), float(v[1]))
    return bounds


def tuned_schedule(args, plant) -> tuple:
    """(the Kp(t) the tuner searches, or None for the controller's own; the default
    tuned names) of the resolved --schedule: a MonotoneSpline started on the paper's
    smoothstep, or --init's kp_spline of the same shape (ValueError, in the options'
    words, for a malformed --schedule or a per-axis spline on a task of other than 3
    axes)."""
    from jaxvcs.cli.common import schedule_options
    from tuning.params import default_tuned
    schedule, default = None, default_tuned(args.controller)
    if args.schedule != "paper":
        parts = args.schedule.split(":")
        m, per_axis = (parts + [""])[1], parts[2:] == ["axis"]
        if parts[0] != "spline" or not m.isdigit() or int(m) < 1 or \
                parts[2:] not in ([], ["axis"]):
            raise ValueError(f"--schedule {args.schedule!r}: must be auto, paper, spline:M "
                             "or spline:M:axis (M >= 1 intervals)")
        from jaxvcs.control.schedules import MonotoneSpline
        from tuning.params import schedule_names
        if per_axis and plant.get("task") is not None:
            from jaxvcs.model.task_space import dimension, space_of
            space_name = space_of(plant["task"])
            if dimension(space_name) != 3:
                raise ValueError(f"--schedule {args.schedule}: one spline per task axis is "
                                 f"written for the 3 axes x, y, z (kp.k0.x, ...); the "
                                 f"{space_name} task has {dimension(space_name)}: use "
                                 f"--schedule spline:{m} (one curve for every axis)")
        schedule = MonotoneSpline.paper_like(int(m), per_axis=per_axis)
        start_spline, _ = schedule_options(args.init, args.controller)
        if start_spline is not None:   # a previous spline run's answer as the start
            import jax
            import numpy as np
            shapes = lambda tree: [np.shape(x) for x in jax.tree_util.tree_leaves(tree)]
            if shapes(start_spline) != shapes(schedule):
                raise ValueError(f"--init {args.init!r}: its kp_spline has knots of shape "
                                 f"{shapes(start_spline)[0]}, --schedule {args.schedule} "
                                 f"needs {shapes(schedule)[0]}")
            schedule = start_spline
        default = schedule_names(int(m), per_axis) + tuple(
            n for n in default if n not in ("k0", "k1", "T"))
    return schedule, default


def objective_spec(args, limits: tuple):
    """The ObjectiveSpec of the options at the motors' limits (V per joint; voltages are
    the tightest joint's); ValueError in the options' words."""
    from tuning.objective import ObjectiveSpec
    v_limit = min(limits)
    try:
        spec = ObjectiveSpec(risk=args.risk, cvar_level=args.cvar_level,
                             v_limit=v_limit, v_target=args.v_target,
                             joint_limits=None if len(set(limits)) == 1 else limits,
                             penalty=args.penalty, sharpness=args.sharpness)
    except ValueError as e:
        raise ValueError(f"{e} (the robot's motors' v_max; --v-target must not exceed "
                         "it)") from None
    if not args.v_margin < spec.v_limit:
        raise ValueError(f"--v-margin {args.v_margin}: must be below the limit {spec.v_limit} V")
    return spec


def run_bound(args) -> dict | None:
    """The nominal bound of --bound for the ratios (:func:`nominal_bound`; None with
    --bound none), read before the run starts, so a bad file ends it before, not after."""
    bound = None if args.bound == "none" else nominal_bound(args.bound, args.horizon)
    if bound is not None and (args.task or args.robot not in (None, "scara")):
        # --bound reads a bound of the nominal case (results/bound.json: the paper's
        # circle on the paper's SCARA); another plant's is 'jaxvcs bound --robot --task'
        why = ("this run's --task / --robot differ from the nominal case of the bound (the "
               "paper's circle on the paper's SCARA)")
        if args.bound != "auto":
            raise ValueError(f"--bound {args.bound!r}: {why}; use --bound none")
        bound = dict(path=None, why=why)
    return bound


def _check_args(args):
    """Everything about the options that can be wrong, before JAX compiles anything."""
    from jaxvcs.cli.common import check_controllers, gains_overrides, schedule_options
    from tuning.params import GainSpace
    from tuning.tuner import TunerSettings

    if args.train_seed == args.holdout_seed:
        raise ValueError(f"--train-seed and --holdout-seed are both {args.train_seed}: the "
                         "held-out scenarios must differ from the training ones")
    figure = output_paths(args)
    if not 0 < args.cvar_level < 1:
        raise ValueError(f"--cvar-level {args.cvar_level}: must be in (0, 1)")
    if args.target is not None and not args.target < 100:
        raise ValueError(f"--target {args.target:g}: must be a percentage in (0, 100) (a "
                         "reduction of the mean Cf by 100 % or more is not reachable)")
    bounds = bounds_file(args.bounds)
    check_controllers([args.controller])
    from jaxvcs.cli.study_options import study_spec
    from jaxvcs.studies.spec import load_plant
    loaded = load_plant(study_spec(args))
    args._motors_source = loaded.motors_source
    plant = loaded.kwargs
    args.schedule = resolved_schedule(args.schedule, args.controller, args.tuned)
    schedule, default = tuned_schedule(args, plant)
    names = (tuple(n.strip() for n in args.tuned.split(",") if n.strip())
             if args.tuned else default)
    from jaxvcs.studies.paper import paper_gains
    init = gains_overrides(args.init, args.controller, [args.controller])
    if args.schedule == "paper" and schedule_options(args.init, args.controller)[0] is not None:
        raise ValueError(f"--init {args.init!r}: has a kp_spline (a spline schedule's knots); "
                         "tune it with --schedule spline:M, or leave it out of the file")
    start = paper_gains(args.controller, plant.get("robot"), plant.get("motors"), **init)
    reference = reference_label(args.controller, args.init)
    space = GainSpace.create(names, bounds, controller=args.controller, gains=start)
    space.encode(start, schedule)   # the start must lie in the box
    if bounds:
        from tuning.params import is_schedule_name, schedule_field
        # a schedule parameter's base name ("kp.inc") boxes every one of that kind
        unknown = set(bounds) - set(space.names) - {
            "kp." + schedule_field(n)[0] for n in space.names if is_schedule_name(n)}
        if unknown:
            raise ValueError(f"bounds file {args.bounds!r}: {sorted(unknown)} are not tuned "
                             f"(tuned: {list(space.names)})")
    robot = plant.get("robot")
    from jaxvcs.studies.scenarios import check_table_size
    for option, n in (("--train", args.train), ("--holdout", args.holdout)):
        try:
            check_table_size(n, *((4, 3) if robot is None else (robot.n_links, robot.n_dof)))
        except ValueError as e:
            raise ValueError(f"{option} {n}: {e}") from None
    study = _study(args, loaded, schedule)
    limits = study["joint_limits"]
    v_limit = min(limits)
    # the defaults written for the SCARA's 40 V, at this robot's limit (tightest joint)
    if args.v_target is None:
        args.v_target = scaled_to_limit(DEFAULT_V_TARGET, v_limit)
    if args.v_margin is None:
        args.v_margin = scaled_to_limit(DEFAULT_V_MARGIN, v_limit)
    args.nominal_cap = resolved_nominal_cap(args.nominal_cap, args.schedule, v_limit)
    built = study["study"]
    # --dynamics: the Configs' form of the dynamics (Config.dynamics), traced into every
    # program of the run; auto by the run's size on a long chain
    work = gradient_steps(args.train, study["configs"]["train"].n_steps, args.steps)
    dynamics = resolved_dynamics(args.dynamics, len(study["template"].robot.joint_types),
                                 work, args.grad_mode)
    built = built.with_configs(built.names[0], {
        k: c.replace(nominal_cap=args.nominal_cap, dynamics=dynamics)
        for k, c in study["configs"].items()})
    built.validate()   # tables, gains, path, step: before any compilation
    configs = built.runs[built.names[0]].configs
    from jaxvcs.cli.rerun import check_same_motors
    check_same_motors(args, study["template"].motors)   # --from: the recorded motors
    spec = objective_spec(args, limits)
    bound = run_bound(args)   # read now: a bad file ends the run before it starts
    settings = TunerSettings(steps=args.steps, learning_rate=args.lr, lr_final=args.lr_final,
                             clip_norm=args.clip,
                             patience=args.patience, checkpoint_every=args.checkpoint_every,
                             v_limit=spec.v_limit - args.v_margin, seed=args.seed,
                             init_jitter=args.init_jitter)
    baseline = args.baseline
    if baseline == "cmaes":
        from tuning.baseline import available_methods
        if "cmaes" not in available_methods():
            raise ValueError("--baseline cmaes needs the cma package (pip install cma); or "
                             "use --baseline random")
    return dict(space=space, dist=built.dist, configs=configs, spec=spec, settings=settings,
                figure=figure, bounds=bounds, plant=plant, start=start,
                schedule=schedule, bound=bound, reference=reference,
                train=study["train"], holdout=study["holdout"],
                template=study["template"], dtype=study["dtype"], notes=study["notes"],
                study=built, gradient_steps=work)


def _study(args, plant, schedule) -> dict:
    """The run's scenarios, grids and template: the options' StudySpec
    (:func:`jaxvcs.cli.study_options.study_spec`), built as ``jaxvcs montecarlo`` builds
    its own and then checked, by the caller, by the same :meth:`Study.validate
    <jaxvcs.studies.spec.Study.validate>`, so what montecarlo refuses in one line (a pose
    task on a 3-joint arm, an unreachable path, the drive train with --control-rate, a
    schedule that does not fit the task, ...) ``tune`` refuses in the same line, before
    anything is compiled (ValueError). plant: the loaded Plant; schedule: the tuner's
    Kp(t) (None: the controller's own).

    Returns dict(study, train, holdout, configs={train, val} (without the nominal cap),
    template (the training grid's), dtype, joint_limits: the motors' v_max per joint, V,
    notes).
    """
    import numpy as np

    from jaxvcs.cli.study_options import study_spec
    study = study_spec(args, schedule=schedule, nominal_cap=None).build(plant)
    name = study.names[0]
    run = study.runs[name]
    configs, template = dict(run.configs), run.template
    notes = []
    if "stribeck" in study.drive:
        # the smoothed friction's own fast mode (jaxvcs.sim.stability.friction_step_limit):
        # past its step limit the rollout chatters and its gradient overflows (NaN)
        from jaxvcs.sim.stability import FRICTION_STABILITY_LIMIT, friction_step_limit
        worst = min((friction_step_limit(template, sc) for sc in study.batches.values()),
                    key=lambda w: w["tau"])
        options = dict(train=("--dt", args.dt), val=("--val-dt", args.val_dt))
        for key, (option, dt) in options.items():
            scheme = configs[key].integrator
            limit = FRICTION_STABILITY_LIMIT[scheme] * worst["tau"]
            if configs[key].dt < limit:
                continue
            why = (f"the smoothed Stribeck friction's mode (slope fric_static / fric_smooth "
                   f"on a motor-side inertia Jm + r^2 D_jj, joint {worst['joint'] + 1}) "
                   f"limits {scheme}'s step to {limit:.3g} s (jaxvcs.sim.stability."
                   "friction_step_limit): past it the rollout chatters and its gradient "
                   "overflows")
            if dt is not None:
                raise ValueError(f"{option} {dt:g}: {why}; give {option} below "
                                 f"{limit:.3g}, or a larger fric_smooth in the scenarios")
            own = configs[key].dt
            k = int(np.floor(own / limit)) + 1   # own / k < limit
            configs[key] = study.config(run.spec, own / k)
            notes.append(f"tune: {why}: {option} {configs[key].dt:.4g} s (the "
                         f"controller's step / {k}) instead of the controller's {own:g} s")
    study = study.with_configs(name, configs)
    n = template.robot.n_dof
    limits = tuple(float(v) for v in np.broadcast_to(
        np.asarray(template.motors.v_max, float), (n,)))
    return dict(study=study, train=study.batches["train"],
                holdout=study.batches["holdout"], configs=configs, template=template,
                dtype=study.dtype, joint_limits=limits, notes=notes)


check_args = _check_args   # public name of the check phase (tests, callers)


def run(args) -> int:
    if getattr(args, "from_results", None):   # --from: the recorded study, again
        from jaxvcs.cli.rerun import rerun_args
        again = rerun_args(args)
        try:
            return run(again)
        finally:   # a run folder the rerun made goes with its error (cli._dispatch)
            args._run_folder = getattr(again, "_run_folder", None)
    t_start = time.perf_counter()
    try:
        setup = _check_args(args)
    except ValueError as e:
        raise _usage(e) from None
    from jaxvcs.cli.common import motors_note
    if motors_note(args):
        print(motors_note(args), file=sys.stderr)
    from jaxvcs.jobs.run_guard import RunRefused, guarded_run, interrupted_code, kept_line
    prog = "jaxvcs tune"
    ckpt = args.out[:-5] + ".ckpt.json"
    try:
        figure = setup["figure"]
        twin = [figure[:-4] + ".pdf"] if figure and figure.lower().endswith(".png") else []
        gains_file = args.out[:-5] + ".gains.json"
        with guarded_run(prog, args.out, [figure, ckpt, gains_file] + twin,
                         ["jaxvcs"] + list(getattr(args, "_argv", []))):
            try:
                from jaxvcs.cli.tune_run import run_phases
                return run_phases(args, setup, t_start)
            except KeyboardInterrupt as e:
                from jaxvcs.jobs.run_folder import continue_hint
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
