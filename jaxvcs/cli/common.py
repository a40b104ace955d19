"""What the commands share: exit codes, the help layout, number options, the task, robot,
sampling and output options, gains files, and UsageError (bad input: exit 2 and one line).

Part of the command line layer (:mod:`jaxvcs.cli`); :mod:`jaxvcs.cli.montecarlo`,
:mod:`jaxvcs.cli.tune` and :mod:`jaxvcs.cli.bound` build their parsers from it.
"""

from __future__ import annotations

import argparse
import os
import sys

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
CONTROLLER_HELP = ("a registered controller (built in: legendre, conventional, none, "
                   "adaptive_jacobian) or a plug-in 'module:Class' / 'FILE.py:Class' "
                   "(a jaxvcs.control.controllers.Controller subclass)")


def add_task_robot_options(p) -> None:
    """--task and --robot, shared by montecarlo and tune."""
    p.add_argument("--task", default=None, metavar="FILE_OR_PLUGIN",
                   help="desired path: a .toml / .json task file (kind = circle | line | "
                        "polyline | spline | lissajous | figure_eight and its numbers, see "
                        "jaxvcs.studies.loaders) or a plug-in 'module:Name' / 'FILE.py:Name' "
                        "(default: the paper's circle)")
    p.add_argument("--robot", default=None, metavar="NAME_OR_FILE",
                   help="scara | puma560, a .toml / .json robot file (DH, inertial and "
                        "motor tables) or a FILE.urdf (revolute, continuous, prismatic and "
                        "fixed joints; examples/robots/ has planar2, ur5e, panda and "
                        "puma560 .urdf) (default: the paper's SCARA)")
    p.add_argument("--motors", default=None, metavar="FILE",
                   help="motors table (.toml / .json: R, L, Km, Kb, Jm, Bm, r, v_max, "
                        "scalars or per joint; jaxvcs.studies.urdf_motors) for --robot. A URDF "
                        "without it uses FILE.motors.toml beside it if there is one, else "
                        "its <transmission> gear ratios and a documented sizing rule from "
                        "its effort / velocity limits (a rule, not data)")


def task_and_robot(args) -> dict:
    """paper_params keywords for --task / --robot / --motors (ValueError on a bad file):
    :func:`jaxvcs.studies.spec.load_plant`; where the motors came from is kept in
    ``args._motors_source`` (for :func:`motors_note` and the results' inputs)."""
    from jaxvcs.studies.spec import StudySpec, load_plant
    plant = load_plant(StudySpec(robot=args.robot, task=args.task,
                                 motors=getattr(args, "motors", None)))
    args._motors_source = plant.motors_source
    return plant.kwargs


def motors_note(args) -> str | None:
    """The line saying the sizing rule gave motor constants (None when it gave none):
    printed once the input is checked, so that a rule (not data) is never silent."""
    source = getattr(args, "_motors_source", None) or {}
    fields = source.get("rule_fields") or []
    if not fields:
        return None
    table = f" (the rest from {source['path']})" if source.get("path") else ""
    return (f"jaxvcs {args.command}: note: motors of {args.robot}: the sizing rule of "
            f"jaxvcs.studies.urdf_motors gave {', '.join(fields)}{table}; it is a rule, "
            "not data: give --motors FILE for the real drives")


def check_controllers(names) -> None:
    """Resolve each controller name in the registry (loading plug-ins); ValueError names
    the registered ones."""
    from jaxvcs.control import controllers
    for name in names:
        controllers.get(name)


class UsageError(Exception):
    """Bad input: reported as one line, exit code 2."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds "(default: X)" to an option's help once: not when the help already states its
    default, nor for flags and options without a default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or not action.option_strings:
            return text
        if isinstance(action, argparse.BooleanOptionalAction):
            on = action.default is True
            return text + f" (default: {action.option_strings[0 if on else 1]})"
        if action.default is None or action.default is argparse.SUPPRESS or action.nargs == 0:
            return text
        return text + " (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message}")


def number_type(kind, low=None, strict=False):
    """An argparse type: an int, or a finite float, bounded below by low (> low if strict)."""
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        finite = kind is int or (v == v and abs(v) != float("inf"))
        below = low is not None and (v <= low if strict else v < low)
        if not finite or below:
            what = "" if kind is int else "a finite number "
            bound = "" if low is None else f"{'>' if strict else '>='} {low}"
            shown = v if kind is int else text
            raise argparse.ArgumentTypeError(f"{shown} must be {what}{bound}".strip())
        return v
    return parse


positive_int = number_type(int, 1)
nonnegative_int = number_type(int, 0)
positive_float = number_type(float, 0, strict=True)


# ----------------------------------------------------------------------------- parser

def output_paths(args) -> str | None:
    """Check ``--out`` (a .json file) and ``--figure`` / ``--no-figure`` (shared by the
    subcommands) and create their folders; returns the figure path (None: no figure).

    Without ``--out`` the results go to a new run folder ``runs/<command>-<UTC time>/``
    (printed at the start), with ``--publish`` to the committed ``results/``
    (:mod:`jaxvcs.jobs.run_folder`): a default run never overwrites a committed result.

    Raises ValueError with the option at fault, before any computation starts.
    """
    from jaxvcs.jobs.run_folder import output_file
    if args.out is not None and not args.out.endswith(".json"):
        raise ValueError(f"--out {args.out!r}: must end with .json")
    if args.figure is not None and args.no_figure:
        raise ValueError("--figure and --no-figure exclude each other")
    args.out, fresh = output_file(args.out, getattr(args, "publish", False), args.command,
                                  f"{args.command}.json")
    args._run_folder = os.path.dirname(args.out) if fresh else None
    figure = None if args.no_figure else (args.figure or args.out[:-5] + ".png")
    if figure is not None and os.path.splitext(figure)[1].lower() not in (".png", ".pdf",
                                                                          ".svg"):
        raise ValueError(f"--figure {figure!r}: must end with .png, .pdf or .svg")
    for path in [args.out] + ([figure] if figure else []):
        folder = os.path.dirname(os.path.abspath(path))
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as e:
            raise ValueError(f"output folder {folder!r} cannot be created: {e.strerror}") \
                from None
        if not os.access(folder, os.W_OK):
            raise ValueError(f"output folder {folder!r} is not writable")
    return figure


# ----------------------------------------------------------------------------- sampled data

def deprecated(new: str):
    """An argparse action for an old spelling of option ``new``: stores the value under
    ``new``'s name and prints one warning line (the old spelling keeps working)."""
    class Deprecated(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"{parser.prog}: warning: {option_string} is deprecated, use {new}",
                  file=sys.stderr)
            setattr(namespace, self.dest, values)
    return Deprecated


def add_sampling_options(p) -> None:
    """--control-rate / --control-delay / --encoder-counts: sampled-data control
    (jaxvcs.sim.sampled), shared by the montecarlo and tune subcommands (--delay: the old
    spelling of --control-delay)."""
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help="sampled-data control at this rate, Hz (1 / rate must be a whole "
                        "number of integration steps --dt; the voltage is held between "
                        "samples); default: continuous-time control, the paper's")
    from jaxvcs.sim.params import MAX_CONTROL_DELAY
    p.add_argument("--control-delay", type=nonnegative_int, default=0, metavar="K",
                   help="with --control-rate: measurement delay, in samples (at most "
                        f"{MAX_CONTROL_DELAY}, and shorter than --horizon; "
                        "Config.control_delay)")
    p.add_argument("--delay", dest="control_delay", type=nonnegative_int,
                   default=argparse.SUPPRESS, action=deprecated("--control-delay"),
                   help=argparse.SUPPRESS)
    p.add_argument("--encoder-counts", type=nonnegative_int, default=0, metavar="N",
                   help="with --control-rate: encoder counts per motor revolution for "
                        "every scenario (0: ideal encoders, or the scenario file's "
                        "encoder_counts)")


def sampling_config(args, config):
    """config with the sampled-data options of args applied (ValueError if misused):
    :func:`jaxvcs.studies.spec.sampled_config`."""
    from jaxvcs.studies.spec import sampled_config
    return sampled_config(config, getattr(args, "control_rate", None), args.control_delay,
                          args.encoder_counts)


def with_encoder_counts(args, scenarios):
    """The scenarios with --encoder-counts set on every one (unchanged when 0)."""
    from jaxvcs.studies import spec
    return spec.with_encoder_counts(scenarios, getattr(args, "encoder_counts", 0))


def sampling_text(config, args) -> str:
    """'' for continuous control, else ', sampled at R Hz (delay K, N counts/rev)'."""
    if not config.control_period:
        return ""
    rate = 1.0 / (config.control_period * config.dt)
    extra = [f"delay {config.control_delay}"] if config.control_delay else []
    if getattr(args, "encoder_counts", 0):
        extra.append(f"{args.encoder_counts} counts/rev")
    return f", sampled at {rate:g} Hz" + (f" ({', '.join(extra)})" if extra else "")


def add_progress_options(p, unit: str) -> None:
    """--quiet and --from RESULTS.json, the same for the commands that rerun from their
    results (montecarlo, tune); unit: what one progress line stands for."""
    p.add_argument("--quiet", action="store_true",
                   help="no progress display (it is also off when stderr is not a "
                        f"terminal; one line per {unit} is printed instead)")
    p.add_argument("--from", dest="from_results", metavar="RESULTS.json", default=None,
                   help="rerun the study a results file of this command records (its "
                        "'inputs': command line, files and their SHA-256, motors, seeds) "
                        "into a new run folder (or --out); refused if a recorded file "
                        "changed. Only --out, --publish, --figure, --no-figure and --quiet "
                        "may be given with it (jaxvcs.studies.provenance)")


def add_output_options(p, command: str) -> None:
    """--out / --publish / --figure / --no-figure, the same for every subcommand."""
    p.add_argument("--out", default=None, metavar="FILE.json",
                   help=f"results file (default: runs/{command}-<UTC time>/{command}.json, a "
                        "new folder each run, so nothing is overwritten)")
    p.add_argument("--publish", action="store_true",
                   help=f"write the committed results/{command}.json and its figure instead "
                        "of a new run folder")
    p.add_argument("--figure", default=None, metavar="FILE",
                   help="figure file, .png / .pdf / .svg (default: --out with .png, and a "
                        ".pdf beside it)")
    p.add_argument("--no-figure", action="store_true", help="do not draw the figure")


# the gains files are read by the study spec; their readers keep these public names here
from jaxvcs.studies.gains_files import gains_overrides, schedule_options  # noqa: E402,F401


def fmt(x, spec=".5g"):
    return "n/a" if x is None else format(x, spec)
