"""The ``jaxvcs`` command and its subcommands.

    jaxvcs montecarlo ...   batched robustness study (``jaxvcs/cli/montecarlo.py``)
    jaxvcs tune ...         gradient gain tuning (``jaxvcs/cli/tune.py``, over the
                            ``tuning`` library; imported only when ``tune`` is asked for)
    jaxvcs bound ...        optimal-control lower bound Cf* (``jaxvcs/cli/bound.py``)

Each command is a module with add_parser(subparsers) and run(args): a new one is a file
here and one line in COMMANDS. The options they share are in :mod:`jaxvcs.cli.common`.
This is the top layer: it may import every other (docs/layout.md).

Bad options and bad config files end with exit code 2 and one line on stderr (no
traceback), so does a second run writing the same ``--out`` while one is running; an I/O
fault ends with 1 and one line naming the file; Ctrl-C ends with 130 and SIGTERM with 143
after saying what was kept (:mod:`jaxvcs.jobs.run_guard`). ``python -m jaxvcs`` is the same
command.
"""

from __future__ import annotations

import importlib
import os
import sys

from jaxvcs.cli.common import EXIT_FAILURE, EXIT_USAGE, Parser, UsageError


# The commands: name -> module with add_parser(subparsers) and run(args). LAZY ones are
# imported only when asked for (tune brings optax and CMA-ES: montecarlo's start-up need
# not pay for them); --help lists them by a one-line stand-in.
COMMANDS = {"montecarlo": "jaxvcs.cli.montecarlo", "tune": "jaxvcs.cli.tune",
            "bound": "jaxvcs.cli.bound"}
LAZY = {"tune": "gradient gain tuning under the motors' voltage limit, compared with "
                "CMA-ES and the starting gains"}


def command_module(name: str):
    """The module of command name (imported now)."""
    return importlib.import_module(COMMANDS[name])


def build_parser(asked: str | None = None):
    """(parser, module of the asked command or None): every command's parser, the lazy
    ones as stand-ins unless asked for."""
    parser = Parser(
        prog="jaxvcs",
        description="Simulate and tune robust task-space voltage control of an electrically "
                    "driven robot (Khorashadizadeh & Fateh 2015). Each run writes into a new "
                    "folder runs/<command>-<UTC time>/ unless --out is given.",
        epilog="`jaxvcs COMMAND --help` lists the options of a command; the model is "
               "described in docs/model.md.")
    from jaxvcs.core.version import __version__
    parser.add_argument("--version", action="version", version=f"jaxvcs {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(COMMANDS) + "}")
    for name in COMMANDS:
        if name in LAZY and name != asked:
            sub.add_parser(name, help=LAZY[name], add_help=False)
        else:
            command_module(name).add_parser(sub)
    return parser, (command_module(asked) if asked in COMMANDS else None)


def _first_positional(argv):
    for a in argv:
        if not a.startswith("-"):
            return a
    return None


def main(argv=None) -> int:
    """Entry point of the ``jaxvcs`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from jaxvcs.jobs.signals import exit_code, signal_name, terminate_as_interrupt
    from jaxvcs.jobs.xla_flags import use_host_devices, use_multi_output_fusion
    use_multi_output_fusion(warn=False)   # ~2x throughput; a running JAX keeps its flags
    try:
        with terminate_as_interrupt():   # SIGTERM like Ctrl-C (jaxvcs.jobs.signals)
            return _dispatch(argv, use_host_devices)
    except UsageError as e:
        print(str(e), file=sys.stderr)
        from jaxvcs.jobs.run_folder import remove_if_empty
        remove_if_empty(getattr(e, "run_folder", None))   # bad input: nothing is left
        return EXIT_USAGE
    except KeyboardInterrupt as e:
        print(f"jaxvcs: interrupted ({signal_name(e)}) before anything was written",
              file=sys.stderr)
        return exit_code(e)
    except BrokenPipeError:   # e.g. `jaxvcs montecarlo ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILURE
    except SystemExit as e:   # --help / --version
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USAGE)


def _dispatch(argv, use_host_devices) -> int:
    """Parse argv and run the subcommand (main() maps the exceptions to exit codes)."""
    parser, module = build_parser(asked=_first_positional(argv))
    args = parser.parse_args(argv)
    args._argv = list(argv)
    from jaxvcs.core.errors import InputError
    try:
        try:
            return _run_command(args, module, use_host_devices)
        except InputError as e:   # bad input a command did not word itself: one line too
            raise UsageError(f"jaxvcs {args.command}: error: {e}") from None
    except UsageError as e:   # the run folder it made (if any) goes with the error
        e.run_folder = getattr(args, "_run_folder", None)
        raise


def _run_command(args, module, use_host_devices) -> int:
    """Run the parsed subcommand (a UsageError leaves no run folder behind: _dispatch)."""
    # compile once: programs persist in a cache folder (JAXVCS_COMPILE_CACHE moves it,
    # =off switches it off); "compiling ..." lines on stderr unless --quiet
    from jaxvcs.jobs import compile_cache
    if not getattr(args, "quiet", False):
        compile_cache.set_log(lambda text: print(text, file=sys.stderr, flush=True))
    compile_cache.enable()
    if args.command is None:
        print("jaxvcs: error: a subcommand is required (" + ", ".join(COMMANDS) + "; see "
              "--help)", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "montecarlo":
        # one host device per core: the chunk is sharded, 2.5x on 2 cores (PERFORMANCE.md)
        use_host_devices(args.host_devices, warn=False)
    return int(module.run(args) or 0)
