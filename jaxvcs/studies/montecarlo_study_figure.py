"""The study figure of ``jaxvcs montecarlo``: what happened over time, drawn from the
results file alone (issue 31)::

    import json
    from jaxvcs.studies.montecarlo_study_figure import study_figure
    from jaxvcs.studies.figure_style import save
    save(study_figure(json.load(open("runs/montecarlo-.../montecarlo.json"))), "mc.png")

Where the file keeps per-step statistics (each controller's ``traces``,
:mod:`jaxvcs.studies.montecarlo_stats`), four rows:

1. the task error over time per controller (median and 5-95 % band over the non-failed
   scenarios; a pose task's translational error in m and rotational error in rad in
   panels of their own), failed scenarios drawn apart as thin lines ending in an x at
   their time of failure; and the fraction of time at the voltage limit and at the
   current limit per joint (bars: mean over scenarios, marker: the worst scenario);
2. the applied voltage of each joint (median, 5-95 % band, and the worst |v| of any
   scenario dotted) against that joint's own +-v_max;
3. the armature current of each joint likewise, against its current limit where the
   drive train has one (the median limit dashed, the scenarios' range shaded);
4. the distribution of Cf per controller (a pose task's translational part in m s and
   rotational part in rad s apart) and, where the file keeps paths, the workspace panels
   of :mod:`jaxvcs.studies.montecarlo_figure`.

A file without traces (written before they were kept, or with ``--traces 0``) draws
:func:`jaxvcs.studies.montecarlo_figure.montecarlo_figure`, the figure it always had.
"""

from __future__ import annotations

import numpy as np

from jaxvcs.model.task_space import resolve
from jaxvcs.studies import montecarlo_figure as mf
from jaxvcs.studies.figure_style import colors

BAND_ALPHA = 0.22
FAILED_ALPHA = 0.55
LOG_RATIO = 30.0   # the error axis is logarithmic where the band spans more than this


def traced(body: dict) -> dict:
    """{controller: its ``traces``} of the controllers whose results keep them."""
    return {k: c["traces"] for k, c in body.get("controllers", {}).items()
            if c.get("traces")}


def _arr(v) -> np.ndarray:
    """A JSON list (nested or not; None for a missing value) as floats, None -> NaN."""
    return np.asarray(v, dtype=float)


def _band(ax, t, block: dict, color, label: str, joint: int | None = None) -> None:
    """Median line and 5-95 % band of a {p05, p50, p95} block (joint: its row)."""
    if block.get("p50") is None:
        return
    pick = (lambda k: _arr(block[k])[joint]) if joint is not None else \
        (lambda k: _arr(block[k]))
    ax.fill_between(t, pick("p05"), pick("p95"), color=color, alpha=BAND_ALPHA, lw=0)
    ax.plot(t, pick("p50"), color=color, lw=1.4, label=label)


def draw_error(ax, traces: dict, palette: dict, part: str = "norm") -> None:
    """Task error over time: bands per controller, failed scenarios apart (x at failure)."""
    lows, highs = [], []
    unit = next(iter(traces.values()))["error"][part]["unit"]
    for name, tr in traces.items():
        t = _arr(tr["t"])
        block = tr["error"][part]
        _band(ax, t, block, palette[name],
              f"{name}: median, 5-95 % of {tr['n_ok']}")
        if block.get("p50") is not None:
            lows.append(_arr(block["p50"]))
            highs.append(_arr(block["p95"]))
        if part != "norm":
            continue
        for k, f in enumerate(tr["failed"]["shown"]):
            e = _arr(f["err"])
            ax.plot(t, e, color=palette[name], lw=0.7, alpha=FAILED_ALPHA, ls="--",
                    label=f"{name}: failed ({tr['failed']['n']})" if k == 0 else None)
            if f["fail_time"] is not None:
                last = np.flatnonzero(np.isfinite(e) & (t <= f["fail_time"]))
                y = e[last[-1]] if last.size else np.nanmax(e)
                ax.plot([f["fail_time"]], [y], "x", color=palette[name], ms=7, mew=1.6)
    lo = np.concatenate(lows) if lows else np.zeros(0)
    lo = lo[np.isfinite(lo) & (lo > 0)]
    hi = np.concatenate(highs) if highs else np.zeros(0)
    if lo.size and np.nanmax(hi) > LOG_RATIO * lo.min():
        ax.set_yscale("log")   # a transient and a steady state decades apart: both shown
    what = dict(norm="task error ‖X̃‖", translational="translational error ‖p_d − p‖",
                rotational="rotational error |log(R_d Rᵀ)|")[part]
    ax.set(xlabel="t (s)", ylabel=f"{what} ({unit})", title=what + " over time")
    ax.legend(loc="best", fontsize=7)


def draw_limit_fractions(ax, traces: dict, palette: dict) -> None:
    """Fraction of time at the voltage limit (solid) and the current limit (hatched) per
    joint: bar the mean over non-failed scenarios, marker the worst scenario."""
    names = list(traces)
    joints = next(iter(traces.values()))["joints"]
    has_current = any(tr["limits"]["current"] for tr in traces.values())
    kinds = ["voltage"] + (["current"] if has_current else [])
    slots = len(names) * len(kinds)
    width = 0.8 / slots
    x = np.arange(len(joints) + 1)
    k, peak = 0, 0.0
    for name in names:
        for kind in kinds:
            block = traces[name]["limits"][kind]
            if block is None or block["per_joint"]["mean"] is None:
                k += 1
                continue
            mean = list(block["per_joint"]["mean"]) + [block["any_joint"]["mean"]]
            worst = list(block["per_joint"]["max"]) + [block["any_joint"]["max"]]
            pos = x - 0.4 + width * (k + 0.5)
            ax.bar(pos, 100 * np.asarray(mean, float), width, color=palette[name],
                   alpha=0.8 if kind == "voltage" else 0.45,
                   hatch=None if kind == "voltage" else "//", edgecolor=palette[name],
                   label=f"{name}: {kind} limit")
            ax.plot(pos, 100 * np.asarray(worst, float), "v", color=palette[name], ms=4)
            peak = max(peak, float(np.nanmax(np.asarray(worst, float))))
            k += 1
    # % of the horizon; a limit that never acts sits at 0, and says so
    ax.set_ylim(0.0, max(ax.get_ylim()[1], 1.0))
    if peak <= 0.0:
        ax.text(0.5, 0.5, "no limit acted in any scenario", transform=ax.transAxes,
                ha="center", va="center", fontsize=9)
    ax.set_xticks(x, joints + ["any"])
    ax.set(ylabel="time at the limit (% of horizon)",
           title="time at the limits (bar: mean, ▼: worst scenario)")
    ax.legend(loc="best", fontsize=7)


def draw_joint(ax, traces: dict, palette: dict, j: int, kind: str) -> None:
    """Voltage (kind "voltage") or current ("current") of joint j over time: bands, the
    worst |value| dotted, the joint's own limit dashed."""
    limit = None
    for name, tr in traces.items():
        t = _arr(tr["t"])
        block = tr[kind]
        _band(ax, t, block, palette[name], name, joint=j)
        if block.get("worst") is not None:
            w = _arr(block["worst"])[j]
            ax.plot(t, w, color=palette[name], lw=0.9, ls=":")
            ax.plot(t, -w, color=palette[name], lw=0.9, ls=":")
        if kind == "voltage":
            limit = (_arr(block["v_max"])[j], None, None)
        elif block.get("limit"):
            lim = block["limit"]
            limit = (lim["p50"][j], lim["min"][j], lim["max"][j])
    unit = "V" if kind == "voltage" else "A"
    if limit is not None and limit[0] is not None:
        mid, lo, hi = limit
        for s in (1, -1):
            ax.axhline(s * mid, color="black", lw=1.0, ls="--")
            if lo is not None and hi is not None and hi > lo:
                ax.axhspan(s * lo, s * hi, color="grey", alpha=0.15, lw=0)
        name = "v_max" if kind == "voltage" else "I_max"
        ax.set_title(f"{traces[next(iter(traces))]['joints'][j]}: "
                     f"±{name} = {mid:.3g} {unit}", fontsize=9)
    else:
        ax.set_title(f"{traces[next(iter(traces))]['joints'][j]}: no current limit"
                     if kind == "current" else "", fontsize=9)
    ax.set_xlabel("t (s)", fontsize=8)
    ax.tick_params(labelsize=7)
    if j == 0:
        ax.set_ylabel("applied v (V)" if kind == "voltage" else "armature current Ia (A)")


def cf_parts(body: dict) -> dict:
    """{controller: (Cf_translational m s, Cf_rotational rad s)} of non-failed scenarios
    of a pose study ({} otherwise)."""
    out = {}
    for name, tr in traced(body).items():
        parts = tr.get("cf_parts")
        if parts:
            a, b = _arr(parts["translational"]["values"]), _arr(parts["rotational"]["values"])
            ok = np.isfinite(a) & np.isfinite(b)
            out[name] = (a[ok], b[ok])
    return out


def _hist(ax, data: dict, palette: dict, xlabel: str) -> None:
    shown = {k: v for k, v in data.items() if v.size}
    if shown:
        allv = np.concatenate(list(shown.values()))
        bins = np.linspace(allv.min(), allv.max(), 31) if allv.max() > allv.min() else 10
        for k, v in shown.items():
            ax.hist(v, bins=bins, histtype="step", lw=1.6, color=palette[k],
                    label=f"{k} (n = {v.size})")
    ax.set(xlabel=xlabel, ylabel="scenarios (count)")
    ax.legend(loc="upper right", fontsize=7)


def study_figure(body: dict):
    """The study figure of a montecarlo results dict (module docstring); the classic
    :func:`~jaxvcs.studies.montecarlo_figure.montecarlo_figure` for a file without traces."""
    traces = traced(body)
    if not traces:
        return mf.montecarlo_figure(body)
    from cycler import cycler
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxvcs.studies.figure_style import OKABE_ITO, RC

    style = dict(RC, **{"axes.prop_cycle": cycler(color=OKABE_ITO)})
    with rc_context(style):   # off-screen, the project's style (as figure_style.new_figure)
        fig = _draw(body, traces, Figure, FigureCanvasAgg)
    fig._jaxvcs_style = style
    return fig


def _draw(body: dict, traces: dict, figure_cls, canvas_cls):
    names = list(body["controllers"])
    palette = dict(zip(names, colors(len(names))))
    first = next(iter(traces.values()))
    pose = resolve(first["space"]).orientation   # a rotation to draw
    n_j = len(first["joints"])
    paths = mf.workspace_paths(body)
    pairs = mf.projections(paths) if paths else []
    n_ws = len(pairs) + (1 if paths and resolve(paths["space"]).orientation else 0)
    n_cf = 3 if pose else 2
    cols_top = (3 if pose else 1) + 1
    width = max(14.0, 2.3 * n_j, 3.6 * (n_cf + n_ws), 4.2 * cols_top)
    fig = figure_cls(figsize=(width, 15.0), layout="constrained")
    canvas_cls(fig)
    rows = fig.subfigures(4, 1, height_ratios=(1.15, 1, 1, 1.25))
    top = rows[0].subplots(1, cols_top, width_ratios=[1.4] * (cols_top - 1) + [1])
    parts = ["norm", "translational", "rotational"] if pose else ["norm"]
    for ax, part in zip(top, parts):
        draw_error(ax, traces, palette, part)
    draw_limit_fractions(top[-1], traces, palette)
    for r, kind in ((1, "voltage"), (2, "current")):
        axes = np.atleast_1d(rows[r].subplots(1, n_j, sharex=True))
        for j, ax in enumerate(axes):
            draw_joint(ax, traces, palette, j, kind)
        axes[0].legend(loc="best", fontsize=7)
        has_limit = kind == "voltage" or first["current"].get("limit")
        rows[r].suptitle(
            ("applied voltage per joint" if kind == "voltage" else "armature current per "
             "joint") + ": median, 5-95 % band, worst |value| dotted"
            + (", the joint's limit dashed" if has_limit else
               " (the drive train has no current limit)"), fontsize=10)
    bottom = np.atleast_1d(rows[3].subplots(1, n_cf + n_ws))
    if pose:
        _hist(bottom[0], mf.cf_samples(body), palette,
              "Cf = ∫‖X̃‖ dt (m s and rad s together)")
        parts_cf = cf_parts(body)
        _hist(bottom[1], {k: v[0] for k, v in parts_cf.items()}, palette,
              "translational part ∫‖p_d − p‖ dt (m s)")
        _hist(bottom[2], {k: v[1] for k, v in parts_cf.items()}, palette,
              "rotational part ∫|log(R_d Rᵀ)| dt (rad s)")
        bottom[0].set_title("Cf per controller", fontsize=10)
    else:
        mf.cf_panels(body, bottom[0], bottom[1], palette)
    for k, pair in enumerate(pairs):
        mf.draw_projection(bottom[n_cf + k], paths, pair, palette)
    if paths and resolve(paths["space"]).orientation:
        mf.draw_orientation(bottom[-1], paths, palette)
    if paths:
        bottom[-1].legend(loc="best", fontsize=6)
    fails = "; ".join(f"{k}: {tr['failed']['n_all']} of {tr['n_scenarios']} failed"
                      for k, tr in traces.items())
    fig.suptitle(mf.title_text(body).replace("failed scenarios left out",
                                             "failed scenarios drawn apart")
                 + f"\n{fails}; bands over each sample time "
                 f"({first['points']} samples, exact quantiles over the batch)"
                 + (f"\n{mf.setup_line(body, paths)}" if paths else ""), fontsize=11)
    return fig


__all__ = ["cf_parts", "draw_error", "draw_joint", "draw_limit_fractions", "study_figure",
           "traced"]
