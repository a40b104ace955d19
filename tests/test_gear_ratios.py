"""Per-joint gear ratios: every place jaxvcs solves the motor equation (10) against an
independent model written here.

The oracle: Pinocchio's articulated-body algorithm on a model rebuilt from the robot's
tables, with the motors' reflected inertia Jm / r^2 as Pinocchio's ``armature`` and the
joint torque Km r^-1 Ia - Bm r^-2 qd (the motor equation (10) divided row by row by r_i,
derived on paper, not from jaxvcs), plus the electrical equation (12); integrated in time
by SciPy's solve_ivp (DOP853, rtol 1e-10). Unequal gears r = (0.01, 0.02, 0.005): the
case the paper's equal gears hid (the row-scaled (10) is not symmetric then).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import jaxvcs
from jaxvcs.studies import optimal_control
from jaxvcs.sim import closed_loop
from jaxvcs.sim.closed_loop import Continuous
from jaxvcs.model.robot import LOCKED, REVOLUTE

GEARS = (0.01, 0.02, 0.005)
TOL = 1e-9


def _dh_se3(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    rot = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([a * ct, a * st, d]))


def _pin_model(robot, motors):
    """pin.Model of the DH tables (joint i about / along z_{i-1}; a locked link rides on
    its predecessor's joint), armature = the reflected rotor inertia Jm / r^2."""
    dh, mass = np.asarray(robot.dh, float), np.asarray(robot.mass, float)
    com, inertia = np.asarray(robot.com, float), np.asarray(robot.inertia, float)
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(robot.gravity, float), np.zeros(3))
    parent, placement = 0, pin.SE3.Identity()
    for i, jt in enumerate(robot.joint_types):
        body = pin.Inertia(mass[i], com[i], inertia[i])
        if jt == LOCKED:
            placement = placement * _dh_se3(*dh[i])
            model.appendBodyToJoint(parent, body, placement)
            continue
        joint = pin.JointModelRZ() if jt == REVOLUTE else pin.JointModelPZ()
        parent = model.addJoint(parent, joint, placement, f"joint{i + 1}")
        placement = _dh_se3(*dh[i])
        model.appendBodyToJoint(parent, body, placement)
    model.armature = np.asarray(motors.Jm / motors.r ** 2, float)
    return model


class Oracle:
    """d/dt (q, qd, Ia) of the motor-driven arm, NumPy + Pinocchio only."""

    def __init__(self, robot, motors):
        self.model = _pin_model(robot, motors)
        self.data = self.model.createData()
        f = lambda name: np.asarray(getattr(motors, name), float)
        self.R, self.L, self.Km, self.Kb = f("R"), f("L"), f("Km"), f("Kb")
        self.Jm, self.Bm, self.r, self.vmax = f("Jm"), f("Bm"), f("r"), f("v_max")

    def qdd(self, q, qd, ia):
        tau = self.Km / self.r * ia - self.Bm / self.r ** 2 * qd   # joint-side torque
        return pin.aba(self.model, self.data, q, qd, tau).copy()

    def ia_dot(self, qd, ia, v, phi):
        v = np.clip(v, -self.vmax, self.vmax)
        return (v - self.R * ia - self.Kb / self.r * qd - phi) / self.L

    def rhs(self, z, v, phi):
        q, qd, ia = np.split(z, 3)
        return np.concatenate([qd, self.qdd(q, qd, ia), self.ia_dot(qd, ia, v, phi)])


@pytest.fixture(scope="module")
def case():
    motors = jaxvcs.make_motors(3, r=GEARS)
    scenario = jaxvcs.paper_scenario(dist_amp=0.0, link_scale=[1.05, 0.97, 1.0, 1.0],
                                     payload=0.3, r_scale=1.1, km_scale=0.95)
    params = jaxvcs.paper_params(motors=motors, scenario=scenario)
    robot, true_motors = jaxvcs.true_plant(params)
    return params, Oracle(robot, true_motors)


def _states(rng, n):
    q = rng.uniform(-np.pi, np.pi, (n, 3))
    q[:, 2] = rng.uniform(-0.3, 0.3, n)
    return q, rng.uniform(-2, 2, (n, 3)), rng.uniform(-3, 3, (n, 3)), rng.uniform(-30, 30, (n, 3))


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b)


_plant_rhs = jax.jit(lambda p, s, v: jaxvcs.plant_derivatives(p, s, v, 0.0,
                                                              phi=jnp.zeros(3)))
_oc_rhs = jax.jit(lambda p, x, v: optimal_control.plant_derivatives(p, x, 0.0, v,
                                                                    jnp.zeros(3)))


def test_the_gears_differ_and_the_row_scaled_matrix_is_not_symmetric(case):
    params, _ = case
    d = np.asarray(jaxvcs.mass_matrix(params.robot, params.q0))
    r = np.asarray(params.motors.r)
    a = np.asarray(jaxvcs.model.motor.reflected_inertia(params.motors, jnp.asarray(d)))
    assert len(set(r.tolist())) == 3
    assert np.max(np.abs(a - a.T)) > 1e-3 * np.max(np.abs(a))   # what a Cholesky misreads
    # the symmetric form: (10) row i divided by r_i, the same equation
    m = np.asarray(jaxvcs.model.motor.joint_inertia(params.motors, jnp.asarray(d)))
    np.testing.assert_allclose(m, m.T, rtol=0, atol=0)
    np.testing.assert_allclose(a, r[:, None] * m, rtol=1e-14)


def test_plant_derivatives_match_pinocchio_aba_with_armature(case):
    params, oracle = case
    for q, qd, ia, v in zip(*_states(np.random.default_rng(0), 20)):
        s = jaxvcs.PlantState(q=jnp.asarray(q), qd=jnp.asarray(qd), ia=jnp.asarray(ia))
        d = _plant_rhs(params, s, jnp.asarray(v))
        z = oracle.rhs(np.concatenate([q, qd, ia]), v, np.zeros(3))
        assert rel(d.qd, z[3:6]) < TOL
        assert rel(d.ia, z[6:]) < TOL
        np.testing.assert_array_equal(d.q, qd)


def test_optimal_control_plant_matches_pinocchio(case):
    params, oracle = case
    for q, qd, ia, v in zip(*_states(np.random.default_rng(1), 10)):
        x = optimal_control.PlantState(q=jnp.asarray(q), qd=jnp.asarray(qd),
                                       ia=jnp.asarray(ia), cf=jnp.zeros(()))
        d = _oc_rhs(params, x, jnp.asarray(v))
        z = oracle.rhs(np.concatenate([q, qd, ia]), v, np.zeros(3))
        assert rel(d.qd, z[3:6]) < TOL
        assert rel(d.ia, z[6:]) < TOL


def test_closed_loop_acceleration_matches_pinocchio(case):
    """The built-in closed loop's right-hand side (a controller attached): its qdd is the
    plant's at the state, whatever the voltage."""
    params, oracle = case
    cfg = jaxvcs.Config(controller="legendre")
    x0 = jaxvcs.initial_state(params, cfg)
    fn = jax.jit(lambda x: closed_loop.derivatives(cfg, params, x, 0.3, jnp.zeros(3), None)[0])
    for q, qd, ia, _ in zip(*_states(np.random.default_rng(2), 5)):
        x = Continuous(q=jnp.asarray(q), qd=jnp.asarray(qd), ia=jnp.asarray(ia),
                       ctrl=x0.ctrl, cf=jnp.zeros(()))
        dx = fn(x)
        assert rel(dx.qd, oracle.qdd(q, qd, ia)) < TOL


def test_open_loop_trajectory_matches_solve_ivp(case):
    """0.2 s under a constant voltage: jaxvcs.plant_step (RK4, 10 us) against the
    oracle integrated by DOP853 at rtol 1e-10 (RK4's own error at this step: 1e-12 and below)."""
    params, oracle = case
    v = np.array([6.0, -4.0, 3.0])
    horizon, dt = 0.2, 1e-5
    cfg = jaxvcs.Config(dt=dt, horizon=horizon, integrator="rk4")
    s0 = jaxvcs.PlantState(q=params.q0, qd=jnp.zeros(3), ia=jnp.zeros(3))

    @jax.jit
    def run(s):
        def body(s, k):
            return jaxvcs.plant_step(params, s, jnp.asarray(v), k * dt, cfg), None
        return jax.lax.scan(body, s, jnp.arange(cfg.n_steps))[0]

    end = run(s0)
    z0 = np.concatenate([np.asarray(params.q0), np.zeros(6)])
    sol = solve_ivp(lambda t, z: oracle.rhs(z, v, np.zeros(3)), (0.0, horizon), z0,
                    method="DOP853", rtol=1e-10, atol=1e-12)
    ref = sol.y[:, -1]
    assert sol.success
    assert rel(end.q, ref[:3]) < TOL        # measured 5e-15
    assert rel(end.qd, ref[3:6]) < TOL      # 7e-15
    assert rel(end.ia, ref[6:]) < TOL       # 2e-12
    assert np.linalg.norm(np.asarray(end.q) - np.asarray(params.q0)) > 1e-2   # it moved
