"""One look for every figure of the project: a colour-blind-safe palette, labelled limit
lines, and files for a paper (PNG at 200 dpi with a PDF beside it, both atomic).

Every figure function of the project (experiments/figures.py, jaxvcs/studies/montecarlo_figure.py,
tuning/figure.py) builds a :class:`matplotlib.figure.Figure` from data and returns it,
so it can be reused from Python; :func:`save` writes it.
"""

from __future__ import annotations

import os

# Okabe & Ito (2008), "Color Universal Design": distinguishable with every common form of
# colour-vision deficiency, and in greyscale by lightness for the first four.
OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
             "#000000")
LIMIT_COLOR = "#555555"
DPI = 200

RC = {
    "axes.prop_cycle": None,   # set in new_figure (cycler import is lazy)
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 9,
    "axes.titlesize": 9.5,
    "legend.fontsize": 8,
    "legend.framealpha": 0.9,
    "savefig.bbox": "tight",
    "pdf.fonttype": 42,        # TrueType in the PDF: editable text for a journal
}


def new_figure(figsize=(5.5, 4.0), mosaic=None, **subplots_kwargs):
    """(Figure, axes) drawn off-screen with the project's style (no pyplot state).
    mosaic: a layout for ``Figure.subplot_mosaic`` (axes is then its dict of axes by
    name); None: ``Figure.subplots(**subplots_kwargs)``."""
    from cycler import cycler
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    style = dict(RC, **{"axes.prop_cycle": cycler(color=OKABE_ITO)})
    with rc_context(style):
        fig = Figure(figsize=figsize, layout="constrained")
        FigureCanvasAgg(fig)
        axes = (fig.subplots(**subplots_kwargs) if mosaic is None
                else fig.subplot_mosaic(mosaic, **subplots_kwargs))
    fig._jaxvcs_style = style   # re-entered when saving, so text and lines agree
    return fig, axes


def colors(n: int):
    """n distinguishable colours: the Okabe-Ito palette up to 8, else viridis steps
    (perceptually uniform and colour-blind safe), for ordered series such as the
    coefficients of a basis."""
    if n <= len(OKABE_ITO):
        return list(OKABE_ITO[:n])
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(i / max(n - 1, 1) * 0.92) for i in range(n)]


def limit_lines(ax, v_max: float, label: str | None = None) -> None:
    """Dashed lines at +-v_max, labelled once in the legend (the motors' voltage limit)."""
    ax.axhline(v_max, color=LIMIT_COLOR, lw=0.8, ls="--",
               label=label or f"±{v_max:g} V limit")
    ax.axhline(-v_max, color=LIMIT_COLOR, lw=0.8, ls="--")


def save(fig, path: str, vector: str | None = "pdf", dpi: int = DPI) -> list[str]:
    """Write fig to path (format from the suffix) and, for a .png, the same figure as
    ``vector`` (pdf or svg; None for none) beside it. Atomic (temp file + os.replace).
    Returns the written paths."""
    from matplotlib import rc_context

    from jaxvcs.jobs.io import atomic_save_figure

    paths = [path]
    stem, ext = os.path.splitext(path)
    if ext.lower() == ".png" and vector:
        paths.append(f"{stem}.{vector}")
    with rc_context(getattr(fig, "_jaxvcs_style", {})):
        for p in paths:
            kwargs = dict(dpi=dpi) if p.lower().endswith(".png") else {}
            if p.lower().endswith(".pdf"):
                kwargs["metadata"] = {"CreationDate": None}   # same figure, same bytes
            elif p.lower().endswith(".svg"):
                kwargs["metadata"] = {"Date": None}
            atomic_save_figure(fig, p, **kwargs)
    return paths
