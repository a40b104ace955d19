"""The paper's cases (docs/model.md, section 8; results/reproduction.md) as data, and how to run one.

Each case is a Config (structure) plus overrides of the paper's gains / scenario, the
paper's Cf and its claim. ``run_case`` returns the metrics of ``reproduction.json``
and the trajectory for the figures.
"""

from __future__ import annotations

import dataclasses

import numpy as np

import jaxvcs



@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    controller: str
    paper_cf: float | None
    claim: str
    n_terms: int = 11
    basis: str = "legendre"
    gains: tuple = ()        # (name, value) overrides of paper_gains
    scenario: tuple = ()     # (name, value) overrides of paper_scenario

    def config(self, **changes) -> jaxvcs.Config:
        cfg = jaxvcs.Config(controller=self.controller, basis=self.basis,
                            n_terms=self.n_terms)
        return cfg.replace(**changes)

    def params(self, config: jaxvcs.Config, **kwargs) -> jaxvcs.Params:
        return jaxvcs.paper_params(config, gains=dict(self.gains),
                                   scenario=jaxvcs.paper_scenario(**dict(self.scenario)),
                                   **kwargs)


UNCERTAIN = (("jhat_scale", 0.5), ("krhat_scale", 0.25))

CASES = {c.name: c for c in [
    Case("sim1_conventional", "conventional", 0.03797,
         "voltages smooth, under 40 V (Fig. 2)"),
    Case("sim2_legendre", "legendre", 0.03709, "Cf close to the conventional controller's"),
    *[Case(f"sim2_terms_{m}", "legendre", 0.03709, "more terms change nothing", n_terms=m)
      for m in (13, 15, 17, 19)],
    Case("sim2_gamma_8000", "legendre", 0.02589, "larger gamma lowers Cf",
         gains=(("gamma", 8000.0),)),
    Case("sim2_increased_uncertainty", "legendre", 0.06892,
         "still robust: tracks, voltages bounded (Figs. 9-10)", scenario=UNCERTAIN),
    Case("sim2_no_robust_term", "none", 0.06941, "the estimate matters: Cf much larger"),
    Case("sim3_adaptive_jacobian", "adaptive_jacobian", 0.0907,
         "worse than Legendre, saturates at the start (Fig. 12)"),
    Case("sim2_chebyshev", "legendre", None, "Remark 5: another basis works as well",
         basis="chebyshev"),
    Case("sim2_fourier", "legendre", None, "Remark 5: another basis works as well",
         basis="fourier"),
]}


def metrics(result: jaxvcs.Rollout, config: jaxvcs.Config, v_max: float = 40.0) -> dict:
    """The per-case numbers of reproduction.json (plus a few used by the claims)."""
    tr = result.trajectory
    t = np.asarray(tr.t)
    v_cmd = np.asarray(tr.v_cmd)
    v = np.asarray(tr.v)
    later = t >= 0.05
    dv = np.diff(v, axis=0)
    return dict(
        cf=float(result.cf),
        v_cmd_peak=float(np.abs(v_cmd).max()),
        v_peak=float(np.abs(v).max()),
        saturated_fraction=float(np.mean(np.any(np.abs(v_cmd) > v_max, axis=1))),
        v_cmd_peak_after_50ms=float(np.abs(v_cmd[later]).max()),
        chatter_rms=float(np.sqrt(np.mean(dv ** 2))),
        final_error=float(result.final_error),
        error_rms_after_2s=float(np.sqrt(np.mean(
            np.sum((np.asarray(tr.xd) - np.asarray(tr.x))[t >= 2.0] ** 2, axis=1)))),
        failed=bool(result.stats.failed > 0),
    )


def run_case(case: Case, config: jaxvcs.Config | None = None, params=None):
    """(metrics dict, Rollout) of one case (float64 when the caller enabled it)."""
    config = config or case.config()
    params = params if params is not None else case.params(config)
    result = jaxvcs.rollout(params, config)
    return metrics(result, config), result


def judge(name: str, m: dict, all_metrics: dict) -> tuple[bool | None, str]:
    """Does the paper's claim for this case hold in our numbers? (verdict, reason)."""
    leg = all_metrics.get("sim2_legendre", {}).get("cf")
    conv = all_metrics.get("sim1_conventional", {}).get("cf")
    cf = m["cf"]
    if name == "sim1_conventional":
        ok = m["v_cmd_peak_after_50ms"] < 40.0
        return ok, (f"max |v_cmd| after 50 ms = {m['v_cmd_peak_after_50ms']:.1f} V "
                    f"(peak {m['v_cmd_peak']:.1f} V at the start)")
    if name == "sim2_legendre" and conv:
        rel = cf / conv - 1
        return abs(rel) < 0.10, f"Cf {rel:+.1%} vs conventional (holds if within 10 %)"
    if name.startswith("sim2_terms_") and leg:
        rel = cf / leg - 1
        return abs(rel) < 0.01, f"Cf {rel:+.2%} vs 11 terms (holds if within 1 %)"
    if name == "sim2_gamma_8000" and leg:
        rel = cf / leg - 1
        return rel < -0.05, (f"Cf {rel:+.1%} vs gamma 1000 (paper: -30 %; holds if "
                             "lower by > 5 %)")
    if name == "sim2_increased_uncertainty":
        ok = (not m["failed"]) and m["error_rms_after_2s"] < 0.01 and m["v_peak"] <= 40.0
        return ok, (f"RMS error after 2 s = {1e3 * m['error_rms_after_2s']:.2f} mm, "
                    f"peak |v| = {m['v_peak']:.1f} V (holds if < 10 mm and bounded)")
    if name == "sim2_no_robust_term" and leg:
        rel = cf / leg - 1
        return rel > 0.10, (f"Cf {rel:+.1%} vs with the robust term (paper: +87 %; holds "
                            "if > +10 %)")
    if name == "sim3_adaptive_jacobian" and leg:
        worse = cf > leg
        sat = m["saturated_fraction"] > 0
        return worse and sat, (f"Cf {cf / leg - 1:+.0%} vs Legendre, saturated "
                               f"{m['saturated_fraction']:.1%} of the time")
    if name in ("sim2_chebyshev", "sim2_fourier") and leg:
        rel = cf / leg - 1
        return abs(rel) < 0.05, f"Cf {rel:+.2%} vs Legendre (holds if within 5 %)"
    return None, "not judged"
