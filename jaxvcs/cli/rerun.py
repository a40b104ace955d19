"""``jaxvcs montecarlo --from RESULTS.json``: the study a results file records, run again.

The file's ``provenance`` block (:mod:`jaxvcs.studies.provenance`) holds the command line
and the SHA-256 of every file it named; the rerun parses that command line again (file
options as the recorded absolute paths, the recorded output options dropped) with this
invocation's output options, after refusing in one line a changed or missing file.
"""

from __future__ import annotations

import json

from jaxvcs.cli.common import UsageError

# what may be given beside --from: where the results go, never what is computed
ALLOWED = ("--from", "--out", "--publish", "--figure", "--no-figure", "--quiet")


def _given_options(argv) -> list:
    """The option names given in argv (``--name`` or ``--name=value``)."""
    return [tok.split("=", 1)[0] for tok in argv if tok.startswith("--")]


def _full_name(name: str) -> str | None:
    """An allowed option that name spells or abbreviates (argparse allows prefixes)."""
    hits = [a for a in ALLOWED if a.startswith(name)]
    return hits[0] if len(hits) == 1 or name in hits else None


def rerun_args(args):
    """The parsed arguments of the run recorded in args.from_results (UsageError: one
    line naming what prevents the rerun)."""
    prog = f"jaxvcs {args.command}"
    path = args.from_results
    where = f"--from {path!r}"
    argv = list(getattr(args, "_argv", []))
    others = [n for n in _given_options(argv) if _full_name(n) is None]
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
    block = body.get("provenance") if isinstance(body, dict) else None
    try:
        provenance.check_files(block, where)
    except ValueError as e:
        raise UsageError(f"{prog}: error: {e}") from None
    recorded = provenance.rerun_argv(block)
    outputs = _output_tokens(argv)
    from jaxvcs.cli import build_parser
    parser, _ = build_parser(asked=args.command)
    again = parser.parse_args([args.command] + recorded + outputs)
    again._argv = [args.command] + recorded + outputs
    again._provenance = block
    again._rerun_of = path
    return again


def _output_tokens(argv) -> list:
    """This invocation's output options (argv without --from and its value)."""
    out, i = [], 0
    argv = [a for a in argv if a != "montecarlo"]
    while i < len(argv):
        tok = argv[i]
        name = _full_name(tok.split("=", 1)[0]) if tok.startswith("--") else None
        flag = name in ("--publish", "--no-figure", "--quiet")
        step = 1 if ("=" in tok or flag) else 2
        if name not in (None, "--from"):
            out += [name] + ([tok.split("=", 1)[1]] if "=" in tok else
                             argv[i + 1:i + step])
        i += step
    return out
