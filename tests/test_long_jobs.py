"""Long jobs that cannot lie (issue 15): resume data verified, one writer per output,
every fault a clear line, SIGTERM like Ctrl-C, stability known up front.

The in-process runs use the float64 chunk program of test_montecarlo.py /
test_cli_montecarlo.py (same Config, chunk 4): within one pytest process it is compiled
once. Only the signal tests start a process (the process boundary is the point there).
"""

import errno
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxvcs
from jaxvcs.studies import montecarlo as mc
from jaxvcs.jobs import resume_store
from jaxvcs.cli import main
from jaxvcs.jobs.output_lock import OutputLock

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["montecarlo", "--controller", "legendre", "--n", "6", "--chunk", "4",
         "--horizon", "0.3", "--dt", "1e-3", "--integrator", "euler", "--seed", "3",
         "--quiet", "--dtype", "float64", "--no-figure",
         "--paths", "0"]   # the figure's paths: tests/test_montecarlo_figure.py


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def load(path):
    with open(path) as f:
        return json.load(f)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A finished run without resume, and the resume file of a run stopped after chunk 0."""
    d = tmp_path_factory.mktemp("reference")
    code = main(SMALL + ["--out", str(d / "ref.json"), "--no-resume"])
    assert code == 0
    code = main(SMALL + ["--out", str(d / "base.json"), "--max-chunks", "1"])
    assert code == 0
    return dict(result=load(str(d / "ref.json")),
                resume=str(d / "base.legendre.resume.json"))


def records(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


def write_records(path, recs, raw=None):
    with open(path, "w") as f:
        f.write(raw if raw is not None else "".join(json.dumps(r) + "\n" for r in recs))


# ----------------------------------------------------------------------------- 1, 2

def edit_cf(recs):
    recs[1]["metrics"]["cf"][1] *= 1.01


def nan_cf(recs):
    recs[1]["metrics"]["cf"][1] = float("nan")


def cut_chunk(recs):
    recs[1]["metrics"] = {k: v[:2] for k, v in recs[1]["metrics"].items()}


def extra_chunk(index):
    def edit(recs):
        recs.append(dict(recs[1], chunk=index))
    return edit


def resigned_nan_cf(recs):
    # a forger who recomputes the checksum still meets the consistency check
    nan_cf(recs)
    body = {k: recs[1][k] for k in ("chunk", "start", "stop", "metrics")}
    recs[1]["sha256"] = resume_store._checksum(recs[0]["fingerprint"], body)


def drop_metric(recs):
    del recs[1]["metrics"]["v_peak"]


def string_cf(recs):
    recs[1]["metrics"]["cf"][0] = "0.1"


def no_header_keys(recs):
    del recs[0]["chunk_size"]


CORRUPTIONS = [
    (edit_cf, "does not match its checksum"),                     # finding 1
    (nan_cf, "does not match its checksum"),
    (cut_chunk, "must be a list of 4 numbers"),
    (extra_chunk(7), "chunk index 7 is outside 0..1"),
    (extra_chunk(-1), "chunk index -1 is outside 0..1"),
    (extra_chunk(0), "chunk 0 appears twice"),
    (resigned_nan_cf, "Cf is finite exactly where the scenario ran through"),
    (drop_metric, "must have exactly the metrics"),               # finding 2
    (string_cf, "holds a value that is not a number"),
    (no_header_keys, "header does not match"),
    ("[]", "is not a jaxvcs resume file"),
    ("null", "is not a jaxvcs resume file"),
    ("{}", "is not a jaxvcs resume file"),
    ('{"format": "jaxvcs-montecarlo-resume/1", "fingerprint": "x", "chunks": {}}',
     "is not a jaxvcs resume file"),
    ("header\n{not json}\n", "is not valid JSON"),
]


@pytest.mark.parametrize("corrupt, expect", CORRUPTIONS,
                         ids=[c if isinstance(c, str) else c.__name__ for c, _ in CORRUPTIONS])
@pytest.mark.slow
def test_inconsistent_resume_file_is_refused_with_one_line(capsys, tmp_path, reference,
                                                           corrupt, expect):
    out = str(tmp_path / "a.json")
    resume = str(tmp_path / "a.legendre.resume.json")
    if isinstance(corrupt, str):
        raw = corrupt
        if raw.startswith("header"):
            raw = raw.replace("header", json.dumps(records(reference["resume"])[0]))
        write_records(resume, None, raw=raw)
    else:
        recs = records(reference["resume"])
        corrupt(recs)
        write_records(resume, recs)
    before = open(resume).read()
    code, _, err = run(capsys, *SMALL, "--out", out)
    line = one_line(err)
    assert code == 2 and expect in line, line
    assert resume in line and "--no-resume" in line
    assert not os.path.exists(out)                 # nothing from it was used
    assert open(resume).read() == before           # nor was it overwritten


def test_a_record_cut_short_by_a_kill_is_dropped_and_recomputed(capsys, tmp_path, reference):
    out = str(tmp_path / "a.json")
    resume = str(tmp_path / "a.legendre.resume.json")
    raw = open(reference["resume"]).read()
    with open(resume, "w") as f:   # chunk 0 intact, then half of a second record
        f.write(raw + raw.splitlines()[1][:200])
    code, _, err = run(capsys, *SMALL, "--out", out)
    assert code == 0 and "cut short" in err
    got, want = load(out)["controllers"]["legendre"], reference["result"]["controllers"]["legendre"]
    assert got["metrics"] == want["metrics"] and got["timing"]["resumed_chunks"] == 1


# ----------------------------------------------------------------------------- 8

def test_each_chunk_is_appended_not_the_file_rewritten(tmp_path):
    import jaxvcs.studies.scenarios as scn
    from test_montecarlo import CFG, CHUNK, TEMPLATE
    path = str(tmp_path / "r.resume.json")
    sc = scn.sample_scenarios("robustness", 12, seed=3)   # 3 chunks of 4
    snapshots = []
    res = mc.run_batch(TEMPLATE, sc, CFG, CHUNK, resume_path=path,
                       progress=lambda p: p.phase == "chunk_done"
                       and snapshots.append(open(path, "rb").read()))
    assert res.complete and len(snapshots) == 3
    for before, after in zip(snapshots, snapshots[1:]):
        assert after.startswith(before)            # earlier bytes never rewritten
    growth = np.diff([len(s) for s in snapshots])
    assert np.all(np.abs(growth - growth[0]) < 0.2 * growth[0])   # O(chunk) per chunk


@pytest.mark.parametrize("when, kept", [("compiling", 0), ("chunk_done", 1)])
def test_a_signal_whose_exception_was_dropped_stops_the_batch(tmp_path, monkeypatch, when,
                                                              kept):
    """A SIGTERM whose exception Python dropped (raised inside a ``__del__``, as inside
    JAX's garbage-collector callback in test_sigterm_and_sigint_say_what_is_kept) still
    stops run_batch: after the first chunk's compile (nothing kept), or after the first
    chunk is saved (that chunk kept), not after all three."""
    import jaxvcs.studies.scenarios as scn
    from jaxvcs.jobs import signals
    from test_montecarlo import CFG, CHUNK, TEMPLATE
    from test_signals import _lose
    path = str(tmp_path / "r.resume.json")
    sc = scn.sample_scenarios("robustness", 12, seed=3)   # the program of the test above
    seen = []

    def progress(p):
        seen.append(p.phase)
        if p.phase == when and seen.count(when) == 1:
            assert len(_lose(signal.SIGTERM, monkeypatch)) == 1

    with signals.terminate_as_interrupt(), pytest.raises(signals.Terminated):
        mc.run_batch(TEMPLATE, sc, CFG, CHUNK, resume_path=path, progress=progress)
    assert resume_store.count_records(path) == kept


# ----------------------------------------------------------------------------- 3

def test_a_second_run_with_the_same_output_is_refused(capsys, tmp_path):
    out = str(tmp_path / "a.json")
    with OutputLock(out, ["jaxvcs", "montecarlo", "--other"]):   # a live run holds it
        code, _, err = run(capsys, *SMALL, "--out", out)
        line = one_line(err)
        assert code == 2 and f"pid {os.getpid()}" in line and "another run" in line, line
        code, _, err = run(capsys, "tune", "--steps", "1", "--train", "2", "--holdout", "2",
                           "--horizon", "0.05", "--out", out, "--quiet")
        line = one_line(err)
        assert code == 2 and f"pid {os.getpid()}" in line, line
    assert not os.path.exists(out)
    # a lock left by a dead process (kill -9: its flock went with it) is taken over
    with open(out + ".lock", "w") as f:
        json.dump(dict(pid=999999, host="gone", started="then", command=["x"]), f)
    code, _, err = run(capsys, *SMALL, "--out", out, "--no-resume")
    assert code == 0, err
    assert os.path.exists(out) and not os.path.exists(out + ".lock")


# ----------------------------------------------------------------------------- 4

def enospc(path):
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), path)


def test_a_resume_write_that_fails_once_loses_nothing(capsys, tmp_path, reference,
                                                      monkeypatch):
    out = str(tmp_path / "a.json")
    real = resume_store.ResumeLog.append
    calls = []

    def flaky(self, i, chunk):
        calls.append(i)
        if len(calls) == 1:
            raise enospc(self.path)
        return real(self, i, chunk)
    monkeypatch.setattr(resume_store.ResumeLog, "append", flaky)
    code, _, err = run(capsys, *SMALL, "--out", out)
    assert code == 0, err
    assert "cannot add chunk 0 to the resume file" in err and "No space left" in err
    assert "writable again: 2 held chunk(s) written" in err
    assert calls == [0, 0, 1]                       # chunk 0 retried after chunk 1
    got = load(out)["controllers"]["legendre"]
    assert got["metrics"] == reference["result"]["controllers"]["legendre"]["metrics"]


def test_a_full_disk_ends_with_one_line_and_the_finished_chunks_kept(capsys, tmp_path,
                                                                     monkeypatch):
    out = str(tmp_path / "a.json")
    resume = str(tmp_path / "a.legendre.resume.json")
    real = resume_store.ResumeLog.append

    def fill_after_first(self, i, chunk):
        if i > 0:
            raise enospc(self.path)
        return real(self, i, chunk)

    def full(path, text):
        raise enospc(path)
    monkeypatch.setattr(resume_store.ResumeLog, "append", fill_after_first)
    monkeypatch.setattr(mc, "atomic_write_text", full)
    code, _, err = run(capsys, *SMALL, "--out", out)
    assert code == 1
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err and f"cannot write {out!r}: No space left" in last, err
    assert f"kept in {resume}" in last
    kept = resume_store.ResumeLog(resume, records(resume)[0]["fingerprint"], 6, 4,
                                  mc.METRICS).load()
    assert list(kept) == [0]                        # verified, usable on the next run


# ----------------------------------------------------------------------------- 7

@pytest.mark.slow
def test_temp_files_are_swept_and_the_figure_is_written_before_the_json(capsys, tmp_path,
                                                                        monkeypatch):
    out = str(tmp_path / "a.json")
    stale = [out + ".k1ll3d.tmp", str(tmp_path / "a.png") + ".x.tmp",
             str(tmp_path / "a.legendre.resume.json") + ".y.tmp"]
    for p in stale:
        open(p, "w").close()
    order = []
    import jaxvcs.cli.montecarlo as cli
    real_fig, real_json = cli.draw_figure, mc.atomic_write_text
    monkeypatch.setattr(cli, "draw_figure", lambda path, *a: (order.append(path),
                                                              real_fig(path, *a)))
    monkeypatch.setattr(mc, "atomic_write_text", lambda path, text: (order.append(path),
                                                                     real_json(path, text)))
    argv = [a for a in SMALL if a != "--no-figure"]
    code, _, err = run(capsys, *argv, "--out", out, "--no-resume")
    assert code == 0, err
    assert order == [str(tmp_path / "a.png"), out]
    assert not any(os.path.exists(p) for p in stale)


def start(out, *extra):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = [a for a in SMALL if a != "--quiet"] + ["--out", out] + list(extra)
    # A suite started in the background ('&' in a script) ignores SIGINT, the child would
    # inherit that, and Python installs no KeyboardInterrupt handler for an ignored
    # SIGINT: handle it here as in a foreground run (not preexec_fn: a fork of JAX)
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    return subprocess.Popen([sys.executable, "-m", "jaxvcs", *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(predicate, proc, timeout=240):
    t0 = time.time()
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout
        time.sleep(0.02)


@pytest.mark.slow
def test_sigterm_and_sigint_say_what_is_kept(tmp_path):
    # SIGTERM after some chunks: like Ctrl-C, exit 143 and the kept chunks named
    out = str(tmp_path / "a.json")
    resume = str(tmp_path / "a.legendre.resume.json")
    proc = start(out, "--n", "4000", "--horizon", "1.0")
    wait_for(lambda: resume_store.count_records(resume) >= 1, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    line = err.strip().splitlines()[-1]
    assert "interrupted (SIGTERM)" in line and f"chunk(s) in {resume}" in line, err
    assert "Traceback" not in err
    # SIGINT during compilation (the lock is taken just before): no resume file named
    out2 = str(tmp_path / "b.json")
    proc = start(out2)
    wait_for(lambda: os.path.exists(out2 + ".lock"), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    line = err.strip().splitlines()[-1]
    # "... before anything finished; nothing to keep" from the run, or "... before anything
    # was written" from jaxvcs.cli.main when the signal lands between taking the lock and
    # the run's own handler: both say that nothing is kept, and name no resume file
    assert "interrupted (SIGINT) before anything" in line and ".resume" not in line
    assert not os.path.exists(str(tmp_path / "b.legendre.resume.json"))
    assert not os.path.exists(out2 + ".lock")


# ----------------------------------------------------------------------------- 5

@pytest.mark.parametrize("field, value", [("horizon", 0), ("horizon", -1),
                                          ("horizon", float("nan")), ("horizon", float("inf")),
                                          ("dt", 0.0), ("dt", float("nan")), ("n_terms", 0),
                                          ("n_terms", 2.5), ("ia_dot_iterations", 0),
                                          ("divergence_current", 0.0), ("integrator", "rk5")])
def test_bad_config_values_raise_input_error(field, value):
    with pytest.raises(jaxvcs.InputError, match=f"Config.{field}"):
        jaxvcs.Config(**{field: value})


def test_bad_constructor_values_raise_input_error():
    for make in (lambda: mc.FailureCriteria(err_bound=float("nan")),
                 lambda: jaxvcs.make_motors(3, R=-1.0),
                 lambda: jaxvcs.paper_gains(gamma=-1.0)):
        with pytest.raises(jaxvcs.InputError):
            make()


# ----------------------------------------------------------------------------- 6b

def test_scenarios_past_the_stability_limit_are_reported_up_front(capsys, tmp_path):
    dist = tmp_path / "small_l.toml"
    dist.write_text("l_scale = {uniform = [0.3, 1.0]}\n")
    out = str(tmp_path / "a.json")
    code, _, err = run(capsys, *SMALL, "--scenarios", str(dist), "--out", out,
                       "--no-resume")
    assert code == 0, err
    res = load(out)
    l_scale = np.asarray(res["scenarios"]["l_scale"])
    r_scale = np.asarray(res["scenarios"]["r_scale"])
    # Euler is stable while dt < 2 L / R: L = 1 mH, R = 1.26 ohm (Table 3)
    unstable = 1e-3 >= 2 * 1e-3 * l_scale / (1.26 * r_scale)
    assert 0 < unstable.sum() < 6
    assert f"{unstable.sum()} of 6 scenarios put dt = 0.001 s past the euler stability " \
           "limit" in err and "l_scale / r_scale" in err
    failed = np.asarray(res["controllers"]["legendre"]["failed"])
    assert np.all(failed[unstable])
    reasons = res["controllers"]["legendre"]["fail_reasons"]
    assert all("diverged" in reasons[i] for i in np.flatnonzero(unstable))


# ----------------------------------------------------------------------------- tune

def test_an_edited_or_misshapen_tuner_checkpoint_is_refused(tmp_path):
    from tuning.params import GainSpace
    from tuning.tuner import CheckpointMismatch, TunerSettings, tune
    space = GainSpace.for_controller("legendre")
    z0 = space.encode(jaxvcs.paper_gains())
    target = np.asarray(z0) + 0.3
    f = lambda z, it: (np.sum((np.asarray(z) - target) ** 2), 2 * (np.asarray(z) - target),
                       dict(constraint=1.0, n_failed=0))
    s = TunerSettings(steps=3, checkpoint_every=1)
    ckpt = str(tmp_path / "t.ckpt.json")
    tune(f, z0, space, s, checkpoint_path=ckpt, max_iterations=2)
    good = load(ckpt)
    edits = {"edited z": lambda d: d["z"].__setitem__(0, d["z"][0] + 1e-3),
             "list": lambda d: [], "null": lambda d: None,
             "no opt_state": lambda d: d.pop("opt_state")}
    for name, edit in edits.items():
        data = json.loads(json.dumps(good))
        data = edit(data) if name in ("list", "null") else (edit(data), data)[1]
        with open(ckpt, "w") as fh:
            json.dump(data, fh)
        with pytest.raises(CheckpointMismatch, match="delete it|not a jaxvcs"):
            tune(f, z0, space, s, checkpoint_path=ckpt)
    with open(ckpt, "w") as fh:
        json.dump(good, fh)
    assert tune(f, z0, space, s, checkpoint_path=ckpt).resumed_from == 2
