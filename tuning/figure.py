"""Convergence figure of a tuning run (written atomically)."""

from __future__ import annotations

import numpy as np

from jaxvcs.io import atomic_save_figure


def _num(v):
    return float(v) if isinstance(v, (int, float)) else np.nan


def convergence_figure(path: str, history: list, baseline: dict | None, space,
                       v_limit: float, batch: int, validation: dict | None = None) -> None:
    """Three panels against scenario rollouts: training risk Cf (gradient tuner and the
    baseline's best-so-far), peak commanded voltage with the limit, tuned gains relative
    to their start; held-out mean Cf as horizontal lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_cf, ax_v, ax_g = fig.subplots(1, 3)
    acc = [h for h in history if not h["rejected"]]
    rej = [h for h in history if h["rejected"]]
    x = np.asarray([(h["iteration"] + 1) * batch for h in acc])
    cf = np.asarray([_num(h.get("aux_risk_cf")) for h in acc])
    feas = np.asarray([bool(h["feasible"]) for h in acc])
    ax_cf.plot(x, cf, "o-", ms=3, label="gradient (Adam), every iterate")
    if (~feas).any():
        ax_cf.plot(x[~feas], cf[~feas], "x", color="C3", label="infeasible iterate")
    for h in rej:
        ax_cf.axvline((h["iteration"] + 1) * batch, color="C3", ls=":", lw=0.8)
    if baseline is not None and baseline["history"]:
        bh = baseline["history"]
        bx = np.asarray([(h["evaluation"] + 1) * batch for h in bh])
        bcf = np.asarray([_num(h.get("aux_risk_cf")) if h["feasible"] else np.nan
                          for h in bh])
        best = np.fmin.accumulate(np.where(np.isfinite(bcf), bcf, np.inf))
        ax_cf.plot(bx, np.where(np.isfinite(best), best, np.nan), "-", color="C2",
                   label=f"{baseline['method']}: best feasible so far")
        ax_cf.plot(bx, bcf, ".", color="C2", ms=3, alpha=0.5)
    if validation:
        for i, (name, v) in enumerate(validation.items()):
            m = v["summary"]["cf"]["mean"]
            if m is not None:
                ax_cf.axhline(m, ls="--", lw=0.8, color=f"C{4 + i}",
                              label=f"held-out mean, {name}")
    ax_cf.set_xlabel("scenario rollouts")
    ax_cf.set_ylabel("training Cf risk (m s)")
    ax_cf.legend(fontsize=7)
    ax_v.plot(x, [_num(h.get("aux_constraint")) for h in acc], "o-", ms=3,
              label="max |v_cmd| (hard)")
    ax_v.plot(x, [_num(h.get("aux_soft_constraint")) for h in acc], ".--", ms=3,
              label="soft peak (log-sum-exp)")
    ax_v.axhline(v_limit, color="k", lw=1, label=f"v_max = {v_limit:g} V")
    ax_v.set_xlabel("scenario rollouts")
    ax_v.set_ylabel("training peak commanded voltage (V)")
    ax_v.legend(fontsize=7)
    if acc:
        g0 = acc[0]["gains"]
        for n in space.names:
            ax_g.semilogy(x, [h["gains"][n] / g0[n] for h in acc], label=n)
    ax_g.set_xlabel("scenario rollouts")
    ax_g.set_ylabel("gain / initial gain")
    ax_g.legend(fontsize=7)
    fig.suptitle("jaxvcs tune: convergence", fontsize=10)
    atomic_save_figure(fig, path, dpi=110)   # PATH.*.tmp: swept by the next run
