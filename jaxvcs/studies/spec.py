"""One study's set-up, written once: :class:`StudySpec` (what to run) and its
:meth:`StudySpec.build` (the prepared objects, :class:`Study`).

``jaxvcs montecarlo``, ``jaxvcs tune`` and ``jaxvcs bound`` map their options to a
StudySpec (:func:`jaxvcs.cli.study_options.study_spec`) and build it: the robot, task and
motors, the scenario distribution and its batches, the drive-train effects and noise the
batches need, the dtype, and per controller its Configs (one per grid: montecarlo's one,
tune's training and validation grids) and its template Params. Everything that can be
wrong with the input is refused here (ValueError, one line) before anything compiles;
:meth:`Study.validate` runs the path, table and step checks of
:func:`jaxvcs.sim.validation.validate` on every (template, Config).

The spec is a frozen description (strings, numbers, tuples); ``build`` reads the files.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

# StudySpec.integrator: "auto" is montecarlo's rule (jaxvcs.studies.montecarlo.auto_grid);
# None leaves the controller's own integrator and step (Config's defaults), as tune does
AUTO = "auto"
# StudySpec.schedule / nominal_cap / noise / drive_train: where the value comes from
FROM_FILE, FROM_SCENARIOS = "file", "scenarios"


@dataclasses.dataclass(frozen=True)
class StudySpec:
    """What a study runs.

    controllers: controller specs (registered names or plug-in 'module:Class'), run on
      the same scenarios; their run names (:func:`jaxvcs.studies.run_names.run_names`)
      key :attr:`Study.runs`.
    robot, task, motors: files or names as ``--robot`` / ``--task`` / ``--motors`` take
      them (None: the paper's SCARA, circle, Table 3 motors).
    scenarios: a preset name, a .json / .toml file or a distribution mapping.
    batches: (name, n, seed) per scenario batch, sampled in this order; seed None: the
      distribution's own seed (0 for the presets).
    horizon: simulated time, s.
    integrator: ``"auto"`` (montecarlo's rule, :func:`jaxvcs.studies.montecarlo.auto_grid`),
      None (the controller's own integrator and step, Config's defaults) or a scheme.
    grids: (name, dt or None) per Config of each controller (dt None: the rule's step).
    control_rate (Hz), control_delay (samples), encoder_counts (per revolution, 0: the
      scenarios'): sampled-data control; None rate: continuous control.
    dtype: ``"float32"`` or ``"float64"`` (building a float64 study turns x64 on).
    p0_seed: seed of the Legendre controller's random P(0).
    gains: a gains file (:mod:`jaxvcs.studies.gains_files`) of overrides by name.
    schedule: Kp(t) of every template: ``"file"`` (the gains file's kp_spline, if any),
      None (the controller's own) or a schedule pytree (e.g. a MonotoneSpline).
    nominal_cap: Config.nominal_cap, V: ``"file"`` (the gains file's), None or a number.
    noise: Config.noise: ``"scenarios"`` (on where a batch has noise) or a bool.
    drive_train: Config.drive_train: ``"scenarios"`` (the effects the batches need) or a
      tuple of effects.
    record: Config.record.
    dynamics: Config.dynamics of every Config (:data:`jaxvcs.model.dynamics.DYNAMICS_FORMS`);
      ``auto`` is resolved by :func:`study_dynamics`: the link-stacked form where every
      batch is small enough to be compile dominated, else left to each program's rule.
    """

    controllers: tuple = ("legendre",)
    robot: str | None = None
    task: str | None = None
    motors: str | None = None
    scenarios: Any = "robustness"
    batches: tuple = (("scenarios", 1024, None),)
    horizon: float = 6.0
    integrator: str | None = AUTO
    grids: tuple = (("run", None),)
    control_rate: float | None = None
    control_delay: int = 0
    encoder_counts: int = 0
    dtype: str = "float32"
    p0_seed: int = 0
    gains: str | None = None
    schedule: Any = FROM_FILE
    nominal_cap: Any = FROM_FILE
    noise: Any = FROM_SCENARIOS
    drive_train: Any = FROM_SCENARIOS
    record: str = "summary"
    dynamics: str = "auto"

    def replace(self, **changes) -> "StudySpec":
        return dataclasses.replace(self, **changes)

    def build(self, plant: "Plant | None" = None) -> "Study":
        """The prepared :class:`Study` (ValueError, one line, on bad input); plant: an
        already loaded :class:`Plant` of the same robot, task and motors."""
        return build(self, plant)


class Plant(NamedTuple):
    """The loaded robot, motors and task: ``kwargs`` are paper_params keywords (robot,
    motors, q_guess, task; empty for the paper's), ``motors_source`` where the motors
    came from (:func:`jaxvcs.studies.loaders.load_robot_with_source`)."""

    kwargs: dict
    motors_source: dict


class Run(NamedTuple):
    """One controller of a study: its spec, its Config per grid (in StudySpec.grids'
    order), its template Params (the paper's scenario, gains with the file's overrides,
    the first grid's Config), the overrides and the starting gains pytree (float, not
    cast to the dtype)."""

    spec: str
    configs: dict
    template: Any
    overrides: dict
    gains: Any

    @property
    def config(self):
        """The first grid's Config (a montecarlo run has only that one)."""
        return next(iter(self.configs.values()))


class Study(NamedTuple):
    """A built :class:`StudySpec`: spec, plant (:class:`Plant`), dist (the distribution
    mapping), seeds {batch: seed}, base (the robot's paper scenario, None for the
    SCARA's), batches {name: Scenario, NumPy, leading axis n}, dtype (a jnp dtype),
    drive (the Config's drive-train effects), noise (Config.noise), runs {run name:
    :class:`Run`}."""

    spec: StudySpec
    plant: Plant
    dist: dict
    seeds: dict
    base: Any
    batches: dict
    dtype: Any
    drive: tuple
    noise: bool
    runs: dict

    @property
    def names(self) -> list:
        """The run names, in the order of StudySpec.controllers."""
        return list(self.runs)

    def config(self, controller: str, dt=None, nominal_cap=None):
        """The Config of ``controller`` on a grid of step dt (None: the rule's) by the
        spec's rule: what :meth:`StudySpec.build` makes for each grid."""
        return grid_config(self.spec, controller, dt, self.drive, self.noise, nominal_cap)

    def with_configs(self, name: str, configs: dict) -> "Study":
        """The study with run ``name``'s Configs replaced (e.g. a finer grid)."""
        runs = dict(self.runs)
        runs[name] = runs[name]._replace(configs=dict(configs))
        return self._replace(runs=runs)

    def validate(self) -> None:
        """:func:`jaxvcs.sim.validation.validate` of every run's template on each of its
        Configs (the path is checked on the first grid only: the others are the same
        path on another step): tables, gains, path, step, before any compilation."""
        from jaxvcs.control import controllers
        from jaxvcs.jobs.compile_cache import remembered
        from jaxvcs.sim.validation import validate
        for run in self.runs.values():
            for i, config in enumerate(run.configs.values()):
                # a check the same template and Config passed before is not run again
                # (its path check traces and runs the task's programs): the compile
                # cache keeps the pass (jaxvcs.jobs.compile_cache.remembered; never a
                # failure, nothing for a plug-in's code)
                remembered(f"jaxvcs.sim.validation.validate|{config!r}|path {i == 0}",
                           run.template,
                           lambda: validate(run.template, config, check_path=i == 0),
                           code=(controllers.get(run.spec),))


def load_plant(spec: StudySpec) -> Plant:
    """The robot, motors and task of spec (ValueError on a bad file)."""
    from jaxvcs.studies.loaders import load_robot_with_source, load_task
    out = {}
    source = dict(kind="paper", path=None, rule_fields=[])
    if spec.robot or spec.motors:
        out["robot"], out["motors"], out["q_guess"], source = \
            load_robot_with_source(spec.robot or "scara", spec.motors)
    if spec.task:
        out["task"] = load_task(spec.task)
    return Plant(kwargs=out, motors_source=source)


def sampled_config(config, rate, delay: int = 0, encoder_counts: int = 0):
    """config with sampled-data control at rate (Hz) and a measurement delay of delay
    samples (ValueError, in the options' words, if misused); rate None: unchanged
    (encoder counts or a delay then need a rate)."""
    if rate is None:
        if delay or encoder_counts:
            raise ValueError("--control-delay and --encoder-counts need --control-rate HZ "
                             "(sampled-data control)")
        return config
    from jaxvcs.sim.sampled import period_steps
    try:
        period = period_steps(rate, config.dt)
    except ValueError as e:
        raise ValueError(f"--control-rate: {e}") from None
    try:
        return config.replace(control_period=period, control_delay=delay)
    except ValueError as e:   # Config's rule, in the options' words
        raise ValueError(f"--control-rate {rate:g} / --control-delay {delay}: {e}") from None


def with_encoder_counts(scenarios, counts: int):
    """The scenarios with ``counts`` encoder counts per revolution on every one
    (unchanged when 0)."""
    if not counts:
        return scenarios
    import numpy as np
    n = int(np.shape(scenarios.jhat_scale)[0])
    return scenarios._replace(encoder_counts=np.full(n, float(counts)))


def grid_config(spec: StudySpec, controller: str, dt, drive: tuple, noise: bool,
                nominal_cap=None):
    """The Config of controller on one grid (dt None: the rule's step), with the spec's
    horizon, record, sampling, drive train and noise."""
    from jaxvcs.sim.params import Config
    if spec.integrator is None:   # the controller's own integrator and step
        steps = {} if dt is None else dict(dt=dt)
    else:
        from jaxvcs.studies.montecarlo import auto_grid
        steps = auto_grid(controller, spec.horizon, integrator=spec.integrator, dt=dt,
                          sampled=spec.control_rate is not None)
    extra = dict(noise=True) if noise else {}
    if nominal_cap is not None:
        extra["nominal_cap"] = nominal_cap
    if drive:
        extra["drive_train"] = drive
    config = Config(controller=controller, horizon=spec.horizon, record=spec.record,
                    **extra, **steps)
    return sampled_config(config, spec.control_rate, spec.control_delay,
                          spec.encoder_counts)


def study_dynamics(dynamics: str, n_links: int, scenario_steps: int) -> str:
    """Config.dynamics of a study's Configs: an explicit form as given; ``auto`` on a
    chain of STACKED_FROM_LINKS links or more whose largest batch is at most
    :data:`jaxvcs.studies.montecarlo.SMALL_BATCH_STEPS` scenario-steps is ``stacked``
    (its time is compiling, which the stacked form halves), else ``auto``, which each
    program resolves by its own rule (the Monte-Carlo batch: unrolled, fast to run).
    Resolved here, into the Config a results file records, so that a re-run of a path
    replays the batch's operations."""
    from jaxvcs.model.dynamics import STACKED_FROM_LINKS
    from jaxvcs.studies.montecarlo import SMALL_BATCH_STEPS
    if (dynamics == "auto" and n_links >= STACKED_FROM_LINKS
            and scenario_steps <= SMALL_BATCH_STEPS):
        return "stacked"
    return dynamics


def build(spec: StudySpec, plant: Plant | None = None) -> Study:
    """:meth:`StudySpec.build`."""
    import jax
    if spec.dtype not in ("float32", "float64"):
        raise ValueError(f"dtype {spec.dtype!r}: must be float32 or float64")
    if spec.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from jaxvcs.control import controllers
    from jaxvcs.model.drive_train import check_effects, effects_of
    from jaxvcs.sim.params import tree_astype
    from jaxvcs.studies.gains_files import gains_overrides, schedule_options
    from jaxvcs.model.robots.scara import scara
    from jaxvcs.studies.paper import paper_gains, paper_params, paper_scenario
    from jaxvcs.studies.run_names import run_names
    from jaxvcs.studies.scenarios import has_noise, load_scenario_config, sample_scenarios

    specs = list(dict.fromkeys(spec.controllers))
    for s in specs:   # resolve each in the registry (loads plug-ins; names the known ones)
        controllers.get(s)
    names = run_names(specs)   # {spec: name}: labels, JSON keys, resume files
    plant = load_plant(spec) if plant is None else plant
    robot = plant.kwargs.get("robot")
    dims = {} if robot is None else dict(n_links=robot.n_links, n_dof=robot.n_dof,
                                         joint_types=robot.joint_types,
                                         motors=plant.kwargs.get("motors"))  # sizes presets
    base = None if robot is None else paper_scenario(robot.n_links, robot.n_dof)
    n_links = (scara() if robot is None else robot).n_links
    largest = max(n for _, n, _ in spec.batches)   # scenarios of the largest batch
    dist = load_scenario_config(spec.scenarios, **dims)
    seeds, batches = {}, {}
    for name, n, seed in spec.batches:
        seeds[name] = int(dist.get("seed", 0)) if seed is None else seed
        batches[name] = with_encoder_counts(
            sample_scenarios(dist, n, seed=seeds[name], base=base), spec.encoder_counts)
    # [issue 23] the drive-train effects the batches need (friction, current limit, ...)
    drive = (check_effects(sum((effects_of(b) for b in batches.values()), ()))
             if spec.drive_train == FROM_SCENARIOS else tuple(spec.drive_train))
    noise = (any(has_noise(b) for b in batches.values())
             if spec.noise == FROM_SCENARIOS else bool(spec.noise))
    dtype = jnp.float64 if spec.dtype == "float64" else jnp.float32
    runs = {}
    for s, name in names.items():
        overrides = gains_overrides(spec.gains, s, specs + list(names.values()), label=name)
        spline, cap = schedule_options(spec.gains, s, label=name)
        if spec.schedule != FROM_FILE:
            spline = spec.schedule
        if spec.nominal_cap != FROM_FILE:
            cap = spec.nominal_cap
        configs = {grid: grid_config(spec, s, dt, drive, noise, cap)
                   for grid, dt in spec.grids}
        configs = {grid: c.replace(dynamics=study_dynamics(spec.dynamics, n_links,
                                                           largest * c.n_steps))
                   for grid, c in configs.items()}
        first = next(iter(configs.values()))
        template = paper_params(first, dtype=dtype, gains=overrides, p0_seed=spec.p0_seed,
                                scenario=base if base is not None else paper_scenario(),
                                **plant.kwargs)
        if spline is not None:
            template = template._replace(kp=tree_astype(spline, dtype))
        gains = paper_gains(s, robot, plant.kwargs.get("motors"), **overrides)
        runs[name] = Run(spec=s, configs=configs, template=template, overrides=overrides,
                         gains=gains)
    return Study(spec=spec, plant=plant, dist=dist, seeds=seeds, base=base,
                 batches=batches, dtype=dtype, drive=drive, noise=noise, runs=runs)


__all__ = ["AUTO", "FROM_FILE", "FROM_SCENARIOS", "Plant", "Run", "Study", "StudySpec",
           "build", "grid_config", "load_plant", "sampled_config", "study_dynamics",
           "with_encoder_counts"]
