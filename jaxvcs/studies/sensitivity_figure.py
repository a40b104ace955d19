"""The figure of ``jaxvcs montecarlo --sensitivity``: which uncertainty costs most, drawn
from the results file alone (its ``sensitivity`` key, :mod:`jaxvcs.studies.sensitivity`)::

    import json
    from jaxvcs.studies.sensitivity_figure import sensitivity_figure
    from jaxvcs.studies.figure_style import save
    save(sensitivity_figure(json.load(open("montecarlo.json"))), "sensitivity.png")

One panel per controller: a horizontal bar per drawn parameter, largest effect on top
(effect = mean |dCf/dtheta| x std(theta), m s), coloured by the sign of the mean
derivative (whether raising the parameter raises Cf on average), at most MAX_BARS bars
(the rest counted under the panel). The panel's title sets the first-order std of Cf
(root sum of squares of the rows' linear_std) beside the study's own Cf std, where the
file has them (``sensitivity_info``).
"""

from __future__ import annotations

from jaxvcs.core.errors import InputError
from jaxvcs.studies.figure_style import OKABE_ITO, new_figure

MAX_BARS = 15
RAISES, LOWERS = OKABE_ITO[1], OKABE_ITO[0]   # mean dCf/dtheta > 0: vermillion; < 0: blue


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def sensitivity_figure(results: dict, max_bars: int = MAX_BARS):
    """The ranking of every controller of a montecarlo results dict, as a Figure.

    Raises InputError where the dict has no ``sensitivity`` key (a run without
    ``--sensitivity``)."""
    table = results.get("sensitivity")
    if not table:
        raise InputError("sensitivity figure: the results have no 'sensitivity' key; run "
                         "jaxvcs montecarlo with --sensitivity")
    info = results.get("sensitivity_info") or {}
    names = list(table)
    longest = max(min(len(rows), max_bars) for rows in table.values())
    fig, axes = new_figure(figsize=(4.2 * len(names), 1.2 + 0.26 * max(longest, 3)),
                           nrows=1, ncols=len(names), squeeze=False)
    for ax, name in zip(axes[0], names):
        rows = table[name]
        shown = rows[:max_bars]
        effects = [r["effect"] or 0.0 for r in shown][::-1]
        labels = [r["parameter"] for r in shown][::-1]
        signs = [(r.get("mean_signed_dcf") or 0.0) for r in shown][::-1]
        ax.barh(range(len(shown)), effects,
                color=[RAISES if s > 0 else LOWERS for s in signs])
        ax.set_yticks(range(len(shown)), labels)
        ax.set_xlabel("effect on Cf: mean |dCf/dθ| × std(θ), m s")
        from matplotlib.ticker import MaxNLocator
        ax.xaxis.set_major_locator(MaxNLocator(4))    # small values: keep labels apart
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.grid(axis="y", visible=False)
        title = name
        i = info.get(name) or {}
        if i.get("linear_cf_std") is not None or i.get("cf_std") is not None:
            title += (f"\nfirst-order std of Cf {_fmt(i.get('linear_cf_std'))} m s "
                      f"(study: {_fmt(i.get('cf_std'))} m s)")
        ax.set_title(title)
        notes = []
        if len(rows) > len(shown):
            notes.append(f"{len(rows) - len(shown)} smaller effect(s) not shown")
        if i.get("not_differentiated"):
            notes.append("not differentiated: " + ", ".join(i["not_differentiated"]))
        if notes:
            ax.text(0.0, -0.16 - 0.02 * len(notes), "\n".join(notes), transform=ax.transAxes,
                    fontsize=7, va="top")
    from matplotlib.patches import Patch
    axes[0][-1].legend(handles=[Patch(color=RAISES, label="raising θ raises Cf (mean)"),
                                Patch(color=LOWERS, label="raising θ lowers Cf (mean)")],
                       loc="lower right")
    return fig


__all__ = ["MAX_BARS", "sensitivity_figure"]
