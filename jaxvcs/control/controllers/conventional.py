"""Conventional robust voltage control, Simulation 1 (docs/model.md, section 4, eqs. 16, 17, 23, 24).

    v = Krhat Jhat^{-1} (Xd_dot + Kp X~) + u_r
    eta = ||R|| ||Ia|| + ||L|| ||dIa/dt|| + ||Kr J^{-1} - Krhat Jhat^{-1}|| ||Xdot|| + ||phi||

The bounds ||R||, ||L||, ||phi|| are gains (r_bound, l_bound, phi_bound). [choice] The
kinematic term uses the true J at the current q (the controller is told the exact
mismatch, which favours it); Config(kinematic_bound="triangle") uses the conservative
2 ||Krhat Jhat^-1|| instead. It needs Ia, dIa/dt and Xdot as feedbacks.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxvcs.control.controllers.base import Controller, register
from jaxvcs.control.controllers.common import (Measurement, Model, check_positive_gains,
                                               jhat_inverse_sf, mu_vector_sf,
                                               nominal_voltage_sf, paper_kp, robust_term_sf)
from jaxvcs.model.linalg import spectral_norm_lists
from jaxvcs.model.scalar_form import to_sf
from jaxvcs.model.smallmat import materialize, smul, snorm, vadd, vsub

NEEDS_IA_DOT = True


class ConventionalGains(NamedTuple):
    """Gains of the conventional robust controller (all traced).

    kp: Kp(t) schedule (1/s). lam (V), beta (1/s): the robust term's lambda e^{-beta t}.
    r_bound (ohm), l_bound (H), phi_bound (V): the bounds ||R||, ||L||, ||phi|| of (16).
    """

    kp: Any
    lam: jax.Array
    beta: jax.Array
    r_bound: jax.Array
    l_bound: jax.Array
    phi_bound: jax.Array


def init_state(config, params):
    return ()


def kinematic_mismatch_bound_sf(config, model: Model):
    """||Kr J^-1 - Krhat Jhat^-1||, V s/m (Config.kinematic_bound says how); lists."""
    # n != 3: the (damped) pseudo-inverses; the spectral norm of the n x m matrix M
    # (jaxvcs.model.linalg.spectral_norm_lists) is sqrt(lambda_max) of its smaller Gram
    # matrix (M^T M, m x m, for n >= m): in closed form for m = 3 (the paper's task) and
    # m = 2, a bound within 1e-3 (10 squarings) for m = 6, with no eigensolver: a batched
    # LAPACK eigh in every stage made the 6-D law 100-200x slower.
    nominal = [[smul(k, v) for v in row] for k, row in zip(model.krhat,
                                                           jhat_inverse_sf(model.jhat))]
    norm = spectral_norm_lists
    if config.kinematic_bound == "triangle":
        return 2.0 * norm(nominal)
    true = [[smul(k, v) for v in row] for k, row in zip(model.kr_true,
                                                        jhat_inverse_sf(model.j_true))]
    return norm([vsub(a, b) for a, b in zip(true, nominal)])


def _bound_parts(config, params, meas: Measurement, model: Model):
    """eta = a + l_bound ||dIa/dt||: the part a that does not depend on dIa/dt."""
    g = params.gains
    return (g.r_bound * snorm(meas.ia)
            + kinematic_mismatch_bound_sf(config, model) * snorm(meas.x_dot) + g.phi_bound)


def uncertainty_bound_sf(config, params, meas: Measurement, model: Model):
    """eta of (16), V (scalar form)."""
    g = params.gains
    return (g.r_bound * snorm(meas.ia) + g.l_bound * snorm(meas.ia_dot)
            + kinematic_mismatch_bound_sf(config, model) * snorm(meas.x_dot) + g.phi_bound)


def control_sf(config, params, ctrl_state, meas: Measurement, model: Model):
    """Scalar form (lists): (v_cmd list, (), aux)."""
    g = params.gains
    eta = uncertainty_bound_sf(config, params, meas, model)
    u_r = robust_term_sf(mu_vector_sf(model, meas.x), eta, g.lam, g.beta, meas.t)
    return vadd(nominal_voltage_sf(model, meas.x, g.kp.evaluate(meas.t), meas.qd), u_r), (), dict(eta=eta)


def control(config, params, ctrl_state, meas: Measurement, model: Model):
    """Returns (v_cmd (n,), d ctrl_state/dt, aux dict)."""
    v_cmd, _, aux = control_sf(config, params, ctrl_state, to_sf(meas, matrices=True),
                               to_sf(model, matrices=True))
    return jnp.stack(v_cmd), (), aux


def solve_algebraic_sf(config, params, ctrl_state, meas: Measurement, model: Model,
                       response, ia_dot_guess: list, ia_dot_noise):
    """Close the dIa/dt algebraic loop (Config.ia_dot = "algebraic"), scalar form.

    dIa/dt depends on v (through ``response``: v_cmd -> (v, dIa/dt), the motors'
    electrical equation), v on eta, and eta on the measured dIa/dt. Only eta carries the
    loop: eta = G(eta) = a + l_bound ||dIa/dt(eta) + noise||, everything else (the
    kinematic bound, the nominal voltage, mu) is computed once. ``meas.ia_dot`` is not
    used; the solver (Config.ia_dot_solver, ia_dot_iterations) starts from ia_dot_guess
    (the previous step's value).

    Returns (v_cmd, v, ctrl_dot, aux, ia_dot), lists.
    """
    g = params.gains
    a = _bound_parts(config, params, meas, model)
    mu = mu_vector_sf(model, meas.x)
    nominal = nominal_voltage_sf(model, meas.x, g.kp.evaluate(meas.t), meas.qd)

    def eta_of(ia_dot):
        seen = ia_dot if ia_dot_noise is None else vadd(ia_dot, ia_dot_noise)
        return a + g.l_bound * snorm(seen)

    def loop(eta):
        v_cmd = vadd(nominal, robust_term_sf(mu, eta, g.lam, g.beta, meas.t))
        v, ia_dot = response(v_cmd)
        return v_cmd, v, ia_dot

    def fixed_point_map(eta):
        return eta_of(materialize(loop(eta)[2]))

    eta = eta_of(ia_dot_guess)
    if config.ia_dot_solver == "direct":
        eta = direct_eta(fixed_point_map, a, eta, config.ia_dot_iterations)
    elif config.ia_dot_solver == "newton":
        # Newton on G(eta) - eta = 0, G' by forward mode. Where 1 - G' is not safely
        # positive (G no contraction there) take the plain fixed-point step.
        def newton(_, eta):
            g_eta, dg = jax.jvp(fixed_point_map, (eta,), (jnp.ones_like(eta),))
            denom = 1.0 - dg
            ok = denom > 0.05
            return jnp.where(ok, eta + (g_eta - eta) / jnp.where(ok, denom, 1.0), g_eta)
        eta = jax.lax.fori_loop(0, config.ia_dot_iterations, newton, eta)
    else:
        # Fixed-point iteration on the scalar eta (a fori_loop: the map is compiled once).
        eta = jax.lax.fori_loop(0, config.ia_dot_iterations,
                                lambda _, e: fixed_point_map(e), eta)
    v_cmd, v, ia_dot = loop(eta)
    return v_cmd, v, (), dict(eta=eta), ia_dot


def direct_eta(fixed_point_map, a, eta0, steps: int):
    """The root of h(eta) = G(eta) - eta by ``steps`` safeguarded Newton steps.

    G (``fixed_point_map``) is the cheap explicit scalar function of the loop: the robust
    term's factor s(eta) = eta^2 / (eta ||mu|| + lam e^{-beta t}), the clipped voltage and
    the motors' electrical equation, then a + l_bound ||dIa/dt||; G' is its forward-mode
    derivative (the clip's derivative is 0 on a saturated motor, so each step solves the
    linearization of the piece its iterate is on). Where the voltage does not saturate
    and lam e^{-beta t} << eta ||mu||, s is linear in eta and h is a quadratic; in general
    it is a quartic per saturation piece, so this is Newton, not a closed form.

    Which root. The fixed-point iteration eta <- G(eta) converges only to a root with
    |G'| <= 1; where G is increasing it moves monotonically from eta0 towards the first
    root in the direction of G(eta0) - eta0. A Newton step here is taken only where
    1 - G' > 0.05 (it then moves in that same direction), else the step is the
    fixed-point step. Every iterate is kept in a bracket [lo, hi] of that root: lo
    starts at a (G >= a, so every root is >= a), an iterate with G(eta) > eta raises lo,
    one with G(eta) < eta lowers hi, and a Newton step leaving the bracket is replaced
    by the fixed-point step (in all steps but the last, which starts from the converged
    root). Where the root is the only one above a, both solvers reach it. That is
    guaranteed where |G'| < 1 on [a, G_max], G_max the largest G that the saturated
    voltage allows; |G'| <= (l_bound / L)(1 - (c / (c + eta ||mu||))^2), c =
    lam e^{-beta t}, so it holds where that is < 1 at eta = G_max. Where G' < -1 at the root the
    fixed-point iteration oscillates and this still finds the root.
    tests/test_algebraic_loop.py checks both against 200 fixed-point iterations on
    random states, saturated ones included.

    The last step's starting point is held constant (stop_gradient): the derivative of
    one Newton step from a fixed point is G_theta / (1 - G'), the implicit function
    theorem's derivative of the root, so forward and reverse mode differentiate the root,
    not the iterates (reverse mode stores nothing of the loop). The first steps - 1
    steps run in a fori_loop: unrolled, the chain of jvps was 4.3x slower per
    integration step (XLA duplicated it into its consumers).
    """
    def newton(eta, lo, hi, bracket=True):
        g_eta, dg = jax.jvp(fixed_point_map, (eta,), (jnp.ones_like(eta),))
        denom = 1.0 - dg
        ok = denom > 0.05
        cand = eta + (g_eta - eta) / jnp.where(ok, denom, 1.0)
        if bracket:
            ok = ok & (cand >= lo) & (cand <= hi)
        up = g_eta > eta
        lo = jnp.where(up, jnp.maximum(lo, eta), lo)
        hi = jnp.where(up, hi, jnp.minimum(hi, eta))
        return jnp.where(ok, cand, g_eta), lo, hi

    carry = (eta0, a + jnp.zeros_like(eta0), jnp.full_like(eta0, jnp.inf))
    carry = jax.lax.stop_gradient(
        jax.lax.fori_loop(0, steps - 1, lambda _, c: newton(*c), carry))
    # the last step from the converged root: no bracket test (lo and hi have closed in on
    # the root, and a rounding-size step outside them must not switch the derivative
    # to the fixed-point step's)
    return newton(*carry, bracket=False)[0]


@register
class Conventional(Controller):
    """``conventional``: Simulation 1's robust law; gains :class:`ConventionalGains`.

    It reads dIa/dt, so its voltage and the motors' electrical equation form an
    algebraic loop, closed by :func:`solve_algebraic_sf` (on eta alone). Its default step
    is 0.5 ms: feeding dIa/dt back makes the electrical mode faster than L/R (Simulation
    1: up to 4200/s against R/L = 1260/s; -5.4e-4 relative Cf error at 1 ms, unstable at
    2 ms, experiments/convergence.py). The exponential integrator holds 0.1 % on
    Simulation 1 up to 3 ms, but not on robustness scenarios on one grid; a graded
    grid is as accurate as this step (``montecarlo_steps``: RK4 0.5 ms for the first
    0.5 s, then etdrk4 at 3 ms; experiments/stiff_step.py --controller conventional;
    experiments/PERFORMANCE.md). On scenarios with a quarter of the paper's inductance no step
    tried holds 0.1 %, 0.5 ms RK4 included (``jaxvcs montecarlo --check-step`` shows it).
    """

    name = "conventional"
    needs_ia_dot = True
    default_dt = 5e-4
    # not longer on one grid: etdrk4 at 1-3 ms is further off on the robustness
    # scenarios than RK4 at 0.5 ms (experiments/PERFORMANCE.md, issue 13)
    default_dt_etdrk4 = 5e-4
    # ... but a longer step's error is made in the saturated approach (the first 0.5 s,
    # where the loop's fast mode is excited) and hardly grows after it. So montecarlo's
    # --integrator auto runs RK4 at 0.5 ms to 0.5 s, then etdrk4 at 3 ms: 4.2x fewer
    # steps, as close to the converged Cf as RK4 0.5 ms throughout (256 robustness
    # scenarios against RK4 at 0.0625 ms: worst 1.32e-3 against 1.30e-3, the same
    # scenario, 3 above 0.1 % in both; median 2.7e-5 against 1.5e-6; Simulation 1 3.3e-5
    # against 1.5e-5): python -m experiments.stiff_step --controller conventional
    # --preset --transient 0.5,rk4,5e-4 --dts 3e-3 --reference-dt 1.25e-4. The loop's
    # direct solve is more accurate still (worst 1.0e-3 against a direct-solve
    # reference) but costs 36 % more per etdrk4 step there (experiments/PERFORMANCE.md)
    montecarlo_steps = dict(integrator="etdrk4", dt=3e-3, transient_time=0.5,
                            transient_integrator="rk4", transient_dt=5e-4)
    tunable = ("k0", "k1", "T", "lam", "beta")

    def default_gains(self, robot=None, motors=None) -> ConventionalGains:
        f = lambda v: jnp.asarray(v, float)
        return ConventionalGains(kp=paper_kp(), lam=f(1.0), beta=f(1.0), r_bound=f(1.3),
                                 l_bound=f(0.002), phi_bound=f(2.0))

    def check(self, params, config):
        check_positive_gains(params.gains)

    def control(self, config, params, state, meas, model):
        return control(config, params, state, meas, model)

    def control_sf(self, config, params, state, meas, model):
        return control_sf(config, params, state, meas, model)

    def solve_algebraic_sf(self, config, params, state, meas, model, response,
                           ia_dot_guess, ia_dot_noise):
        return solve_algebraic_sf(config, params, state, meas, model, response,
                                  ia_dot_guess, ia_dot_noise)
