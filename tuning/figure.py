"""Convergence figure of a tuning run, from its data (so a committed ``tune.json`` can be
redrawn: :func:`tune_figure_from_results`)."""

from __future__ import annotations

import numpy as np

from jaxvcs.studies.figure_style import OKABE_ITO, colors, new_figure, save

METHOD_NAMES = {"cmaes": "CMA-ES", "random": "random search"}


def _num(v):
    return float(v) if isinstance(v, (int, float)) else np.nan


def tune_figure(history: list, baseline: dict | None, names, v_limit: float, batch: int,
                validation: dict | None = None, joint_limits=None):
    """Three panels against scenario rollouts: (1) the training Cf risk of the gradient
    tuner's iterates and of the baseline's evaluations with its best feasible so far, and
    on the right-hand axis the held-out mean Cf of each gain set; (2) the training peak
    commanded voltage with the limit; (3) the tuned gains relative to their start.

    history: the tuner's rows; baseline: the baseline's dict (method, history) or None;
    names: the tuned gains; batch: training scenarios per evaluation; validation:
    {gain set: {"summary": {"cf": {"mean": ...}}}}. v_limit: the robot's v_max, V (the
    line of the middle panel); joint_limits: the per-joint v_max where they differ (then
    v_limit is the tightest and the panel's voltages are scaled to it).
    """
    fig, (ax_cf, ax_v, ax_g) = new_figure(figsize=(13, 5.0), ncols=3)
    blue, orange, green, pink = OKABE_ITO[:4]
    acc = [h for h in history if not h["rejected"]]
    rej = [h for h in history if h["rejected"]]
    x = np.asarray([h["iteration"] * batch for h in acc])
    cf = np.asarray([_num(h.get("aux_risk_cf")) for h in acc])
    feas = np.asarray([bool(h["feasible"]) for h in acc], bool)
    ax_cf.plot(x, cf, "o-", ms=3, color=blue, label="gradient (Adam): iterates")
    if (~feas).any():
        ax_cf.plot(x[~feas], cf[~feas], "x", color=orange, ms=6,
                   label="gradient: infeasible iterate")
    for i, h in enumerate(rej):
        ax_cf.axvline(h["iteration"] * batch, color=orange, ls=":", lw=0.8,
                      label="rejected step" if i == 0 else None)
    if baseline is not None and baseline.get("history"):
        method = METHOD_NAMES.get(baseline["method"], baseline["method"])
        bh = baseline["history"]
        bx = np.asarray([h["evaluation"] * batch for h in bh])
        bcf = np.asarray([_num(h.get("aux_risk_cf")) if h["feasible"] else np.nan
                          for h in bh])
        best = np.fmin.accumulate(np.where(np.isfinite(bcf), bcf, np.inf))
        ax_cf.plot(bx, bcf, "s", color=green, ms=3, alpha=0.6,
                   label=f"{method}: feasible evaluations")
        ax_cf.plot(bx, np.where(np.isfinite(best), best, np.nan), "-", color=green,
                   label=f"{method}: best feasible so far")
    ax_cf.set(xlabel="scenario rollouts", ylabel="training Cf risk (m s)",
              title="Training risk and held-out mean Cf")
    handles, labels = ax_cf.get_legend_handles_labels()
    if validation:
        # a right-hand axis for the held-out values, on the same scale as the left one
        ax_r = ax_cf.twinx()
        ax_r.spines["right"].set_visible(True)
        ax_r.grid(False)
        own = {"paper": ("k", "--"), "default": ("k", "--"), "initial": ("k", "--"),
               "tuned": (blue, "-.")}
        means = []
        for name, v in validation.items():
            m = v["summary"]["cf"]["mean"]
            if m is not None:
                color, ls = own.get(name, (green, ":"))
                line = ax_r.axhline(m, ls=ls, lw=1.3, color=color,
                                    label=f"held-out mean, {METHOD_NAMES.get(name, name)} "
                                          "gains (right axis)")
                handles.append(line)
                labels.append(line.get_label())
                means.append(m)
        lo, hi = ax_cf.get_ylim()
        if means:
            lo, hi = min(lo, min(means)), max(hi, max(means))
            pad = 0.03 * (hi - lo)
            lo, hi = lo - pad, hi + pad
        ax_cf.set_ylim(lo, hi)
        ax_r.set_ylim(lo, hi)
        ax_r.set_ylabel("held-out mean Cf (m s)")
    ax_cf.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
                 fontsize=7, frameon=False)
    ax_v.plot(x, [_num(h.get("aux_constraint")) for h in acc], "o-", ms=3, color=blue,
              label="max |v_cmd| (hard)")
    ax_v.plot(x, [_num(h.get("aux_soft_constraint")) for h in acc], ".--", ms=3,
              color=pink, label="soft peak (log-sum-exp)")
    if joint_limits is None:
        ax_v.axhline(v_limit, color="k", lw=1, label=f"limit v_max = {v_limit:g} V")
        ylabel = "training peak commanded voltage (V)"
    else:
        ax_v.axhline(v_limit, color="k", lw=1,
                     label=f"limit: tightest v_max = {v_limit:g} V (of "
                           f"{', '.join(format(v, 'g') for v in joint_limits)} V)")
        ylabel = f"training peak |v_cmd,j| {v_limit:g} / v_max,j (V)"
    ax_v.set(xlabel="scenario rollouts", ylabel=ylabel,
             title="Voltage constraint (gradient tuner)")
    ax_v.legend(fontsize=7)
    if acc:
        g0 = acc[0]["gains"]
        for n, c in zip(names, colors(len(names))):
            ax_g.semilogy(x, [h["gains"][n] / g0[n] for h in acc], color=c, label=n)
    ax_g.set(xlabel="scenario rollouts", ylabel="gain / initial gain",
             title="Gains of the gradient tuner")
    ax_g.legend(fontsize=7, ncol=3, loc="best")
    fig.suptitle("jaxvcs tune: convergence")
    return fig


def tune_figure_from_results(body: dict):
    """:func:`tune_figure` from a ``jaxvcs tune`` results file (its JSON as a dict)."""
    return tune_figure(body["tuner"]["history"], body.get("baseline"),
                       body["gain_space"]["names"], body["objective"]["v_limit"],
                       body["options"]["train"], body.get("validation"),
                       body["objective"].get("joint_limits"))


def convergence_figure(path: str, history: list, baseline: dict | None, space,
                       v_limit: float, batch: int, validation: dict | None = None,
                       joint_limits=None) -> None:
    """Draw :func:`tune_figure` and save it at path (and a .pdf beside a .png)."""
    save(tune_figure(history, baseline, space.names, v_limit, batch, validation,
                     joint_limits), path)
