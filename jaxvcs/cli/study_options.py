"""The one mapping from a command's options to its :class:`jaxvcs.studies.spec.StudySpec`.

``jaxvcs montecarlo``, ``jaxvcs tune`` and ``jaxvcs bound`` share --robot, --task,
--motors, --scenarios, --horizon, --dtype, --p0-seed and the sampling options; they
differ in the batches (montecarlo: --n at --seed; tune: --train at --train-seed and
--holdout at --holdout-seed; bound: the draws up to --index at --seed), the grids
(montecarlo: one by its --integrator rule at --dt; tune: the controller's own at --dt
and --val-dt; bound: the controller's own at --dt) and the gains file (--gains, --init).
"""

from __future__ import annotations


def study_spec(args, **changes):
    """The StudySpec of a parsed command line (args.command names the command); changes:
    fields the command decides itself (tune's schedule, bound's controllers, ...)."""
    from jaxvcs.studies.spec import StudySpec
    common = dict(robot=args.robot, task=args.task, motors=getattr(args, "motors", None),
                  scenarios=args.scenarios, horizon=args.horizon,
                  control_rate=getattr(args, "control_rate", None),
                  control_delay=getattr(args, "control_delay", 0),
                  encoder_counts=getattr(args, "encoder_counts", 0),
                  p0_seed=getattr(args, "p0_seed", 0))
    if args.command == "montecarlo":
        own = dict(controllers=tuple([args.controller] + list(args.compare)),
                   batches=(("scenarios", args.n, args.seed),), integrator=args.integrator,
                   grids=(("run", args.dt),), dtype=args.dtype, gains=args.gains,
                   dynamics=getattr(args, "dynamics", "auto"))
    elif args.command == "tune":
        own = dict(controllers=(args.controller,),
                   batches=(("train", args.train, args.train_seed),
                            ("holdout", args.holdout, args.holdout_seed)),
                   integrator=None, grids=(("train", args.dt), ("val", args.val_dt)),
                   dtype=args.dtype, gains=args.init)
        # noise as montecarlo: on where the scenarios have it (the tuner's rollouts then
        # see the measurement noise the scenarios state; before, it was silently off)
    elif args.command == "bound":
        # the open-loop bound: float64, the full record, no noise nor drive train (both
        # refused by name, cli.bound.refuse_unmodelled)
        own = dict(controllers=("none",), batches=(("scenario", args.index + 1, args.seed),),
                   integrator=None, grids=(("run", args.dt),), dtype="float64",
                   record="full", noise=False, drive_train=())
    else:
        raise ValueError(f"no study for the command {args.command!r}")
    return StudySpec(**{**common, **own, **changes})
