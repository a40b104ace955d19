"""``jaxvcs montecarlo --from RESULTS.json`` (and ``jaxvcs tune --from``): the study a
results file records, run again.

The file's ``inputs`` block (:mod:`jaxvcs.studies.provenance`) holds the command line
and the SHA-256 of every file it named; the rerun parses that command line again (file
options as the recorded absolute paths, the recorded output options dropped) with this
invocation's output options, after refusing in one line a changed or missing file.
An option whose default follows the figure (montecarlo's ``--traces`` and ``--paths``:
none without one) takes the value the recorded run computed with (its ``options``), so
that a rerun that draws a figure the run did not (or leaves out one it drew) still runs
the recorded program, and gives its Cf to the last bit.
"""

from __future__ import annotations

import json

from jaxvcs.cli.common import UsageError



def inputs_block(args, template, dist, seeds: dict, controllers) -> dict:
    """The results file's ``inputs`` (jaxvcs.studies.provenance.record) of a command's run:
    template the Params it simulates (its robot and motors), dist the scenario
    distribution."""
    from jaxvcs.studies.provenance import record
    robot = template.robot if args.robot or args.motors else None
    return record(["jaxvcs"] + list(getattr(args, "_argv", [])), robot_spec=args.robot,
                  robot=robot, motors=template.motors,
                  motors_source=getattr(args, "_motors_source", {}), task_spec=args.task,
                  scenarios_spec=args.scenarios, dist=dist, seeds=seeds,
                  controllers=controllers)


def check_same_motors(args, motors) -> None:
    """A rerun's motors are the recorded ones (InputError otherwise); nothing for a run
    not made by --from."""
    if getattr(args, "_provenance", None):
        from jaxvcs.studies.provenance import same_motors
        same_motors(args._provenance, motors, f"--from {args._rerun_of!r}")


# what may be given beside --from: where the results go, never what is computed
ALLOWED_DESTS = ("from_results", "out", "publish", "figure", "no_figure", "quiet", "command")
# options left unset (None) on the command line whose value then follows the figure: a
# rerun takes the recorded run's resolved value (its results' "options"). Otherwise a
# rerun with a figure of a --no-figure run computed the batch with traces, another
# program, whose Cf XLA rounds differently (1 ulp, measured)
FIGURE_DEFAULTS = ("traces", "paths")


def _given_options(args, parser) -> list:
    """The options of args that differ from the command's defaults (as --name)."""
    defaults = vars(parser.parse_args([args.command]))
    return [f"--{k.replace('_', '-')}" for k, v in vars(args).items()
            if not k.startswith("_") and k not in ALLOWED_DESTS and v != defaults.get(k)]


def rerun_args(args):
    """The parsed arguments of the run recorded in args.from_results (UsageError: one
    line naming what prevents the rerun)."""
    prog = f"jaxvcs {args.command}"
    path = args.from_results
    where = f"--from {path!r}"
    from jaxvcs.cli import build_parser
    parser, _ = build_parser(asked=args.command)
    others = _given_options(args, parser)
    if others:
        raise UsageError(f"{prog}: error: {where}: {others[0]} cannot be given with --from "
                         "(the recorded run's options are used; only --out, --publish, "
                         "--figure, --no-figure and --quiet may be)")
    try:
        with open(path, encoding="utf-8") as f:
            body = json.load(f)
    except OSError as e:
        raise UsageError(f"{prog}: error: {where}: cannot be read: {e.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"{prog}: error: {where}: not valid JSON ({e})") from None
    from jaxvcs.studies import provenance
    block = body.get("inputs") if isinstance(body, dict) else None
    try:
        provenance.check_files(block, where)
    except ValueError as e:
        raise UsageError(f"{prog}: error: {e}") from None
    recorded = provenance.rerun_argv(block)
    outputs = _output_tokens(args)
    again = parser.parse_args([args.command] + recorded + outputs)
    options = body.get("options") if isinstance(body.get("options"), dict) else {}
    for dest in FIGURE_DEFAULTS:
        value = options.get(dest)
        if getattr(again, dest, False) is None and type(value) is int:
            setattr(again, dest, value)
            recorded += [f"--{dest}", str(value)]
    again._argv = [args.command] + recorded + outputs
    again._provenance = block
    again._rerun_of = path
    return again


def _output_tokens(args) -> list:
    """This invocation's output options as command-line tokens."""
    out = [] if args.out is None else ["--out", args.out]
    out += [] if args.figure is None else ["--figure", args.figure]
    return out + [flag for flag, dest in (("--publish", "publish"),
                                          ("--no-figure", "no_figure"), ("--quiet", "quiet"))
                  if getattr(args, dest, False)]
