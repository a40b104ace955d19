"""Checks of the Simulation-3 controller (jaxvcs/control/controllers/adaptive_jacobian.py).

The closed-form SCARA regressors against the general RNEA / Jacobian of the library, the
control law and its adaptation laws against the formulas of docs/adaptive_jacobian.md
(derivatives by central differences, independent of the jax.jvp of the implementation),
and a short closed-loop rollout.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.control.controllers import adaptive_jacobian as aj
from jaxvcs.control.controllers.common import Measurement, Model
from jaxvcs.model.motor import reflected_inertia
from jaxvcs.control.reference import desired

G_AXIS3 = 9.81
# jitted once (eager dispatch of the RNEA is slow); D, G and c(v) = C(q, v) v all come
# from the one compiled inverse dynamics
_inverse_dynamics = jax.jit(jaxvcs.inverse_dynamics)
_control = jax.jit(aj.control, static_argnums=0)
# the regressors too: eagerly, each of their hundreds of scalar ops is a dispatch
_dynamic_regressor = jax.jit(aj.dynamic_regressor)
_kinematic_regressor = jax.jit(aj.kinematic_regressor)
_jacobian_estimate = jax.jit(aj.jacobian_estimate)
_jacobian = jax.jit(jaxvcs.jacobian)


def _gravity_forces(robot, q):
    return np.asarray(_inverse_dynamics(robot, q, np.zeros(3), np.zeros(3)))


def _mass_matrix(robot, q):
    g = _gravity_forces(robot, q)
    return np.stack([np.asarray(_inverse_dynamics(robot, q, np.zeros(3), e)) - g
                     for e in np.eye(3)], axis=1)


def _bias_forces(robot, q, qd):
    return np.asarray(_inverse_dynamics(robot, q, qd, np.zeros(3)))


def _robots():
    """The paper's SCARA and a perturbed one (longer links, payload): the parameters
    are computed from the tables, not typed in."""
    base = jaxvcs.scara()
    other = base.replace(dh=base.dh.at[:2, 2].multiply(jnp.array([1.1, 0.9])))
    return [base, jaxvcs.with_payload(other, 3.0)]


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 2.9),
                      rng.uniform(-0.3, 0.3)])
        yield q, rng.normal(size=3), rng.normal(size=3)


@pytest.mark.parametrize("robot", _robots(), ids=["scara", "perturbed+payload"])
def test_dynamic_regressor_equals_rnea(robot):
    rigid = jaxvcs.make_motors(3, Jm=0.0, Bm=0.0)
    motors = jaxvcs.make_motors(3)
    th_rigid = aj.dynamic_parameters(robot, rigid)
    th_motor = aj.dynamic_parameters(robot, motors)
    for q, qd, qdd in _states(8):
        yd = np.asarray(_dynamic_regressor(q, qd, qd, qdd, G_AXIS3))
        tau = np.asarray(_inverse_dynamics(robot, q, qd, qdd))
        np.testing.assert_allclose(yd @ th_rigid, tau, rtol=1e-12, atol=1e-10)
        # with the motors: eq. (10) divided by r (joint side, per unit Km/r Ia)
        d = np.asarray(_mass_matrix(robot, q))
        lhs = (np.asarray(reflected_inertia(motors, d)) @ qdd
               + np.asarray(motors.Bm / motors.r) * qd
               + np.asarray(motors.r) * (tau - d @ qdd)) / np.asarray(motors.r)
        np.testing.assert_allclose(yd @ th_motor, lhs, rtol=1e-12, atol=1e-10)


def test_dynamic_regressor_at_a_reference_velocity():
    """At qr' != q': Yd(q, q', qr', a) + Yd(q, qr', q', a) = 2 (D a + G) + c(q'+qr') - c(q')
    - c(qr'), c(v) = C(q, v) v from RNEA (C is linear in its velocity argument). RNEA fixes
    only this symmetric part; the skew test below pins the Christoffel choice."""
    robot = jaxvcs.scara()
    theta = aj.dynamic_parameters(robot)
    for q, qd, qdd in _states(4, seed=5):
        qr = 0.5 * qd + 0.1
        d = np.asarray(_mass_matrix(robot, q))
        g = np.asarray(_gravity_forces(robot, q))

        def c_of(v):
            return np.asarray(_bias_forces(robot, q, v)) - g

        y_sym = (np.asarray(_dynamic_regressor(q, qd, qr, qdd, G_AXIS3)) @ theta
                 + np.asarray(_dynamic_regressor(q, qr, qd, qdd, G_AXIS3)) @ theta)
        np.testing.assert_allclose(y_sym, 2 * (d @ qdd + g) + c_of(qd + qr) - c_of(qd)
                                   - c_of(qr), rtol=1e-10, atol=1e-9)


def test_regressor_coriolis_matrix_makes_mdot_minus_2c_skew():
    robot = jaxvcs.scara()
    theta = aj.dynamic_parameters(robot, jaxvcs.make_motors(3))
    eye = jnp.eye(3)

    def mass(q):
        g = _dynamic_regressor(q, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), G_AXIS3) @ theta
        return jnp.stack([_dynamic_regressor(q, jnp.zeros(3), jnp.zeros(3), e, G_AXIS3)
                          @ theta - g for e in eye], axis=1)

    _mass_rate = jax.jit(lambda q, qd: jax.jvp(mass, (q,), (qd,))[1])
    for q, qd, _ in _states(4, seed=2):
        q, qd = jnp.asarray(q), jnp.asarray(qd)
        g = _dynamic_regressor(q, qd, jnp.zeros(3), jnp.zeros(3), G_AXIS3) @ theta
        # C e_j = Yd(q, qd, e_j, 0) theta - B e_j - G  (B = Bm/r^2 = theta[7:10])
        c = jnp.stack([_dynamic_regressor(q, qd, e, jnp.zeros(3), G_AXIS3) @ theta
                       - theta[7:10] * e - g for e in eye], axis=1)
        mdot = _mass_rate(q, qd)
        n = np.asarray(mdot - 2 * c)
        np.testing.assert_allclose(n, -n.T, atol=1e-10)
        np.testing.assert_allclose(np.asarray(mass(q)),
                                   np.asarray(_mass_matrix(robot, q))
                                   + np.diag([2.0, 2.0, 2.0]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("robot", _robots(), ids=["scara", "perturbed+payload"])
def test_kinematic_regressor_equals_jacobian(robot):
    theta_k = aj.kinematic_parameters(robot)
    for q, qd, _ in _states(8, seed=1):
        np.testing.assert_allclose(np.asarray(_kinematic_regressor(q, qd) @ theta_k),
                                   np.asarray(_jacobian(robot, q) @ qd),
                                   rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.asarray(_jacobian_estimate(q, theta_k)),
                                   np.asarray(_jacobian(robot, q)), atol=1e-14)


def test_jacobian_estimate_inverse_closed_form():
    rng = np.random.default_rng(4)
    for q, qd, _ in _states(6, seed=3):
        theta_k = rng.uniform(0.3, 1.5, 3)
        jh = np.asarray(aj.jacobian_estimate(q, theta_k))
        np.testing.assert_allclose(np.asarray(aj.jacobian_estimate_inverse(q, theta_k)) @ jh,
                                   np.eye(3), atol=1e-12)
        np.testing.assert_allclose(jh @ qd, np.asarray(aj.kinematic_regressor(q, qd))
                                   @ theta_k, atol=1e-14)


def test_default_params_seeded_and_checked():
    robot = jaxvcs.scara()
    a, b = aj.default_params(robot), aj.default_params(robot)
    np.testing.assert_array_equal(np.asarray(a.theta_d0), np.asarray(b.theta_d0))
    c = aj.default_params(robot, seed=1)
    assert not np.allclose(np.asarray(a.theta_d0), np.asarray(c.theta_d0))
    ratio = np.asarray(a.theta_k0) / np.asarray(aj.kinematic_parameters(robot))
    assert np.all((ratio >= 0.5) & (ratio <= 1.5))
    exact = aj.default_params(robot, spread=0.0)
    np.testing.assert_allclose(np.asarray(exact.w0), 0.01 / 0.26)
    with pytest.raises(ValueError, match="SCARA"):
        aj.default_params(jaxvcs.puma560())
    with pytest.raises(ValueError, match="unknown"):
        aj.default_params(robot, k_p=1.0)


# --------------------------------------------------------------------------------------
# The control law and the adaptation laws against the formulas (central differences)
# --------------------------------------------------------------------------------------

def _law(c, task, t, q, qd, x, thk, thd, w, h=1e-4):
    """The torque-level law written from the docs, NumPy + central differences."""
    c = jax.tree_util.tree_map(np.asarray, c)

    def dxd(tt):
        xd, xd_dot = desired(task, tt)
        return np.asarray(xd), np.asarray(xd_dot)

    def kin_rate(q_, qd_, x_, t_):
        xd, _ = dxd(t_)
        yk = np.asarray(aj.kinematic_regressor(q_, qd_))
        return c.gamma_k * (yk.T @ ((c.kp + c.alpha * c.kv) * (x_ - xd)))

    def qr_dot(t_, q_, x_, thk_):
        xd, xd_dot = dxd(t_)
        return np.linalg.solve(np.asarray(aj.jacobian_estimate(q_, thk_)),
                               xd_dot - c.alpha * (x_ - xd))

    xd, xd_dot = dxd(t)
    jh = np.asarray(aj.jacobian_estimate(q, thk))
    x_hat_dot = jh @ qd
    thk_dot = kin_rate(q, qd, x, t)
    qr = qr_dot(t, q, x, thk)
    qrr = (qr_dot(t + h, q + h * qd, x + h * x_hat_dot, thk + h * thk_dot)
           - qr_dot(t - h, q - h * qd, x - h * x_hat_dot, thk - h * thk_dot)) / (2 * h)
    s = qd - qr
    yd = np.asarray(aj.dynamic_regressor(q, qd, qr, qrr, c.g_axis3))
    tau = -jh.T @ (c.kv * (x_hat_dot - xd_dot) + c.kp * (x - xd)) + yd @ thd
    return dict(qr=qr, qrr=qrr, s=s, tau=tau, i_d=w * tau, thk_dot=thk_dot,
                thd_dot=-c.gamma_d * (yd.T @ s), w_dot=-c.gamma_w * s * tau,
                x_hat_dot=x_hat_dot)


def test_control_and_one_adaptation_step_match_the_formulas():
    cfg = jaxvcs.Config(controller="adaptive_jacobian")
    params = jaxvcs.paper_params(cfg)
    c, task = params.gains, params.task
    rng = np.random.default_rng(7)
    est = aj.init_state(cfg, params)
    t = 0.7
    q = np.asarray(params.q0) + rng.normal(0.0, 0.05, 3)
    qd = rng.normal(0.0, 0.2, 3)
    x = np.asarray(jaxvcs.forward_kinematics(params.robot, q)) + rng.normal(0, 0.01, 3)
    ia = rng.normal(0.0, 3.0, 3)
    nan3, nan33 = jnp.full(3, jnp.nan), jnp.full((3, 3), jnp.nan)
    xd, xd_dot = desired(task, t)
    meas = Measurement(t=jnp.asarray(t), q=jnp.asarray(q), qd=jnp.asarray(qd),
                       x=jnp.asarray(x), x_dot=nan3, ia=jnp.asarray(ia), ia_dot=nan3)
    # the true plant (j_true, kr_true), Xdot and dIa/dt must not be used: NaN here
    model = Model(jhat=nan33, krhat=nan3, j_true=nan33, kr_true=nan3, xd=xd, xd_dot=xd_dot,
                  xd_ddot=nan3)
    v, rates, aux = _control(cfg, params, est, meas, model)

    e = jax.tree_util.tree_map(np.asarray, est)
    law = _law(c, task, t, q, qd, x, e.theta_k, e.theta_d, e.w)
    np.testing.assert_allclose(np.asarray(aux["qr_dot"]), law["qr"], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(aux["qr_ddot"]), law["qrr"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(aux["tau_d"]), law["tau"], rtol=1e-7)
    np.testing.assert_allclose(np.asarray(aux["i_d"]), law["i_d"], rtol=1e-7)

    # dI_d/dt along (1, q', qr'', Jhat q', theta_hat rates): central difference
    h = 1e-4
    def i_d_at(sign):
        return _law(c, task, t + sign * h, q + sign * h * qd, qd + sign * h * law["qrr"],
                    x + sign * h * law["x_hat_dot"], e.theta_k + sign * h * law["thk_dot"],
                    e.theta_d + sign * h * law["thd_dot"], e.w + sign * h * law["w_dot"])["i_d"]
    i_d_dot = (i_d_at(1) - i_d_at(-1)) / (2 * h)
    np.testing.assert_allclose(np.asarray(aux["i_d_dot"]), i_d_dot, rtol=1e-5, atol=1e-6)

    cn = jax.tree_util.tree_map(np.asarray, c)
    z = ia - law["i_d"]
    v_expected = e.r * ia + e.kr * qd + e.l * i_d_dot - cn.kz * z - cn.ks * law["s"]
    np.testing.assert_allclose(np.asarray(v), v_expected, rtol=1e-6, atol=1e-8)
    expected = aj.Estimates(theta_k=law["thk_dot"], theta_d=law["thd_dot"], w=law["w_dot"],
                            r=-cn.gamma_r * z * ia, kr=-cn.gamma_kr * z * qd,
                            l=-cn.gamma_l * z * i_d_dot)
    for name in aj.Estimates._fields:
        np.testing.assert_allclose(np.asarray(getattr(rates, name)), getattr(expected, name),
                                   rtol=1e-5, atol=1e-12, err_msg=name)
    # one explicit adaptation step of dt: theta_hat + dt * rate
    dt = 1e-3
    stepped = jax.tree_util.tree_map(lambda a, r: a + dt * r, est, rates)
    np.testing.assert_allclose(np.asarray(stepped.theta_k),
                               e.theta_k + dt * law["thk_dot"], rtol=1e-12)


def test_projection_stops_an_estimate_at_its_bound():
    rate = jnp.array([-1.0, 1.0, -1.0, 1.0])
    value = jnp.array([0.2, 0.2, 5.0, 5.0])
    out = aj._project(value, rate, jnp.full(4, 0.2), jnp.full(4, 5.0))
    np.testing.assert_array_equal(np.asarray(out), [0.0, 1.0, -1.0, 0.0])


@pytest.mark.slow
def test_short_rollout_finite_and_adapting():
    cfg = jaxvcs.Config(controller="adaptive_jacobian", horizon=0.5, dt=1e-3)
    params = jaxvcs.paper_params(cfg)
    r = jaxvcs.rollout(params, cfg)
    assert np.isfinite(float(r.cf)) and float(r.stats.failed) == 0.0
    assert 0.0 < float(r.cf) < 0.05
    # the error shrinks from 0.1 m
    assert float(r.final_error) < 0.05
    e0, e1 = aj.init_state(cfg, params), r.final_state.ctrl
    for name in aj.Estimates._fields:
        moved = np.max(np.abs(np.asarray(getattr(e1, name)) - np.asarray(getattr(e0, name))))
        assert moved > 0.0, name
    # Fig. 12's behaviour: the command exceeds 40 V at the start only
    v = np.asarray(r.trajectory.v_cmd)
    over = np.any(np.abs(v) > 40.0, axis=1)
    assert over.any() and not over[100:].any()
    assert np.all(np.isfinite(np.asarray(r.trajectory.ctrl.theta_d)))
