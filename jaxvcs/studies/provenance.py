"""What a results file needs to be rerun from itself: its ``inputs`` block.

A study's numbers depend on its inputs (robot, motors, task, scenario distribution, seeds,
controllers, options), some of them files that can change after the run. The block
records, in plain JSON:

* ``argv``: the command line as given, and ``cwd``, the folder it was given in (relative
  paths in argv are relative to it);
* ``files``: for each file option (``--robot``, ``--motors``, ``--task``, ``--scenarios``,
  ``--gains``, a ``--controller FILE.py:Class``; tune's ``--init``, ``--bounds``,
  ``--bound``) given a file, its absolute path and SHA-256, and for a URDF without
  ``--motors`` the motors table found beside it;
* ``robot``: name, joint count and file (path + SHA-256, or the built-in name);
* ``motors``: every constant per joint as simulated (in the run's dtype; R ohm, L H, Km N m/A, Kb V s/rad, Jm kg m^2,
  Bm N m s/rad, r, v_max V) and where they came from (``kind``: paper, robot file, table,
  sizing rule; ``path`` + ``sha256`` of a file; ``rule_fields``: the constants the sizing
  rule of :mod:`jaxvcs.studies.urdf_motors` gave);
* ``task``: the file (path + SHA-256) and its parsed content, a plug-in's name (and its
  file's hash), or the paper's circle;
* ``scenarios``: the preset name or file (path + SHA-256) and the parsed distribution;
* ``seeds``: the scenario seed(s) and the Legendre controller's P(0) seed (tune: also the
  tuner's);
* ``controllers``: the specs as given.

:func:`rerun_argv` turns a block back into a command line (file options as the recorded
absolute paths, output options dropped, so the rerun goes to a new run folder) after
:func:`check_files` has refused, naming the file, any recorded file that is gone or whose
SHA-256 changed.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from jaxvcs.core.errors import InputError

FORMAT = "jaxvcs-provenance/1"
FILE_OPTIONS = ("--robot", "--motors", "--task", "--scenarios", "--gains", "--init",
                "--bounds", "--bound", "--controller")   # --controller: a FILE.py:Class
# options that say where the results go, not what is computed: a rerun takes its own
OUTPUT_OPTIONS = ("--out", "--figure", "--publish", "--no-figure", "--quiet")
FLAG_OPTIONS = ("--publish", "--no-figure", "--quiet")


def sha256_of(path: str) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_entry(path: str, cwd: str | None = None) -> dict:
    """{path (absolute), sha256} of an existing file."""
    full = os.path.abspath(os.path.join(cwd or os.getcwd(), str(path)))
    return dict(path=full, sha256=sha256_of(full))


def plugin_file(spec: str) -> str | None:
    """The file of a ``FILE.py:Name`` plug-in spec (None for ``module:Name``)."""
    head = str(spec).rsplit(":", 1)[0]
    return head if head.endswith(".py") and os.path.isfile(head) else None


def argv_files(argv, cwd: str) -> dict:
    """{option: file_entry} for each file option of argv whose value is an existing file
    (a preset, a robot name or a ``module:Name`` plug-in is not a file)."""
    out = {}
    for option, value in option_values(argv):
        if option in FILE_OPTIONS:
            path, suffix = value, ""
            if not os.path.isfile(os.path.join(cwd, value)) and plugin_file(value):
                path = plugin_file(value)
                suffix = value[len(path):]   # ":Name" of a FILE.py:Name plug-in
            if os.path.isfile(os.path.join(cwd, path)):
                out[option] = dict(given=value, suffix=suffix, **file_entry(path, cwd))
    return out


def option_values(argv):
    """(option, value) pairs of argv's ``--opt value`` / ``--opt=value`` tokens (flags get
    value None)."""
    argv = list(argv)
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        if tok.startswith("--") and "=" in tok:
            name, value = tok.split("=", 1)
            out.append((name, value))
        elif tok.startswith("--") and tok not in FLAG_OPTIONS and i + 1 < len(argv) \
                and not argv[i + 1].startswith("--"):
            out.append((tok, argv[i + 1]))
            i += 1
        elif tok.startswith("--"):
            out.append((tok, None))
        i += 1
    return out


def motors_entry(motors, source: dict, cwd: str | None = None) -> dict:
    """The motors' constants (per joint, as Python floats: exact for float32 and float64)
    and their source (:func:`jaxvcs.studies.loaders.load_robot_with_source`)."""
    entry = dict(kind=source.get("kind", "paper"), path=None, sha256=None,
                 rule_fields=list(source.get("rule_fields", [])))
    if source.get("path"):
        entry.update(file_entry(source["path"], cwd))
    entry["constants"] = {k: np.asarray(v).tolist() for k, v in motors._asdict().items()}
    return entry


def task_entry(spec, cwd: str | None = None) -> dict:
    """A task's record: the paper's circle (spec None), a file with its parsed content,
    or a plug-in (with its file's hash for ``FILE.py:Name``)."""
    if spec is None:
        return dict(given=None, kind="paper circle")
    spec = str(spec)
    if os.path.splitext(spec)[1].lower() in (".toml", ".json"):
        from jaxvcs.studies.scenarios import load_table
        return dict(given=spec, kind="file", **file_entry(spec, cwd),
                    content=load_table(spec, what="task"))
    path = plugin_file(spec)
    return dict(given=spec, kind="plug-in", **(file_entry(path, cwd) if path else {}))


def scenarios_entry(spec, dist: dict, cwd: str | None = None) -> dict:
    """The scenario distribution: preset name or file (+ hash), and its parsed content."""
    from jaxvcs.studies.scenarios import PRESETS
    if isinstance(spec, str) and spec in PRESETS:
        return dict(given=spec, kind="preset", content=dist)
    return dict(given=str(spec), kind="file", **file_entry(str(spec), cwd), content=dist)


def record(argv, *, robot_spec, robot, motors, motors_source, task_spec, scenarios_spec,
           dist, seeds: dict, controllers, cwd: str | None = None) -> dict:
    """The inputs block of a study (module docstring); seeds: {name: int}."""
    cwd = os.path.abspath(cwd or os.getcwd())
    robot_file = None
    if robot_spec is not None and os.path.isfile(os.path.join(cwd, str(robot_spec))):
        robot_file = file_entry(str(robot_spec), cwd)
    files = argv_files(argv, cwd)
    if motors_source.get("path") and "--motors" not in files:   # a table beside a URDF
        files["motors beside the URDF"] = dict(given=motors_source["path"], suffix="",
                                               **file_entry(motors_source["path"], cwd))
    return dict(
        format=FORMAT, argv=list(argv), cwd=cwd, files=files,
        robot=dict(given=robot_spec, name=robot.name if robot is not None else "scara",
                   n_dof=None if robot is None else robot.n_dof,
                   **(robot_file or {})),
        motors=motors_entry(motors, motors_source, cwd),
        task=task_entry(task_spec, cwd),
        scenarios=scenarios_entry(scenarios_spec, dist, cwd),
        seeds={k: int(v) for k, v in seeds.items()},
        controllers=list(controllers))


def check_files(block: dict, where: str) -> None:
    """InputError naming the first recorded file that is gone or whose SHA-256 changed
    (the rerun would not be the same study)."""
    if not isinstance(block, dict) or block.get("format") != FORMAT:
        raise InputError(f"{where}: no 'inputs' block of format {FORMAT!r} (written by "
                         "an older jaxvcs, or not a jaxvcs montecarlo results file): it "
                         "cannot be rerun from itself")
    for option, entry in block.get("files", {}).items():
        path = entry["path"]
        if not os.path.isfile(path):
            raise InputError(f"{where}: {option} file {path!r} is gone: the rerun needs "
                             "the same file")
        if sha256_of(path) != entry["sha256"]:
            raise InputError(f"{where}: {option} file {path!r} has changed since the run "
                             f"(SHA-256 {entry['sha256'][:12]}... recorded, "
                             f"{sha256_of(path)[:12]}... now): restore it to rerun the "
                             "same study")


def rerun_argv(block: dict) -> list:
    """The recorded command line (without the command's name) with each file option's
    value the recorded absolute path and the output options removed."""
    argv = list(block["argv"])
    if argv and argv[0] == "jaxvcs":
        argv = argv[1:]
    files = block.get("files", {})
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        name = tok.split("=", 1)[0] if tok.startswith("--") else None
        has_inline = name is not None and "=" in tok
        takes_value = (name is not None and not has_inline and name not in FLAG_OPTIONS
                       and i + 1 < len(argv) and not argv[i + 1].startswith("--"))
        step = 2 if takes_value else 1
        if name in OUTPUT_OPTIONS or name == "--from":
            i += step
            continue
        if name in files:
            entry = files[name]
            out += [name, entry["path"] + entry.get("suffix", "")]
        elif name is None and tok in ("montecarlo", "tune", "bound") and not out:
            pass   # the command's name: the caller puts its own
        else:
            out += argv[i:i + step]
        i += step
    return out


def same_motors(block: dict, motors, where: str) -> None:
    """InputError unless the motors of the rerun have the recorded constants (a motors
    table beside a URDF that appeared or went changes them without a file option)."""
    recorded = block["motors"]["constants"]
    now = {k: np.asarray(v).tolist() for k, v in motors._asdict().items()}
    for k, v in recorded.items():
        if now.get(k) != v:
            raise InputError(f"{where}: the motors' {k} is {now.get(k)} now, {v} in the run "
                             f"(motors from {block['motors']['kind']}"
                             + (f" {block['motors']['path']}" if block["motors"]["path"]
                                else "") + "): not the same study")
