"""Which scenarios put the integration step past the scheme's stability limit, known
before anything runs.

The electrical mode of a motor decays at rate R/L; an explicit scheme is stable for it
only while dt < limit * L / R, with the real-axis limit of the scheme
(:data:`STABILITY_LIMIT`). A scenario's true motor has R * r_scale and L * l_scale, so
the scenarios past the limit follow from the sampled scales alone. (For the
conventional controller, whose bound feeds dIa/dt back into v, the loop's electrical
mode is faster still: the rule is necessary, not sufficient.)
"""

from __future__ import annotations

import numpy as np

# Real-axis stability limits |lambda dt| of the explicit schemes (lambda = -R/L).
STABILITY_LIMIT = {"euler": 2.0, "heun": 2.0, "rk4": 2.785,
                   # the exponential integrator solves the -R/L mode exactly: no limit
                   # from it (its step is set by accuracy, experiments/stiff_step.py)
                   "etdrk4": float("inf")}


def step_limits(motors, scenarios) -> np.ndarray:
    """The largest stable step of each scenario's electrical mode, per unit of the
    scheme's limit (s): min_i (L_i / R_i) l_scale / r_scale, shape (n,). Each motor's
    current equation is its own mode -R_i / L_i (a URDF robot's motors differ per joint:
    min L over max R would be far below every motor's own time constant)."""
    tau = np.min(np.asarray(motors.L, float) / np.asarray(motors.R, float))
    return tau * np.asarray(scenarios.l_scale, float) / np.asarray(scenarios.r_scale, float)


def _parts(config) -> list:
    """(scheme, step) of each part of config's grid (a graded grid has two)."""
    parts = [(config.integrator, config.dt)]
    if config.transient_time:
        parts.insert(0, (config.transient_integrator, config.transient_dt))
    return parts


def _worst_part(config):
    """The part of the grid closest to its stability limit: (scheme, step)."""
    return max(_parts(config), key=lambda p: p[1] / STABILITY_LIMIT[p[0]])


def unstable_scenarios(motors, scenarios, config) -> np.ndarray:
    """Bool mask (n,): scenarios whose electrical mode makes config's step unstable (on
    a graded grid, either part's)."""
    scheme, dt = _worst_part(config)
    limit = STABILITY_LIMIT[scheme] * step_limits(motors, scenarios)
    return np.asarray(dt, float) >= limit


def describe_unstable(motors, scenarios, config) -> str | None:
    """One line on the scenarios past the limit (count, fields, the bound), or None."""
    bad = unstable_scenarios(motors, scenarios, config)
    if not bad.any():
        return None
    scheme, dt = _worst_part(config)
    tau = np.min(np.asarray(motors.L, float) / np.asarray(motors.R, float))
    ratio = dt / (STABILITY_LIMIT[scheme] * tau)
    l_bad = np.asarray(scenarios.l_scale, float)[bad]
    r_bad = np.asarray(scenarios.r_scale, float)[bad]
    dt_all = STABILITY_LIMIT[scheme] * float(step_limits(motors, scenarios).min())
    return (f"{int(bad.sum())} of {bad.size} scenarios put dt = {dt:g} s past the "
            f"{scheme} stability limit {STABILITY_LIMIT[scheme]} L/R "
            f"of their motors (fields l_scale / r_scale: their ratio is below "
            f"{ratio:.4g}; l_scale {l_bad.min():.3g}..{l_bad.max():.3g}, r_scale "
            f"{r_bad.min():.3g}..{r_bad.max():.3g}): they will diverge and be counted as "
            f"failed; --dt below {dt_all:.3g} s would run them all")


# The real-axis limits for the smoothed friction's mode (below): the exponential scheme
# solves only the electrical (and LuGre bristle) modes exactly; for this one it is the
# explicit RK4 underneath
FRICTION_STABILITY_LIMIT = dict(STABILITY_LIMIT, etdrk4=STABILITY_LIMIT["rk4"])


def friction_step_limit(params, scenarios) -> dict:
    """The largest stable step of the smoothed Stribeck friction's mode, per unit of the
    scheme's limit (s), and where it is reached.

    Near zero speed tau = g(omega) tanh(omega / eps) is a viscous term of slope Fs / eps
    (N m s/rad, motor side; jaxvcs.model.friction.stribeck_torque), so the motor speed
    has the mode -Fs / (eps J), J = Jm + r^2 D_jj the motor-side inertia (kg m^2). An
    explicit step past limit * eps J / Fs makes the primal chatter about omega = 0
    (bounded by the tanh, so it does not diverge: Cf is silently off) while its
    derivative, the linearization along that chatter, grows by a factor > 1 every step
    and overflows: the NaN gradient of ``jaxvcs tune`` with friction on the URDF arms,
    whose small motors (Jm ~ 1e-6 kg m^2, r ~ 0.01) put the limit near 0.1 ms, against
    the SCARA's ~10 ms. D_jj is taken at the start pose q0 of the nominal robot (a
    joint's inertia changes along the path: the rule is necessary, not sufficient).

    Returns dict(tau, joint, scenario): tau = min over scenarios and joints of
    eps J / Fs (s; inf where no scenario has static friction), the joint (0-based) and
    the scenario index where it is smallest.
    """
    import jax.numpy as jnp

    from jaxvcs.model.dynamics import mass_matrix
    n = params.robot.n_dof
    d = np.diag(np.asarray(mass_matrix(params.robot, jnp.asarray(params.q0)), float))
    jm = np.broadcast_to(np.asarray(params.motors.Jm, float), (n,))
    r = np.broadcast_to(np.asarray(params.motors.r, float), (n,))
    inertia = jm + r * r * d
    fs = np.asarray(scenarios.fric_static, float)
    eps = np.asarray(scenarios.fric_smooth, float)
    b = fs.shape[0] if fs.ndim else 1
    fs = np.broadcast_to(fs.reshape(b, -1) if fs.ndim else fs, (b, n))
    eps = np.broadcast_to(eps.reshape(eps.shape[0], -1) if eps.ndim else eps, (b, n))
    with np.errstate(divide="ignore"):
        tau = np.where(fs > 0, eps * inertia / np.where(fs > 0, fs, 1.0), np.inf)
    k = int(np.argmin(tau))
    return dict(tau=float(tau.flat[k]), scenario=k // n, joint=k % n)


def describe_friction_step(params, scenarios, config) -> str | None:
    """One line when config's step is past the smoothed Stribeck friction's step limit
    (:func:`friction_step_limit`; only with the ``stribeck`` effect on), or None."""
    if "stribeck" not in config.drive_train:
        return None
    worst = friction_step_limit(params, scenarios)
    # the part of the grid closest to *this* mode's limit (etdrk4 does not solve it)
    scheme, dt = max(_parts(config), key=lambda p: p[1] / FRICTION_STABILITY_LIMIT[p[0]])
    limit = FRICTION_STABILITY_LIMIT[scheme] * worst["tau"]
    if dt < limit:
        return None
    return (f"dt = {dt:g} s is past the {scheme} step limit {limit:.3g} s of the smoothed "
            f"Stribeck friction's mode (fric_static / fric_smooth on the motor-side "
            f"inertia Jm + r^2 D_jj; joint {worst['joint'] + 1}, scenario "
            f"{worst['scenario']}): the rollout chatters about zero speed and its Cf is "
            f"off; --dt below {limit:.3g} s, or a larger fric_smooth")


__all__ = ["FRICTION_STABILITY_LIMIT", "STABILITY_LIMIT", "describe_friction_step",
           "describe_unstable", "friction_step_limit", "step_limits", "unstable_scenarios"]
