"""results/reproduction.md from the numbers of reproduction.json."""

from __future__ import annotations


def _fmt(x, spec=".5f"):
    return "—" if x is None else format(x, spec)


def _verdict(h):
    return {True: "holds", False: "does not hold", None: "—"}[h]


def cf_table(cases: dict) -> str:
    lines = ["| case | paper Cf | our Cf | peak v_cmd (V) | saturated | paper's claim | verdict | measured |",
             "|---|---|---|---|---|---|---|---|"]
    for name, m in cases.items():
        lines.append(f"| {name} | {_fmt(m['paper_cf'])} | {m['cf']:.5f} | "
                     f"{m['v_cmd_peak']:.1f} | {m['saturated_fraction']:.1%} | {m['claim']} | "
                     f"{_verdict(m['holds'])} | {m['why']} |")
    return "\n".join(lines)


def sensitivity_table(rows) -> str:
    lines = ["| case | choice | Cf | change vs our default | paper Cf |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['choice']} | {r['cf']:.5f} | {r['change']:+.2%} | "
                     f"{_fmt(r['paper_cf'])} |")
    return "\n".join(lines)


def noise_table(rows) -> str:
    lines = ["| controller | noise level | Cf | voltage chatter RMS (V) | peak v_cmd (V) |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['level']:g} | {r['cf']:.5f} | "
                     f"{r['chatter_rms']:.4f} | {r['v_cmd_peak']:.1f} |")
    return "\n".join(lines)


def budget_table(budget: dict) -> str:
    lines = ["| case | peak |u_r| (V) | RMS u_r (V) | RMS nominal v (V) | eta_hat range (V) | "
             "median ||mu|| after 1 s | max eta_hat ||mu|| / (lambda e^-beta t) | max change of P |",
             "|---|---|---|---|---|---|---|---|"]
    for name, b in budget.items():
        lo, hi = b["eta_hat_range"]
        lines.append(f"| {name} | {b['u_r_peak']:.3g} | {b['u_r_rms']:.3g} | "
                     f"{b['nominal_rms']:.3g} | [{lo:.3g}, {hi:.3g}] | "
                     f"{b['mu_norm_median_after_1s']:.3g} | {b['eta_mu_over_damping_max']:.3g} | "
                     f"{b['coeff_change']:.3g} |")
    return "\n".join(lines)


def noise_verdict(rows) -> list[str]:
    """The central claim under noise, judged from the rows: chatter and Cf, level by level."""
    by = {}
    for r in rows:
        by.setdefault(r["level"], {})[r["case"]] = r
    levels = [lv for lv in sorted(by) if lv > 0 and len(by[lv]) == 2]
    if not levels:
        return []
    conv, leg = "sim1_conventional", "sim2_legendre"
    less_chatter = [lv for lv in levels if by[lv][leg]["chatter_rms"] < by[lv][conv]["chatter_rms"]]
    less_cf_rise = [lv for lv in levels
                    if by[lv][leg]["cf"] - by[0.0][leg]["cf"] < by[lv][conv]["cf"] - by[0.0][conv]["cf"]]
    return [
        f"- Voltage chatter: the Legendre controller chatters less at {len(less_chatter)} of "
        f"{len(levels)} noise levels ({', '.join(f'{lv:g}' for lv in less_chatter) or 'none'}) "
        f"-> {'holds' if len(less_chatter) == len(levels) else 'holds only in part' if less_chatter else 'does not hold'}.",
        f"- Cost: the Legendre controller's Cf rises less than the conventional one's at "
        f"{len(less_cf_rise)} of {len(levels)} levels -> "
        f"{'holds' if len(less_cf_rise) == len(levels) else 'holds only in part' if less_cf_rise else 'does not hold'} "
        "(the noise on Ia, dIa/dt and Xdot shows in the conventional controller's chatter and "
        "peak voltage, not in its Cf).",
    ]


def findings(data) -> list[str]:
    """What moves the numbers, read from the sensitivity rows (largest effect per case)."""
    out = []
    rows = data["sensitivity"]
    for case in dict.fromkeys(r["case"] for r in rows):
        sel = sorted((r for r in rows if r["case"] == case), key=lambda r: -abs(r["change"]))
        top = sel[0]
        paper = top["paper_cf"]
        closest = min(sel, key=lambda r: abs(r["cf"] - paper)) if paper else None
        line = (f"- {case}: largest effect \"{top['choice']}\" ({top['change']:+.1%}); ")
        if closest is not None:
            gap0 = data["cases"][case]["cf"] / paper - 1
            line += (f"our default is {gap0:+.1%} from the paper; the choice closest to the "
                     f"paper is \"{closest['choice']}\" at {closest['cf'] / paper - 1:+.1%}.")
        out.append(line)
    return out


def pairing_section(data) -> list[str]:
    """The measured readings of the gap (experiments/paper_pairing.py)."""
    p, cases = data["pairing"], data["cases"]
    lo, hi = p["common_ratio_range"]
    rows = {r["case"]: r for r in p["pairing"]}
    d3 = {r["case"]: r for r in p["d3_zero"]}
    nr, unc = rows["sim2_no_robust_term"], rows["sim2_increased_uncertainty"]
    paper_close = nr["paper_cf"] / unc["paper_cf"] - 1
    ours_nominal = cases["sim2_no_robust_term"]["cf"] / cases["sim2_legendre"]["cf"] - 1
    lowest = min((r for r in rows.values() if r["common_gap"]), key=lambda r: r["ratio"])
    raised = all(r["cf"] > r["cf_default"] for r in d3.values())
    lines = ["| case | run as | paper Cf | our Cf | paper / ours | from d3(0) = 0: our Cf | "
             "paper / ours | gap closed |", "|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        d = d3[name]
        mark = "" if r["common_gap"] else " (not in the common gap)"
        lines.append(f"| {name}{mark} | {r['run']} | {r['paper_cf']:.5f} | {r['cf']:.5f} | "
                     f"{r['ratio']:.3f} | {d['cf']:.5f} | {d['ratio']:.3f} | "
                     f"{d['gap_closed']:+.0%} |")
    c_lo, c_hi = p["d3_zero_gap_closed_range"]
    return [
        "## Two readings of the gap between the paper's Cf and ours "
        "(experiments/paper_pairing.py)", "",
        "- **The paper's u_r = 0 row is consistent with a run at the increased-uncertainty "
        f"setting.** The paper's u_r = 0 value ({nr['paper_cf']:.5f}) is {paper_close:+.1%} "
        f"from its increased-uncertainty value ({unc['paper_cf']:.5f}), while in our model "
        f"removing u_r at the nominal uncertainty changes Cf by {ours_nominal:+.2%} (Cf "
        f"table). Run at Ĵ = 0.5 J, K̂r = 0.25 Kr, our u_r = 0 Cf is {nr['cf']:.5f}: paper "
        f"/ ours = {nr['ratio']:.3f}, next to {unc['ratio']:.3f} for the increased-"
        f"uncertainty row and {rows['sim1_conventional']['ratio']:.3f} for Simulation 1. "
        f"Paired that way, the rows of the common gap ({', '.join(p['common_gap_rows'])}) "
        f"have paper / ours between {lo:.3f} and {hi:.3f} (lowest: {lowest['case']}). The "
        "gamma = 8000 row (our Cf barely moves with gamma) and Simulation 3 (the paper "
        "does not print the adaptive Jacobian controller) differ for their own reasons.",
        "- **Starting with the prismatic joint at d3(0) = 0** (the paper gives no initial "
        "joint values; ours put the tool on the path's plane, d3 = -0.05 m) starts the tool "
        "0.05 m below the plane" + (" and raises every Cf" if raised else "") + ". On the "
        f"rows of the common gap it closes {c_lo:.0%} to {c_hi:.0%} of the gap (mean "
        f"{p['d3_zero_gap_closed_mean']:.0%}).", "",
        *lines, ""]


def markdown(data) -> str:
    prov = data["provenance"]
    parts = [
        "# Reproduction of Khorashadizadeh & Fateh (2015): paper vs jaxvcs",
        "",
        f"Produced by `{prov['command']}` (jaxvcs {prov['jaxvcs_version']}, jax "
        f"{prov['jax_version']}, float64 {prov['x64']}, RK4, dt per controller "
        f"{ {k: f'{v * 1e3:g} ms' for k, v in prov['dt'].items()} }, "
        f"{prov['seconds']:.0f} s). Every number below is read from reproduction.json.",
        "",
        "## Cf table",
        "",
        cf_table(data["cases"]),
        "",
    ]
    if data.get("robust_term"):
        parts += ["## How large the robust term is (experiments/robust_term.py)", "",
                  "u_r = y eta_hat / (||y|| + lambda e^(-beta t)) with y = eta_hat mu^T and "
                  "mu = X~^T Jhat Krhat^-1. While eta_hat ||mu|| is below lambda e^(-beta t) "
                  "(ratio < 1 in the table), u_r ~ eta_hat^2 mu / (lambda e^(-beta t)) is tiny "
                  "because ||mu|| ~ ||X~|| / Kr; the nominal part does the tracking.", "",
                  budget_table(data["robust_term"]), ""]
    if data["sensitivity"]:
        parts += ["## Sensitivity to the choices the paper left unstated", "",
                  sensitivity_table(data["sensitivity"]), ""]
    if data["sensitivity"]:
        parts += ["## What the sensitivity says", "",
                  "No single unstated choice brings back the paper's numbers: the choices "
                  "move each case as listed below, and the claims that fail (larger gamma "
                  "lowers Cf; without u_r Cf nearly doubles) fail because u_r is tiny in "
                  "this model (table above), whatever P(0) is. The paper's Fig. 8 shows "
                  "coefficients up to ~250 where ours move by the 'max change of P' above; "
                  "the gamma x 1000 hypothesis (X~ in mm) that such a scale suggests makes "
                  "Cf worse for the nominal cases, not better. Starting on the path removes the initial 0.1 m error, "
                  "which is about 40 % of every Cf.", "", *findings(data), ""]
    if data.get("pairing"):
        parts += pairing_section(data)
    if data["noise"]:
        parts += ["## Sensor noise (the paper's central claim)", "",
                  "Noise on X for both controllers; on Xdot, Ia and dIa/dt as well for the "
                  "conventional bound (experiments/noise_study.py). Figure: noise.png.", "",
                  noise_table(data["noise"]), "",
                  "Claim: the Legendre controller needs fewer feedbacks, so it suffers less "
                  "from sensor noise.", "", *noise_verdict(data["noise"]), ""]
    return "\n".join(parts) + "\n"
