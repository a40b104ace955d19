"""Redraw the figure of a ``jaxvcs montecarlo`` or ``jaxvcs tune`` results file from its
data, without rerunning anything.

    python -m experiments.redraw runs/tune-20261216T060000Z/tune.json [more.json ...]

Each figure is written beside its JSON file (same stem, .png and .pdf), or to
``--figure`` for a single file.
"""

from __future__ import annotations

import argparse
import json
import os


def figure_of(body: dict):
    """The Figure of a results dict, by its ``format`` field."""
    kind = body.get("format", "")
    if kind.startswith("jaxvcs-montecarlo/"):
        # the study figure where the file keeps per-step traces, else the classic one
        from jaxvcs.studies.montecarlo_study_figure import study_figure
        return study_figure(body)
    if kind.startswith("jaxvcs-tune/"):
        from tuning.figure import tune_figure_from_results
        return tune_figure_from_results(body)
    raise ValueError(f"format {kind!r}: not a jaxvcs montecarlo or tune results file")


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.redraw",
        description="Redraw the figure of jaxvcs montecarlo / tune results files from their "
                    "data (beside each file, as .png and .pdf).")
    ap.add_argument("files", nargs="+", metavar="RESULTS.json",
                    help="results files written by jaxvcs montecarlo or jaxvcs tune")
    ap.add_argument("--figure", default=None, metavar="FILE",
                    help="figure path, .png / .pdf / .svg, for a single results file "
                         "(default: the results file's stem with .png)")
    args = ap.parse_args(argv)
    if args.figure and len(args.files) > 1:
        ap.error("--figure takes one results file")
    from jaxvcs.studies.figure_style import save
    for path in args.files:
        with open(path) as f:
            body = json.load(f)
        try:
            fig = figure_of(body)
        except ValueError as e:
            ap.error(f"{path}: {e}")
        out = args.figure or os.path.splitext(path)[0] + ".png"
        print("wrote " + " and ".join(save(fig, out)))


if __name__ == "__main__":
    main()
