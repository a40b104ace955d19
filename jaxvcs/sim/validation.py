"""Check a simulation's inputs on concrete values, before anything is compiled.

Inside ``jax.jit`` the numbers are traced and cannot be checked, so the checks run here,
at construction time: :func:`validate` is called by :func:`jaxvcs.simulate`, by the
Monte-Carlo and tuning commands on their templates, and can be called by a user before
jitting their own function. Every error names the field, the value and the rule.

Rules: robot tables (shapes, masses, inertia tensors positive semi-definite and obeying
the triangle inequality, finite DH numbers); motors (R, L, Km, Kb, r, v_max > 0; Jm,
Bm >= 0); gains (> 0; the bounds of the conventional controller >= 0); scenario (scales
> 0; payload, onset, noise levels, encoder counts >= 0; counts > 0 only with
sampled-data control); initial state and P(0) of the right shapes; the
desired path inside the workspace and away from singular Jacobians (checked by inverse
kinematics along it); and the integration step under the stability limit of the
scheme for the electrical time constant L/R. A user's pieces (a plug-in controller's
init and law, the trajectory, the gains) are called once on concrete values at t = 0
and traced once (:mod:`jaxvcs.sim.pieces`): one line naming the piece (``file:Class``), the
field, what it got and what it needs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.task_space import check_joints, dimension, space_of, task_space
from jaxvcs.control import controllers
from jaxvcs.sim.params import Config, Params
from jaxvcs.sim.pieces import check_controller, check_gains_leaves, check_trajectory, piece_label
from jaxvcs.sim.stability import STABILITY_LIMIT
from jaxvcs.model.robot import MAX_LINKS, check_link_inertia

MIN_SINGULAR_VALUE = 1e-2   # smallest singular value of J allowed on the path, m/rad
PATH_SAMPLES = 61


def _concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _values(x):
    return np.asarray(x, dtype=float)


def _require(ok: bool, field: str, value, rule: str):
    if not ok:
        value = np.asarray(value)
        shown = value.tolist() if value.size <= 12 else f"array of shape {value.shape}"
        raise InputError(f"{field} = {shown}: {rule}")


def validate_robot(robot, prefix="robot"):
    nl = robot.n_links
    _require(nl <= MAX_LINKS, f"{prefix}.joint_types", f"{nl} joints",
             f"at most {MAX_LINKS} joints (the closed loop is unrolled per joint)")
    shapes = dict(dh=(nl, 4), mass=(nl,), com=(nl, 3), inertia=(nl, 3, 3), gravity=(3,))
    for name, shape in shapes.items():
        value = _values(getattr(robot, name))
        _require(value.shape == shape, f"{prefix}.{name}", f"shape {value.shape}",
                 f"must have shape {shape} for {nl} links")
        _require(bool(np.all(np.isfinite(value))), f"{prefix}.{name}", value, "must be finite")
    mass, inertia = _values(robot.mass), _values(robot.inertia)
    for i in range(nl):
        try:
            check_link_inertia(i, mass[i], inertia[i])
        except ValueError as e:
            raise InputError(f"{prefix}: {e}") from None


def validate_motors(motors, n: int, prefix="motors"):
    for name in motors._fields:
        value = _values(getattr(motors, name))
        _require(value.shape == (n,), f"{prefix}.{name}", f"shape {value.shape}",
                 f"must have shape ({n},), one entry per joint")
        positive = name in ("R", "L", "Km", "Kb", "r", "v_max")
        _require(bool(np.all(value > 0) if positive else np.all(value >= 0)),
                 f"{prefix}.{name}", value, "must be > 0" if positive else "must be >= 0")


def validate_gains(params: Params, config: Config):
    """The gains are numbers, then the controller's own rules for them
    (Controller.check), as InputError."""
    ctrl = controllers.get(config.controller)
    check_gains_leaves(params.gains, f"controller {piece_label(ctrl)}")
    try:
        ctrl.check(params, config)
    except ValueError as e:
        raise InputError(f"{e} (controller {config.controller!r})") from None


def validate_task(task, horizon: float):
    """The trajectory is a pytree with ``evaluate(t)`` giving finite (m,) values (m the
    task space's dimension) that traces under JAX (:func:`jaxvcs.sim.pieces.check_trajectory`)."""
    check_trajectory(task, horizon)


def scenario_shapes(name: str, n_links: int, n_dof: int) -> tuple:
    """The shapes a (single) Scenario field may have: key (2,); link_scale a scalar or
    (n_links,); q0_offset (n_dof,) or a scalar; every other field a scalar or one value
    per joint (n_dof,), broadcast."""
    if name == "key":
        return ((2,),)
    if name == "link_scale":
        return ((), (n_links,))
    return ((), (n_dof,))


def validate_scenario(sc, prefix="scenario", effects: tuple = (), n_links=None, n_dof=None):
    """Each field finite and in range; with n_links and n_dof, of a shape
    :func:`scenario_shapes` allows (a (5,) vector on a 3-joint arm is refused, not
    broadcast or cut)."""
    for name in sc._fields:
        if n_dof is not None:
            shape = np.shape(getattr(sc, name))
            allowed = scenario_shapes(name, n_links, n_dof)
            _require(shape in allowed, f"{prefix}.{name}", f"shape {shape}",
                     "must have shape " + " or ".join(map(str, allowed))
                     + f" (a scalar or one value per {'link' if name == 'link_scale' else 'joint'}"
                     f", for the robot's {n_links if name == 'link_scale' else n_dof})"
                     if name != "key" else "must have shape (2,) (PRNG key data)")
        if name == "key":
            continue
        value = _values(getattr(sc, name))
        _require(bool(np.all(np.isfinite(value))), f"{prefix}.{name}", value, "must be finite")
        if name.endswith("_scale"):
            _require(bool(np.all(value > 0)), f"{prefix}.{name}", value, "must be > 0")
        elif name in ("payload", "dist_onset", "encoder_counts") or name.startswith("noise_"):
            _require(bool(np.all(value >= 0)), f"{prefix}.{name}", value, "must be >= 0")
    from jaxvcs.model.drive_train import check_scenario
    check_scenario(sc, effects, prefix)


def validate_path(params: Params, config: Config):
    """Inverse kinematics of X~ = 0 along Xd(t), warm-started sample to sample from q0,
    in the task's space (its solver and Jacobian, jaxvcs.model.task_space): the path must
    be reachable and stay away from singular task Jacobians (smallest singular value above
    MIN_SINGULAR_VALUE)."""
    space = task_space(params.task)
    q = np.asarray(params.q0, float)
    # the forward kinematics run in the robot's precision: 1e-9 m is out of float32's reach
    eps = float(jnp.finfo(params.robot.dh.dtype).eps)
    for t in np.linspace(0.0, config.horizon, PATH_SAMPLES):
        x = np.asarray(params.task.evaluate(jnp.asarray(t))[0], float)
        _require(bool(np.all(np.isfinite(x))), "task", x, "the path must be finite")
        shown = f"Xd(t={t:.3f} s) = {x.round(4).tolist()} ({space.name} task)"
        try:   # the start's programs (TaskSpace.newton_functions), compiled once
            q = space.inverse_kinematics(params.robot, x, q,
                                         tol=max(1e-9, 50 * eps) * max(1.0, np.abs(x).max()))
        except ValueError:
            raise InputError(f"task: {shown} is outside the workspace (inverse kinematics "
                             "from the previous path point does not reach it); move or "
                             "shrink the path") from None
        _, jac = space.newton_functions(params.robot, x)
        smin = np.linalg.svd(np.asarray(jac(q)), compute_uv=False)[-1]
        if smin < MIN_SINGULAR_VALUE:
            raise InputError(f"task: {shown} passes near a singular Jacobian (smallest "
                             f"singular value {smin:.3g} < {MIN_SINGULAR_VALUE}); Assumption "
                             "2 requires the task Jacobian of full row rank (nonsingular "
                             "where n = m)")


def stable_step(params: Params, config: Config) -> float:
    """Largest stable step for the electrical mode of the true plant, s."""
    m, sc = params.motors, params.scenario
    # each motor's current equation is its own mode -R_i / L_i (per-joint motors differ)
    tau = np.min(_values(m.L) / _values(m.R)) * np.min(_values(sc.l_scale)
                                                     / _values(sc.r_scale))
    return STABILITY_LIMIT[config.integrator] * float(tau)


def validate(params: Params, config: Config = Config(), check_path: bool = True) -> None:
    """Raise :class:`InputError` (a ValueError) if any input breaks a rule.

    Params inside a trace (under jit / vmap / grad) cannot be checked and are passed
    through: validate the concrete template before transforming.
    """
    if not _concrete(params):
        return
    validate_robot(params.robot)
    n = params.robot.n_dof
    validate_motors(params.motors, n)
    validate_task(params.task, config.horizon)
    validate_gains(params, config)
    validate_scenario(params.scenario, effects=config.drive_train,
                      n_links=params.robot.n_links, n_dof=n)
    counts = _values(params.scenario.encoder_counts)
    _require(config.control_period > 0 or not np.any(counts > 0),
             "scenario.encoder_counts", counts,
             "quantized encoders are read by the sampled-data controller only: set "
             "Config.control_period >= 1 (jaxvcs.sim.sampled), or counts 0 (ideal encoders)")
    q0 = _values(params.q0)
    _require(q0.shape == (n,), "q0", f"shape {q0.shape}", f"must have shape ({n},)")
    _require(bool(np.all(np.isfinite(q0))), "q0", q0, "must be finite")
    p0 = _values(params.p0)
    _require(bool(np.all(np.isfinite(p0))), "p0", p0, "must be finite")
    space = space_of(params.task)
    check_joints(space, n)
    if space != "position":
        # what is written for the paper's 3-D position only (docs/task_spaces.md)
        _require(config.controller != "adaptive_jacobian", "Config.controller",
                 config.controller, f"the adaptive Jacobian controller supports the "
                 f"position task only, not a {space} task: its regressors are the SCARA's "
                 "closed forms for the 3-D tip position (docs/adaptive_jacobian.md); use "
                 "legendre, conventional or none for this task")
    if params.kp is not None:
        # a Kp(t) schedule in Params.kp (a spline the tuner searches, a gains file's
        # kp_spline) gives one gain for every task axis or one per axis of *this* task
        m = dimension(space)
        shape = tuple(np.shape(np.asarray(params.kp.evaluate(jnp.asarray(0.0)))))
        _require(shape in ((), (m,)), "Params.kp", f"Kp(t) of shape {shape}",
                 f"a {space} task has {m} axes: the schedule must give a scalar (one gain "
                 f"for every axis) or ({m},) (one per axis of this task)")
    # the user's pieces once on concrete values at t = 0 (jaxvcs.sim.pieces)
    check_controller(params, config)
    limit = stable_step(params, config)
    _require(config.dt < limit, "Config.dt", config.dt,
             f"must be below the {config.integrator} stability limit {limit:.4g} s for the "
             f"electrical time constant L/R (use a smaller step)")
    if check_path:
        validate_path(params, config)


def simulate(params: Params, config: Config = Config()):
    """:func:`validate`, then :func:`jaxvcs.rollout`: the checked entry point."""
    from jaxvcs.sim.closed_loop import rollout
    validate(params, config)
    return rollout(params, config)
