"""One look for every figure of the project: a colour-blind-safe palette, labelled limit
lines, and files for a paper (PNG at 200 dpi with a PDF beside it, both atomic).

Every figure function of the project (experiments/figures.py, jaxvcs/studies/montecarlo_figure.py,
tuning/figure.py) builds a :class:`matplotlib.figure.Figure` from data and returns it,
so it can be reused from Python; :func:`save` writes it.
"""

from __future__ import annotations

import os
from contextlib import contextmanager, nullcontext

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
    Returns the written paths.

    For two files the layout (the figure's layout engine, at the PNG's dpi) and the tight
    bounding box are computed once and kept for both: each ``savefig`` would otherwise
    measure every text of the figure twice more, most of the time of a many-panel figure
    (the PNG is the same to the pixel; the vector file takes the PNG's layout instead of
    one measured at 72 dpi: positions move by about 1 pt at most, the same to the eye)."""
    from matplotlib import rc_context

    from jaxvcs.jobs.io import atomic_save_figure

    paths = [path]
    stem, ext = os.path.splitext(path)
    if ext.lower() == ".png" and vector:
        paths.append(f"{stem}.{vector}")
    with rc_context(getattr(fig, "_jaxvcs_style", {})):
        with _laid_out(fig, dpi) if len(paths) > 1 else nullcontext() as bbox:
            for p in paths:
                kwargs = dict(dpi=dpi) if p.lower().endswith(".png") else {}
                if p.lower().endswith(".pdf"):
                    kwargs["metadata"] = {"CreationDate": None}   # same figure, same bytes
                elif p.lower().endswith(".svg"):
                    kwargs["metadata"] = {"Date": None}
                if bbox is not None:
                    kwargs["bbox_inches"] = bbox
                atomic_save_figure(fig, p, **kwargs)
    return paths


@contextmanager
def _laid_out(fig, dpi: float):
    """Lay fig out once at dpi (its layout engine, as savefig would) and yield the area
    savefig would write (inches; :rc:`savefig.bbox` "tight" padded by
    :rc:`savefig.pad_inches`, else None for the whole figure), with the layout engine
    off so that each savefig draws the kept positions at once; engine and dpi come back."""
    from matplotlib import rc_context, rcParams

    engine, dpi0 = fig.get_layout_engine(), fig.dpi
    tight = rcParams["savefig.bbox"] == "tight"
    if engine is None and not tight:   # nothing to compute before drawing
        yield None
        return
    fig.dpi = dpi
    try:
        if engine is not None:   # what savefig's first draw does first (the rest: no need)
            engine.execute(fig)
        bbox = None
        if tight:
            pad = rcParams["savefig.pad_inches"]
            bbox = fig.get_tightbbox().padded(pad, pad)   # as savefig measures it
    finally:
        fig.dpi = dpi0
    with rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)   # none at all: savefig then draws once, no first pass
    try:
        yield bbox
    finally:
        fig.set_layout_engine(engine)
