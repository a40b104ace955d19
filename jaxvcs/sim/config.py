"""The static structure of a simulation by concern: :class:`Config` and its parts.

A :class:`Config` (frozen, hashable: a static jit argument and part of compile-cache
keys) holds

* the law: ``controller`` and its options (``basis``, ``n_terms``, ``ia_dot``,
  ``ia_dot_iterations``, ``ia_dot_solver``, ``kinematic_bound``) and ``nominal_cap``;
* ``grid`` (:class:`Grid`): the time grid, step dt (s), horizon (s), integrator, the
  stage loop's memory layout and, optionally, a graded start (:class:`Graded`);
* ``sampling`` (:class:`Sampling`): sampled-data control, None for the paper's
  continuous-time control;
* ``guard`` (:class:`Guard`): the divergence bounds a step may not pass;
* ``record``, ``noise``, ``drive_train``: what a rollout returns, the measurement-noise
  switch, the drive-train effects beyond the paper's ideal motor;
* ``dynamics``: the form the rigid-body dynamics is traced in (unrolled scalars or
  link-stacked arrays; :data:`jaxvcs.model.dynamics.DYNAMICS_FORMS`).

Each part checks its own fields (one-line :class:`~jaxvcs.core.errors.InputError`, named
by the flat field as always); ``Config`` checks what spans parts (the controller's
default step, whole numbers of steps, the control period against the horizon).

Today's flat keywords keep working through one table, :data:`FLAT` (flat name -> field
path): ``Config(dt=3e-3, control_period=5)`` builds the parts, ``config.dt`` and
``config.control_period`` read them, ``config.replace(dt=...)`` writes them, and
``repr(config)`` / :meth:`Config.flat` print them in today's order, so a run's
fingerprint and its results file's ``config`` are unchanged. Fields added since
(:data:`LATER_FIELDS`: ``dynamics``) are printed after them only where they are not at
their default, so a Config that leaves them there keeps today's repr and results file.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

from jaxvcs.control import controllers
from jaxvcs.core.errors import InputError
from jaxvcs.core.flat_args import positional_as_named
from jaxvcs.model.dynamics import DYNAMICS_FORMS

IA_DOT_MODES = ("previous_step", "algebraic")
IA_DOT_SOLVERS = ("newton", "fixed_point", "direct")
# Iterations of each algebraic-loop solver when Config.ia_dot_iterations is None: from
# the cold start at t = 0 (dIa/dt = 0) Newton is exact to 1e-12 V after 6 steps on the
# paper's case; the plain fixed-point iteration contracts by ~0.7 there and 30 steps
# leave 1.5e-4 V, warm-started later on far less. Paper case, 6 s: Cf of 30 fixed-point
# iterations within 1.3e-9 of the converged loop, and as fast as 6 Newton steps within
# this machine's noise (experiments/ablations.py: 0.84x-1.2x over runs); the
# fixed point stays the default, as the reproduction was computed with it.
DEFAULT_IA_DOT_ITERATIONS = {"newton": 6, "fixed_point": 30, "direct": 6}
KINEMATIC_BOUNDS = ("true_jacobian", "triangle")
INTEGRATORS = ("rk4", "heun", "euler", "etdrk4")
RECORDS = ("full", "summary")
STAGE_CARRIES = ("auto", "packed", "tree")
# the schemes a graded grid (Grid.graded) can use: jaxvcs.sim.closed_loop.grid_step
GRADED = ("rk4", "etdrk4")

# Divergence bounds (Guard.error, m; Guard.current, multiples of the true motor's stall
# current v_max / R). The paper's runs stay below 0.2 m and one stall current; a
# scenario past either bound is diverging (an RK4 step past its stability limit grows
# the current by 1e4 or more per step), and freezing it there, before anything
# overflows, keeps its gradients finite (jaxvcs.sim.freeze).
DIVERGENCE_ERROR = 10.0
DIVERGENCE_CURRENT = 100.0
# Longest measurement delay of the sampled-data controller (Sampling.delay), in
# samples: the delay line is a tuple of that many readings traced into every step.
MAX_CONTROL_DELAY = 64


def _positive_number(v) -> bool:
    return (not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
            and v > 0)


def _one_of(name: str, value, allowed) -> None:
    if value not in allowed:
        raise InputError(f"Config.{name} = {value!r}: must be one of {allowed}")


def _whole_steps(what: str, span, dt):
    steps = span / dt
    if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
        raise InputError(f"Config.{what} = {steps}: must be a whole number of steps, at "
                         "least 1")


@dataclasses.dataclass(frozen=True)
class Graded:
    """A graded start of the time grid: the first ``time`` seconds are integrated with
    ``integrator`` at step ``dt`` (s), the rest of the horizon with the grid's own
    integrator and step. Both schemes are rk4 or etdrk4 (:data:`GRADED`: one scan of
    etdrk4's formulas, the motors' exact rate switched off for an rk4 step), both parts
    whole numbers of their steps (checked by the :class:`Grid` that holds it, which knows
    the horizon). Flat names: ``transient_time``, ``transient_integrator``,
    ``transient_dt``.

    For a controller whose fast dynamics are confined to the start (the conventional
    one: its dIa/dt loop's transients come with the saturated approach, and after about
    0.5 s its error hardly grows; experiments/stiff_step.py --controller conventional
    --transient 0.5,rk4,5e-4), a short step there and etdrk4's long one after hold the
    accuracy of the short step throughout (``jaxvcs montecarlo --integrator auto`` does
    that for it). Noise is drawn once per step.
    """

    time: float
    integrator: str
    dt: float

    def __post_init__(self):
        if not _positive_number(self.dt):
            raise InputError(f"Config.transient_dt = {self.dt!r}: must be a finite "
                             "number > 0 (s), the step of the first transient_time seconds")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"Config.transient_integrator = {self.integrator!r}: "
                             f"must be one of {INTEGRATORS}")


@dataclasses.dataclass(frozen=True)
class Grid:
    """The time grid of a rollout.

    Attributes:
      dt: integration step, s (None: the controller's default, resolved by
        :class:`Config`: ``default_dt``, or ``default_dt_etdrk4`` with etdrk4).
      horizon: simulated time, s (steps = horizon / dt).
      integrator: ``rk4`` (default), ``heun``, ``euler``, or ``etdrk4``: the
        exponential Runge-Kutta scheme that solves the motors' -R/L mode exactly, so its
        step is not capped by L/R (default step 3 ms for the Legendre-type controllers;
        jaxvcs.sim.integrators.etdrk4). Cf is a state of it.
      stage_carry: memory layout of the RK4 stage loop, a speed choice only (results
        equal to rounding): ``packed`` flat vectors (fast for one rollout), ``tree`` one
        buffer per state scalar (fast under vmap), ``auto`` (default) packed for
        :func:`~jaxvcs.sim.closed_loop.rollout` and tree in Monte-Carlo and tuning
        batches. Pass ``tree`` (or :func:`jaxvcs.sim.closed_loop.batched`) when you vmap
        a rollout yourself.
      graded: None (one grid, the default) or a :class:`Graded` start.
    """

    dt: float | None = None
    horizon: float = 6.0
    integrator: str = "rk4"
    stage_carry: str = "auto"
    graded: Graded | None = None

    def __post_init__(self):
        _one_of("integrator", self.integrator, INTEGRATORS)
        _one_of("stage_carry", self.stage_carry, STAGE_CARRIES)
        for name in ("dt", "horizon"):
            v = getattr(self, name)
            if not (name == "dt" and v is None) and not _positive_number(v):
                raise InputError(f"Config.{name} = {v!r}: must be a finite number > 0 (s)")
        if self.graded is not None and not isinstance(self.graded, Graded):
            raise TypeError(f"Grid.graded = {self.graded!r}: must be None or a Graded")
        if self.dt is None:     # the controller's default step: Config resolves it
            return
        if self.graded is None:
            _whole_steps("horizon / dt", self.horizon, self.dt)
            return
        g = self.graded
        t = g.time
        if isinstance(t, bool) or not _positive_number(t) or not t < self.horizon:
            raise InputError(f"Config.transient_time = {t!r}: must be a number of seconds "
                             f"> 0 and below the horizon ({self.horizon} s), or 0 for one "
                             "grid (then leave transient_dt None)")
        if g.integrator not in GRADED or self.integrator not in GRADED:
            raise InputError(f"Config.transient_time with integrator {self.integrator!r} "
                             f"after transient_integrator {g.integrator!r}: a "
                             f"graded grid runs {' and '.join(GRADED)} steps (one scan of "
                             "etdrk4's formulas, the motors' exact rate switched off for an "
                             "rk4 step); choose from those")
        _whole_steps("transient_time / transient_dt", t, g.dt)
        _whole_steps("(horizon - transient_time) / dt", self.horizon - t, self.dt)

    @property
    def n_steps(self) -> int:
        """Integration steps of a rollout (both parts of a graded grid)."""
        if self.graded is None:
            return int(round(self.horizon / self.dt))
        g = self.graded
        return int(round(g.time / g.dt)) + int(round((self.horizon - g.time) / self.dt))

    @property
    def steps_of_dt(self) -> float:
        """The horizon in steps of dt (n_steps on one grid): what a count of steps
        weighted by their length (Stats.saturated_steps) is a fraction of."""
        if self.graded is None:
            return self.n_steps
        return self.horizon / self.dt


@dataclasses.dataclass(frozen=True)
class Sampling:
    """Sampled-data control (:mod:`jaxvcs.sim.sampled`).

    Attributes:
      period: the controller samples every ``period`` integration steps (period
        period dt, rate 1 / (period dt); ``jaxvcs.sim.sampled.period_steps`` converts a
        rate in Hz) and its voltage is held in between; 0: continuous-time control (a
        Config stores None for it).
      delay: measurement delay, in samples (needs period >= 1; at most
        :data:`MAX_CONTROL_DELAY`).

    Flat names: ``control_period``, ``control_delay``.
    """

    period: int
    delay: int = 0

    def __post_init__(self):
        for name, v in (("control_period", self.period), ("control_delay", self.delay)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"Config.{name} = {v!r}: must be an int >= 0")
        if self.delay and not self.period:
            raise InputError(f"Config.control_delay = {self.delay}: a measurement "
                             "delay needs sampled-data control (Config.control_period >= 1)")
        if self.delay > MAX_CONTROL_DELAY:
            raise InputError(f"Config.control_delay = {self.delay}: must be at most "
                             f"{MAX_CONTROL_DELAY} samples (the delay line is traced into "
                             "every step)")


@dataclasses.dataclass(frozen=True)
class Guard:
    """The divergence guard (:mod:`jaxvcs.sim.freeze`): a step whose task error ||X~||
    would pass ``error`` (m) or any motor current |Ia| ``current`` (multiples of the
    stall current v_max / R of the true motor) is not taken; the scenario freezes at its
    last state inside them and is flagged failed. Far outside any tracking run (the
    defaults change no paper result), they catch an unstable integration or loop long
    before it overflows, so the frozen scenario's gradients stay finite. Flat names:
    ``divergence_error``, ``divergence_current``."""

    error: float = DIVERGENCE_ERROR
    current: float = DIVERGENCE_CURRENT

    def __post_init__(self):
        for name, v in (("divergence_error", self.error),
                        ("divergence_current", self.current)):
            if not _positive_number(v):
                raise InputError(f"Config.{name} = {v!r}: must be a finite number > 0")


# The parts held as one object each (the rest of Config's fields are plain values).
PARTS = {"grid": Grid, "sampling": Sampling, "guard": Guard}

# Flat name (today's Config(...) keywords, config.<flat>, config.replace, repr, results
# files) -> field path. Its order is today's field order, which repr(config) and
# Config.flat() keep (a run's fingerprint hashes the repr): do not reorder.
FLAT: dict[str, tuple] = {
    "controller": ("controller",), "basis": ("basis",), "n_terms": ("n_terms",),
    "dt": ("grid", "dt"), "horizon": ("grid", "horizon"),
    "integrator": ("grid", "integrator"),
    "ia_dot": ("ia_dot",), "ia_dot_iterations": ("ia_dot_iterations",),
    "kinematic_bound": ("kinematic_bound",), "record": ("record",), "noise": ("noise",),
    "ia_dot_solver": ("ia_dot_solver",), "stage_carry": ("grid", "stage_carry"),
    "control_period": ("sampling", "period"), "control_delay": ("sampling", "delay"),
    "divergence_error": ("guard", "error"), "divergence_current": ("guard", "current"),
    "nominal_cap": ("nominal_cap",),
    "transient_time": ("grid", "graded", "time"),
    "transient_integrator": ("grid", "graded", "integrator"),
    "transient_dt": ("grid", "graded", "dt"),
    "drive_train": ("drive_train",),
}
# the value a flat name reads where its part is None (one grid, continuous control), and
# a flat construction's default
FLAT_DEFAULTS = {
    "controller": "legendre", "basis": "legendre", "n_terms": 11, "dt": None,
    "horizon": 6.0, "integrator": "rk4", "ia_dot": "algebraic", "ia_dot_iterations": None,
    "kinematic_bound": "true_jacobian", "record": "full", "noise": False,
    "ia_dot_solver": "fixed_point", "stage_carry": "auto", "control_period": 0,
    "control_delay": 0, "divergence_error": DIVERGENCE_ERROR,
    "divergence_current": DIVERGENCE_CURRENT, "nominal_cap": None,
    "transient_time": 0.0, "transient_integrator": "rk4", "transient_dt": None,
    "drive_train": (),
}
# Top-level fields added after FLAT's 22 (keyword-only, read as config.<name>) -> default:
# repr(config) and Config.flat() print one only where it is not its default, so every
# Config that leaves it there keeps today's repr (a tuning run's fingerprint, a
# Monte-Carlo resume key) and results file; one set elsewhere is printed (a program key
# built from the repr, a persistent compile cache's, tells the forms apart).
LATER_FIELDS = {"dynamics": "auto"}


def _read(obj, name, skip=0):
    """The flat field name of obj: a Config, or (skip=1) the part holding it."""
    out = obj
    for p in FLAT[name][skip:]:
        out = getattr(out, p)
        if out is None:
            return FLAT_DEFAULTS[name]
    return out


@dataclasses.dataclass(frozen=True, init=False, repr=False)
class Config:
    """Static structure of a simulation, by concern (module docstring).

    ``Config(controller=..., grid=Grid(...), sampling=Sampling(...), guard=Guard(...),
    ...)``, or today's flat keywords (:data:`FLAT`: ``Config(dt=3e-3,
    integrator="etdrk4", control_period=5)``); flat names of a part given whole go on
    top of it (``Config(grid=g, dt=2e-3)`` is g with dt = 2 ms), so
    ``dataclasses.replace`` works as before. Positional values follow FLAT's order.
    ``config.<flat name>`` reads a field wherever it lives, ``config.replace(...)`` takes
    parts and flat names, equal Configs hash equal whichever way they were spelled.

    Attributes:
      controller: a name in the controller registry (:mod:`jaxvcs.control.controllers`):
        ``conventional`` (Sim 1), ``legendre`` (Sim 2; the basis is set by ``basis``),
        ``none`` (nominal part only, u_r = 0), ``adaptive_jacobian`` (Sim 3), one you
        registered, or a plug-in ``module:Class`` / ``FILE.py:Class``.
      basis: ``legendre`` | ``chebyshev`` | ``fourier`` for the bound estimate.
      n_terms: number of basis functions (psi_0 .. psi_{n_terms-1}).
      ia_dot: how the conventional controller gets dIa/dt (a [choice], docs/model.md
        section 7): ``algebraic`` (default) the algebraic loop (dIa/dt depends on v, which
        depends on dIa/dt through eta) solved at every evaluation (``ia_dot_solver``),
        warm-started from the previous step's value: the continuous-time system, whose Cf
        converges as dt -> 0 (and matches the SciPy baseline); ``previous_step`` the
        value measured one step earlier (an alternative): a one-step delay, so Cf
        depends on dt to first order (0.85 % at dt = 2 ms, 0.2 % at 1 ms, measured by
        experiments/convergence.py).
      ia_dot_solver: how ``algebraic`` solves the loop, a scalar equation eta = G(eta)
        for the conventional bound: ``fixed_point`` (default) or ``newton`` (G' by
        forward mode, a plain fixed-point step where 1 - G' is not safely positive;
        exact to rounding, about as fast), or ``direct``: Newton safeguarded by the
        fixed-point iteration's bracket, differentiated as the root (implicit function
        theorem), and a root also where the fixed-point iteration oscillates
        (jaxvcs.control.controllers.conventional.direct_eta).
      ia_dot_iterations: iterations of that solver (None: 30 fixed-point iterations,
        6 Newton or direct steps; DEFAULT_IA_DOT_ITERATIONS).
      kinematic_bound: the conventional bound's term ||Kr J^-1 - Krhat Jhat^-1||
        (a [choice], docs/model.md section 7): ``true_jacobian`` evaluates it with the
        true J at the current q (default, favours the controller); ``triangle`` uses
        only what the controller knows, the conservative 2 ||Krhat Jhat^-1||.
      nominal_cap: None (the paper's controller) or a voltage cap, V: the feedback rate
        Kp X~ of the nominal term is scaled down (factor in [0, 1]) so that the nominal
        voltage Krhat Jhat^-1 (Xd_dot + a Kp X~) stays within the cap on every motor
        while the error is large (jaxvcs.control.schedules); a documented extension.
      grid: the time grid (:class:`Grid`; flat ``dt``, ``horizon``, ``integrator``,
        ``stage_carry`` and, for a :class:`Graded` start, ``transient_time``,
        ``transient_integrator``, ``transient_dt``). A graded grid is not for
        sampled-data control (one grid).
      sampling: None (default) continuous-time control, the paper's; a
        :class:`Sampling` (flat ``control_period`` >= 1, ``control_delay``)
        sampled-data control.
      guard: the divergence bounds (:class:`Guard`; flat ``divergence_error`` m,
        ``divergence_current`` multiples of the stall current).
      record: ``full`` returns the trajectory; ``summary`` only the scalar metrics.
      noise: static switch for measurement noise (the levels are traced, in Scenario).
      drive_train: the drive-train effects beyond the paper's ideal motor, a tuple from
        ``stribeck``, ``lugre`` (friction, one of the two), ``current_limit``,
        ``cogging``, ``thermal`` (:mod:`jaxvcs.model.drive_train`); their parameters are
        Scenario fields. () (default): the paper's motor.
      dynamics: the form RNEA and the mass matrix are traced in (static structure, a
        speed choice only: the same results to rounding, 1e-12 relative):
        ``unrolled`` scalars link by link (fast to run, its program grows with the
        chain), ``stacked`` the link-stacked arrays (:mod:`jaxvcs.model.dynamics_arrays`:
        a program of about one size for any chain, faster to compile, slower to run),
        ``auto`` (default) stacked on chains of ``STACKED_FROM_LINKS`` (5) links or more,
        unrolled below (the SCARA's 4 links: unrolled). Where a program is compiled once
        and run a few times, compile dominates: single rollouts, ``jaxvcs.cost`` and its
        ``jax.jacfwd`` / ``jax.grad``, a short ``jaxvcs tune`` (at most
        ``jaxvcs.cli.tune_dynamics.SMALL_TUNE_STEPS`` gradient scenario-steps; a longer one
        writes ``unrolled`` into its Configs), the sensitivity in reverse mode (up to
        ``jaxvcs.studies.sensitivity.REVERSE_STACKED_STEPS``; in forward mode it takes
        the batch's rule) and the bound take auto's rule (measured on the Panda's pose task, 1.2 s, etdrk4 3 ms, f64, under
        multi-output fusion: XLA compile of forward / jacfwd / grad 8.0 / 20.5 / 21.9 s
        unrolled, 5.4 / 10.5 / 15.3 s stacked; the SCARA's 2.4 / 4.8 / 6.1 s). A batched
        Monte-Carlo kernel is run-time dominated (a B = 256 batch step runs 2.05x slower
        stacked), so the Monte-Carlo kernel (:mod:`jaxvcs.studies.montecarlo`) resolves
        ``auto`` to ``unrolled`` before tracing; an explicit ``stacked`` is honoured, and
        a study whose batches are small enough to be compile dominated sets it
        (:func:`jaxvcs.studies.spec.study_dynamics`: ``jaxvcs montecarlo --n 16`` on
        the Panda).
        Keyword only (not in :data:`FLAT`); printed by repr and :meth:`flat` only where
        it is not ``auto``.
    """

    controller: str = "legendre"
    basis: str = "legendre"
    n_terms: int = 11
    ia_dot: str = "algebraic"
    ia_dot_iterations: int | None = None
    ia_dot_solver: str = "fixed_point"
    kinematic_bound: str = "true_jacobian"
    # [issue 14] saturation-aware nominal term (jaxvcs.sim.nominal_cap.nominal_rate_factor_sf)
    nominal_cap: float | None = None
    grid: Grid = Grid()
    sampling: Sampling | None = None
    guard: Guard = Guard()
    record: str = "full"
    noise: bool = False
    # [issue 23] drive-train effects (jaxvcs.model.drive_train.EFFECTS); (): the paper's motor
    drive_train: tuple = ()
    # [issue 28] the dynamics' traced form (jaxvcs.model.dynamics.DYNAMICS_FORMS)
    dynamics: str = "auto"

    def __init__(self, *args, **kw):
        kw = positional_as_named("Config", FLAT, args, kw)
        unknown = sorted(set(kw) - set(FLAT) - set(PARTS) - set(LATER_FIELDS))
        if unknown:
            raise TypeError(f"Config() got unexpected keyword argument(s) {unknown}: known "
                            f"are the parts {list(PARTS)} and the flat names "
                            f"{list(FLAT) + list(LATER_FIELDS)}")
        # flat names of a part given whole go on top of it (as replace does): that part
        # is taken apart into its flat names
        opened = {FLAT[n][0] for n in kw if n in FLAT and FLAT[n][0] in PARTS
                  and FLAT[n][0] in kw}
        for part in opened:
            value = kw.pop(part)
            if not isinstance(value, (PARTS[part], type(None))):
                raise TypeError(f"Config.{part} = {value!r}: must be a {PARTS[part].__name__}")
            for n, path in FLAT.items():
                if path[0] == part and n not in kw:
                    kw[n] = FLAT_DEFAULTS[n] if value is None else _read(value, n, skip=1)

        def flat(name):
            return kw.get(name, FLAT_DEFAULTS[name])

        controller = flat("controller")
        try:
            ctrl = controllers.get(controller)
        except ValueError as e:
            raise InputError(f"Config.controller = {controller!r}: must be one of "
                             f"{controllers.names()} or a plug-in 'module:Class' / "
                             f"'FILE.py:Class' ({e})") from None
        law = {n: flat(n) for n in ("basis", "n_terms", "ia_dot", "ia_dot_iterations",
                                    "ia_dot_solver", "kinematic_bound", "nominal_cap")}
        _check_law(law)
        grid = kw["grid"] if "grid" in kw else _flat_grid(flat, ctrl)
        if not isinstance(grid, Grid):
            raise TypeError(f"Config.grid = {grid!r}: must be a Grid")
        if grid.dt is None:
            grid = dataclasses.replace(grid, dt=_default_dt(ctrl, grid.integrator))
        guard = kw["guard"] if "guard" in kw else Guard(flat("divergence_error"),
                                                        flat("divergence_current"))
        if not isinstance(guard, Guard):
            raise TypeError(f"Config.guard = {guard!r}: must be a Guard")
        _one_of("record", flat("record"), RECORDS)
        noise = flat("noise")
        if type(noise).__name__ not in ("bool", "bool_"):
            raise InputError(f"Config.noise = {noise!r}: must be True or False")
        sampling = kw["sampling"] if "sampling" in kw else Sampling(flat("control_period"),
                                                                    flat("control_delay"))
        if sampling is not None and not isinstance(sampling, Sampling):
            raise TypeError(f"Config.sampling = {sampling!r}: must be None or a Sampling")
        if sampling is not None and not sampling.period:
            sampling = None   # period 0: continuous-time control, stored one way
        dynamics = kw.get("dynamics", LATER_FIELDS["dynamics"])
        _one_of("dynamics", dynamics, DYNAMICS_FORMS)
        from jaxvcs.model.drive_train import check_effects
        values = dict(law, controller=controller, grid=grid, sampling=sampling, guard=guard,
                      record=flat("record"), noise=bool(noise),
                      drive_train=check_effects(flat("drive_train")), dynamics=dynamics)
        for name, value in values.items():
            object.__setattr__(self, name, value)
        self._check_parts_together()

    def _check_parts_together(self):
        """The rules that span parts: sampled-data control against the grid."""
        refusal = sampled_data_refusal(self)
        if refusal:
            raise InputError(refusal)
        if self.sampling is None:
            return
        n, period, delay = self.n_steps, self.sampling.period, self.sampling.delay
        if period > n:
            raise InputError(f"Config.control_period = {period} steps "
                             f"({period * self.dt:g} s): the control period "
                             f"must not be longer than the horizon ({self.horizon:g} s = "
                             f"{n} steps of dt)")
        if delay * period >= n:
            raise InputError(f"Config.control_delay = {delay} samples "
                             f"({delay * period * self.dt:g} "
                             f"s): the measurement delay must be shorter than the horizon "
                             f"({self.horizon:g} s)")

    @property
    def n_steps(self) -> int:
        """Integration steps of a rollout (both parts of a graded grid)."""
        return self.grid.n_steps

    @property
    def steps_of_dt(self) -> float:
        """The horizon in steps of dt (n_steps on one grid): what a count of steps
        weighted by their length (Stats.saturated_steps) is a fraction of."""
        return self.grid.steps_of_dt

    def flat(self) -> dict:
        """{flat name: value} of every field, in FLAT's order (today's field order), then
        those of :data:`LATER_FIELDS` not at their default: what a results file records
        as its ``config`` (and ``Config(**flat)`` builds again)."""
        out = {name: _read(self, name) for name in FLAT}
        for name, default in LATER_FIELDS.items():
            if getattr(self, name) != default:
                out[name] = getattr(self, name)
        return out

    def replace(self, **changes) -> "Config":
        """A copy with parts (``grid=Grid(...)``, ...) and / or fields (by flat name,
        ``dt=...``) replaced: flat names go on top of the parts (``dt=None`` asks for the
        controller's default step again). ``dataclasses.replace(config, ...)`` does the
        same."""
        return Config(**{**{f.name: getattr(self, f.name) for f in dataclasses.fields(self)},
                         **changes})

    def __repr__(self):
        return "Config(" + ", ".join(f"{k}={v!r}" for k, v in self.flat().items()) + ")"


def _flat_property(name):
    return property(lambda self: _read(self, name),
                    doc=f"Flat view of {'.'.join(FLAT[name])} (today's Config.{name}).")


for _name, _path in FLAT.items():
    if len(_path) > 1:
        setattr(Config, _name, _flat_property(_name))


def _check_law(law: dict) -> None:
    """The law's options, in place: ia_dot_iterations None -> its solver's default."""
    if law["ia_dot_iterations"] is None and law["ia_dot_solver"] in DEFAULT_IA_DOT_ITERATIONS:
        law["ia_dot_iterations"] = DEFAULT_IA_DOT_ITERATIONS[law["ia_dot_solver"]]
    for name, allowed in (("ia_dot", IA_DOT_MODES), ("ia_dot_solver", IA_DOT_SOLVERS),
                          ("kinematic_bound", KINEMATIC_BOUNDS)):
        _one_of(name, law[name], allowed)
    from jaxvcs.control.bases import BASES
    if law["basis"] not in BASES:
        raise InputError(f"Config.basis = {law['basis']!r}: must be one of {sorted(BASES)}")
    for name in ("n_terms", "ia_dot_iterations"):
        v = law[name]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(f"Config.{name} = {v!r}: must be an int >= 1")
    cap = law["nominal_cap"]
    if cap is not None and not _positive_number(cap):
        raise InputError(f"Config.nominal_cap = {cap!r}: must be None or a "
                         "finite number > 0 (V)")


def _default_dt(ctrl, integrator: str) -> float:
    """The controller's default step, s, for the integrator (etdrk4's is its own)."""
    return ctrl.default_dt_etdrk4 if integrator == "etdrk4" else ctrl.default_dt


def _flat_grid(flat, ctrl) -> Grid:
    """The Grid of flat keywords (flat(name) -> the value or its default), dt None
    resolved to the controller's default: no graded start where transient_time is 0 and
    transient_dt None (transient_integrator is then unused, as it always was)."""
    t, t_dt = flat("transient_time"), flat("transient_dt")
    graded = (None if t == 0 and t_dt is None
              else Graded(t, flat("transient_integrator"), t_dt))
    dt = flat("dt")
    return Grid(dt=_default_dt(ctrl, flat("integrator")) if dt is None else dt,
                horizon=flat("horizon"), integrator=flat("integrator"),
                stage_carry=flat("stage_carry"), graded=graded)


def sampled_data_refusal(config: "Config") -> str | None:
    """The one line saying what sampled-data control (``Config.sampling``,
    jaxvcs.sim.sampled) does not model among the other things ``config`` asks for, or
    None when they compose. The one place for that rule: ``Config`` raises it, and a
    command that maps options onto a Config (montecarlo, tune) can ask it first.

    Composes: every drive-train effect (``Config.drive_train``: friction, the current
    limit, cogging, heating are the plant's, carried and stepped between samples like
    q, qdot, Ia), noise, delays, encoder quantization, every task space. Refused: a
    graded grid (``Config.grid.graded``), since a control period is a whole number
    of steps of one grid."""
    if not config.control_period:
        return None
    if config.transient_time:
        return ("Config.transient_time with sampled-data control (control_period): a "
                "control period is a whole number of steps of one grid; leave "
                "transient_time at 0")
    return None


__all__ = ["Config", "FLAT", "FLAT_DEFAULTS", "GRADED", "Graded", "Grid", "Guard",
           "LATER_FIELDS", "PARTS", "Sampling", "sampled_data_refusal"]
