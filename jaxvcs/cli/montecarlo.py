"""``jaxvcs montecarlo``: the batched robustness study on the command line (the study
itself is :mod:`jaxvcs.studies.montecarlo`)."""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

from jaxvcs.cli.common import (CONTROLLER_HELP, EXIT_FAILURE, EXIT_OK, HelpFormatter,
                               UsageError, add_output_options, add_progress_options,
                               add_sampling_options, add_task_robot_options, fmt,
                               output_paths, sampling_text, positive_int, nonnegative_int,
                               positive_float)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "montecarlo", help="batched Monte-Carlo robustness study",
        description="Roll out the closed loop for N sampled uncertainty scenarios (vmapped, "
                    "chunked, sharded over all devices), print statistics of Cf, write every "
                    "scenario's parameters and metrics to a JSON file and a figure. A "
                    "stopped run resumes from its finished chunks.",
        formatter_class=HelpFormatter)
    p.add_argument("--controller", default="legendre", metavar="CONTROLLER",
                   help="controller to study: " + CONTROLLER_HELP)
    p.add_argument("--compare", nargs="+", default=[], metavar="CONTROLLER",
                   help="more controllers run on the same scenarios, into the same file "
                        "and figure (default: none)")
    add_task_robot_options(p)
    p.add_argument("--gains", metavar="FILE",
                   help="JSON / TOML of overrides of the controller's own gains by name, "
                        "e.g. {\"gamma\": 8000, \"k1\": 150}; a table named after a "
                        "controller (its name or as given) applies to that controller only")
    from jaxvcs.studies.scenarios import preset_names
    p.add_argument("--scenarios", default="robustness", metavar="FILE_OR_PRESET",
                   help=f"scenario distribution: preset {preset_names()} (fitted to the "
                        "robot's joints), or a .json / .toml file (see jaxvcs.studies.scenarios)")
    _add_batch_options(p)
    p.add_argument("--det-threshold", type=float, default=1e-2, metavar="M2",
                   help="failure: min |det J| below this, m^2")
    p.add_argument("--err-bound", type=positive_float, default=0.5, metavar="M",
                   help="failure: peak task error above this, m")
    add_output_options(p, "montecarlo")
    _add_record_options(p)
    p.add_argument("--distributed", action="store_true",
                   help="multi-host run: call jax.distributed.initialize() first (on SLURM, "
                        "Open MPI, Kubernetes, Cloud TPU the settings are detected; else "
                        "give the three options below)")
    p.add_argument("--coordinator", metavar="HOST:PORT",
                   help="with --distributed: address of process 0")
    p.add_argument("--num-processes", type=positive_int, metavar="N",
                   help="with --distributed: number of processes")
    p.add_argument("--process-id", type=nonnegative_int, metavar="I",
                   help="with --distributed: this process's index")
    add_progress_options(p, "chunk")
    return p


def _add_batch_options(p) -> None:
    """The batch and its grid: scenarios, seeds, chunks, devices, dtype, step,
    horizon, integrator and sampled-data control."""
    p.add_argument("--n", type=positive_int, default=1024, help="number of scenarios")
    p.add_argument("--seed", type=nonnegative_int, default=None,
                   help="scenario seed (default: the distribution's seed, 0 for presets)")
    p.add_argument("--p0-seed", type=nonnegative_int, default=0,
                   help="seed of the Legendre controller's random P(0)")
    p.add_argument("--chunk", type=positive_int, default=None,
                   help="scenarios per compiled call, rounded up to a multiple of the "
                        "device count (default: 512 per device, fewer if a device's "
                        "memory is small; jaxvcs.studies.montecarlo.default_chunk_size)")
    p.add_argument("--host-devices", type=positive_int, default=None, metavar="N",
                   help="on a CPU, split each chunk over N host devices, one per core "
                        "(default: the cores this process may use; ignored when "
                        "XLA_FLAGS already sets a host device count)")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="floating point precision of the simulation")
    p.add_argument("--dt", type=positive_float, default=None,
                   help="integration step, s (default: the controller's default of "
                        "jaxvcs.Config)")
    p.add_argument("--horizon", type=positive_float, default=6.0, help="simulated time, s")
    p.add_argument("--integrator", choices=("auto", "rk4", "heun", "euler", "etdrk4"),
                   default="auto",
                   help="integration scheme; auto: etdrk4 (exponential, 3 ms, Cf within "
                        "0.1 %% of a converged reference, experiments/stiff_step.py) for "
                        "legendre, none and adaptive_jacobian (any controller whose "
                        "default_dt_etdrk4 exceeds its default_dt); for conventional a "
                        "graded grid, rk4 at 0.5 ms for the first 0.5 s (its fast, "
                        "saturated approach), then etdrk4 at 3 ms (the controller's "
                        "montecarlo_steps); rk4 on one grid with --dt, and for every "
                        "controller under --control-rate (a control period is a whole "
                        "number of integration steps)")
    p.add_argument("--dynamics", choices=("auto", "unrolled", "stacked"), default="auto",
                   help="how RNEA and the mass matrix are traced: unrolled into scalars "
                        "(fastest to run: a B = 256 batch step of the Panda 2x faster) or "
                        "link-stacked (the same forces to rounding; compiles faster); "
                        "auto: stacked on chains of 5 links or more when the batch has "
                        "at most 500000 scenario-steps (--n x steps: its time is "
                        "compiling), else unrolled (Config.dynamics)")
    add_sampling_options(p)


def _add_record_options(p) -> None:
    """What the run keeps and checks beyond the batch's metrics: paths, traces, the
    sensitivity, resume files, the chunk limit, the precision and step checks."""
    p.add_argument("--paths", type=nonnegative_int, default=None, metavar="N",
                   help="after the batch, re-run the first, the median-Cf and the worst-Cf "
                        "non-failed scenario of each controller with a full record and keep "
                        "their paths, N points each, in the results file (key 'paths', "
                        "jaxvcs.studies.montecarlo_paths) for the figure's workspace panels "
                        "(one more compile per controller; measured per controller at the "
                        "6 s horizon on 2 shared CPU cores: 25 s on the SCARA paper case, "
                        "29 s on planar2, 51 s on the UR5e pose task); 0: "
                        "none (the figure then has no workspace panels) (default: 300 when "
                        "a figure is drawn, 0 with --no-figure)")
    p.add_argument("--traces", type=nonnegative_int, default=None, metavar="N",
                   help="keep per-step statistics over the scenarios, N samples over the "
                        "horizon, computed in the batch (error, voltage and current per "
                        "joint, time at the limits, failures; key 'traces' of each "
                        "controller, jaxvcs.studies.montecarlo_stats) for the study figure "
                        "and report.html; 0: none (default: 200 when a figure is drawn, 0 "
                        "with --no-figure)")
    from jaxvcs.cli import montecarlo_sensitivity
    montecarlo_sensitivity.add_option(p)
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="keep finished chunks in OUT_STEM.NAME.resume.json (NAME: the "
                        "controller's name, a plug-in's class name if it has none) and "
                        "continue from them")
    p.add_argument("--max-chunks", type=nonnegative_int, default=None, metavar="K",
                   help="stop after computing K chunks per controller (continue later "
                        "with --resume)")
    p.add_argument("--check-f64", type=positive_int, nargs="?", const=64, default=0,
                   metavar="N",
                   help="also run the first N scenarios (default 64) in float64 and report "
                        "the f32 - f64 difference of Cf")
    p.add_argument("--check-step", type=positive_int, nargs="?", const=64, default=0,
                   metavar="N",
                   help="also run the first N scenarios (default 64) at half the step and "
                        "report how much Cf moves (the estimate of its discretization "
                        "error), with a warning where it is above 0.1 %%: worth it when "
                        "the scenarios, robot or gains are not the presets the default "
                        "steps were chosen on")


def summary_table(summaries: dict) -> str:
    """The printed table: one row per controller (Cf in m s)."""
    head = (f"{'controller':<18}{'n':>6}{'failed':>14}{'Cf mean':>11}{'std':>11}{'p50':>11}"
            f"{'p95':>11}{'p99':>11}{'worst':>11}{'CVaR95':>11}{'sat.frac':>10}"
            f"{'sat.scen':>10}{'Vcmd max':>10}")
    rows = [head, "-" * len(head)]
    for name, s in summaries.items():
        cf, sat = s["cf"], s["saturation"]
        failed = f"{s['n_failed']} ({100 * s['failure_rate']:.1f}%)"
        rows.append(f"{name:<18}{s['n']:>6}{failed:>14}" + "".join(
            f"{fmt(cf[k]):>11}" for k in ("mean", "std", "p50", "p95", "p99", "worst",
                                           "cvar95"))
            + f"{fmt(sat['mean_fraction'], '.3g'):>10}"
            + f"{fmt(sat['scenarios_saturated'], '.3g'):>10}"
            + f"{fmt(s['v_cmd_peak']['max'], '.4g'):>10}")
    failures = [f"{name}: " + ", ".join(f"{r} {c}" for r, c in s["failures"].items())
                for name, s in summaries.items() if s["n_failed"]]
    if failures:
        rows.append("failures by reason (a scenario can have several): " + "; ".join(failures))
    return "\n".join(rows)


def draw_figure(path: str, body: dict) -> None:
    """The results file's figure (jaxvcs.studies.montecarlo_study_figure; without traces
    the classic one), at path and, for a .png, as a .pdf beside it; atomically."""
    from jaxvcs.studies.figure_style import save
    from jaxvcs.studies.montecarlo_study_figure import study_figure
    save(study_figure(body), path)


def report_path(args, figure: str | None) -> str | None:
    """report.html in a new run folder, else OUT_STEM.report.html; None without a figure."""
    if figure is None:
        return None
    folder = getattr(args, "_run_folder", None)
    return os.path.join(folder, "report.html") if folder else args.out[:-5] + ".report.html"


def write_report(path: str, body: dict, figure: str, timing: dict) -> None:
    """report.html (jaxvcs.studies.montecarlo_report) with the figure embedded as PNG
    (the written .png itself, else drawn again as one) and, where the results have a
    ``sensitivity`` key and a sensitivity_figure exists, that figure too; atomically."""
    import io

    from jaxvcs.jobs.io import atomic_write_text
    from jaxvcs.studies.montecarlo_report import report_html

    if figure.lower().endswith(".png"):
        with open(figure, "rb") as f:
            figures = {"study figure": f.read()}
    else:
        from jaxvcs.studies.montecarlo_study_figure import study_figure
        buf = io.BytesIO()
        study_figure(body).savefig(buf, format="png", dpi=150)
        figures = {"study figure": buf.getvalue()}
    if body.get("sensitivity"):
        try:   # the sensitivity study's own figure, where that module provides one
            from jaxvcs.studies.sensitivity_figure import sensitivity_figure
        except ImportError:
            sensitivity_figure = None
        if sensitivity_figure is not None:
            buf = io.BytesIO()
            sensitivity_figure(body).savefig(buf, format="png", dpi=150)
            figures["sensitivity"] = buf.getvalue()
    atomic_write_text(path, report_html(body, figures, timing))


def trace_entries(setup: dict, results: dict, points: int) -> dict:
    """{controller: the results file's ``traces``} (jaxvcs.studies.montecarlo_stats)."""
    import numpy as np

    from jaxvcs.model.task_space import space_of
    from jaxvcs.studies import montecarlo_traces as mt
    from jaxvcs.studies.montecarlo_stats import trace_statistics

    out = {}
    for name, r in results.items():
        if not r.traces:
            continue
        run = setup["runs"][name]
        cfg = run["config"]
        v_max = np.asarray(run["template"].motors.v_max, float)
        limit = (mt.current_limits(setup["scenarios"], v_max.size)
                 if mt.has_current_limit(cfg) else None)
        out[name] = trace_statistics(r.traces, r.metrics, r.failed, r.reasons, cfg,
                                     mt.sample_times(cfg, points), v_max, limit,
                                     setup["criteria"].err_bound,
                                     space_of(run["template"].task))
    return out


DEFAULT_PATH_POINTS = 300   # --paths when a figure is drawn


def record_paths(setup: dict, results: dict, n_points: int) -> dict:
    """The results file's ``paths`` (jaxvcs.studies.montecarlo_paths): each controller's
    representative scenarios re-run with a full record, one compiled program per
    controller (its compilation reported like the batch's)."""
    import jax

    from jaxvcs.control import controllers
    from jaxvcs.jobs.compile_cache import first_call_reported
    from jaxvcs.studies import montecarlo_paths as mp

    per_controller = {}
    for name, r in results.items():
        run = setup["runs"][name]
        config = mp.full_config(run["config"])
        template = run["template"]
        # Saved and reloaded like the batch's program (a warm run skips its tracing):
        # the key names everything the program closes over, the config and the
        # structure of Params (the task's class, the controller's state); a plug-in
        # law's program is not saved (code). The saved executable is keyed by the
        # arguments' layout and loaded onto the devices it was compiled for
        # (compile_cache.compile_traced), so a run on another number of host devices
        # compiles its own.
        key = f"paths|{config!r}|{jax.tree_util.tree_structure(template)}"
        program = first_call_reported(mp.record_fn(config),
                                      f"{name}, full record of its paths", key=key,
                                      code=(controllers.get(config.controller),))
        per_controller[name] = mp.controller_paths(
            template, setup["scenarios"], config, r.metrics["cf"], r.failed, n_points,
            run=program)
    first = setup["runs"][setup["controllers"][0]]
    return mp.paths_record(first["template"].task, first["config"].horizon, per_controller,
                           dtype=setup["dtype"])


def paths_line(paths: dict, seconds: float) -> str:
    """One printed line on the re-run scenarios whose paths the results file keeps."""
    parts = [f"{name}: " + ", ".join(f"#{p['scenario']} ({p['label']})" for p in ps)
             if ps else f"{name}: none (every scenario failed)"
             for name, ps in paths["controllers"].items()]
    return (f"paths ({paths['space']} task, full record, {seconds:.1f} s) of "
            + "; ".join(parts))


def auto_steps(args, name: str) -> dict:
    """The Config fields of the grid for controller name from --integrator, --dt,
    --control-rate and --horizon (:func:`jaxvcs.studies.montecarlo.auto_grid`)."""
    from jaxvcs.studies.montecarlo import auto_grid
    return auto_grid(name, args.horizon, integrator=args.integrator, dt=args.dt,
                     sampled=getattr(args, "control_rate", None) is not None)


def steps_text(config) -> str:
    """The grid in words: 'rk4 dt = 0.0005 s', or 'rk4 dt = 0.0005 s to 1 s, then etdrk4
    dt = 0.003 s' (a graded grid)."""
    rest = f"{config.integrator} dt = {config.dt:g} s"
    if not config.transient_time:
        return rest
    return (f"{config.transient_integrator} dt = {config.transient_dt:g} s to "
            f"{config.transient_time:g} s, then {rest}")


def _prepare(args):
    """Everything that can be wrong with the input, checked before any compilation."""
    cluster = dict(coordinator_address=args.coordinator, num_processes=args.num_processes,
                   process_id=args.process_id)
    if any(v is not None for v in cluster.values()) and not args.distributed:
        raise ValueError("--coordinator / --num-processes / --process-id need --distributed")
    if args.traces == 1:
        raise ValueError("--traces 1: the per-step statistics need at least 2 samples over "
                         "the horizon (or 0 for none)")
    if args.check_f64 and args.dtype == "float64":
        raise ValueError("--check-f64 compares float32 with float64: use it with --dtype "
                         "float32")
    figure = output_paths(args)

    import jax
    if args.distributed:
        # CPU processes gather results with gloo collectives (accelerators use their own)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(**{k: v for k, v in cluster.items() if v is not None})
    if args.dtype == "float64" or args.check_f64:
        jax.config.update("jax_enable_x64", True)
    from jaxvcs.cli import montecarlo_sensitivity
    from jaxvcs.cli.study_options import study_spec
    from jaxvcs.studies.montecarlo import FailureCriteria

    criteria = FailureCriteria(det_threshold=args.det_threshold, err_bound=args.err_bound)
    study = study_spec(args).build()
    args._motors_source = study.plant.motors_source
    scenarios = study.batches["scenarios"]
    montecarlo_sensitivity.check(args, scenarios)
    study.validate()   # tables, gains, path, step: before any compilation
    runs = {name: dict(spec=r.spec, config=r.config, template=r.template,
                       overrides=r.overrides) for name, r in study.runs.items()}
    return dict(controllers=study.names, figure=figure, criteria=criteria, dist=study.dist,
                seed=study.seeds["scenarios"], scenarios=scenarios, dtype=study.dtype,
                runs=runs, study=study)


prepare_montecarlo = _prepare   # public name of the check phase (tests, callers)


def process_age() -> float:
    """Seconds since this process started (Linux /proc; 0 where unknown): the imports
    and start-up before the command's own code, counted in its printed wall time."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


def run(args) -> int:
    if getattr(args, "from_results", None):   # --from: the recorded study, again
        from jaxvcs.cli.rerun import rerun_args
        again = rerun_args(args)
        try:
            return _run(again)
        finally:   # a run folder the rerun made goes with its error (cli._dispatch)
            args._run_folder = getattr(again, "_run_folder", None)
    return _run(args)


def _run(args) -> int:
    t_start = time.perf_counter() - process_age()
    try:
        setup = _prepare(args)
        from jaxvcs.cli.rerun import check_same_motors   # a rerun: the same motors
        check_same_motors(args, setup["runs"][setup["controllers"][0]]["template"].motors)
    except ValueError as e:
        raise UsageError(f"jaxvcs montecarlo: error: {e}") from None
    from jaxvcs.cli.common import motors_note
    note = motors_note(args)
    if note:
        print(note, file=sys.stderr)
    from jaxvcs.jobs.run_folder import announce
    announce(args)

    import jax

    from jaxvcs.jobs.run_folder import continue_hint
    from jaxvcs.jobs.run_guard import RunRefused, guarded_run, interrupted_code, kept_line
    from jaxvcs.sim.stability import describe_friction_step, describe_unstable

    prog = "jaxvcs montecarlo"
    lead = jax.process_index() == 0
    stem = args.out[:-5]
    resumes = {name: f"{stem}.{name}.resume.json" if args.resume else None
               for name in setup["controllers"]}
    if lead:   # what can be known before running: scenarios past the stability limit
        for name in setup["controllers"]:
            run = setup["runs"][name]
            line = describe_unstable(run["template"].motors, setup["scenarios"], run["config"])
            if line:
                print(f"{prog}: warning: [{name}] {line}", file=sys.stderr, flush=True)
            line = describe_friction_step(run["template"], setup["scenarios"], run["config"])
            if line:
                print(f"{prog}: warning: [{name}] {line}", file=sys.stderr, flush=True)
    try:
        from jaxvcs.cli.montecarlo_sensitivity import figure_path
        figures = [setup["figure"]] + ([figure_path(setup["figure"])]
                                       if args.sensitivity is not None else [])
        companions = figures + [f"{stem}.{name}.resume.json"
                                for name in setup["controllers"]]
        for fig in figures:
            if fig and fig.lower().endswith(".png"):
                companions.append(fig[:-4] + ".pdf")   # figure_style.save's twin
        if setup["figure"]:
            companions.append(report_path(args, setup["figure"]))
        with guarded_run(prog, args.out, companions,
                         ["jaxvcs"] + list(getattr(args, "_argv", [])), lead=lead):
            try:
                return _run_montecarlo(args, setup, resumes, t_start, lead)
            except KeyboardInterrupt as e:
                print(kept_line(prog, e, list(resumes.values()), continue_hint(args)),
                      file=sys.stderr)
                return interrupted_code(e)
    except RunRefused as e:
        print(str(e), file=sys.stderr)
        return e.code


def _run_montecarlo(args, setup, resumes, t_start, lead) -> int:
    """The run after the check phase: the batches (and their checks), the sensitivity,
    the traces and paths, the files, then the printout."""
    import jax

    from jaxvcs.cli import montecarlo_sensitivity as ms
    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies import montecarlo_traces as mt

    if args.traces is None:   # the traces are the figure's: none without one
        args.traces = 0 if setup["figure"] is None else mt.TRACE_POINTS
    phases = {"start-up and checks": time.perf_counter() - t_start}   # s, each phase named
    results, checks, step_checks = _batches(args, setup, resumes, phases, lead)
    if len(results) < len(setup["controllers"]):
        return EXIT_OK
    t_phase = time.perf_counter()
    sensitivity = ms.run(args, setup, results, args.chunk or mc.default_chunk_size())
    if sensitivity is not None:
        phases["sensitivity"] = time.perf_counter() - t_phase

    summaries = {name: r.summary for name, r in results.items()}
    wall = time.perf_counter() - t_start
    src = args.scenarios if isinstance(args.scenarios, str) else "config"
    header = (f"Monte-Carlo: {args.n} scenarios ({src}, seed {setup['seed']}), {args.dtype}, "
              + ", ".join(f"{k}: {steps_text(setup['runs'][k]['config'])}"
                          if len(setup["controllers"]) > 1 else
                          steps_text(setup['runs'][k]['config'])
                          for k in setup["controllers"])
              + sampling_text(setup["runs"][setup["controllers"][0]]["config"], args)
              + f", horizon {args.horizon:g} s, "
              f"{jax.device_count()} device(s); Cf in m s; statistics over non-failed "
              "scenarios")
    if not lead:
        return EXIT_OK
    paths, paths_s = None, 0.0
    if args.paths is None:   # the paths are the figure's: none without one
        args.paths = 0 if setup["figure"] is None else DEFAULT_PATH_POINTS
    t_phase = time.perf_counter()
    traces = trace_entries(setup, results, args.traces) if args.traces else {}
    if traces:
        phases["trace statistics"] = time.perf_counter() - t_phase
    if args.paths:
        t_paths = time.perf_counter()
        paths = record_paths(setup, results, args.paths)
        paths_s = time.perf_counter() - t_paths
        phases["paths"] = paths_s
    body = results_body(args, setup, results, checks, step_checks, traces, paths,
                        sensitivity, wall)
    written = _write_files(args, setup, body, resumes, phases, t_start, sensitivity)
    if written is None:
        return EXIT_FAILURE
    report, replaced = written
    _print_summary(header, summaries, results, checks, None, step_checks)
    if paths is not None:
        print(paths_line(paths, paths_s))
    for line in limit_lines(traces):
        print(line)
    if sensitivity is not None:
        print("\n".join(ms.lines(sensitivity)))
    figures = [setup["figure"]] + ([ms.figure_path(setup["figure"])] if sensitivity else [])
    print(f"wrote {args.out}" + "".join(f", {f}" for f in figures if f)
          + (f" and {report}" if setup["figure"] else "")
          + (f" (replacing an earlier run's results, {replaced})" if replaced else ""))
    wall = time.perf_counter() - t_start
    print(f"wall time {wall:.1f} s, the whole command (" + ", ".join(
        f"{k} {v:.1f} s" for k, v in phases.items()) + ")")
    return EXIT_OK


def _batches(args, setup, resumes, phases, lead) -> tuple:
    """({name: BatchResult}, precision checks, step checks) of each controller's batch on
    the scenarios (a controller stopped by --max-chunks is left out, with a line saying
    what was kept); phases gets each one's time."""
    from jaxvcs.jobs.progress import batch_printer
    from jaxvcs.jobs.run_folder import continue_hint
    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies.scenarios import take

    scenarios = setup["scenarios"]
    results, checks, step_checks = {}, {}, {}
    for name in setup["controllers"]:
        t_phase = time.perf_counter()
        run = setup["runs"][name]
        resume = resumes[name]
        printer = batch_printer(name, quiet=args.quiet or not lead)
        try:
            res = mc.run_batch(run["template"], scenarios, run["config"],
                               args.chunk or mc.default_chunk_size(),
                               criteria=setup["criteria"], resume_path=resume,
                               max_chunks=args.max_chunks, progress=printer,
                               trace_points=args.traces or None)
        except mc.ResumeMismatch as e:
            raise UsageError(f"jaxvcs montecarlo: error: {e}") from None
        finally:
            printer.close()   # end the live line before any message (Ctrl-C included)
        if not res.complete:
            t = res.timing
            kept = f" kept in {resume}" if resume else " (not kept: --no-resume)"
            if t["unsaved_chunks"]:
                kept += f" ({t['unsaved_chunks']} of them could not be written and are lost)"
            print(f"jaxvcs montecarlo: [{name}] stopped by --max-chunks {args.max_chunks} "
                  f"with {t['chunks_done']}/{t['n_chunks']} chunks done{kept}; "
                  f"{continue_hint(args)}", file=sys.stderr)
            continue
        results[name] = res
        phases[f"batch {name}"] = time.perf_counter() - t_phase
        t_phase = time.perf_counter()
        if args.check_f64:
            k = min(args.check_f64, len(res.failed))
            low = res._replace(metrics={m: v[:k] for m, v in res.metrics.items()},
                               failed=res.failed[:k])
            checks[name] = mc.precision_check(run["template"], take(scenarios, slice(0, k)),
                                              run["config"], args.chunk or k, low_result=low)
        if args.check_step:
            k = min(args.check_step, len(res.failed))
            coarse = res._replace(metrics={m: v[:k] for m, v in res.metrics.items()},
                                  failed=res.failed[:k])
            step_checks[name] = mc.step_check(run["template"], take(scenarios, slice(0, k)),
                                              run["config"], args.chunk or k,
                                              coarse_result=coarse)
        if args.check_f64 or args.check_step:
            phases[f"checks {name}"] = time.perf_counter() - t_phase
    return results, checks, step_checks


def results_body(args, setup, results, checks, step_checks, traces, paths, sensitivity,
                 wall) -> dict:
    """The results file (format jaxvcs-montecarlo/1) as JSON values, before its timing."""
    import dataclasses

    import jax
    import numpy as np

    import jaxvcs
    from jaxvcs.studies import montecarlo as mc
    from jaxvcs.studies.scenarios import to_columns

    scenarios = setup["scenarios"]
    # the files first, then the printout (a closed stdout cannot lose the results)
    options = {k: v for k, v in vars(args).items()
               if k != "command" and not k.startswith("_")}
    body = dict(
        format="jaxvcs-montecarlo/1", version=jaxvcs.__version__,
        jax_version=jax.__version__,
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        command=["jaxvcs"] + list(getattr(args, "_argv", [])),
        seed=setup["seed"], options=options, scenario_distribution=setup["dist"],
        failure_criteria=dataclasses.asdict(setup["criteria"]), n_devices=jax.device_count(),
        wall_s=wall, scenarios=to_columns(scenarios),
        controllers={
            name: dict(spec=setup["runs"][name]["spec"],
                       config=setup["runs"][name]["config"].flat(),
                       gains={f: np.asarray(v).tolist() for f, v in jaxvcs.named_leaves(
                           setup["runs"][name]["template"].gains).items()},
                       gains_overrides=setup["runs"][name]["overrides"],
                       summary=r.summary, timing=r.timing,
                       metrics=r.metrics, failed=r.failed,
                       fail_reasons=[",".join(k for k in mc.REASONS if r.reasons[k][i])
                                     for i in range(len(r.failed))],
                       **({"traces": traces[name]} if name in traces else {}))
            for name, r in results.items()},
        precision_check=checks or None, step_check=step_checks or None)
    if paths is not None:
        body["paths"] = paths
    if sensitivity is not None:
        body.update(sensitivity=sensitivity["sensitivity"],
                    sensitivity_info=sensitivity["sensitivity_info"])
    body["inputs"] = provenance_block(args, setup)
    if getattr(args, "_rerun_of", None):
        body["rerun_of"] = os.path.abspath(args._rerun_of)
    return mc.to_jsonable(body)


def _write_files(args, setup, body, resumes, phases, t_start, sensitivity):
    """The figure, the sensitivity figure and report.html, then the results file (the
    record, last); the finished chunks' resume files go once it is written. Returns
    (report path, the replaced earlier results or None), or None after a write failed
    (its line printed)."""
    from jaxvcs.cli import montecarlo_sensitivity as ms
    from jaxvcs.jobs.io import dumps
    from jaxvcs.jobs.run_folder import continue_hint
    from jaxvcs.jobs.run_guard import earlier_run, write_outputs
    from jaxvcs.studies import montecarlo as mc

    replaced = earlier_run(args.out)
    # figure first, results file last: the JSON is the record, and a stop between the
    # two leaves the earlier JSON (or none) beside the new figure, never the reverse
    writes = []
    report = report_path(args, setup["figure"])

    def timed(phase, write):
        def run_it():
            t0 = time.perf_counter()
            write()
            phases[phase] = time.perf_counter() - t0
        return run_it
    if setup["figure"]:
        writes.append((setup["figure"], timed("figure", lambda: draw_figure(setup["figure"],
                                                                            body))))
        if sensitivity is not None:
            sens_fig = ms.figure_path(setup["figure"])
            writes.append((sens_fig, timed("sensitivity figure",
                                           lambda: ms.draw(sens_fig, body))))
        writes.append((report, timed("report", lambda: write_report(
            report, body, setup["figure"], dict(phases)))))

    def write_results():
        # the command's time up to this file, each phase named (the printed line adds
        # this write itself)
        body.update(timing=dict(phases_s=dict(phases)), wall_s=time.perf_counter() - t_start)
        mc.atomic_write_text(args.out, dumps(body))
    writes.append((args.out, timed("results file", write_results)))
    kept = [p for p in resumes.values() if p and os.path.exists(p)]
    error = write_outputs("jaxvcs montecarlo", writes,
                          kept_hint=(f"finished chunks are kept in {', '.join(kept)}; fix "
                                     f"that and {continue_hint(args)} and write the results"
                                     if kept else "the results are not kept (--no-resume)"))
    if error:
        print(error, file=sys.stderr)
        return None
    for path in kept:
        os.unlink(path)
    return report, replaced


def limit_lines(traces: dict) -> list[str]:
    """One printed line per controller: how much of the time a limit acted (mean over
    non-failed scenarios, and the share of scenarios where it acted at all)."""
    out = []
    for name, tr in traces.items():
        parts = []
        for kind in ("voltage", "current"):
            block = tr["limits"][kind]
            if block is None:
                parts.append("no current limit in the drive train")
                continue
            a = block["any_joint"]
            if a["mean"] is None:
                continue
            parts.append(f"{kind} limit {100 * a['mean']:.3g} % of the time (worst scenario "
                         f"{100 * a['max']:.3g} %, acted in {100 * a['scenarios_active']:.3g} % "
                         "of scenarios)")
        out.append(f"[{name}] " + "; ".join(parts))
    return out


def provenance_block(args, setup) -> dict:
    """The results file's ``inputs`` (jaxvcs.studies.provenance): what --from needs."""
    from jaxvcs.cli.rerun import inputs_block
    return inputs_block(args, setup["runs"][setup["controllers"][0]]["template"],
                        setup["dist"], dict(scenarios=setup["seed"], p0=args.p0_seed),
                        [setup["runs"][n]["spec"] for n in setup["controllers"]])


def _print_summary(header, summaries, results, checks, wall, step_checks=None):
    print(header)
    print(summary_table(summaries))
    for name, r in results.items():
        t = r.timing
        rate = "n/a (all resumed)" if t["scenario_steps_per_s"] is None else \
            f"{t['scenarios_per_s']:.1f} scenarios/s = {t['scenario_steps_per_s']:.3g} " \
            "scenario-steps/s"
        print(f"[{name}] compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s, {rate} "
              f"(chunk {t['chunk_size']})")
    for name, c in checks.items():
        print(f"[{name}] f32 - f64 Cf on {c['n_compared']}/{c['n']} scenarios: max |d| "
              f"{fmt(c['max_abs'], '.3g')} m s, mean |d| {fmt(c['mean_abs'], '.3g')}, "
              f"max rel {fmt(c['max_rel'], '.3g')}, failure mismatches "
              f"{c['failed_mismatch']}")
    for name, c in (step_checks or {}).items():
        print(step_check_line(name, c))
        if c["n_above"]:
            print(f"jaxvcs montecarlo: warning: [{name}] {c['n_above']} of "
                  f"{c['n_compared']} checked scenarios change Cf by more than "
                  f"{100 * c['limit']:g} % when the step is halved (worst scenario "
                  f"{c['worst']}: {c['max_rel']:.3g}): their reported Cf is uncertain by at "
                  f"least that much; run again with --dt {c['shortest_half']:g} or smaller (and "
                  "--check-step to see it settle)", file=sys.stderr)
    if wall is not None:
        print(f"wall time {wall:.1f} s")


def step_check_line(name: str, c: dict) -> str:
    """One line on a :func:`jaxvcs.studies.montecarlo.step_check` result."""
    if c["transient_dt"] is None:
        steps = f"dt = {c['dt']:g} s against dt = {c['dt_half']:g} s"
    else:   # a graded grid: the transient's step / the rest's
        steps = (f"dt = {c['transient_dt']:g} / {c['dt']:g} s against "
                 f"{c['transient_dt'] / 2:g} / {c['dt_half']:g} s")
    return (f"[{name}] step check: Cf at {steps} "
            f"on {c['n_compared']}/{c['n']} scenarios: max relative change "
            f"{fmt(c['max_rel'], '.3g')} (scenario {c['worst']}), median "
            f"{fmt(c['median_rel'], '.3g')}; {c['n_above']} above {100 * c['limit']:g} %, "
            f"failure mismatches {c['failed_mismatch']}")

