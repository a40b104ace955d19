"""The physical limit of a scenario: the open-loop optimal-control lower bound on Cf.

Problem, for one deterministic scenario (no measurement noise)::

    Cf* = min over v(t)   int_0^T ||Xd(t) - X(q(t))|| dt
          subject to      the scenario's true plant (:func:`jaxvcs.sim.prepare.true_plant`:
                          rigid body and motors (10), (12), disturbance phi(t)),
                          the paper's start (at rest at q0 + offset, Ia = 0),
                          |v_i(t)| <= v_max_i.

In any task space (docs/task_spaces.md): X~ = Xd - X is the position error (m) of the
paper's ``position`` task, that of the plane's two coordinates (m) for a ``planar`` one,
and (p_d - p m, log(R_d R^T) rad) for a ``pose`` task
(:func:`jaxvcs.model.task_space.task_error_sf`, the closed loop's running cost).

The drive train (:mod:`jaxvcs.model.drive_train`: friction, current limit, cogging,
heating) is not in this plant: :func:`solve_bound` refuses a scenario or config with it
(:func:`check_modelled`) rather than bound the ideal motor instead.

Any controller, run on the same scenario, produces one admissible voltage signal (its
applied, saturated voltage), so its Cf is at least Cf*: the minimum bounds what *any*
gains of *any* controller can reach. What this module computes is the best signal found
on a time grid (an upper estimate of the continuous minimum); the refinement check of
:func:`refinement_check` (knot spacing and step halved) says how far the grid is from it.

Discretization: RK4 with the step ``dt`` of the closed loop (Cf integrated as a state, as
in the closed loop), the voltage held over each step (zero-order hold). The disturbance
is sampled at each step's midpoint, as the closed loop does.

Method: *stabilized single shooting* with L-BFGS (:func:`lbfgs`), float64, and a smoothing
continuation. The applied voltage of step k is

    v_k = soft_clip(u_j(k) + f(x_k, t_k), v_max)     (:func:`soft_clip`),
    f(x, t) = Kr J(q)^+ (Xd_dot(t) + k_fb X~(t)) + phi(t)     (the true Kr, J and phi),

with the decision variables u held over ``knot_dt`` (5 ms: 5 steps) and f the exact-model
voltage whose back-emf drives the joints at J^+ (Xd_dot + k_fb X~), the known disturbance
cancelled (J and Xd_dot the task's: for the pose [J_v; J_r(e)^-1 J_w] and (p_d_dot,
J_l(e)^-1 omega_d), so that dX~/dt = Xd_dot - J qdot; J^+ the exact pseudo-inverse in the
position space, J^-1 or the controllers' damped least squares in the others), sampled
at the step's start (adding the resistive drop R Ia made the start better, 0.0131
against 0.0165 m s, but the optimization slower: 0.00996 against 0.00985 after 500
iterations on a 0.5 s horizon). Why this form:

* soft_clip (identity up to 0.75 v_max, a tanh beyond) maps every real w onto
  (-v_max, v_max): the box |v| <= v_max holds by construction and an unconstrained quasi-Newton method applies (no projection);
* for any admissible signal there is a u that gives it (u = soft_clip^-1(v) - f
  along its own trajectory), so the feedback changes the *conditioning*, not the
  problem: with f = 0 (plain single shooting) a voltage early on moves the whole later
  trajectory, the Hessian spans many orders of magnitude, and projected Adam and
  box-constrained L-BFGS-B stall far above the optimum (0.0159 and 0.0113 against
  0.0098 m s on the paper's case); with f, a change of u is corrected by the feedback
  within ~1/k_fb s, as multiple shooting achieves with its continuity constraints, but
  without an NLP solver (IPOPT is not a dependency);
* u = 0 is itself a controller, exact-model task-space voltage control, Cf ~0.02 m s
  on the paper's case: the optimizer starts from a good, admissible signal;
* ||X~|| is not differentiable at X~ = 0, where the optimum lives after the transient:
  the running cost is smoothed to sqrt(||X~||^2 + eps^2) - eps (<= ||X~||) and eps is
  stepped down (1e-3 ... 1e-7 m), each stage warm-started from the last; the reported Cf*
  is always the *exact* cost of the final signal, replayed through the plant.
"""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.control.controllers.common import jhat_inverse_apply_sf
from jaxvcs.core.errors import InputError
from jaxvcs.core.loop_seed import seeded
from jaxvcs.model.drive_train import effects_in_values, effects_of
from jaxvcs.sim.closed_loop import initial_state, true_plant
from jaxvcs.model.dynamics import inertials_sf, mass_matrix_and_bias_sf, rnea_sf
from jaxvcs.sim.integrators import SCHEMES
from jaxvcs.model.kinematics import (dh_table, jacobian_sf, joint_trig, origins_sf,
                                     rotations_sf)
from jaxvcs.model.motor import acceleration_solve_sf, current_rate_sf, motor_lists
from jaxvcs.model.task_space import resolve, space_of, task_space
from jaxvcs.sim.params import Config, Params
from jaxvcs.sim.plant import Flow
from jaxvcs.control.reference import desired_sf, disturbance_sf
from jaxvcs.model.scalar_form import as_scalar, from_list, from_sf, to_list, to_sf
from jaxvcs.model.smallmat import (mmul, mtrans, mtvec, scho_solve_spd, snorm, ssum, vadd,
                                   vscale)

HOLDS = ("zoh", "linear")
DEFAULT_SMOOTHING = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


# The open-loop plant's state: q, qd (n,), Ia (n,) A and the running cost cf, m s -- the
# loops' integrated plant state (jaxvcs.sim.plant.Flow; drive () here), one type, under
# the name this module has always given it.
PlantState = Flow


class OpenLoopTrajectory(NamedTuple):
    """Samples at the start of each step k = 0 .. n_steps - 1 and the end state.

    t (N,) s; q, qd, ia (N, n); x, xd (N, m): the task's natural coordinates of the tip and
    of the desired path (:func:`jaxvcs.model.task_space.task_point_sf`: position (N, 3) m,
    planar (N, 2) m, pose (N, 6): position m and rotation vector rad); err (N,) ||X~||
    (m; the pose's mixes m and rad, as its Cf); v (N, n) applied V; cf (N,) running cost
    at t_k; cf_final: Cf at the horizon (m s); final: PlantState.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    ia: jax.Array
    x: jax.Array
    xd: jax.Array
    err: jax.Array
    v: jax.Array
    cf: jax.Array
    cf_final: jax.Array
    final: PlantState


def running_cost(err_vec, eps=0.0):
    """||X~|| (eps = 0, zero gradient at 0) or its smoothing sqrt(||X~||^2 + eps^2) - eps
    (m; the pose's X~ mixes m and rad, eps then smooths both alike).

    err_vec: X~ of any task space, an (m,) array or an m-list (scalar form)."""
    terms = (list(err_vec) if isinstance(err_vec, list)
             else [err_vec[i] for i in range(jnp.shape(err_vec)[0])])
    if isinstance(eps, (int, float)) and eps == 0:
        return snorm(terms)
    return jnp.sqrt(ssum([e * e for e in terms]) + eps * eps) - eps


class _Plant(NamedTuple):
    """What the plant's right-hand side needs that does not depend on the state."""

    joint_types: tuple
    table: list
    inertials: list
    gravity: list
    motors: dict
    dynamics: str = "auto"   # the traced form of the rigid body (Config.dynamics; static)


def _plant(params: Params, dynamics: str = "auto") -> _Plant:
    robot, motors = true_plant(params)
    return _Plant(joint_types=robot.joint_types, table=dh_table(robot),
                  inertials=inertials_sf(robot), gravity=to_list(robot.gravity),
                  motors=motor_lists(motors), dynamics=dynamics)


def _frames(plant: _Plant, q: list):
    trig = joint_trig(plant.joint_types, plant.table, q)
    rots = rotations_sf(plant.table, trig)
    return rots, origins_sf(plant.table, trig, rots)


def _task_error(space: str, rots: list, origins: list, xd: list) -> list:
    """X~ of the tip against xd (scalar form): the position's as it always was, the other
    spaces' by :func:`jaxvcs.model.task_space.task_error_sf` (the closed loop's X~)."""
    return resolve(space).error_sf(rots[-1], origins[-1], xd)


def _rhs(plant: _Plant, task, x: PlantState, t, v: list, phi: list, eps):
    """d/dt of the plant state (scalar form: lists of scalars), the closed loop's
    equations: (10) solved for qdd with the true robot and motors, (12) for dIa/dt; the
    cost rate is ||X~|| of the task's space (smoothed by eps)."""
    rots, origins = _frames(plant, x.q)
    jt, m = plant.joint_types, plant.motors
    d, bias = mass_matrix_and_bias_sf(jt, plant.inertials, rots, origins, x.qd,
                                      plant.gravity, plant.dynamics)
    qdd = acceleration_solve_sf(m, d, x.ia, x.qd, bias)
    xd, _ = desired_sf(task, t)
    return PlantState(q=list(x.qd), qd=qdd, ia=current_rate_sf(m, x.ia, x.qd, v, phi),
                      cf=running_cost(_task_error(space_of(task), rots, origins, xd), eps))


def plant_derivatives(params: Params, x: PlantState, t, v, phi, eps=0.0,
                      dynamics: str = "auto") -> PlantState:
    """d/dt of the open-loop plant state (arrays) of the scenario's true plant under the
    applied voltage v (n,) V and the disturbance phi (n,) V; eps smooths the cost rate;
    dynamics: the traced form of the rigid body (Config.dynamics; static)."""
    xs = to_sf(x)
    dx = _rhs(_plant(params, dynamics), params.task, xs, t, to_list(jnp.asarray(v)),
              to_list(jnp.asarray(phi)), eps)
    dtype = jnp.result_type(x.cf)
    return from_sf(dx, dtype)


def _start(params: Params, config: Config) -> PlantState:
    s = initial_state(params, config.replace(controller="none"))
    return PlantState(q=to_list(s.q), qd=to_list(s.qd), ia=to_list(s.ia), cf=s.cf)


def _plant_step(plant, params, config, x, t, v_of_stage, eps):
    """One RK4 step; v_of_stage(c) gives the voltage list at t + c dt (c in [0, 1])."""
    sc = params.scenario
    phi = disturbance_sf(sc.dist_amp, sc.dist_onset, t + 0.5 * config.dt, len(x.q))

    def f(xx, tt):
        return _rhs(plant, params.task, xx, tt, v_of_stage((tt - t) / config.dt), phi,
                    eps), ()
    return SCHEMES["rk4"](f, x, t, config.dt)[0]


class _Sample(NamedTuple):
    """The task at a step's start (scalar form, m the space's dimension): x, xd (m,) the
    natural coordinates of the tip and the path (the record's); err (m,) X~; xd_dot (m,)
    the desired task rate and jac (m x n) the true task Jacobian, with dX~/dt =
    xd_dot - jac qdot (the pose: (p_d_dot, J_l(e)^-1 omega_d) and [J_v; J_r(e)^-1 J_w],
    :func:`jaxvcs.model.task_space.task_terms_sf`)."""

    x: list
    xd: list
    err: list
    xd_dot: list
    jac: list


def _sample(plant, params, x, t) -> _Sample:
    """The :class:`_Sample` of the true robot at the plant state x and time t."""
    rots, origins = _frames(plant, x.q)
    xd, xd_dot = desired_sf(params.task, t)
    jac = jacobian_sf(plant.joint_types, rots, origins)
    space = task_space(params.task)
    # the true robot is the only one here: it is the "nominal" of the terms too (a
    # position's terms are its kinematics, x_dot unused)
    terms = space.terms_sf(plant.joint_types, rots, rots, origins[-1], jac, jac, None, x.qd,
                           xd, xd_dot)
    return _Sample(x=space.point_sf(rots[-1], origins[-1]), xd=xd,
                   err=_task_error(space, rots, origins, xd), xd_dot=terms.xd_dot,
                   jac=terms.j_true)


def _row(x: PlantState, t, s: _Sample, v, dtype):
    arr = lambda a: from_list(a, dtype)
    xd = [as_scalar(c, dtype) for c in s.xd]
    return (t, arr(x.q), arr(x.qd), arr(x.ia), arr(s.x), arr(xd),
            as_scalar(running_cost(s.err), dtype), arr(v), x.cf)


def _trajectory(final: PlantState, out, dtype) -> OpenLoopTrajectory:
    fin = from_sf(final, dtype)
    return OpenLoopTrajectory(*out, cf_final=final.cf, final=fin)


def simulate_open_loop(params: Params, config: Config, voltages, hold: str = "zoh",
                       eps=0.0) -> OpenLoopTrajectory:
    """The scenario's true plant driven by a given voltage signal (traceable).

    Args:
      voltages: (n_steps, n) applied voltages, V, sample k at t_k = k dt. They are used
        as given (clip them yourself if they may exceed v_max).
      hold: ``zoh`` holds v_k over [t_k, t_k+1); ``linear`` interpolates between v_k and
        v_k+1 (the last sample held), the hold that reproduces a closed-loop rollout from
        its samples to O(dt^2).
      eps: smoothing of the running cost (0: the exact ||X~||).

    Any task space (docs/task_spaces.md): the running cost is ||X~|| of the task's space,
    x and xd are recorded in its natural coordinates (:class:`OpenLoopTrajectory`).
    """
    if hold not in HOLDS:
        raise ValueError(f"hold = {hold!r}: must be one of {HOLDS}")
    plant = _plant(params, config.dynamics)
    x0 = _start(params, config)
    dtype = x0.cf.dtype
    v = jnp.asarray(voltages, dtype)
    n_steps, n = config.n_steps, len(x0.q)
    if v.shape != (n_steps, n):
        raise ValueError(f"voltages have shape {v.shape}: expected (n_steps, n) = "
                         f"({n_steps}, {n}) for horizon {config.horizon} s, dt {config.dt} s")
    v_next = jnp.concatenate([v[1:], v[-1:]])

    def body(x, k):
        t = k.astype(dtype) * config.dt
        vk, vn = to_list(v[k]), to_list(v_next[k])
        stage = (lambda c: vk) if hold == "zoh" else \
            (lambda c: [a + c * (b - a) for a, b in zip(vk, vn)])
        out = _row(x, t, _sample(plant, params, x, t), vk, dtype)
        return _plant_step(plant, params, config, x, t, stage, eps), out

    final, out = jax.lax.scan(body, x0, jnp.arange(n_steps))
    return _trajectory(final, out, dtype)


# ----------------------------------------------------------------------------- the bound

def _knot_steps(config: Config, knot_dt: float) -> int:
    ratio = knot_dt / config.dt
    if not (ratio >= 1 and abs(ratio - round(ratio)) < 1e-6 * ratio):
        raise ValueError(f"knot_dt = {knot_dt} s: must be a whole multiple (>= 1) of the "
                         f"step dt = {config.dt} s")
    return int(round(ratio))


def soft_clip(w, v_max, knee: float = 0.75):
    """w itself for |w| <= knee v_max, above it a tanh that approaches v_max: onto
    (-v_max, v_max), C1, and exact in the interior (a plain v_max tanh(w / v_max)
    distorts a steady 8 V by 1.3 %, a steady tracking error the knots must undo)."""
    a = knee * v_max
    s = jnp.abs(w)
    over = a + (v_max - a) * jnp.tanh((s - a) / (v_max - a))
    return jnp.where(s <= a, w, jnp.sign(w) * over)


def n_knots(config: Config, knot_dt: float) -> int:
    """Number of voltage knots on the horizon (the last one may be shorter)."""
    return -(-config.n_steps // _knot_steps(config, knot_dt))


def policy_rollout(u, params: Params, config: Config, knot_dt: float,
                   feedback_gain=50.0, eps=0.0, resistive_from=None) -> OpenLoopTrajectory:
    """The plant under v_k = soft_clip(u_j(k) + f(x_k, t_k), v_max) (module docs).

    u: (n_knots, n) knot values, V. Traceable; the applied voltages are in ``.v``.
    resistive_from: from this time on (s; None: never) f also supplies R Ia_load, the
    resistive drop of the current that holds the bias forces at the present state,
    Ia_load = (r (C qd + G) + Bm r^-1 qd) / Km, so that u = 0 tracks without a steady
    error after the transient (the vertical joint's gravity load needs a standing
    current). (Cancelling R Ia itself instead removes the electrical damping: measured,
    the tail then oscillates, Cf* 0.0138 against 0.0104 m s.)
    """
    plant = _plant(params, config.dynamics)
    x0 = _start(params, config)
    dtype = x0.cf.dtype
    ks = _knot_steps(config, knot_dt)
    u = jnp.asarray(u, dtype)
    # the start depends on u as every later state does (jaxvcs.core.loop_seed): the
    # gradient's JVP then transforms the step once
    x0 = seeded(x0, u)
    vmax = plant.motors["v_max"]
    kr = plant.motors["kr"]

    sc = params.scenario
    position = space_of(params.task) == "position"

    def body(x, k):
        t = k.astype(dtype) * config.dt
        s = _sample(plant, params, x, t)
        w = vadd(s.xd_dot, vscale(feedback_gain, s.err))
        if position:
            # J^+ w = J^T (J J^T)^-1 w: J^-1 w for a square Jacobian (SCARA)
            qd_ref = mtvec(s.jac, scho_solve_spd(mmul(s.jac, mtrans(s.jac)), w))
        else:
            # m != 3 task coordinates: J^-1 w (n = m), else the controllers' damped least
            # squares J^T (J J^T + rho^2 I)^-1 w (the damping only conditions u, any f
            # leaves the set of reachable signals as it is)
            qd_ref = jhat_inverse_apply_sf(s.jac, w)
        phi = disturbance_sf(sc.dist_amp, sc.dist_onset, t + 0.5 * config.dt, len(x.q))
        uk = u[k // ks]
        if resistive_from is None:
            load = [0.0] * len(x.q)
        else:
            m = plant.motors
            rots, origins = _frames(plant, x.q)
            bias = rnea_sf(plant.joint_types, plant.inertials, rots, origins, x.qd,
                           [0.0] * len(x.q), plant.gravity, plant.dynamics)
            on = (t >= resistive_from).astype(dtype)
            load = [on * m["R"][i] * (m["r"][i] * bias[i] + m["bm_r"][i] * x.qd[i])
                    / m["Km"][i] for i in range(len(x.q))]
        vk = [soft_clip(uk[i] + kr[i] * qd_ref[i] + phi[i] + load[i], vm)
              for i, vm in enumerate(vmax)]
        out = _row(x, t, s, vk, dtype)
        return _plant_step(plant, params, config, x, t, lambda c: vk, eps), out

    final, out = jax.lax.scan(body, x0, jnp.arange(config.n_steps))
    return _trajectory(final, out, dtype)


def lbfgs(fg: Callable, x0: np.ndarray, iterations: int, memory_size: int = 20,
          tol: float = 1e-7, callback: Callable | None = None) -> np.ndarray:
    """Minimize with L-BFGS (two-loop recursion, backtracking Armijo line search).

    fg(x) -> (value, gradient) on flat float64 vectors. Stops after ``iterations``, when
    the value changed by less than tol (relative) over 10 iterations, or when no step
    along the search direction decreases it. callback(iteration, value) after each.
    """
    x = np.asarray(x0, float).copy()
    f, g = fg(x)
    s_list, y_list, values = [], [], [f]
    for it in range(iterations):
        q = g.copy()
        alphas = []
        for s, y in zip(reversed(s_list), reversed(y_list)):
            a = (s @ q) / (y @ s)
            alphas.append(a)
            q -= a * y
        if s_list:
            q *= (s_list[-1] @ y_list[-1]) / (y_list[-1] @ y_list[-1])
        else:
            q *= 1e-2 / max(np.linalg.norm(g), 1e-300)   # a small first step
        for (s, y), a in zip(zip(s_list, y_list), reversed(alphas)):
            q += s * (a - (y @ q) / (y @ s))
        d = -q
        slope = g @ d
        if not slope < 0:                 # not a descent direction: restart the memory
            s_list, y_list = [], []
            d, slope = -g * 1e-2 / max(np.linalg.norm(g), 1e-300), -1e-2 * np.linalg.norm(g)
        step, accepted = 1.0, False
        for _ in range(30):
            x_new = x + step * d
            f_new, g_new = fg(x_new)
            if math.isfinite(f_new) and f_new <= f + 1e-4 * step * slope:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        s, y = x_new - x, g_new - g
        if s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            s_list.append(s)
            y_list.append(y)
            if len(s_list) > memory_size:
                s_list.pop(0)
                y_list.pop(0)
        x, f, g = x_new, f_new, g_new
        values.append(f)
        if callback is not None:
            callback(it + 1, f)
        if len(values) > 10 and abs(values[-11] - values[-1]) <= tol * abs(values[-1]):
            break
    return x


class BoundResult(NamedTuple):
    """What :func:`solve_bound` returns (NumPy / host values).

    cf: Cf* of the best signal, exact cost (replayed with zero-order hold), m s.
    cf_policy: the same from the optimizer's own rollout (equal to rounding).
    cf_first, first_window: Cf* accumulated over [0, first_window] s (where it is spent).
    u: (n_knots, n) knot values; v: (n_steps, n) applied voltages, V; t: (n_steps,) s.
    err: (n_steps,) ||X~|| at t_k (m; m and rad for a pose). saturated_fraction: share
    of (step, motor) samples with |v| >= 0.99 v_max. start_cf: Cf of u = 0 (the
    exact-model controller).
    history: one dict per iteration (stage, eps, loss, cf). iterations, wall_s.
    dt, knot_dt, horizon, feedback_gain: the grid and the parameterization.
    window, window_cf: the optimized window [0, window] and the optimum on it, m s
    (window = horizon when the whole horizon was optimized).
    """

    cf: float
    cf_policy: float
    cf_first: float
    first_window: float
    u: np.ndarray
    v: np.ndarray
    t: np.ndarray
    err: np.ndarray
    saturated_fraction: float
    start_cf: float
    history: list
    iterations: int
    wall_s: float
    dt: float
    knot_dt: float
    horizon: float
    feedback_gain: float
    resistive_from: float | None
    window: float
    window_cf: float


def bound_objective(params: Params, config: Config, knot_dt: float = 0.005,
                    feedback_gain: float = 50.0, scale: float = 0.01,
                    resistive_from=None) -> Callable:
    """``f(u, eps) -> Cf_eps(u) / scale``: the smoothed cost of the parameterized signal
    (not jitted; differentiable in u, the function the solver minimizes)."""
    def f(u, eps):
        return policy_rollout(u, params, config, knot_dt, feedback_gain, eps,
                              resistive_from).cf_final / scale
    return f


DRIVE_TRAIN_REFUSAL = ("the optimal-control bound does not model the drive train (friction, "
                       "current limit, cogging, heating): its open-loop plant is the paper's "
                       "ideal motor")


def check_modelled(params: Params, config: Config) -> None:
    """InputError if the scenario or config asks for what the open-loop plant does not
    model: a drive-train effect (Config.drive_train, the scenario's own effects, or
    drive-train values that are not inert: jaxvcs.model.drive_train.effects_in_values).
    The bound would otherwise be that of the friction-free plant, silently."""
    effects = (tuple(config.drive_train) or effects_of(params.scenario)
               or effects_in_values(params.scenario))
    if effects:
        raise InputError(f"{DRIVE_TRAIN_REFUSAL}, and this scenario has {list(effects)}; "
                         "drop those fields (or Config.drive_train) to bound the ideal "
                         "motor")


def solve_bound(params: Params, config: Config = Config(controller="none"), *,
                knot_dt: float = 0.005, feedback_gain: float = 50.0,
                smoothing: Sequence[float] = DEFAULT_SMOOTHING,
                iterations: int | Sequence[int] = 150, tol: float = 1e-7,
                u0=None, memory_size: int = 20, first_window: float = 0.5,
                window: float | None = 1.0, polish_iterations: int = 60,
                resistive_from: float | None = None,
                progress: Callable[[dict], None] | None = None) -> BoundResult:
    """Cf* of the scenario in ``params`` on the horizon and step of ``config``, in the
    task's space (position, planar or pose: the cost is ||X~|| of that space,
    docs/task_spaces.md).

    Args:
      params: the scenario (its true plant, disturbance, start; gains are not used).
      config: ``dt`` and ``horizon`` (the controller field only picks the default dt).
      knot_dt: spacing of the voltage knots, s (a whole multiple of dt).
      feedback_gain: k_fb of the stabilizing term, 1/s (a conditioning choice only).
      smoothing: the eps stages of the running cost, m, largest first.
      iterations: L-BFGS iterations per stage (an int or one per stage).
      tol: a stage ends early when the loss changed by less than tol (relative) over 10
        iterations.
      u0: (n_knots, n) start (default zeros: the exact-model controller); e.g. the
        result of a coarser grid, :func:`refine_knots`.
      window: when shorter than the horizon (and no u0 is given), the continuation runs
        on [0, window] only (the transient, where Cf* is spent: a full-horizon iteration
        costs horizon / window times more), then the signal, extended by the feedback
        alone (u = 0), is polished on the whole horizon with ``polish_iterations`` at the
        last eps; after the window the feedback also cancels R Ia (``resistive_from`` =
        window). ``window_cf`` (the optimum on [0, window]) bounds Cf* from below to the
        solver's accuracy, ``cf`` (an admissible signal's exact cost) from above.
      resistive_from: see :func:`policy_rollout` (set from ``window`` when it applies).
      progress: called with each history row.
    """
    check_modelled(params, config)
    if not jax.config.jax_enable_x64:
        raise ValueError("solve_bound needs float64 (the optimum tracks to ~1e-9 m): call "
                         "jax.config.update('jax_enable_x64', True) first")
    smoothing = tuple(float(e) for e in smoothing)
    if not smoothing or any(not (e > 0 and math.isfinite(e)) for e in smoothing):
        raise ValueError(f"smoothing = {smoothing}: need one or more eps > 0, m")
    iters = (iterations,) * len(smoothing) if isinstance(iterations, int) else tuple(iterations)
    if len(iters) != len(smoothing) or any(int(i) < 0 for i in iters):
        raise ValueError(f"iterations = {iterations}: an int >= 0 or one per smoothing stage")
    n = params.q0.shape[0]
    shape = (n_knots(config, knot_dt), n)
    head = None
    if window is not None and u0 is None and window < config.horizon - 0.5 * config.dt:
        head = solve_bound(params, config.replace(horizon=window), knot_dt=knot_dt,
                           feedback_gain=feedback_gain, smoothing=smoothing,
                           iterations=iterations, tol=tol, memory_size=memory_size,
                           first_window=first_window, window=None, progress=progress)
        u0 = np.zeros(shape)
        u0[:head.u.shape[0]] = head.u
        smoothing, iters = smoothing[-1:], (int(polish_iterations),)
        resistive_from = window
    u = jnp.zeros(shape) if u0 is None else jnp.asarray(u0, jnp.float64)
    if u.shape != shape:
        raise ValueError(f"u0 has shape {u.shape}: expected {shape} (n_knots, n)")
    # One compiled program (value and gradient) and the L-BFGS recursion on the host:
    # optax.lbfgs's zoom line search, jitted with it, traces the reverse-mode rollout
    # several times (measured: 300 s of compilation for a 0.5 s horizon, against
    # ~0.3 s per iteration).
    # Both programs take params as an argument, so that with the commands' compile cache
    # on (jaxvcs.jobs.compile_cache) a later run loads them instead of tracing them again
    # (the key names everything else they close over; a user's task class is not saved).
    from jaxvcs.jobs.compile_cache import first_call_reported
    key = (f"solve_bound|{config!r}|{float(knot_dt)!r}|{float(feedback_gain)!r}|"
           f"{resistive_from!r}|{jax.tree_util.tree_structure(params)}")
    vg_p = first_call_reported(
        lambda u, e, p: jax.value_and_grad(bound_objective(
            p, config, knot_dt, feedback_gain, resistive_from=resistive_from))(u, e),
        "the bound's value and gradient", key=key + "|value_and_grad", code=(params,))
    exact_p = first_call_reported(
        lambda u, p: policy_rollout(u, p, config, knot_dt, feedback_gain,
                                    resistive_from=resistive_from),
        "the bound's rollout", key=key + "|rollout", code=(params,))
    vg = lambda u, e: vg_p(u, e, params)
    exact = lambda u: exact_p(u, params)
    t0 = time.perf_counter()
    start_cf = float(exact(jnp.zeros(shape)).cf_final)
    history: list = [] if head is None else list(head.history)
    best_u, best_cf = u, float(exact(u).cf_final)
    for stage, (eps, n_it) in enumerate(zip(smoothing, iters)):
        e = jnp.asarray(eps)

        def fg(x):
            val, g = vg(jnp.asarray(x.reshape(shape)), e)
            return float(val), np.asarray(g, float).ravel()

        def show(it, value):
            row = dict(iteration=len(history) + 1, stage=stage + 1, eps=eps, loss=value,
                       seconds=time.perf_counter() - t0)
            history.append(row)
            if progress is not None:
                progress(row)
        x = lbfgs(fg, np.asarray(u, float).ravel(), int(n_it), memory_size=memory_size,
                  tol=tol, callback=show)
        u = jnp.asarray(x.reshape(shape))
        cf = float(exact(u).cf_final)
        if history:
            history[-1]["cf_exact"] = cf
        if cf < best_cf:
            best_u, best_cf = u, cf
    traj = exact(best_u)
    replay = simulate_open_loop(params, config, traj.v)
    vmax = np.asarray(params.motors.v_max)
    v = np.asarray(traj.v)
    k_first = min(int(round(first_window / config.dt)), config.n_steps - 1)
    return BoundResult(
        cf=float(replay.cf_final), cf_policy=float(traj.cf_final),
        cf_first=float(np.asarray(replay.cf)[k_first]) if first_window < config.horizon
        else float(replay.cf_final), first_window=first_window,
        u=np.asarray(best_u), v=v, t=np.asarray(traj.t), err=np.asarray(replay.err),
        saturated_fraction=float(np.mean(np.abs(v) >= 0.99 * vmax)), start_cf=start_cf,
        history=history, iterations=len(history), wall_s=time.perf_counter() - t0,
        dt=float(config.dt), knot_dt=float(knot_dt), horizon=float(config.horizon),
        feedback_gain=float(feedback_gain), resistive_from=resistive_from,
        window=float(config.horizon) if head is None else float(window),
        window_cf=float(replay.cf_final) if head is None else head.cf)


def refine_knots(u, factor: int = 2) -> np.ndarray:
    """Knot values on a grid ``factor`` times finer (each value repeated): the same signal
    up to the feedback's sampling, the warm start of a refinement."""
    return np.repeat(np.asarray(u), factor, axis=0)


def refinement_check(params: Params, config: Config, result: BoundResult, **kwargs) -> dict:
    """Solve again with the knot spacing and the step halved, warm-started from result.

    Returns dict(coarse, fine, change, relative_change, fine_result): Cf* on both grids.
    """
    fine_cfg = config.replace(dt=config.dt / 2)
    kwargs.setdefault("feedback_gain", result.feedback_gain)
    kwargs.setdefault("resistive_from", result.resistive_from)
    fine = solve_bound(params, fine_cfg, knot_dt=result.knot_dt / 2,
                       u0=refine_knots(result.u), **kwargs)
    change = fine.cf - result.cf
    return dict(coarse=dict(cf=result.cf, dt=result.dt, knot_dt=result.knot_dt),
                fine=dict(cf=fine.cf, dt=fine.dt, knot_dt=fine.knot_dt), change=change,
                relative_change=change / result.cf, fine_result=fine)


__all__ = ["BoundResult", "DEFAULT_SMOOTHING", "HOLDS", "OpenLoopTrajectory", "PlantState",
           "bound_objective", "lbfgs", "soft_clip", "n_knots", "plant_derivatives", "policy_rollout",
           "refine_knots", "refinement_check", "running_cost", "simulate_open_loop",
           "solve_bound"]
