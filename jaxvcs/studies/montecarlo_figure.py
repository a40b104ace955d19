"""The figure of ``jaxvcs montecarlo``, drawn from the results file's data (so a
committed ``montecarlo.json`` can be redrawn)::

    import json
    from jaxvcs.studies.montecarlo_figure import montecarlo_figure
    from jaxvcs.studies.figure_style import save
    save(montecarlo_figure(json.load(open("results/montecarlo.json"))), "mc.png")

The distribution of Cf per controller (step histograms and box plots), and, where the
results file keeps the paths of re-run scenarios (its ``paths`` key,
:mod:`jaxvcs.studies.montecarlo_paths`), the robot's own workspace above it: a planar
task's path in its plane, a position task's x-y and x-z (or y-z) projections, a pose
task's position projections and its orientation error angle over time. The desired path
is dashed, each re-run scenario drawn in its controller's colour (one line style per
scenario). The axis ranges come from the task (:func:`workspace_limits`: the desired
path over the horizon, a margin, equal aspect), never from fixed numbers. A file without
``paths`` (written before they were kept, or with ``--paths 0``) draws the distribution
alone, as before.
"""

from __future__ import annotations

import os

import numpy as np

from jaxvcs.model.task_space import resolve
from jaxvcs.studies.figure_style import colors, new_figure


def cf_samples(body: dict) -> dict:
    """{controller: Cf of its non-failed, finite scenarios} from a montecarlo results dict."""
    out = {}
    for name, c in body["controllers"].items():
        cf = np.asarray([np.nan if v is None else v for v in c["metrics"]["cf"]], float)
        ok = ~np.asarray(c["failed"], bool) & np.isfinite(cf)
        out[name] = cf[ok]
    return out


# ------------------------------------------------------------------- workspace panels

MARGIN = 0.15        # of the desired path's largest span, added on each side
MIN_SPAN = 0.05      # m: the span of a desired path that stands still (a held point)
WIDEN_CAP = 3.0      # the ranges grow to show the re-run paths up to this many times
SCENARIO_STYLES = ("-", "-.", ":", (0, (5, 1.5)))   # first, median Cf, worst Cf, more
POSITION = ("x", "y", "z")


def workspace_paths(body: dict) -> dict | None:
    """The results file's ``paths`` if it holds at least one re-run path, else None."""
    paths = body.get("paths")
    if not paths or not any(paths.get("controllers", {}).values()):
        return None
    return paths


def position_columns(coordinates: list) -> list[int]:
    """Indices of the position coordinates (x, y, z) among a path's coordinates."""
    return [i for i, c in enumerate(coordinates) if c in POSITION]


def workspace_limits(desired, actual=(), margin: float = MARGIN, min_span: float = MIN_SPAN,
                     cap: float = WIDEN_CAP) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per column of desired ((N, k) position coordinates, m): a box around the
    desired path, every column the same width (the largest span plus ``margin`` of it on
    each side, at least ``min_span``), so that equal-aspect panels share one scale. It
    grows to show the points of ``actual`` (arrays (K, k)) outside it, by at most a
    factor ``cap`` of its half width, so a path that wandered far does not shrink the
    task to a dot (what lies beyond is clipped)."""
    d = np.asarray(desired, float)
    low, high = d.min(axis=0), d.max(axis=0)
    span = max(float((high - low).max()), min_span)
    half = span / 2 + margin * span
    mid = (low + high) / 2
    lo, hi = mid - half, mid + half
    for a in actual:
        a = np.asarray(a, float)
        a = a[np.all(np.isfinite(a), axis=1)]
        if a.size:
            pad = 0.05 * span
            lo = np.minimum(lo, a.min(axis=0) - pad)
            hi = np.maximum(hi, a.max(axis=0) + pad)
    return np.maximum(lo, mid - cap * half), np.minimum(hi, mid + cap * half)


def projections(paths: dict) -> list[tuple[int, int]]:
    """The (horizontal, vertical) coordinate index pairs of the workspace panels: a
    planar task its plane; position and pose x-y, and x-z or y-z (x-z unless the desired
    path spans y farther than x by more than 1 %: a circle in x-y gets x-z)."""
    pos = position_columns(paths["coordinates"])
    if len(pos) == 2:
        return [(pos[0], pos[1])]
    xd = np.asarray(paths["desired"]["xd"], float)
    spread = np.ptp(xd[:, pos], axis=0)
    return [(pos[0], pos[1]), (pos[0] if spread[1] <= 1.01 * spread[0] else pos[1], pos[2])]


def rotation_matrices(rotvec) -> np.ndarray:
    """exp of rotation vectors (N, 3) rad -> (N, 3, 3), Rodrigues' formula."""
    r = np.asarray(rotvec, float).reshape(-1, 3)
    angle = np.linalg.norm(r, axis=1)
    safe = np.where(angle > 0, angle, 1.0)
    k = r / safe[:, None]
    kx = np.zeros((len(r), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx = kx - kx.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def orientation_error_deg(x, xd) -> np.ndarray:
    """Angle of R_d R^T (deg) per point from pose coordinates x = (p, r) and xd = (p_d,
    r_d), (N, 6), r and r_d rotation vectors: the norm of the pose task's orientation
    error. atan2 of the sine and cosine parts, accurate at small and large angles."""
    rel = rotation_matrices(np.asarray(xd, float)[:, 3:]) @ \
        rotation_matrices(np.asarray(x, float)[:, 3:]).transpose(0, 2, 1)
    skew = rel - rel.transpose(0, 2, 1)
    vee = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    sin = np.linalg.norm(vee, axis=1) / 2
    cos = (np.trace(rel, axis1=1, axis2=2) - 1) / 2
    return np.degrees(np.arctan2(sin, cos))


def _path_label(name: str, p: dict) -> str:
    return f"{name}: {p['label']} (#{p['scenario']}, Cf {p['cf']:.3g})"


def draw_projection(ax, paths: dict, pair: tuple[int, int], palette: dict) -> None:
    """One workspace panel: the desired path dashed, each re-run path in its controller's
    colour (a dot at its start), equal aspect, ranges from :func:`workspace_limits`."""
    names = paths["coordinates"]
    i, j = pair
    pos = position_columns(names)
    xd = np.asarray(paths["desired"]["xd"], float)
    runs = [(name, p) for name, ps in paths["controllers"].items() for p in ps]
    lo, hi = workspace_limits(xd[:, pos],
                              [np.asarray(p["x"], float)[:, pos] for _, p in runs])
    at = {c: k for k, c in enumerate(pos)}
    ax.plot(xd[:, i], xd[:, j], color="black", lw=1.2, ls="--", label="desired", zorder=3)
    for name, ps in paths["controllers"].items():
        for k, p in enumerate(ps):
            x = np.asarray(p["x"], float)
            ax.plot(x[:, i], x[:, j], color=palette[name], lw=1.3,
                    ls=SCENARIO_STYLES[min(k, len(SCENARIO_STYLES) - 1)],
                    label=_path_label(name, p))
            ax.plot(x[0, i], x[0, j], "o", color=palette[name], ms=3)
    ax.set(xlim=(lo[at[i]], hi[at[i]]), ylim=(lo[at[j]], hi[at[j]]),
           xlabel=f"{names[i]} (m)", ylabel=f"{names[j]} (m)")
    ax.set_aspect("equal", adjustable="box")
    plane = len(pos) == 2
    ax.set_title(f"{names[i]}-{names[j]} {'plane' if plane else 'projection'} "
                 "(base frame)")


def draw_orientation(ax, paths: dict, palette: dict) -> None:
    """The pose task's orientation error angle over time (deg), desired 0 dashed."""
    horizon = float(np.asarray(paths["desired"]["t"], float)[-1])
    ax.axhline(0.0, color="black", lw=1.2, ls="--", label="desired")
    for name, ps in paths["controllers"].items():
        for k, p in enumerate(ps):
            ax.plot(np.asarray(p["t"], float), orientation_error_deg(p["x"], p["xd"]),
                    color=palette[name], lw=1.3,
                    ls=SCENARIO_STYLES[min(k, len(SCENARIO_STYLES) - 1)],
                    label=_path_label(name, p))
    ax.set(xlim=(0.0, horizon), xlabel="t (s)",
           ylabel="orientation error ∠(R_d Rᵀ) (deg)", title="orientation error")


def _cf_panels(body: dict, ax_h, ax_b, palette: dict) -> None:
    """Step histograms (one colour each, no blending) and box plots of Cf."""
    from matplotlib.ticker import MaxNLocator

    data = cf_samples(body)
    shown = {k: v for k, v in data.items() if v.size}
    if shown:
        allv = np.concatenate(list(shown.values()))
        bins = np.linspace(allv.min(), allv.max(), 41) if allv.max() > allv.min() else 10
        for k, v in shown.items():
            ax_h.hist(v, bins=bins, histtype="step", lw=1.6, color=palette[k],
                      label=f"{k} (n = {v.size})")
        box = ax_b.boxplot(list(shown.values()), tick_labels=list(shown), whis=(1, 99),
                           patch_artist=True, medianprops=dict(color="black"))
        for patch, k in zip(box["boxes"], shown):
            patch.set(facecolor=palette[k], alpha=0.35, edgecolor=palette[k])
    ax_h.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax_h.set(xlabel="Cf = ∫‖X̃‖ dt (m s)", ylabel="scenarios (count)")
    ax_h.legend(loc="upper right")
    ax_b.set(ylabel="Cf (m s); whiskers p1 and p99")
    ax_b.grid(axis="x", visible=False)


def _title(body: dict) -> str:
    n = len(body.get("scenarios", {}).get("jhat_scale", [])) or \
        max((len(c["failed"]) for c in body["controllers"].values()), default=0)
    src = body.get("options", {}).get("scenarios", "?")
    steps = "; ".join(f"{k}: dt = {1e3 * c['config']['dt']:g} ms"
                      for k, c in body["controllers"].items())
    horizon = next(iter(body["controllers"].values()))["config"]["horizon"]
    return (f"Cf over {n} sampled scenarios ({src}, seed {body.get('seed', '?')}), "
            f"horizon {horizon:g} s, failed scenarios left out\nintegration step: {steps}")


def _setup_line(body: dict, paths: dict) -> str:
    opts = body.get("options", {})
    name = lambda v, default: os.path.basename(v) if v else default
    return (f"robot {name(opts.get('robot'), 'scara')}, task "
            f"{name(opts.get('task'), 'the paper circle')} ({paths['space']} task space)")


cf_panels = _cf_panels     # public names for the study figure
title_text = _title
setup_line = _setup_line

MOSAICS = {1: [["w0", "h"], ["w0", "b"]],
           2: [["w0", "w1"], ["h", "b"]],
           3: [["w0", "w1", "w2"], ["h", "h", "b"]]}
SIZES = {1: (11.0, 6.0), 2: (10.0, 8.5), 3: (14.0, 8.5)}


def montecarlo_figure(body: dict):
    """The distribution of Cf per controller and, where the results keep re-run paths,
    the workspace panels above it (see the module docstring); the title names the
    scenarios and each controller's step."""
    data = cf_samples(body)
    palette = dict(zip(data, colors(len(data))))
    paths = workspace_paths(body)
    if paths is None:
        fig, (ax_h, ax_b) = new_figure(figsize=(10, 4.0), ncols=2, width_ratios=(1.6, 1))
        _cf_panels(body, ax_h, ax_b, palette)
        fig.suptitle(_title(body))
        return fig
    pairs = projections(paths)
    pose = resolve(paths["space"]).orientation
    n_top = len(pairs) + pose
    fig, ax = new_figure(figsize=SIZES[n_top], mosaic=MOSAICS[n_top],
                         **({"height_ratios": (1.25, 1)} if n_top > 1 else {}))
    for k, pair in enumerate(pairs):
        draw_projection(ax[f"w{k}"], paths, pair, palette)
    if pose:
        draw_orientation(ax[f"w{n_top - 1}"], paths, palette)
    ax[f"w{n_top - 1}"].legend(loc="best", fontsize=7)
    _cf_panels(body, ax["h"], ax["b"], palette)
    fig.suptitle(_title(body) + "\n" + _setup_line(body, paths)
                 + "; paths: the first, median-Cf and worst-Cf scenario re-run")
    return fig
