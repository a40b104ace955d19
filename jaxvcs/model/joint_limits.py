"""Inverse kinematics that starts the arm inside its joint limits (issue 30).

The Newton solvers of :mod:`jaxvcs.model.kinematics` and :mod:`jaxvcs.model.task_space`
find *a* joint position with zero task error; from a singular guess (a straight arm at
q = 0) a redundant arm's least-squares steps can end many turns away, e.g. q4 = -16.6 rad
against limits of +-2.09 rad. :func:`start_inside_limits` keeps their answer where it lies
inside the robot's limits (so the shipped examples' initial states are unchanged to the
bit), else

1. shifts each revolute angle outside its interval by a whole number of turns 2 pi k,
   where one lands inside (the same pose: the kinematics are 2 pi periodic),
2. else searches inside the limits: projected Newton (each step's least-squares solve
   over the joints not pinned at a bound, then clipped to [lower, upper]) from the guess
   clipped into the limits, then from STARTS fixed draws inside them (seeded: the same
   start every run),
3. else refuses (InputError) naming the joint, its value and its limit.

Limits are the robot's :class:`~jaxvcs.model.robot.JointLimits` (rad for a revolute joint,
m for a prismatic one; +-inf where there is none). A robot without limits is solved as
before.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.robot import Robot
from jaxvcs.model.task_space import resolve

# Starts drawn inside the limits after the guess (each a projected Newton run of at most
# MAX_ITER steps, ~ms each on a 7-joint arm); a bounded, deterministic search.
STARTS = 16
MAX_ITER = 200
SEED = 0
# A run whose residual has not fallen below STALL_RATIO of its best for STALL_STEPS steps
# has stalled (Newton near a zero converges quadratically, far faster).
STALL_RATIO, STALL_STEPS = 0.99, 25
TWO_PI = 2.0 * math.pi


def limit_arrays(robot: Robot):
    """(lower, upper, revolute mask), (n_dof,) float arrays and a bool array, or None when
    the robot has no finite limit."""
    if robot.limits is None:
        return None
    lo = np.asarray(robot.limits.lower, float)
    hi = np.asarray(robot.limits.upper, float)
    if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        return None
    types = [t for t in robot.joint_types if t != "locked"]
    revolute = np.array([t == "revolute" for t in types], bool)
    if revolute.shape != lo.shape:   # no joint types written: treat all as revolute
        revolute = np.ones(lo.shape, bool)
    return lo, hi, revolute


def wrap_into_limits(q, lower, upper, revolute) -> np.ndarray:
    """q with each revolute angle outside [lower, upper] shifted by the whole turns 2 pi k
    that put it inside, where some k does (the nearest-to-lower such k); others as given.
    Angles already inside are returned unchanged (the same float)."""
    q = np.array(q, float)
    for i in range(q.size):
        if not revolute[i] or lower[i] <= q[i] <= upper[i]:
            continue
        k = math.ceil((lower[i] - q[i]) / TWO_PI)   # smallest k with q + 2 pi k >= lower
        shifted = q[i] + TWO_PI * k
        if shifted <= upper[i]:
            q[i] = shifted
    return q


def outside(q, lower, upper) -> list:
    """Indices of the joints of q outside [lower, upper]."""
    q = np.asarray(q, float)
    return [int(i) for i in np.nonzero((q < lower) | (q > upper))[0]]


def newton_functions(robot: Robot, space: str, xd):
    """(q -> X~, q -> task Jacobian) as NumPy-in callables, jitted: the space's
    (:meth:`jaxvcs.model.task_space.TaskSpace.newton_functions`; for the position task
    the functions :func:`jaxvcs.model.kinematics.inverse_kinematics` jits, so their
    compiled programs are shared)."""
    return resolve(space).newton_functions(robot, xd)


def projected_newton(robot: Robot, space: str, xd, q0, lower, upper, tol: float,
                     max_iter: int = MAX_ITER, fns=None):
    """A zero of the task error inside [lower, upper] from q0 (clipped into them), or None.

    Each step is the least-squares Newton step on the joints that are free: a joint at a
    bound whose step would leave the interval is held there (its column removed), then the
    new q is clipped. Stops at ||X~|| < tol, after max_iter steps or when stalled."""
    err_fn, jac_fn = fns or newton_functions(robot, space, xd)
    q = np.clip(np.asarray(q0, float), lower, upper)
    best, since = np.inf, 0
    for _ in range(max_iter):
        r = np.asarray(err_fn(q))
        err = float(np.linalg.norm(r))
        if err < tol:
            return q
        # stalled against the bounds (a local minimum of ||X~|| in the box): next start
        best, since = (err, 0) if err < STALL_RATIO * best else (best, since + 1)
        if since >= STALL_STEPS:
            return None
        jq = np.asarray(jac_fn(q))
        free = np.ones(q.size, bool)
        for _ in range(q.size):   # release a pinned joint only if its step points inside
            step = np.zeros(q.size)
            if not free.any():
                break
            step[free] = np.linalg.lstsq(jq[:, free], r, rcond=None)[0]
            pinned = ((q <= lower) & (step < 0)) | ((q >= upper) & (step > 0))
            if not np.any(pinned & free):
                break
            free &= ~pinned
        q = np.clip(q + step, lower, upper)
    return None


def starts_inside(lower, upper, n: int, seed: int = SEED) -> np.ndarray:
    """(n, n_dof) fixed draws uniform inside the limits (+-pi where a side is unlimited)."""
    lo = np.where(np.isfinite(lower), lower, np.minimum(-math.pi, upper - TWO_PI))
    hi = np.where(np.isfinite(upper), upper, np.maximum(math.pi, lo + TWO_PI))
    rng = np.random.default_rng(seed)
    return lo + (hi - lo) * rng.random((n, np.size(lower)))


def _unit(revolute: bool) -> str:
    return "rad" if revolute else "m"


def start_inside_limits(robot: Robot, space: str, xd, q_guess, tol: float | None = None,
                        starts: int = STARTS) -> np.ndarray:
    """Joint position with zero task error against xd (the task's start Xd(0)) inside the
    robot's joint limits (see the module docstring), on concrete values.

    space: a task space of :mod:`jaxvcs.model.task_space` (a name or a space object;
    the position's solver is :func:`jaxvcs.model.kinematics.inverse_kinematics`). The plain solver's answer from q_guess is
    kept where it lies inside the limits. Raises ValueError where the plain solver fails
    and the robot has no limits (as before), InputError where no solution inside the limits
    is found, naming the joint and its limit."""
    xd = np.asarray(xd, float)
    if tol is None:   # the plain solvers' own default
        tol = 50 * float(jnp.finfo(robot.dh.dtype).eps) * max(1.0, np.abs(xd).max())
    solve = resolve(space).inverse_kinematics   # the position's: kinematics.inverse_kinematics
    limits = limit_arrays(robot)
    if limits is None:
        return solve(robot, xd, q_guess, tol=tol)
    lower, upper, revolute = limits
    first, failure = None, None
    try:
        first = solve(robot, xd, q_guess, tol=tol)
    except ValueError as e:
        failure = e
    fns = newton_functions(robot, space, xd)
    if first is not None:
        if not outside(first, lower, upper):
            return first
        wrapped = wrap_into_limits(first, lower, upper, revolute)
        if not outside(wrapped, lower, upper):
            # the same pose to rounding; a few Newton steps restore the tolerance
            q = projected_newton(robot, space, xd, wrapped, lower, upper, tol, fns=fns)
            if q is not None:
                return q
    guess = np.asarray(q_guess, float)
    for q0 in [guess] + list(starts_inside(lower, upper, starts)):
        q = projected_newton(robot, space, xd, q0, lower, upper, tol, fns=fns)
        if q is not None:
            return q
    names = robot.joint_names or tuple(f"joint{i + 1}" for i in range(lower.size))
    if first is None:
        raise InputError(f"inverse kinematics of the start Xd(0) = {xd.round(6).tolist()}: no "
                         f"solution inside the joint limits (from q_guess and {starts} starts "
                         f"inside them; without limits: {failure}); move the task's start "
                         "into the workspace or give q0") from None
    bad = outside(wrap_into_limits(first, lower, upper, revolute), lower, upper)
    # a revolute angle also as its equivalent in (-pi, pi], the one a reader compares
    turn = lambda a: (a + math.pi) % TWO_PI - math.pi
    where = "; ".join(f"joint {names[i]!r} at {first[i]:.4g} {_unit(revolute[i])}"
                      + (f" ({turn(first[i]):.4g} rad modulo 2 pi)"
                         if revolute[i] and abs(turn(first[i]) - first[i]) > 1e-12 else "")
                      + f" outside its limits [{lower[i]:.4g}, {upper[i]:.4g}]"
                      for i in bad)
    raise InputError(f"inverse kinematics of the start Xd(0) = {xd.round(6).tolist()}: the "
                     f"solution found has {where}, and none inside the limits was found (from "
                     f"q_guess and {starts} starts inside them); move the task's start, or "
                     "give q_guess (the robot or motors file) or q0 inside the limits")


__all__ = ["limit_arrays", "newton_functions", "outside", "projected_newton", "start_inside_limits",
           "starts_inside", "wrap_into_limits"]
