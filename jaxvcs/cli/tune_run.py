"""The run of ``jaxvcs tune`` after its check phase (:func:`jaxvcs.cli.tune.check_args`):
the gradient tuner, the gradient-free baseline, the held-out validation and its gate,
the printout and the files, one function per phase (:func:`run_phases` calls them)."""

from __future__ import annotations

import dataclasses
import datetime
import os
import sys
import time
from typing import Any, NamedTuple

from jaxvcs.cli.common import UsageError
from jaxvcs.cli.tune_report import (gains_file_body, limit_line, nominal_comparison,
                                    non_finite_why, result_line)


def _log(args, text):
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _live_display(args, label, total, unit, first_phase):
    """A live line (jaxvcs.jobs.progress) when stderr is a terminal and not --quiet, else None
    (then the plain per-row lines are printed)."""
    from jaxvcs.jobs.progress import ProgressDisplay
    display = ProgressDisplay(label, total, unit, quiet=args.quiet)
    if not display.live:
        display.close()
        return None
    display.phase(first_phase)
    return display


def _show_row(args, live, row, line):
    if live is None:
        _log(args, line)
        return
    done = row.get("iteration", row.get("evaluation", 0))   # both count from 1
    loss = row["loss"]
    live.update(done, note=f"loss {loss if isinstance(loss, str) else format(loss, '.4g')}, "
                           f"peak v_cmd {row.get('aux_constraint', float('nan')):.3g} V")


class _Tuned(NamedTuple):
    """What the phases of a tune run hand on: the gradient tuner's TuneResult, the
    baseline's method, fallback note and result (None: no baseline)."""

    res: Any
    method: str
    fallback: str | None
    base_res: dict | None


def run_phases(args, setup, t_start) -> int:
    """The run after the check phase: the gradient tuner, the baseline, the held-out
    validation and its gate, the nominal comparison, the printout and the files; every
    program of it traced with --dynamics' form of the dynamics (the run's Configs carry
    it: Config.dynamics, static structure of each program)."""
    from jaxvcs.jobs.run_folder import announce
    announce(args)
    for note in setup["notes"]:
        _log(args, note)
    note = dynamics_note(args, setup)
    if note:
        _log(args, note)
    meta = _meta(args, setup)
    res = _gradient_tuner(args, setup, meta)
    if res is None:   # stopped by --max-iterations: the state is kept
        return 0
    tuned = _baseline(args, setup, res)
    val, gates = _validation(args, setup, tuned)
    spec, ref = setup["spec"], setup["reference"]
    ver = _verdicts(val, gates, spec.v_limit, args.target, ref, spec.joint_limits is not None)
    nominal = None
    if args.bound != "none":
        nominal = nominal_comparison(args, setup["bound"], setup["template"],
                                     setup["configs"]["val"], setup["dtype"], setup["start"],
                                     gates, setup["space"], ref)
    wall = time.perf_counter() - t_start
    _print_results(args, setup, tuned, val, gates, ver, nominal, wall)
    return _write_results(args, setup, meta, tuned, val, gates, ver, nominal, wall)


def traced_form(setup) -> str:
    """``stacked`` or ``unrolled``: the form of RNEA and the mass matrix this run's
    programs trace (the training Config's dynamics on this arm; auto: stacked on chains
    of STACKED_FROM_LINKS links or more)."""
    from jaxvcs.model.dynamics import stacked_form
    stacked = stacked_form(setup["configs"]["train"].dynamics,
                           len(setup["template"].robot.joint_types))
    return "stacked" if stacked else "unrolled"


def dynamics_note(args, setup) -> str | None:
    """The line that says which form auto chose on a chain long enough for both (None
    otherwise: an explicit --dynamics, or a short chain, always unrolled)."""
    from jaxvcs.cli.tune_dynamics import small_run_limit
    from jaxvcs.model.dynamics import STACKED_FROM_LINKS
    n_links = len(setup["template"].robot.joint_types)
    if args.dynamics != "auto" or n_links < STACKED_FROM_LINKS:
        return None
    work = setup["gradient_steps"]   # what check_args chose the form by
    if traced_form(setup) == "stacked":
        return (f"tune: link-stacked dynamics ({n_links} links, {work} gradient "
                f"scenario-steps: compile dominated; --dynamics unrolled for the unrolled "
                "form)")
    return (f"tune: unrolled dynamics ({n_links} links, {work} gradient scenario-steps, "
            f"over {small_run_limit(args.grad_mode)}: run-time dominated; --dynamics "
            "stacked compiles faster)")


def _held_out_config(setup, config):
    """config with its dynamics resolved to this run's form (:func:`traced_form`): the
    held-out batches take the tuning run's form, as every program of it does (the form
    was chosen for the run's size, jaxvcs.cli.tune_dynamics.resolved_dynamics), where
    ``run_batch`` alone would resolve auto to unrolled
    (jaxvcs.studies.montecarlo.batch_config). No resume file: no fingerprint hashes it."""
    return config.replace(dynamics=traced_form(setup))


def _meta(args, setup) -> dict:
    """The results file's head: format, command, options, seeds, the objective, the
    settings, the grids and the starting gains."""
    import numpy as np

    import jaxvcs
    from jaxvcs.jobs.io import provenance
    space, spec, settings = setup["space"], setup["spec"], setup["settings"]
    cfg_train, cfg_val = setup["configs"]["train"], setup["configs"]["val"]
    template, base_gains = setup["template"], setup["start"]
    options = {k: v for k, v in vars(args).items()
               if k != "command" and not k.startswith("_")}
    return dict(format="jaxvcs-tune/1",
                created=datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"),
                command=["jaxvcs"] + list(getattr(args, "_argv", [])),
                provenance=provenance(), options=options,
                seeds=dict(train=args.train_seed, holdout=args.holdout_seed, tuner=args.seed,
                           p0=args.p0_seed),
                scenario_distribution=setup["dist"], gain_space=space.to_json(),
                objective=dataclasses.asdict(spec),
                tuner_settings=dataclasses.asdict(settings),
                config_train=cfg_train.flat(),
                config_validation=cfg_val.flat(),
                dynamics=traced_form(setup),
                reference=setup["reference"],
                v_max=list(spec.joint_limits or (spec.v_limit,) * template.robot.n_dof),
                v_limit=spec.v_limit, v_target=spec.v_target, nominal_cap=args.nominal_cap,
                start_gains={f: np.asarray(v).tolist()
                             for f, v in jaxvcs.named_leaves(base_gains).items()})


def _training_batch(setup) -> tuple:
    """(z0, the training scenarios on the device in the run's dtype): where both tuners
    start and what they evaluate."""
    import jax
    import jax.numpy as jnp

    from jaxvcs.sim.params import tree_astype
    z0 = setup["space"].encode(setup["start"], setup["schedule"])
    return z0, jax.tree_util.tree_map(jnp.asarray, tree_astype(setup["train"], setup["dtype"]))


def _gradient_tuner(args, setup, meta):
    """The gradient tuner on the training batch (progress lines, checkpoints, partial
    results); its TuneResult, or None when --max-iterations stopped it."""
    from jaxvcs.cli.common import sampling_text
    from jaxvcs.control import controllers as registry
    from jaxvcs.jobs.compile_cache import first_call_reported
    from jaxvcs.jobs.io import atomic_write_json
    from jaxvcs.jobs.run_folder import continue_hint
    from tuning.objective import make_value_and_grad
    from tuning.tuner import CheckpointMismatch, fingerprint, format_row, tune

    space, spec, settings = setup["space"], setup["spec"], setup["settings"]
    cfg_train = setup["configs"]["train"]
    # built and validated in the check phase (_study), as montecarlo's
    train, template = setup["train"], setup["template"]
    z0, train_dev = _training_batch(setup)
    vg = make_value_and_grad(space, template, cfg_train, spec, args.grad_mode)
    ckpt = args.out[:-5] + ".ckpt.json" if args.resume else None
    run_fp = fingerprint(repr(cfg_train), repr(spec), args.grad_mode, args.p0_seed,
                         template, train)
    # the traced gradient program is saved and reused by an identical later run (run_fp
    # hashes repr(cfg_train), which names its dynamics form wherever it is not auto, and
    # the template, whose chain decides auto's)
    vg = first_call_reported(vg, f"the {args.grad_mode}-mode gradient, {args.train} "
                                 "scenarios",
                             key=f"tune|{run_fp}|{space.to_json()}",
                             code=(registry.get(cfg_train.controller), template, space))
    _log(args, f"tune: {args.controller}, gains {list(space.names)}, {args.train} training "
               f"scenarios ({args.scenarios}, seed {args.train_seed}), {args.dtype}, dt = "
               f"{cfg_train.dt:g} s{sampling_text(cfg_train, args)}, horizon {cfg_train.horizon:g} s, "
               f"{args.grad_mode}-mode "
               "gradients; compiling ...")
    _log(args, f"tune: {limit_line(spec)}; penalty from {spec.v_target:.4g} V, training "
               f"iterates within {settings.v_limit:.4g} V (margin {args.v_margin:.4g} V), "
               f"nominal cap {'off' if args.nominal_cap is None else format(args.nominal_cap, '.4g') + ' V'}")

    def partial(res):
        atomic_write_json(args.out, dict(meta, status="running", tuner=_tuner_json(res)))

    try:
        live = _live_display(args, "tune", settings.steps, "iterations",
                             "compiling the gradient, then iteration 1")
        try:
            res = tune(lambda z, it: vg(z, train_dev), z0, space, settings,
                       checkpoint_path=ckpt, run_fingerprint=run_fp,
                       progress=lambda row: _show_row(args, live, row,
                                                      format_row(row, space, settings.steps)),
                       on_checkpoint=partial, max_iterations=args.max_iterations)
        finally:
            if live:
                live.close()   # end the live line before any message (Ctrl-C included)
    except CheckpointMismatch as e:
        raise UsageError(f"jaxvcs tune: error: {e} (or --no-resume)") from None
    if res.status == "running":
        _log(args, f"tune: stopped by --max-iterations after iteration {res.iterations}; "
                   f"state kept in {ckpt}; {continue_hint(args)}")
        return None
    _log(args, result_line(res, settings.v_limit))
    return res


def _baseline(args, setup, res) -> _Tuned:
    """The gradient-free baseline with the gradient tuner's number of rollouts on the
    same training batch (--baseline; auto: CMA-ES, else random search with a warning)."""
    import jax.numpy as jnp

    from jaxvcs.control import controllers as registry
    from jaxvcs.jobs.compile_cache import first_call_reported
    from tuning import baseline as bl
    from tuning.objective import make_evaluator
    from tuning.tuner import fingerprint

    space, spec, settings = setup["space"], setup["spec"], setup["settings"]
    cfg_train, template, dtype = setup["configs"]["train"], setup["template"], setup["dtype"]
    z0, train_dev = _training_batch(setup)
    base_res = None
    method = args.baseline
    fallback = None
    if method == "auto":
        method = bl.available_methods()[0]
        if method != "cmaes":
            fallback = ("the cma package is not installed (pip install cma): the baseline is "
                        "a (1+1) random search instead of CMA-ES")
            print(f"jaxvcs tune: WARNING: {fallback}", file=sys.stderr, flush=True)
    if method != "none":
        evals = args.baseline_evals or res.iterations
        # saved and reused by an identical later run, as the gradient's program is: the
        # key hashes what the loss closes over (the Config, the objective and the
        # template; the gains and the training batch are its arguments)
        key = fingerprint(repr(cfg_train), repr(spec), template)
        ev = first_call_reported(make_evaluator(space, template, cfg_train, spec),
                                 f"the baseline's loss, {args.train} scenarios",
                                 key=f"tune-baseline|{key}|{space.to_json()}",
                                 code=(registry.get(cfg_train.controller), template, space))
        _log(args, f"baseline: {method}, {evals} evaluations x {args.train} scenarios "
                   f"(= the tuner's {res.iterations} x {args.train} rollouts)")

        def evaluate(z):
            loss, aux, _ = ev(jnp.asarray(z, dtype), train_dev)
            return loss, aux

        live_b = _live_display(args, method, evals, "evaluations",
                               "compiling the loss, then evaluation 1")

        def show(row):
            _show_row(args, live_b, row,
                      f"baseline eval {row['evaluation']:>3}/{evals} | loss "
                      f"{row['loss'] if isinstance(row['loss'], str) else format(row['loss'], '.5g')}"
                      f" | Cf {row['aux_risk_cf']:.5g} | peak v_cmd "
                      f"{row['aux_constraint']:.4g} V{'' if row['feasible'] else ' | INFEASIBLE'}"
                      f" | {row['seconds']:.1f} s")
        try:
            base_res = bl.search(evaluate, z0, space, evals, method=method, seed=args.seed,
                                 v_limit=settings.v_limit, progress=show)
        finally:
            if live_b:
                live_b.close()

    return _Tuned(res, method, fallback, base_res)


def _validation(args, setup, tuned: _Tuned) -> tuple:
    """(val, gates): the starting gains on the held-out batch, and each tuner's
    training-feasible iterates checked there in order of training loss until one meets
    the limit with no failure (the gate of the answer)."""
    import jax.numpy as jnp

    from jaxvcs.studies.paper import paper_params
    from tuning.validate import evaluate_gain_sets, feasible_candidates, first_feasible_on_holdout

    res, method, base_res = tuned.res, tuned.method, tuned.base_res
    space, spec = setup["space"], setup["spec"]
    cfg_val, template, dtype = setup["configs"]["val"], setup["template"], setup["dtype"]
    cfg_val = _held_out_config(setup, cfg_val)
    holdout, plant, base_gains = setup["holdout"], setup["plant"], setup["start"]
    per_joint = spec.joint_limits is not None   # the joints' limits differ
    _log(args, f"validation on {args.holdout} held-out scenarios (seed {args.holdout_seed}), "
               f"dt = {cfg_val.dt:g} s")
    val_template = template._replace(p0=paper_params(cfg_val, p0_seed=args.p0_seed,
                                                     dtype=dtype, **_plant_kwargs(plant)).p0)
    paper_template = paper_params(cfg_val, dtype=dtype, gains=base_gains,
                                  p0_seed=args.p0_seed, **_plant_kwargs(plant))
    ref = setup["reference"]   # "paper", "default" (a law's own) or "initial" (--init)
    val = evaluate_gain_sets(paper_template, holdout, cfg_val.replace(nominal_cap=None),
                             {ref: base_gains}, chunk_size=args.chunk)
    # The held-out set gates the answer: the best training-feasible iterates, in order of
    # training loss, until one meets the limit on the held-out scenarios too.
    gates = {}
    tuners = [("tuned", res.history, "iteration")]
    if base_res is not None:
        tuners.append((method, base_res["history"], "evaluation"))
    for name, history, key in tuners:
        cands = [(f"{key} {h[key]}", space.apply(jnp.asarray(h["z"]), val_template), h)
                 for h in feasible_candidates(history, args.holdout_candidates)]
        gate = first_feasible_on_holdout(val_template, holdout, cfg_val, cands,
                                         v_limit=spec.v_limit, per_joint=per_joint,
                                         chunk_size=args.chunk)
        if name == "tuned" and not gate["checks"] and res.stop_reason:
            gate["why"] = non_finite_why(res)
            gate["stopped"] = res.stop_reason
        gates[name] = gate
        for c in gate["checks"]:
            _log(args, f"held-out check [{name}] {c['label']}: peak v_cmd "
                       f"{_num(c['peak_v_cmd'], '.4g')} V, saturated "
                       f"{_percent(c['saturated_fraction'])} of the time, failed "
                       f"{c['n_failed']}: "
                       f"{'FEASIBLE' if c['feasible'] else 'infeasible'}")
        if gate["result"] is not None:
            val[name if gate["chosen"] is not None else f"{name} (infeasible)"] = gate["result"]
    return val, gates


def _print_results(args, setup, tuned: _Tuned, val, gates, ver, nominal, wall) -> None:
    """The held-out table, the limits and saturation, each tuner's answer, the verdict,
    the nominal comparison and the rollout counts."""
    from tuning.validate import table
    res, method, fallback, base_res = tuned
    spec, ref = setup["spec"], setup["reference"]
    cfg_val = setup["configs"]["val"]
    per_joint = spec.joint_limits is not None
    print(f"held-out: {args.holdout} scenarios ({args.scenarios}, seed {args.holdout_seed}), "
          f"{args.dtype}, dt = {cfg_val.dt:g} s; Cf in m s, voltages in V")
    print(table(val, reference=ref))
    print(limit_line(spec) + "; held-out saturation (fraction of time any joint is at its "
          "v_max, mean over scenarios): " + ", ".join(
              f"{k} {_percent(v['summary']['saturation']['mean_fraction'])}"
              for k, v in val.items()))
    for name, gate in gates.items():
        if gate["chosen"] is not None:
            c = gate["checks"][gate["chosen"]]
            print(f"{name} gains ({c['label']}, held-out peak v_cmd {c['peak_v_cmd']:.4g} V): "
                  + ", ".join(f"{k} = {v:.5g}" for k, v in gate["gains"].items()))
        else:
            print(f"{name}: {'NO TUNED GAINS' if gate.get('stopped') else 'NO FEASIBLE GAINS'}"
                  f": " + gate["why"])
    if fallback:
        print(f"baseline: {method} ({fallback})")
    if args.target is not None:
        v = ver["tuned"]
        red = v["mean_cf_reduction"]
        rule = ("every joint within its v_max" if per_joint
                else f"peak v_cmd <= {spec.v_limit:g} V")
        print(f"target (held-out mean Cf -{args.target:g} % vs {ref} gains, {rule}, no "
              f"failure): {'PASSED' if v['passed'] else 'NOT MET'}: "
              f"mean Cf {'n/a' if red is None else format(-100 * red, '+.1f') + ' %'}, peak "
              f"v_cmd {_num(v['peak_v_cmd'], '.4g')} V, failed {v['n_failed']}")
    if nominal is not None:
        print(nominal["text"])
    print(f"rollouts: gradient tuner {res.iterations} x {args.train} (wall "
          f"{res.wall_s:.0f} s in this call)" + (
              f", {method} {base_res['evaluations']} x {args.train} (wall "
              f"{base_res['wall_s']:.0f} s)" if base_res else "") + f"; total wall {wall:.0f} s")


def _write_results(args, setup, meta, tuned: _Tuned, val, gates, ver, nominal, wall) -> int:
    """The gains file (when there is an answer), the figure and the results file (last:
    the record of the run); the checkpoint goes once they are written."""
    from jaxvcs.jobs.io import atomic_write_json
    res, method, fallback, base_res = tuned
    space, spec, template = setup["space"], setup["spec"], setup["template"]
    ckpt = args.out[:-5] + ".ckpt.json" if args.resume else None
    gains_path = args.out[:-5] + ".gains.json"
    answer = gates["tuned"]
    body = dict(meta, status=res.status, tuner=_tuner_json(res),
                baseline=base_res, baseline_method=method, baseline_fallback=fallback,
                # feasible None: not judged (the gradient tuner stopped on a non-finite value)
                answer=dict(feasible=None if answer.get("stopped")
                            else answer["chosen"] is not None, gains=answer["gains"],
                            stopped=answer.get("stopped"),
                            candidate=None if answer["chosen"] is None
                            else answer["checks"][answer["chosen"]]["label"],
                            why=answer["why"],
                            gains_file=gains_path if answer["chosen"] is not None else None),
                holdout_gate={k: dict(chosen=g["chosen"], checks=g["checks"], why=g["why"],
                                      stopped=g.get("stopped"))
                              for k, g in gates.items()},
                v_margin=args.v_margin,
                validation={
                    k: dict(summary=v["summary"], timing=v["timing"],
                            cf=v["metrics"]["cf"], v_cmd_peak=v["metrics"]["v_cmd_peak"],
                            saturated_fraction=v["metrics"]["saturated_fraction"],
                            failed=v["failed"]) for k, v in val.items()},
                holdout_saturation={k: v["summary"]["saturation"] for k, v in val.items()},
                verdict=ver, nominal=nominal, wall_s=wall)
    from jaxvcs.cli.rerun import inputs_block   # what --from reruns (jaxvcs.studies.provenance)
    body["inputs"] = inputs_block(args, template, setup["dist"], dict(
        train=args.train_seed, holdout=args.holdout_seed, tuner=args.seed, p0=args.p0_seed),
        [args.controller])
    if getattr(args, "_rerun_of", None):
        body["rerun_of"] = os.path.abspath(args._rerun_of)
    # figure and gains file first, results file last (the JSON is the record of the run)
    try:
        if answer["chosen"] is not None:
            # read directly by `jaxvcs montecarlo --gains` (a table per controller)
            atomic_write_json(gains_path, gains_file_body(args, answer["gains"], space,
                                                          template, spec))
        if setup["figure"]:
            from tuning.figure import convergence_figure
            convergence_figure(setup["figure"], res.history, base_res, space,
                               spec.v_limit, args.train, val,
                               joint_limits=spec.joint_limits)
        atomic_write_json(args.out, body)
    except OSError as e:
        kept = f"; the tuner's state is kept in {ckpt}" if ckpt and os.path.exists(ckpt) \
            else ""
        print(f"jaxvcs tune: error: cannot write {e.filename!r}: {e.strerror}{kept}",
              file=sys.stderr)
        return 1
    if ckpt and os.path.exists(ckpt):
        os.unlink(ckpt)
    print(f"wrote {args.out}" + (f", {gains_path}" if answer["chosen"] is not None else "")
          + (f" and {setup['figure']}" if setup["figure"] else ""))
    return 0


def _plant_kwargs(plant):
    """paper_params keywords of --task / --robot, with the robot's paper scenario."""
    kw = dict(plant)
    robot = kw.get("robot")
    if robot is not None:
        from jaxvcs.studies.paper import paper_scenario
        kw["scenario"] = paper_scenario(robot.n_links, robot.n_dof)
    return kw


def _num(x, spec):
    return "n/a" if x is None else format(x, spec)


def _percent(x):
    return "n/a" if x is None else f"{100 * x:.3g} %"


def _verdicts(val, gates, v_limit, target, reference="paper", per_joint=False):
    """Held-out numbers of each tuner's answer against the starting gains (``reference``:
    paper, default or initial); ``passed`` only when a target was asked for."""
    from tuning.validate import verdict
    out = {}
    for name, gate in gates.items():
        key = name if gate["chosen"] is not None else f"{name} (infeasible)"
        if key not in val:
            out[name] = dict(candidate=name, feasible=None if gate.get("stopped") else False,
                             stopped=gate.get("stopped"), mean_cf_reduction=None,
                             peak_v_cmd=None, n_failed=None, passed=False if target else None)
            continue
        v = verdict(val, reference=reference, candidate=key, v_limit=v_limit,
                    min_reduction=0.0 if target is None else target / 100.0,
                    per_joint=per_joint)
        v["feasible"] = gate["chosen"] is not None
        v["passed"] = bool(v["passed"] and v["feasible"]) if target is not None else None
        if target is None:
            v["min_reduction"] = None
        out[name] = v
    return out


def _tuner_json(res) -> dict:
    return dict(status=res.status, iterations=res.iterations, rejected=res.rejected,
                resumed_from=res.resumed_from, best_iteration=res.best_iteration,
                best_loss=res.best_loss, best_feasible=res.best_feasible,
                gains_best=res.gains_best, z_best=res.z_best, history=res.history,
                wall_s=res.wall_s, stop_reason=res.stop_reason)
