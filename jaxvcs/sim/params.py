"""The pytrees of a closed-loop simulation: static Config, traced Params and State.

Rule: everything a study varies (gains, uncertainty scenario, initial state, tables) is
an array leaf of :class:`Params` and is traced, so a new value never recompiles and can
be vmapped or differentiated; everything structural (which controller, basis, number of
terms, step, horizon, integrator) lives in the frozen, hashable :class:`Config`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


from jaxvcs.control import controllers
from jaxvcs.core.errors import InputError
from jaxvcs.model.motor import Motors
from jaxvcs.model.robot import Robot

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

class _DefaultDt(Mapping):
    """{controller: default integration step, s}, read from the controller registry
    (each controller's ``default_dt``; experiments/convergence.py measured the built-in
    ones: legendre / none 1 ms, conventional 0.5 ms)."""

    def __getitem__(self, name):
        return controllers.get(name).default_dt

    def __iter__(self):
        return iter(controllers.names())

    def __len__(self):
        return len(controllers.names())


DEFAULT_DT = _DefaultDt()


# Default step of the exponential integrator (Config(integrator="etdrk4")), s: the
# largest step of 2, 3, 4, 5 ms at which Cf stays within 0.1 % of a converged RK4
# reference on the paper's Legendre / no-robust-term / adaptive-Jacobian cases and on
# 256 robustness scenarios with L down to 0.25 of Table 3 (worst 7.9e-4; 4 ms: 1.2e-3;
# experiments/stiff_step.py). The conventional controller's fast mode is not the
# motors' -R/L (its bound feeds dIa/dt back into v), so it keeps its RK4 step.
class _DefaultDtEtdrk4(_DefaultDt):
    """{controller: default step with Config(integrator="etdrk4"), s}: each controller's
    ``default_dt_etdrk4`` (3 ms for the Legendre-type ones; 0.5 ms for the conventional
    one, whose fast mode is not the motors' -R/L)."""

    def __getitem__(self, name):
        return controllers.get(name).default_dt_etdrk4


DEFAULT_DT_ETDRK4 = _DefaultDtEtdrk4()


# Divergence bounds (Config.divergence_error, m; Config.divergence_current, multiples of
# the true motor's stall current v_max / R). The paper's runs stay below 0.2 m and one
# stall current; a scenario past either bound is diverging (an RK4 step past its
# stability limit grows the current by 1e4 or more per step), and freezing it there,
# before anything overflows, keeps its gradients finite (jaxvcs.sim.freeze).
# Longest measurement delay of the sampled-data controller (Config.control_delay), in
# samples: the delay line is a tuple of that many readings traced into every step.
MAX_CONTROL_DELAY = 64

DIVERGENCE_ERROR = 10.0
DIVERGENCE_CURRENT = 100.0


def _positive_number(v) -> bool:
    return (not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
            and v > 0)


@dataclasses.dataclass(frozen=True)
class Config:
    """Static structure of a simulation.

    Attributes:
      controller: a name in the controller registry (:mod:`jaxvcs.control.controllers`):
        ``conventional`` (Sim 1), ``legendre`` (Sim 2; the basis is set by ``basis``),
        ``none`` (nominal part only, u_r = 0), ``adaptive_jacobian`` (Sim 3), one you
        registered, or a plug-in ``module:Class`` / ``FILE.py:Class``.
      basis: ``legendre`` | ``chebyshev`` | ``fourier`` for the bound estimate.
      n_terms: number of basis functions (psi_0 .. psi_{n_terms-1}).
      dt: integration step, s (None: DEFAULT_DT of the controller). horizon:
        simulated time, s (steps = horizon / dt).
      integrator: ``rk4`` (default), ``heun``, ``euler``, or ``etdrk4``: the
        exponential Runge-Kutta scheme that solves the motors' -R/L mode exactly, so
        its step is not capped by L/R (default step DEFAULT_DT_ETDRK4, 3 ms for the
        Legendre-type controllers; jaxvcs.sim.integrators.etdrk4). Cf is a state of it.
      ia_dot: how the conventional controller gets dIa/dt (a [choice], docs/model.md section 7):
        ``algebraic`` (default) the algebraic loop (dIa/dt depends on v, which depends
        on dIa/dt through eta) solved at every evaluation (``ia_dot_solver``),
        warm-started from the previous step's value: the
        continuous-time system, whose Cf converges as dt -> 0 (and matches the SciPy
        baseline); ``previous_step`` the value measured one step earlier (an
        alternative): a one-step delay, so Cf depends on dt to first order (0.85 % at
        dt = 2 ms, 0.2 % at 1 ms, measured by experiments/convergence.py).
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
        (a [choice], docs/model.md section 7): ``true_jacobian`` evaluates it with the true J at the current
        q (default, favours the controller); ``triangle`` uses only what the
        controller knows, the conservative 2 ||Krhat Jhat^-1||.
      record: ``full`` returns the trajectory; ``summary`` only the scalar metrics.
      noise: static switch for measurement noise (the levels are traced, in Scenario).
      nominal_cap: None (the paper's controller) or a voltage cap, V: the feedback rate
        Kp X~ of the nominal term is scaled down (factor in [0, 1]) so that the nominal
        voltage Krhat Jhat^-1 (Xd_dot + a Kp X~) stays within the cap on every motor
        while the error is large (jaxvcs.control.schedules); a documented extension.
      transient_time, transient_integrator, transient_dt: a graded grid. With
        transient_time > 0 (s) the first transient_time seconds are integrated with
        transient_integrator at step transient_dt (s), the rest with integrator at dt;
        0 (default): one grid. For a controller whose fast dynamics are confined to the
        start (the conventional one: its dIa/dt loop's transients come with the
        saturated approach, and after about 0.5 s its error hardly grows; experiments/
        stiff_step.py --controller conventional --transient 0.5,rk4,5e-4), a short step
        there and etdrk4's long one after hold the accuracy of the short step
        throughout (``jaxvcs montecarlo --integrator auto`` does that for it). Both
        schemes are rk4 or etdrk4 (GRADED), both parts whole numbers of their steps;
        not with sampled-data control (one grid). Noise is drawn once per step.
      stage_carry: memory layout of the RK4 stage loop, a speed choice only (results
        equal to rounding): ``packed`` flat vectors (fast for one rollout), ``tree`` one
        buffer per state scalar (fast under vmap), ``auto`` (default) packed for
        :func:`~jaxvcs.sim.closed_loop.rollout` and tree in Monte-Carlo and tuning
        batches. Pass ``tree`` (or :func:`jaxvcs.sim.closed_loop.batched`) when you vmap
        a rollout yourself.
      control_period: 0 (default) continuous-time control, the paper's; N >= 1
        sampled-data control (:mod:`jaxvcs.sim.sampled`): the controller samples every N
        integration steps (period N dt, rate 1 / (N dt); ``jaxvcs.sim.sampled.period_steps``
        converts a rate in Hz) and its voltage is held in between.
      control_delay: measurement delay of the sampled-data controller, in samples
        (needs control_period >= 1).
      drive_train: the drive-train effects beyond the paper's ideal motor, a tuple from
        ``stribeck``, ``lugre`` (friction, one of the two), ``current_limit``,
        ``cogging``, ``thermal`` (:mod:`jaxvcs.model.drive_train`); their parameters are
        Scenario fields. () (default): the paper's motor. Continuous control only.
      divergence_error (m), divergence_current (multiples of the stall current
        v_max / R of the true motor): a step whose task error ||X~|| or any motor
        current |Ia| would go past these is not taken; the scenario freezes at its last
        state inside them and is flagged failed (:mod:`jaxvcs.sim.freeze`). Far outside
        any tracking run (the defaults change no paper result), they catch an unstable
        integration or loop long before it overflows, so the frozen scenario's
        gradients stay finite.
    """

    controller: str = "legendre"
    basis: str = "legendre"
    n_terms: int = 11
    dt: float | None = None
    horizon: float = 6.0
    integrator: str = "rk4"
    ia_dot: str = "algebraic"
    ia_dot_iterations: int | None = None
    kinematic_bound: str = "true_jacobian"
    record: str = "full"
    noise: bool = False
    ia_dot_solver: str = "fixed_point"
    stage_carry: str = "auto"
    control_period: int = 0
    control_delay: int = 0
    divergence_error: float = DIVERGENCE_ERROR
    divergence_current: float = DIVERGENCE_CURRENT
    # [issue 14] saturation-aware nominal term (jaxvcs.sim.nominal_cap.nominal_rate_factor_sf)
    nominal_cap: float | None = None
    # graded grid: the first transient_time s with transient_integrator at transient_dt
    transient_time: float = 0.0
    transient_integrator: str = "rk4"
    transient_dt: float | None = None
    # [issue 23] drive-train effects (jaxvcs.model.drive_train.EFFECTS); (): the paper's motor
    drive_train: tuple = ()

    def __post_init__(self):
        try:
            ctrl = controllers.get(self.controller)
        except ValueError as e:
            raise InputError(f"Config.controller = {self.controller!r}: must be one of "
                             f"{controllers.names()} or a plug-in 'module:Class' / "
                             f"'FILE.py:Class' ({e})") from None
        if self.dt is None:
            object.__setattr__(self, "dt", ctrl.default_dt_etdrk4 if self.integrator == "etdrk4"
                               else ctrl.default_dt)
        if self.ia_dot_iterations is None and self.ia_dot_solver in DEFAULT_IA_DOT_ITERATIONS:
            object.__setattr__(self, "ia_dot_iterations",
                               DEFAULT_IA_DOT_ITERATIONS[self.ia_dot_solver])
        checks = [("ia_dot", self.ia_dot, IA_DOT_MODES),
                  ("ia_dot_solver", self.ia_dot_solver, IA_DOT_SOLVERS),
                  ("kinematic_bound", self.kinematic_bound, KINEMATIC_BOUNDS),
                  ("integrator", self.integrator, INTEGRATORS),
                  ("record", self.record, RECORDS),
                  ("stage_carry", self.stage_carry, STAGE_CARRIES)]
        for name, value, allowed in checks:
            if value not in allowed:
                raise InputError(f"Config.{name} = {value!r}: must be one of {allowed}")
        from jaxvcs.control.bases import BASES
        if self.basis not in BASES:
            raise InputError(f"Config.basis = {self.basis!r}: must be one of {sorted(BASES)}")
        for name, low in (("n_terms", 1), ("ia_dot_iterations", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise InputError(f"Config.{name} = {v!r}: must be an int >= {low}")
        for name in ("dt", "horizon"):
            if not _positive_number(getattr(self, name)):
                raise InputError(f"Config.{name} = {getattr(self, name)!r}: must be a finite "
                                 "number > 0 (s)")
        for name in ("divergence_error", "divergence_current"):
            if not _positive_number(getattr(self, name)):
                raise InputError(f"Config.{name} = {getattr(self, name)!r}: must be a finite "
                                 "number > 0")
        if self.nominal_cap is not None and not _positive_number(self.nominal_cap):
            raise InputError(f"Config.nominal_cap = {self.nominal_cap!r}: must be None or a "
                             "finite number > 0 (V)")
        if type(self.noise).__name__ not in ("bool", "bool_"):
            raise InputError(f"Config.noise = {self.noise!r}: must be True or False")
        object.__setattr__(self, "noise", bool(self.noise))
        for name in ("control_period", "control_delay"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"Config.{name} = {v!r}: must be an int >= 0")
        if self.control_delay and not self.control_period:
            raise InputError(f"Config.control_delay = {self.control_delay}: a measurement "
                             "delay needs sampled-data control (Config.control_period >= 1)")
        if self.control_delay > MAX_CONTROL_DELAY:
            raise InputError(f"Config.control_delay = {self.control_delay}: must be at most "
                             f"{MAX_CONTROL_DELAY} samples (the delay line is traced into "
                             "every step)")
        from jaxvcs.model.drive_train import check_effects
        object.__setattr__(self, "drive_train", check_effects(self.drive_train))
        refusal = sampled_data_refusal(self)
        if refusal:
            raise InputError(refusal)
        if self.transient_time == 0 and self.transient_dt is None:
            _whole_steps("horizon / dt", self.horizon, self.dt)
        else:
            self._check_transient()
        if self.control_period:
            n = self.n_steps
            if self.control_period > n:
                raise InputError(f"Config.control_period = {self.control_period} steps "
                                 f"({self.control_period * self.dt:g} s): the control period "
                                 f"must not be longer than the horizon ({self.horizon:g} s = "
                                 f"{n} steps of dt)")
            if self.control_delay * self.control_period >= n:
                raise InputError(f"Config.control_delay = {self.control_delay} samples "
                                 f"({self.control_delay * self.control_period * self.dt:g} "
                                 f"s): the measurement delay must be shorter than the horizon "
                                 f"({self.horizon:g} s)")

    def _check_transient(self):
        t = self.transient_time
        if isinstance(t, bool) or not _positive_number(t) or not t < self.horizon:
            raise InputError(f"Config.transient_time = {t!r}: must be a number of seconds "
                             f"> 0 and below the horizon ({self.horizon} s), or 0 for one "
                             "grid (then leave transient_dt None)")
        if not _positive_number(self.transient_dt):
            raise InputError(f"Config.transient_dt = {self.transient_dt!r}: must be a finite "
                             "number > 0 (s), the step of the first transient_time seconds")
        if self.transient_integrator not in INTEGRATORS:
            raise InputError(f"Config.transient_integrator = {self.transient_integrator!r}: "
                             f"must be one of {INTEGRATORS}")
        if self.transient_integrator not in GRADED or self.integrator not in GRADED:
            raise InputError(f"Config.transient_time with integrator {self.integrator!r} "
                             f"after transient_integrator {self.transient_integrator!r}: a "
                             f"graded grid runs {' and '.join(GRADED)} steps (one scan of "
                             "etdrk4's formulas, the motors' exact rate switched off for an "
                             "rk4 step); choose from those")
        _whole_steps("transient_time / transient_dt", t, self.transient_dt)
        _whole_steps("(horizon - transient_time) / dt", self.horizon - t, self.dt)

    @property
    def n_steps(self) -> int:
        """Integration steps of a rollout (both parts of a graded grid)."""
        if not self.transient_time:
            return int(round(self.horizon / self.dt))
        return (int(round(self.transient_time / self.transient_dt))
                + int(round((self.horizon - self.transient_time) / self.dt)))

    @property
    def steps_of_dt(self) -> float:
        """The horizon in steps of dt (n_steps on one grid): what a count of steps
        weighted by their length (Stats.saturated_steps) is a fraction of."""
        if not self.transient_time:
            return self.n_steps
        return self.horizon / self.dt

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)


# the schemes a graded grid (Config.transient_time) can use: jaxvcs.sim.closed_loop.grid_step
GRADED = ("rk4", "etdrk4")


def sampled_data_refusal(config: "Config") -> str | None:
    """The one line saying what sampled-data control (``Config.control_period``,
    jaxvcs.sim.sampled) does not model among the other things ``config`` asks for, or
    None when they compose. The one place for that rule: ``Config`` raises it, and a
    command that maps options onto a Config (montecarlo, tune) can ask it first.

    Composes: every drive-train effect (``Config.drive_train``: friction, the current
    limit, cogging, heating are the plant's, carried and stepped between samples like
    q, qdot, Ia), noise, delays, encoder quantization, every task space. Refused: a
    graded grid (``Config.transient_time``), since a control period is a whole number
    of steps of one grid."""
    if not config.control_period:
        return None
    if config.transient_time:
        return ("Config.transient_time with sampled-data control (control_period): a "
                "control period is a whole number of steps of one grid; leave "
                "transient_time at 0")
    return None


def _whole_steps(what: str, span, dt):
    steps = span / dt
    if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
        raise InputError(f"Config.{what} = {steps}: must be a whole number of steps, at "
                         "least 1")


# One uncertainty scenario: sub-pytrees by concern (jaxvcs.sim.scenario), with today's
# flat names through one table (Scenario.from_flat, sc.<flat name>, _replace).
from jaxvcs.sim.scenario import Scenario  # noqa: E402  (re-exported here, as always)


class Params(NamedTuple):
    """Everything numeric of one closed-loop simulation.

    robot, motors: the nominal tables (the true plant is these modified by scenario).
    task: the desired path, any trajectory pytree with ``evaluate(t) -> (xd, xd_dot,
    xd_ddot)`` (:mod:`jaxvcs.control.reference`). gains: the controller's own gains pytree
    (``controllers.get(name).default_gains(robot, motors)``; e.g.
    :class:`~jaxvcs.control.controllers.LegendreGains`). scenario: as above. q0: (n,) nominal
    initial joint position (the plant starts at rest, Ia = 0). p0: (n_terms,) initial
    basis coefficients P(0) (read by the basis controllers only).
    kp: None (Kp(t) is the controller's own ``gains.kp``) or a schedule pytree with
    evaluate(t), 1/s (e.g. :class:`jaxvcs.control.schedules.MonotoneSpline`) that replaces it:
    issue 14's override, used by ``jaxvcs tune --schedule spline:M``. evaluate(t) is a
    scalar (Kp = k I) or an (m,) array, the diagonal of a per-task-axis Kp
    (``--schedule spline:M:axis``).
    """

    robot: Robot
    motors: Motors
    task: Any
    gains: Any
    scenario: Scenario
    q0: jax.Array
    p0: jax.Array
    kp: Any = None   # [issue 14] a Kp(t) schedule pytree replacing gains.kp; None: gains.kp


class Stats(NamedTuple):
    """Running metrics, accumulated at the start of every step."""

    v_cmd_peak: jax.Array     # max |commanded voltage| over time and motors, V
    v_peak: jax.Array         # max |applied voltage|, V
    saturated_steps: jax.Array  # steps with any motor saturated (in steps of Config.dt)
    err_peak: jax.Array       # max ||X~||, m
    det_min: jax.Array        # min |det J(q)| seen (n != 3: sqrt det(J J^T)), m^2
    failed: jax.Array         # 1.0 once the state went non-finite (then frozen), else 0.0
    fail_time: jax.Array      # time of the first non-finite step, s (inf if none)


class State(NamedTuple):
    """Closed-loop state at t_k.

    q, qd, ia: plant state Z = (q, qdot, Ia). ctrl: continuous controller state (e.g.
    the basis coefficients P). cf: running cost int ||X~|| dt, m s. ia_dot_meas: the last
    measured dIa/dt (for the ``previous_step`` choice), A/s. k: step index. sampled:
    what the sampled-data controller holds between its samples
    (:class:`jaxvcs.sim.sampled.Held`: the held command, the delay line of measurements);
    ``()`` for continuous control.
    """

    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    ctrl: Any
    cf: jax.Array
    ia_dot_meas: jax.Array
    k: jax.Array
    stats: Stats
    sampled: Any = ()
    drive: Any = ()   # [issue 23] jaxvcs.model.drive_train.DriveState; () when none is modelled


def tree_astype(tree, dtype):
    """Cast every floating leaf of a pytree to dtype (keys and ints untouched)."""
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    return jax.tree_util.tree_map(cast, tree)
