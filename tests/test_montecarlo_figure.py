"""The montecarlo figure's workspace panels (jaxvcs.studies.montecarlo_figure) and the
paths behind them (jaxvcs.studies.montecarlo_paths, the results file's ``paths``).

Three short command-line runs (planar2 planar, SCARA position, UR5e pose; a few
scenarios over 0.1-0.3 s, float64) shared by the tests through module fixtures: the
stored path of a re-run scenario equals a direct rollout of it, the figure draws for
each task space with axis ranges that contain the desired path, and a results file
without paths draws the Cf distribution alone. The same runs keep per-step statistics
(``traces``) and a report.html: the study figure has every panel in each space, a pose's
Cf parts bound its Cf, the committed results file (no traces) still redraws, and the
report opens in headless Chromium with every image loaded and the JSON's numbers.
"""

import json
import os

import numpy as np
import pytest

from jaxvcs.cli import build_parser, main
from jaxvcs.studies import montecarlo_figure as mf
from jaxvcs.studies import montecarlo_paths as mp

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")
PLANAR = ["--robot", os.path.join(EX, "robots", "planar2.urdf"),
          "--task", os.path.join(EX, "tasks", "planar2_circle.toml"),
          "--scenarios", os.path.join(EX, "scenarios", "planar2_robustness.toml"),
          "--n", "5", "--horizon", "0.3", "--paths", "40"]
# the options of test_cli_montecarlo.py's SMALL runs (the same batch program)
POSITION = ["--n", "6", "--chunk", "4", "--horizon", "0.3", "--dt", "1e-3",
            "--integrator", "euler", "--seed", "3"]
POSE = ["--robot", os.path.join(EX, "robots", "ur5e.urdf"),
        "--task", os.path.join(EX, "tasks", "ur5e_pose_circle.toml"),
        "--n", "2", "--horizon", "0.1", "--dt", "1e-3", "--integrator", "euler"]


def _run(tmp_path_factory, name, options):
    out = str(tmp_path_factory.mktemp(name) / "mc.json")
    argv = ["montecarlo", *options, "--dtype", "float64", "--quiet", "--out", out]
    assert main(argv) == 0
    with open(out) as f:
        return dict(argv=argv, out=out, body=json.load(f))


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    return _run(tmp_path_factory, "planar", PLANAR)


@pytest.fixture(scope="module")
def position(tmp_path_factory):
    return _run(tmp_path_factory, "position", POSITION)


@pytest.fixture(scope="module")
def pose(tmp_path_factory):
    return _run(tmp_path_factory, "pose", POSE)


# ----------------------------------------------------------------------- cheap pieces

def test_representative_scenarios():
    cf = [0.3, None, 0.1, 0.5, 0.2, 0.9, np.nan]
    failed = [True, False, False, False, False, True, False]
    # non-failed finite: #2 0.1, #3 0.5, #4 0.2 -> first #2, median #4, worst #3
    assert mp.representative(cf, failed) == [("first", 2), ("median Cf", 4),
                                             ("worst Cf", 3)]
    # the first is also the median: one path, both labels
    assert mp.representative([0.2, 0.1, 0.3], [False] * 3) == [
        ("first = median Cf", 0), ("worst Cf", 2)]
    assert mp.representative([0.4], [False]) == [("first = median Cf = worst Cf", 0)]
    assert mp.representative([0.1, 0.2], [True, True]) == []


@pytest.mark.parametrize("graded", [False, True])
def test_decimate_keeps_the_samples_nearest_a_uniform_grid(graded):
    t = (np.concatenate([np.arange(1000) * 5e-4, 0.5 + np.arange(1834) * 3e-3])
         if graded else np.arange(2000) * 3e-3)
    keep = mp.decimate(t, 300)
    assert keep[0] == 0 and keep[-1] == t.size - 1
    assert np.all(np.diff(keep) > 0) and keep.size <= 300
    grid = np.linspace(t[0], t[-1], 300)
    nearest = {int(np.argmin(np.abs(t - g))) for g in grid}   # brute force
    assert set(keep.tolist()) == nearest
    assert np.array_equal(mp.decimate(t[:50], 300), np.arange(50))


def test_compact_float32_values_read_back_exactly():
    a = np.random.default_rng(1).normal(size=(50, 6)).astype(np.float32) * 3
    c = mp.compact(a)
    assert c.dtype == np.float64 and np.array_equal(c.astype(np.float32), a)
    assert len(json.dumps(c.tolist())) < 0.7 * len(json.dumps(a.astype(float).tolist()))
    b = np.linspace(0, 1, 7)
    assert np.array_equal(mp.compact(b), b)   # float64 as it is


def test_orientation_error_angle_equals_the_so3_log():
    """The figure's NumPy angle of R_d R^T against jaxvcs.model.orientation (exp, log)."""
    from jaxvcs.model import orientation as so3
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(12, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 8), [1e-7, 0.3, np.pi - 1e-6, 3.0]])
    r = axes * angles[:, None]
    r_d = np.roll(r, 3, axis=0) * 0.9
    x = np.concatenate([np.zeros((12, 3)), r], 1)
    xd = np.concatenate([np.ones((12, 3)), r_d], 1)
    got = mf.orientation_error_deg(x, xd)
    want = [np.degrees(np.linalg.norm(np.asarray(so3.log_sf(
        np.asarray(so3.exp_sf(list(a))) @ np.asarray(so3.exp_sf(list(b))).T), float)))
        for a, b in zip(r_d, r)]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mf.orientation_error_deg(x, x), 0.0, atol=1e-12)


def test_axis_limits_come_from_the_task():
    """planar2's circle in x-z (0.6, 0.3) against the SCARA's paper circle in x-y
    (0.75, 0.75): each box brackets its own circle with a margin and they differ."""
    from jaxvcs.studies.loaders import load_task
    from jaxvcs.studies.paper import paper_circle
    boxes = {}
    for name, task in (("planar2", load_task(os.path.join(EX, "tasks",
                                                          "planar2_circle.toml"))),
                       ("scara", paper_circle())):
        xd = mp.desired_path(task, 6.0)["xd"]
        pts = xd if xd.shape[1] == 2 else xd[:, :2]
        lo, hi = mf.workspace_limits(pts)
        assert np.all(lo < pts.min(axis=0)) and np.all(hi > pts.max(axis=0))
        np.testing.assert_allclose(hi - lo, (1 + 2 * mf.MARGIN) * np.ptp(pts, axis=0).max())
        boxes[name] = (lo, hi)
    (lo, hi), (lo_s, hi_s) = boxes["planar2"], boxes["scara"]
    assert np.all(lo < [0.5, 0.2]) and np.all(hi > [0.7, 0.4]) and np.all(hi < [0.8, 0.5])
    assert np.all(lo_s < 0.65) and np.all(hi_s > 0.85) and np.all(lo_s > 0.55)
    assert not np.allclose(lo, lo_s) and not np.allclose(hi, hi_s)
    # a path outside the box widens it, at most WIDEN_CAP times its half width
    far = np.array([[5.0, 0.3]])
    _, hi_w = mf.workspace_limits(pts, [far])
    half = (hi_s[0] - lo_s[0]) / 2
    assert hi_w[0] == pytest.approx(lo_s[0] + half + mf.WIDEN_CAP * half)


# ----------------------------------------------------------------------- the runs

@pytest.mark.slow
def test_stored_path_equals_a_direct_rollout(planar):
    """Each re-run scenario's stored (t, x, xd) is the full record of a rollout of that
    scenario (its parameters taken from the results file's scenario columns) at the
    stored times, to 1e-12; its Cf is the batch's."""
    import jax

    from jaxvcs.cli.montecarlo import prepare_montecarlo
    from jaxvcs.sim.closed_loop import rollout
    from jaxvcs.sim.params import Scenario
    body = planar["body"]
    paths = body["paths"]
    assert paths["space"] == "planar_xz" and paths["coordinates"] == ["x", "z"]
    args = build_parser()[0].parse_args(planar["argv"])
    setup = prepare_montecarlo(args)
    run = setup["runs"]["legendre"]
    config = run["config"].replace(record="full")
    stored = paths["controllers"]["legendre"]
    assert [p["label"] for p in stored][-1].endswith("worst Cf") and len(stored) >= 2
    cf_batch = body["controllers"]["legendre"]["metrics"]["cf"]
    columns = body["scenarios"]
    for p in stored:
        sc = Scenario(**{f: np.asarray(v[p["scenario"]], np.asarray(
            getattr(setup["scenarios"], f)).dtype) for f, v in columns.items()})
        r = jax.jit(rollout, static_argnames="config")(
            run["template"]._replace(scenario=sc), config=config)
        t = np.asarray(r.trajectory.t)
        idx = [int(np.argmin(np.abs(t - s))) for s in p["t"]]
        np.testing.assert_allclose(t[idx], p["t"], rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.asarray(r.trajectory.x)[idx], p["x"], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(r.trajectory.xd)[idx], p["xd"], rtol=0,
                                   atol=1e-12)
        assert len(p["t"]) <= 40 and p["t"][0] == 0.0 and idx[-1] == t.size - 1
        assert p["cf"] == pytest.approx(cf_batch[p["scenario"]], rel=1e-9)
    # the desired path: the task over the horizon
    d = paths["desired"]
    assert d["t"][0] == 0.0 and d["t"][-1] == pytest.approx(0.3)
    xd0 = np.asarray(run["template"].task.evaluate(0.0)[0])
    np.testing.assert_allclose(d["xd"][0], xd0, atol=1e-15)


def _workspace_axes(fig):
    return {ax.get_title(): ax for ax in fig.axes if ax.get_title()}


def _check_limits(ax, xd_cols):
    xd = np.asarray(xd_cols, float)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 < xd[:, 0].min() and x1 > xd[:, 0].max()
    assert y0 < xd[:, 1].min() and y1 > xd[:, 1].max()
    assert ax.get_aspect() == 1.0


@pytest.mark.slow
def test_figure_planar(planar, tmp_path):
    from jaxvcs.studies.figure_style import save
    fig = mf.montecarlo_figure(planar["body"])
    axes = _workspace_axes(fig)
    assert list(axes) == ["x-z plane (base frame)"]
    _check_limits(axes["x-z plane (base frame)"], planar["body"]["paths"]["desired"]["xd"])
    assert len(fig.axes) == 3   # the plane, the histogram, the box plot
    assert os.path.getsize(planar["out"][:-5] + ".png") > 0   # the command drew it
    save(fig, str(tmp_path / "planar.png"))


@pytest.mark.slow
def test_figure_position(position):
    body = position["body"]
    assert body["paths"]["space"] == "position"
    fig = mf.montecarlo_figure(body)
    axes = _workspace_axes(fig)
    xd = np.asarray(body["paths"]["desired"]["xd"])
    # x-y, and z against the coordinate the desired arc spans farther (over 0.3 s the
    # paper circle's first arc runs along y)
    side = 1 if np.ptp(xd[:, 1]) > 1.01 * np.ptp(xd[:, 0]) else 0
    second = f"{'xy'[side]}-z projection (base frame)"
    assert list(axes) == ["x-y projection (base frame)", second]
    _check_limits(axes["x-y projection (base frame)"], xd[:, [0, 1]])
    _check_limits(axes[second], xd[:, [side, 2]])
    # the full circle: a tie, x-z
    from jaxvcs.studies.paper import paper_circle
    full = dict(coordinates=["x", "y", "z"],
                desired=dict(xd=mp.desired_path(paper_circle(), 6.0)["xd"]))
    assert mf.projections(full) == [(0, 1), (0, 2)]
    # the ranges grew to show the re-run paths (the SCARA starts at the circle's centre)
    for p in body["paths"]["controllers"]["legendre"]:
        _check_limits(axes["x-y projection (base frame)"], np.asarray(p["x"])[:, [0, 1]])


@pytest.mark.slow
def test_figure_pose(pose):
    body = pose["body"]
    paths = body["paths"]
    assert paths["space"] == "pose" and len(paths["coordinates"]) == 6
    fig = mf.montecarlo_figure(body)
    axes = _workspace_axes(fig)
    assert "orientation error" in axes and "x-y projection (base frame)" in axes
    xd = np.asarray(paths["desired"]["xd"])
    _check_limits(axes["x-y projection (base frame)"], xd[:, [0, 1]])
    # the plotted angle is the pose task's orientation error of the stored path
    p = paths["controllers"]["legendre"][0]
    line = [ln for ln in axes["orientation error"].get_lines()
            if ln.get_label().startswith("legendre")][0]
    np.testing.assert_allclose(line.get_ydata(), mf.orientation_error_deg(p["x"], p["xd"]))
    np.testing.assert_allclose(line.get_xdata(), p["t"])


@pytest.mark.slow
def test_results_without_paths_draw_the_distribution_alone(position, tmp_path):
    out = str(tmp_path / "none.json")
    assert main(["montecarlo", *POSITION, "--dtype", "float64", "--quiet", "--paths", "0",
                 "--no-figure", "--out", out]) == 0
    with open(out) as f:
        body = json.load(f)
    assert "paths" not in body
    # the re-runs leave the batch's results as they are
    assert body["controllers"]["legendre"]["metrics"] == \
        position["body"]["controllers"]["legendre"]["metrics"]
    fig = mf.montecarlo_figure(body)
    assert len(fig.axes) == 2 and not _workspace_axes(fig)
    with open(os.path.join(ROOT, "results", "montecarlo.json")) as f:
        old = json.load(f)   # the committed file, written before paths were kept
    assert "paths" not in old and len(mf.montecarlo_figure(old).axes) == 2


# ----------------------------------------------------------------------- the study figure
# (jaxvcs.studies.montecarlo_study_figure, from the per-step statistics each run keeps)

def _titles(fig):
    return [ax.get_title() for ax in fig.axes]


@pytest.mark.parametrize("name", ["planar", "position", "pose"])
@pytest.mark.slow
def test_study_figure_has_every_panel(name, request):
    from jaxvcs.studies.montecarlo_study_figure import study_figure
    run = request.getfixturevalue(name)
    body = run["body"]
    tr = body["controllers"]["legendre"]["traces"]
    n = len(body["controllers"]["legendre"]["failed"])
    assert tr["n_traced"] == n and len(tr["t"]) == tr["points"] >= 2
    assert tr["t"][0] == 0.0 and tr["t"][-1] < body["controllers"]["legendre"][
        "config"]["horizon"]
    fig = study_figure(body)
    titles = _titles(fig)
    assert "task error ‖X̃‖ over time" in titles
    assert any(t.startswith("time at the limits") for t in titles)
    n_j = len(tr["joints"])
    v_titles = [t for t in titles if "±v_max" in t]
    assert len(v_titles) == n_j
    for j, t in enumerate(v_titles):   # each joint against its own limit
        assert f"{tr['voltage']['v_max'][j]:.3g} V" in t
    assert sum("no current limit" in t for t in titles) == n_j   # none in these drives
    if name == "pose":
        assert "translational error ‖p_d − p‖ over time" in titles
        assert "rotational error |log(R_d Rᵀ)| over time" in titles
        labels = [ax.get_xlabel() for ax in fig.axes]
        assert any(lb.endswith("(m s)") and "translational" in lb for lb in labels)
        assert any(lb.endswith("(rad s)") and "rotational" in lb for lb in labels)
        ylabels = [ax.get_ylabel() for ax in fig.axes]
        assert any("(m)" in y and "translational" in y for y in ylabels)
        assert any("(rad)" in y and "rotational" in y for y in ylabels)
    # the phases of the whole command's time are in the file, the paths' re-run included
    phases = body["timing"]["phases_s"]
    assert {"batch legendre", "paths", "figure", "report"} <= set(phases)
    assert body["wall_s"] >= sum(phases.values()) - 1e-6


@pytest.mark.slow
def test_pose_cf_parts_bound_cf(pose):
    """Euler's Cf is the left Riemann sum of ||X~||, the same sum the parts are taken
    with: max(Cf_t, Cf_r) <= Cf <= Cf_t + Cf_r (the triangle inequality per step)."""
    c = pose["body"]["controllers"]["legendre"]
    parts = c["traces"]["cf_parts"]
    assert parts["translational"]["unit"] == "m s" and parts["rotational"]["unit"] == "rad s"
    for cf, a, b in zip(c["metrics"]["cf"], parts["translational"]["values"],
                        parts["rotational"]["values"]):
        assert a > 0 and b > 0
        assert max(a, b) <= cf * (1 + 1e-9) and cf <= (a + b) * (1 + 1e-9)


def test_committed_results_redraw():
    """A results file from before the traces (the committed one) draws its old figure,
    through the study figure and experiments.redraw alike."""
    from experiments.redraw import figure_of
    from jaxvcs.studies.montecarlo_study_figure import study_figure
    with open(os.path.join(ROOT, "results", "montecarlo.json")) as f:
        old = json.load(f)
    assert not any("traces" in c for c in old["controllers"].values())
    assert len(study_figure(old).axes) == 2 and len(figure_of(old).axes) == 2


# ----------------------------------------------------------------------- report.html

def _report(run):
    return run["out"][:-5] + ".report.html"


@pytest.mark.slow
def test_report_opens_in_a_browser_with_the_json_numbers(planar, tmp_path):
    """Headless Chromium loads report.html from disk: every figure decodes, and every
    number of the summary table is the results file's (to its 6 printed digits)."""
    import re
    import shlex
    from html import unescape

    from experiments.render_report import chromium, loaded_dom
    if chromium() is None:
        pytest.skip("no chromium installed (Debian: apt-get install chromium): the "
                    "browser check of report.html is not run")
    body = planar["body"]
    page = loaded_dom(_report(planar))
    assert page["total"] >= 1 and page["loaded"] == page["total"]
    cells = dict(re.findall(r'<td data-key="([^"]+)">([^<]*)</td>', page["dom"]))
    summary = [k for k in cells if k.startswith("controllers.legendre.summary.")]
    assert len(summary) >= 10
    for key in summary:
        v = body
        for part in key.split("."):
            v = v[part]
        text = unescape(cells[key])
        if v is None:
            assert text == "–", key
        else:
            assert float(text) == pytest.approx(v, rel=5e-6, abs=0), key
    command = re.search(r'<code id="command">([^<]*)</code>', page["dom"]).group(1)
    assert unescape(command) == shlex.join(body["command"])
    # the check can fail: a broken image is counted as not loaded
    with open(_report(planar)) as f:
        broken = f.read().replace("base64,", "base64,AAAA", 1)
    bad = tmp_path / "broken.html"
    bad.write_text(broken)
    page = loaded_dom(str(bad))
    assert page["loaded"] == page["total"] - 1


@pytest.mark.slow
def test_report_sensitivity_table_when_the_key_is_there(planar):
    """A ``sensitivity`` block (what --sensitivity stores) becomes a table ranked by
    |effect|; without it there is none."""
    import re

    from jaxvcs.studies.montecarlo_report import report_html
    body = dict(planar["body"], sensitivity={"legendre": [
        dict(parameter="km_scale", spread=0.1, mean_dcf=0.02, effect=0.002),
        dict(parameter="payload", spread=0.5, mean_dcf=-0.5, effect=-0.25)]})
    page = report_html(body, {})
    rows = re.findall(r'<tr><th>([^<]+)</th><td data-key="sensitivity\.legendre\.(\d)'
                      r'\.spread">([^<]+)</td>', page)
    assert [(p, float(s)) for p, _, s in rows] == [("payload", 0.5), ("km_scale", 0.1)]
    assert "sensitivity" not in report_html(planar["body"], {}).split("<h2>Run it again")[0]
