"""Does every combination compose, or is it refused for a stated reason? (issue 29 item 6)

    python -m experiments.composition [--out docs/composition.md] [--tree DIR]
                                      [--timeout S] [--only I,J,...] [--jobs K]

Six axes: robot (the paper's SCARA, the 2-link planar arm, the UR5e, the Panda), task
space (position, planar, pose), controller (legendre, conventional, adaptive_jacobian,
a plug-in law: examples/task_pd.py:TaskPD), loop (continuous, sampled at 1 kHz), drive
train (none, the ``friction`` preset, a current limit alone) and command (montecarlo,
tune, bound). :func:`pairwise_cells` picks a set of cells covering every pair of values
of two axes (a greedy covering array: the same set every run). Each cell is run
as a user runs it: ``python -m jaxvcs COMMAND ...`` in a fresh process, on the tree
--tree (default: this checkout; point it at another checkout to measure it), with tiny
sizes (2 scenarios, 10 ms horizon at dt = 0.5 ms, one tuner step), no compile cache.
``bound`` computes the optimal-control bound and compares it with the cell's
controller (``--compare``); it has no ``--control-rate``, so its sampled cells show how
it answers that option.

Each cell is classified:

* ``ok``: exit 0, no traceback, no NaN in what it printed or wrote;
* ``refused``: exit 2 with one ``error:`` line and no traceback (the line is the table's);
* ``broken``: a traceback, exit 1 (or any other code), or a NaN in the output;
* ``timeout``: not done in --timeout seconds (the cell's sizes are tiny: compile time);
* ``not run``: (--merge only) a cell no merged run finished.

Cells invalid by physics or by documented scope (a 3-D position or a 6-D pose task on
the 2-joint arm, a pose on the 3-joint SCARA, the adaptive Jacobian law off the SCARA's
position task, docs/adaptive_jacobian.md) are expected refusals: the table names the
reason beside the line the command printed.

Writes the markdown table (cell, class, wall time, the refusal or failure line) to
--out and the raw results beside it (.json). Cells run one at a time by default
(--jobs K: K at once; wall times then include the contention).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

AXES = {
    "robot": ("scara", "planar2", "ur5e", "panda"),
    "space": ("position", "planar", "pose"),
    "controller": ("legendre", "conventional", "adaptive_jacobian", "plugin"),
    "loop": ("continuous", "sampled"),
    "drive": ("none", "friction", "current_limit"),
    "command": ("montecarlo", "tune", "bound"),
}
PLUGIN = "examples/task_pd.py:TaskPD"
DT, HORIZON, RATE = "5e-4", "0.01", "1000"   # s, s, Hz (a period of 2 steps)

# Task files: the examples where there is one, else written by task_files (the same
# circles in another space).
PAPER_CIRCLE = dict(kind="circle", center=[0.75, 0.75, 0.0], radius=0.1,
                    rate=1.0471975511965976)
HELD_DOWN = dict(kind="held", rotvec=[3.141592653589793, 0.0, 0.0])   # tool pointing down


def expected_refusal(cell: dict) -> str:
    """Why a cell is invalid by physics or documented scope ('' if it is not)."""
    joints = {"scara": 3, "planar2": 2, "ur5e": 6, "panda": 7}[cell["robot"]]
    need = {"position": 3, "planar": 2, "pose": 6}[cell["space"]]
    if joints < need:
        return (f"a {cell['space']} task has {need} coordinates; the {cell['robot']} has "
                f"{joints} joints")
    if cell["controller"] == "adaptive_jacobian" and (cell["robot"], cell["space"]) != (
            "scara", "position"):
        return ("the adaptive Jacobian law's regressors are the SCARA's closed forms for "
                "its 3-D tip position (docs/adaptive_jacobian.md)")
    return ""


def pairwise_cells() -> list[dict]:
    """A covering array of strength 2 over AXES: every pair of values of two axes in at
    least one cell. Greedy over all cells (a few hundred): each new cell the one covering
    the most still-uncovered pairs (ties: the first in AXES' order), first among the
    cells valid by physics and scope, so a pair is run where it can be; the pairs only an
    invalid cell has (a pose task on the planar arm) then by invalid cells, the expected
    refusals. Deterministic: the same list every run."""
    names = list(AXES)
    every = [dict(zip(names, v)) for v in itertools.product(*AXES.values())]

    def pairs(cell):
        return {((a, cell[a]), (b, cell[b])) for a, b in itertools.combinations(names, 2)}

    uncovered = set().union(*(pairs(c) for c in every))
    cells = []
    for pool in ([c for c in every if not expected_refusal(c)], every):
        while True:
            best = max(pool, key=lambda c: len(pairs(c) & uncovered))
            if not pairs(best) & uncovered:
                break
            cells.append(best)
            uncovered -= pairs(best)
    return cells


def _toml(table: dict, orientation: dict | None = None) -> str:
    fmt = lambda v: json.dumps(v) if not isinstance(v, str) else f'"{v}"'
    lines = [f"{k} = {fmt(v)}" for k, v in table.items()]
    if orientation:
        lines += ["", "[orientation]"] + [f"{k} = {fmt(v)}" for k, v in orientation.items()]
    return "\n".join(lines) + "\n"


def task_files(tree: str, work: str) -> dict:
    """{(robot, space): task file or None (the command's default, the paper's circle)}."""
    ex = os.path.join(tree, "examples", "tasks")
    out = {("scara", "position"): None}

    def write(name, table, orientation=None):
        path = os.path.join(work, name)
        with open(path, "w") as f:
            f.write(_toml(table, orientation))
        return path

    out[("scara", "planar")] = write("scara_planar.toml", dict(space="planar", plane="xy",
                                                               **PAPER_CIRCLE))
    out[("scara", "pose")] = write("scara_pose.toml", dict(space="pose", **PAPER_CIRCLE),
                                   HELD_DOWN)
    planar2 = dict(kind="lissajous", center=[0.6, 0.0, 0.3], amplitude=[0.1, 0.0, 0.1],
                   frequency=[1.0471975511965976] * 3,
                   phase=[-1.5707963267948966, 0.0, 3.141592653589793])
    out[("planar2", "planar")] = os.path.join(ex, "planar2_circle.toml")
    out[("planar2", "position")] = write("planar2_position.toml", planar2)
    out[("planar2", "pose")] = write("planar2_pose.toml", dict(space="pose", **planar2),
                                     HELD_DOWN)
    for robot in ("ur5e", "panda"):
        out[(robot, "position")] = os.path.join(ex, f"{robot}_circle.toml")
        out[(robot, "pose")] = os.path.join(ex, f"{robot}_pose_circle.toml")
    out[("ur5e", "planar")] = write("ur5e_planar.toml", dict(
        space="planar", plane="xy", kind="circle", center=[-0.5, -0.13, 0.35], radius=0.1,
        rate=1.0471975511965976))
    out[("panda", "planar")] = write("panda_planar.toml", dict(
        space="planar", plane="xy", kind="circle", center=[0.55, 0.0, 0.5], radius=0.1,
        rate=1.0471975511965976))
    return out


def scenario_file(tree: str, work: str, robot: str, drive: str) -> str | None:
    """--scenarios of a cell: the default (None), the friction preset, or a file with a
    current limit alone (2-4 A); the planar arm's none: its robustness example (the
    presets' payload is beyond what it can hold)."""
    if drive == "friction":
        return "friction"
    if drive == "current_limit":
        path = os.path.join(work, "current_limit.toml")
        with open(path, "w") as f:
            f.write('description = "a driver current limit alone, 2-4 A"\nseed = 0\n'
                    'current_limit = {uniform = [2.0, 4.0]}\n')
        return path
    if robot == "planar2":
        return os.path.join(tree, "examples", "scenarios", "planar2_robustness.toml")
    return None


def command_for(cell: dict, tree: str, work: str, out: str) -> list[str]:
    """The command line of a cell, as a user types it (tiny sizes)."""
    robot = {"scara": None}.get(cell["robot"],
                                os.path.join(tree, "examples", "robots", f"{cell['robot']}.urdf"))
    task = task_files(tree, work)[(cell["robot"], cell["space"])]
    scen = scenario_file(tree, work, cell["robot"], cell["drive"])
    ctrl = PLUGIN if cell["controller"] == "plugin" else cell["controller"]
    cmd = [sys.executable, "-m", "jaxvcs", cell["command"]]
    if cell["command"] == "bound":   # the optimal control bound; the controller compared
        cmd += ["--compare", ctrl, "--horizon", HORIZON, "--dt", DT, "--iterations", "2",
                "--no-refine"]
    elif cell["command"] == "tune":
        cmd += ["--controller", ctrl, "--train", "2", "--holdout", "2", "--steps", "1",
                "--horizon", HORIZON, "--dt", DT, "--val-dt", DT, "--baseline", "none"]
    else:
        cmd += ["--controller", ctrl, "--n", "2", "--horizon", HORIZON, "--dt", DT]
    if cell["loop"] == "sampled":
        cmd += ["--control-rate", RATE]
    if robot:
        cmd += ["--robot", robot]
    if task:
        cmd += ["--task", task]
    if scen:
        cmd += ["--scenarios", scen]
    return cmd + ["--no-figure", "--quiet", "--out", out]


NAN = re.compile(r"(?<![A-Za-z])nan(?![A-Za-z])", re.IGNORECASE)


def classify(rc: int | None, stdout: str, stderr: str, written: str = "") -> tuple[str, str]:
    """(class, line) of a finished (rc) or timed-out (None) cell; line: the refusal, or
    what broke."""
    if rc is None:
        return "timeout", ""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if "Traceback (most recent call last)" in stderr:
        last = lines[-1] if lines else ""
        return "broken", f"traceback: {last[:300]}"
    if rc == 0:
        for where, text in (("output", stdout + stderr), ("results file", written)):
            if NAN.search(text):
                hit = next(ln for ln in text.splitlines() if NAN.search(ln))
                return "broken", f"NaN in the {where}: {hit.strip()[:300]}"
        return "ok", ""
    errors = [ln for ln in lines if "error:" in ln]
    if rc == 2 and len(errors) == 1:
        return "refused", errors[0].strip()[:400]
    return "broken", f"exit {rc}: {(lines[-1] if lines else '')[:300]}"


def run_cell(cell: dict, tree: str, work: str, timeout: float) -> dict:
    """Run one cell in a fresh process on ``tree``; its class, line and wall time."""
    folder = tempfile.mkdtemp(dir=work)
    out = os.path.join(folder, f"{cell['command']}.json")
    cmd = command_for(cell, tree, folder, out)
    env = dict(os.environ, PYTHONPATH=tree, JAXVCS_COMPILE_CACHE="off")
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                              timeout=timeout)
        rc, so, se = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as e:
        rc, so, se = None, str(e.stdout or ""), str(e.stderr or "")
    wall = time.perf_counter() - t0
    written = open(out).read() if os.path.exists(out) else ""
    klass, line = classify(rc, so, se, written)
    return dict(cell=cell, cls=klass, line=line, wall_s=round(wall, 1),
                expected=expected_refusal(cell),
                command=" ".join(os.path.relpath(c, tree) if c.startswith(tree) else c
                                 for c in cmd[1:]))


def markdown(results: list[dict], tree: str) -> str:
    counts = {k: sum(r["cls"] == k for r in results)
              for k in ("ok", "refused", "broken", "timeout", "not run")}
    expected = sum(1 for r in results if r["expected"])
    head = [
        "# Composition: every combination runs or is refused for a stated reason",
        "",
        "Written by `python -m experiments.composition` (issue 29 item 6): a pairwise-"
        "covering set of cells over robot, task space, controller, loop, drive train and "
        "command, each run as a user runs it (`python -m jaxvcs ...`, 2 scenarios, "
        f"{float(HORIZON) * 1e3:g} ms at dt = {DT} s, the sampled loop at {RATE} Hz, a "
        "fresh process, no compile cache). Classes: ok (exit 0, no NaN), refused (exit 2, "
        "one `error:` line), broken (traceback, exit 1, NaN), timeout (compile time past the "
        "limit on a loaded machine: wall times here are on 2 cores shared with other jobs).",
        "",
        f"Tree: `{os.path.basename(os.path.abspath(tree))}`. **{len(results)} cells: "
        + ", ".join(f"{v} {k}" for k, v in counts.items()) + f"** ({expected} expected "
        "refusals, invalid by physics or documented scope).",
        "",
        "| # | robot | space | controller | loop | drive | command | class | wall s | "
        "expected refusal | line |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = []
    for i, r in enumerate(results):
        c, i = r["cell"], r.get("index", i)
        line = r["line"].replace("|", "\\|")
        rows.append(f"| {i} | {c['robot']} | {c['space']} | {c['controller']} | {c['loop']} "
                    f"| {c['drive']} | {c['command']} | {r['cls']} | {r['wall_s']:g} | "
                    f"{r['expected'] or ''} | {line} |")
    return "\n".join(head + rows) + "\n"


def summary(results: list[dict]) -> str:
    counts = {k: sum(r["cls"] == k for r in results)
              for k in ("ok", "refused", "broken", "timeout", "not run")}
    return f"{len(results)} cells: " + ", ".join(f"{v} {k}" for k, v in counts.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, metavar="FILE.md",
                    help="markdown table (default: a new runs/composition-<UTC time>.md; "
                         "the committed docs/composition.md is written only when named)")
    ap.add_argument("--tree", default=ROOT, help="the checkout whose jaxvcs runs the cells")
    ap.add_argument("--timeout", type=float, default=600.0, help="per cell, s")
    ap.add_argument("--only", default=None, help="comma-separated cell numbers")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--merge", nargs="+", default=None, metavar="FILE.jsonl",
                    help="write --out from the per-cell results of earlier runs (each run "
                         "appends its cells to --out with .jsonl as they finish) instead "
                         "of running cells")
    args = ap.parse_args(argv)
    out = args.out or os.path.join(ROOT, "runs", time.strftime(
        "composition-%Y%m%dT%H%M%SZ.md", time.gmtime()))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tree = os.path.abspath(args.tree)
    cells = pairwise_cells()
    if args.merge:
        return write(out, merged(args.merge, cells), tree)
    picked = (range(len(cells)) if args.only is None else
              [int(i) for i in args.only.split(",")])
    work = tempfile.mkdtemp(prefix="composition-")

    log = os.path.splitext(out)[0] + ".jsonl"

    def one(i):
        r = dict(run_cell(cells[i], tree, work, args.timeout), index=i)
        with open(log, "a") as f:   # as it finishes: a stopped run keeps its cells
            f.write(json.dumps(r) + "\n")
        print(f"[{i}] {' '.join(cells[i].values())}: {r['cls']} {r['wall_s']:g} s "
              f"{r['line']}", flush=True)
        return r

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(one, picked))
    return write(out, results, tree)


def merged(paths: list[str], cells: list[dict]) -> list[dict]:
    """The per-cell results of earlier runs (.jsonl), in cell order; a cell run twice:
    its last result. Refuses results of cells that are not this list's."""
    by_index = {}
    for path in paths:
        with open(path) as f:
            for line in f:
                if line.strip():
                    r = json.loads(line)
                    if cells[r["index"]] != r["cell"]:
                        raise SystemExit(f"{path}: cell {r['index']} is not this script's")
                    by_index[r["index"]] = r
    missing = dict(cls="not run", line="(not run: the run was stopped)", wall_s=0.0,
                   command="")
    return [by_index.get(i, dict(missing, cell=c, index=i, expected=expected_refusal(c)))
            for i, c in enumerate(cells)]


def write(out: str, results: list[dict], tree: str) -> int:
    with open(out, "w") as f:
        f.write(markdown(results, tree))
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(dict(tree=tree, results=results), f, indent=1)
    print(summary(results))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
