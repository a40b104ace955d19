"""``report.html``: one self-contained page per ``jaxvcs montecarlo`` run (issue 31).

The page opens in a browser from the disk, with no server and nothing fetched: its
figures are embedded as base64 PNG (``data:`` URIs), its style inline. It shows the
summary table of the results file (Cf in m s per controller, failures, time at the
voltage and current limits), the study figure, a sensitivity table where the file has a
``sensitivity`` key, the configuration that produced it (options, scenario distribution,
each controller's grid and gains) and the command line to run it again.

    from jaxvcs.studies.montecarlo_report import report_html
    html = report_html(body, {"study figure": png_bytes})

Every number of the table is printed with :data:`DIGITS` significant digits (``fmt_num``)
in a cell whose ``data-key`` names where it comes from in the results file, so a reader
(or a test) can hold the page against the JSON.
"""

from __future__ import annotations

import base64
import html
import json
import shlex

DIGITS = 6


def fmt_num(v) -> str:
    """A number as the table prints it (DIGITS significant digits); None as an en dash."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    return f"{float(v):.{DIGITS}g}"


def _cell(value, key: str) -> str:
    return f'<td data-key="{html.escape(key)}">{html.escape(fmt_num(value))}</td>'


def _limit_any(tr: dict | None, kind: str, stat: str):
    if not tr:
        return None
    block = tr["limits"].get(kind)
    return None if block is None else block["any_joint"][stat]


SUMMARY_COLUMNS = (
    ("n", ("n",)), ("failed", ("n_failed",)), ("Cf mean (m s)", ("cf", "mean")),
    ("Cf std", ("cf", "std")), ("Cf p50", ("cf", "p50")), ("Cf p95", ("cf", "p95")),
    ("Cf p99", ("cf", "p99")), ("Cf worst", ("cf", "worst")), ("CVaR95", ("cf", "cvar95")),
    ("time at v limit, mean", ("saturation", "mean_fraction")),
    ("scenarios at v limit", ("saturation", "scenarios_saturated")),
    ("peak v_cmd (V)", ("v_cmd_peak", "max")), ("peak v (V)", ("v_peak", "max")))


def summary_rows(body: dict) -> list[tuple[str, list[tuple[str, object]]]]:
    """[(controller, [(data-key, value)])] of the summary table, in column order: the
    summary's numbers, then the time any joint was at the current limit (mean over
    non-failed scenarios; None without a current limit or without traces)."""
    rows = []
    for name, c in body["controllers"].items():
        s = c["summary"]
        cells = []
        for _, path in SUMMARY_COLUMNS:
            v = s
            for p in path:
                v = v[p]
            cells.append((f"controllers.{name}.summary." + ".".join(path), v))
        cells.append((f"controllers.{name}.traces.limits.current.any_joint.mean",
                      _limit_any(c.get("traces"), "current", "mean")))
        rows.append((name, cells))
    return rows


def _summary_table(body: dict) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h, _ in SUMMARY_COLUMNS)
    out = ['<table id="summary"><thead><tr><th>controller</th>' + head
           + "<th>time at I limit, mean</th></tr></thead><tbody>"]
    for name, cells in summary_rows(body):
        out.append(f'<tr data-controller="{html.escape(name)}"><th>{html.escape(name)}</th>'
                   + "".join(_cell(v, k) for k, v in cells) + "</tr>")
    out.append("</tbody></table>")
    failures = [f"{k}: " + ", ".join(f"{r} {n}" for r, n in c["summary"]["failures"].items())
                for k, c in body["controllers"].items() if c["summary"]["n_failed"]]
    if failures:
        out.append("<p>failures by reason (a scenario can have several): "
                   + html.escape("; ".join(failures)) + "</p>")
    return "\n".join(out)


def sensitivity_table(body: dict) -> str:
    """The ``sensitivity`` key's ranking ({controller: [{parameter, spread, mean_dcf,
    effect}]}) as one table per controller, largest |effect| first; "" without it."""
    sens = body.get("sensitivity")
    if not isinstance(sens, dict) or not sens:
        return ""
    out = ["<h2>Which uncertainty costs most (dCf/dθ × spread)</h2>"]
    for name, entries in sens.items():
        if not isinstance(entries, list):
            continue
        rows = sorted(entries, key=lambda e: -abs(e.get("effect") or 0.0))
        out.append(f'<h3>{html.escape(str(name))}</h3><table class="sensitivity"><thead><tr>'
                   "<th>parameter</th><th>spread</th><th>mean dCf/dθ</th>"
                   "<th>effect (m s)</th></tr></thead><tbody>")
        for i, e in enumerate(rows):
            key = f"sensitivity.{name}.{i}"
            out.append(f"<tr><th>{html.escape(str(e.get('parameter')))}</th>"
                       + _cell(e.get("spread"), key + ".spread")
                       + _cell(e.get("mean_dcf"), key + ".mean_dcf")
                       + _cell(e.get("effect"), key + ".effect") + "</tr>")
        out.append("</tbody></table>")
    return "\n".join(out)


def _pre(obj) -> str:
    return "<pre>" + html.escape(json.dumps(obj, indent=1, default=str)) + "</pre>"


def _configuration(body: dict) -> str:
    parts = ["<h2>Configuration</h2>"]
    opts = body.get("options", {})
    parts.append("<h3>options</h3><table class=\"options\"><tbody>" + "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(json.dumps(v, default=str))}"
        "</td></tr>" for k, v in opts.items()) + "</tbody></table>")
    parts.append("<h3>scenario distribution</h3>" + _pre(body.get("scenario_distribution")))
    parts.append("<h3>failure criteria</h3>" + _pre(body.get("failure_criteria")))
    for name, c in body["controllers"].items():
        cfg = c.get("config", {})
        grid = {k: cfg.get(k) for k in ("controller", "integrator", "dt", "transient_time",
                                        "transient_dt", "transient_integrator", "horizon",
                                        "control_period", "drive_train", "noise")
                if k in cfg}
        parts.append(f"<h3>{html.escape(name)}: grid and gains</h3>"
                     + _pre(dict(grid=grid, gains=c.get("gains"),
                                 gains_overrides=c.get("gains_overrides"))))
    return "\n".join(parts)


def rerun_command(body: dict) -> str:
    """The command line that produced the file, shell-quoted (it writes into a new run
    folder unless it names --out)."""
    return shlex.join(str(a) for a in body.get("command") or ["jaxvcs", "montecarlo"])


STYLE = """body{font-family:sans-serif;margin:1.5em;max-width:110em}
table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #bbb;padding:.2em .5em;
text-align:right;font-size:.9em}thead th{background:#eee}tbody th{text-align:left}
img{max-width:100%;border:1px solid #ddd}pre{background:#f6f6f6;padding:.5em;overflow:auto;
font-size:.8em}code{background:#f0f0f0;padding:.1em .3em}"""


def report_html(body: dict, figures: dict, timing: dict | None = None) -> str:
    """The page (module docstring). figures: {caption: PNG bytes}, embedded in order;
    timing: {phase: s} printed under the header (the phases done before the page)."""
    first = next(iter(body["controllers"].values()))
    horizon = first.get("config", {}).get("horizon")
    n = first["summary"]["n"]
    title = (f"jaxvcs montecarlo: {n} scenarios, {', '.join(body['controllers'])}, "
             f"horizon {horizon} s")
    imgs = []
    for caption, png in figures.items():
        data = base64.b64encode(png).decode("ascii")
        imgs.append(f'<figure><img alt="{html.escape(caption)}" '
                    f'src="data:image/png;base64,{data}"><figcaption>'
                    f"{html.escape(caption)}</figcaption></figure>")
    phases = ""
    if timing:
        phases = ("<p>time (s): " + html.escape(", ".join(
            f"{k} {v:.1f}" for k, v in timing.items())) + "</p>")
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>written {html.escape(str(body.get('created')))} by jaxvcs "
        f"{html.escape(str(body.get('version')))} (JAX {html.escape(str(body.get('jax_version')))})"
        f", seed {html.escape(str(body.get('seed')))}, {body.get('n_devices')} device(s)</p>",
        phases,
        "<h2>Summary (statistics over non-failed scenarios; Cf in m s, fractions of the "
        "horizon)</h2>", _summary_table(body),
        "<h2>Figures</h2>", *imgs,
        sensitivity_table(body),
        "<h2>Run it again</h2><p><code id=\"command\">"
        + html.escape(rerun_command(body)) + "</code></p><p>(without <code>--out</code> it "
        "writes into a new run folder under <code>runs/</code>)</p>",
        _configuration(body), "</body></html>"])


__all__ = ["DIGITS", "SUMMARY_COLUMNS", "fmt_num", "report_html", "rerun_command",
           "sensitivity_table", "summary_rows"]
