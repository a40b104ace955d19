"""Two measured readings of the gap between the paper's Cf and ours (docs/model.md, "The
choices the paper left open").

* Pairing: the paper's u_r = 0 value (0.06941) is within 1 % of its increased-uncertainty
  value (0.06892), while in our model u_r = 0 changes Cf by < 0.1 % at the nominal
  uncertainty. We run u_r = 0 at the increased-uncertainty setting (Jhat = 0.5 J,
  Krhat = 0.25 Kr) and compare the paper/ours ratio of every row with the u_r = 0 row
  paired that way.
* The start d3(0) = 0: the paper does not give the initial joint values; with the
  prismatic joint at d3 = 0 instead of -0.05 m the tool starts 0.05 m below the path
  (X_z(0) = -d4), an initial error the paper's Fig. 4 does not show in x or y. We run
  every paper case from that start and report how much of the gap it closes.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from experiments.cases import CASES, UNCERTAIN, Case, run_case

PAPER_ROWS = ("sim1_conventional", "sim2_legendre", "sim2_gamma_8000",
              "sim2_increased_uncertainty", "sim2_no_robust_term", "sim3_adaptive_jacobian")
# The rows whose claim our model reproduces in kind, where ours is below the paper's by
# a similar factor once u_r = 0 is paired with the increased uncertainty: the "common gap".
# gamma 8000 (our Cf barely moves with gamma) and Sim. 3 (the paper does not print the
# adaptive Jacobian controller; ours is reconstructed) differ for their own reasons.
COMMON_GAP_ROWS = ("sim1_conventional", "sim2_legendre", "sim2_increased_uncertainty",
                   "sim2_no_robust_term")

NO_ROBUST_UNCERTAIN = Case("sim2_no_robust_term_increased_uncertainty", "none", 0.06941,
                           "the paper's u_r = 0 row, run at Jhat = 0.5 J, Krhat = 0.25 Kr",
                           scenario=UNCERTAIN)
PAIRED = {"sim2_no_robust_term": NO_ROBUST_UNCERTAIN}


def _d3_zero(case: Case):
    cfg = case.config()
    params = case.params(cfg)
    q0 = np.asarray(params.q0).copy()
    q0[2] = 0.0
    return cfg, params._replace(q0=jnp.asarray(q0, params.q0.dtype))


def paper_pairing(results: dict, progress=print) -> dict:
    """results: case name -> metrics of the reproduction (with "cf").

    Returns {"pairing": rows, "d3_zero": rows, summary numbers}. A pairing row has the
    paper's Cf, ours (u_r = 0 run at the increased uncertainty) and paper / ours; a
    d3_zero row has ours from the d3(0) = 0 start and the fraction of the gap
    (paper - ours) it closes, for the paired runs.
    """
    m, _ = run_case(NO_ROBUST_UNCERTAIN)
    progress(f"  pairing: u_r = 0 at increased uncertainty Cf {m['cf']:.5f}")
    pairing, d3 = [], []
    for name in PAPER_ROWS:
        case = PAIRED.get(name, CASES[name])
        ours = m["cf"] if name in PAIRED else results[name]["cf"]
        paper = CASES[name].paper_cf
        pairing.append(dict(case=name, run=case.name, paper_cf=paper, cf=ours,
                            ratio=paper / ours, common_gap=name in COMMON_GAP_ROWS))
        md, _ = run_case(case, *_d3_zero(case))
        d3.append(dict(case=name, run=case.name, paper_cf=paper, cf_default=ours,
                       cf=md["cf"], ratio=paper / md["cf"],
                       gap_closed=(md["cf"] - ours) / (paper - ours),
                       common_gap=name in COMMON_GAP_ROWS))
        progress(f"  d3(0) = 0: {case.name:42s} Cf {md['cf']:.5f} (from {ours:.5f}; paper "
                 f"{paper}): {100 * d3[-1]['gap_closed']:.0f} % of the gap closed")
    common = [r for r in pairing if r["common_gap"]]
    closed = [r["gap_closed"] for r in d3 if r["common_gap"]]
    return dict(pairing=pairing, d3_zero=d3,
                common_gap_rows=list(COMMON_GAP_ROWS),
                common_ratio_range=[min(r["ratio"] for r in common),
                                    max(r["ratio"] for r in common)],
                d3_zero_gap_closed_range=[min(closed), max(closed)],
                d3_zero_gap_closed_mean=float(np.mean(closed)))
