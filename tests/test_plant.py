"""The plant on its own (jaxvcs.sim.plant): its right-hand side is the closed loop's, its
step agrees with an independent SciPy solve of the open loop, and measure() quantizes
the encoders to within half a count."""

import pytest
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import jaxvcs
from jaxvcs.sim.closed_loop import Continuous, derivatives, true_plant
from jaxvcs.sim.plant import PlantState, measure, plant_derivatives, plant_step

CFG = jaxvcs.Config(controller="legendre", horizon=0.3)


@functools.lru_cache(maxsize=None)
def params():
    return jaxvcs.paper_params(CFG)


def _state(p):
    return PlantState(q=p.q0 + jnp.array([0.02, -0.03, 0.01]), qd=jnp.array([0.3, -0.2, 0.05]),
                      ia=jnp.array([1.5, -0.7, 2.0]))


def test_plant_derivatives_are_the_closed_loops():
    """Same dynamics as the closed loop's right-hand side at the voltage it applied."""
    p = params()
    ps = _state(p)
    ctrl = jaxvcs.initial_state(p, CFG).ctrl
    x = Continuous(q=ps.q, qd=ps.qd, ia=ps.ia, ctrl=ctrl, cf=jnp.zeros(()))
    t = jnp.asarray(4.5)   # after the disturbance onset: phi = 1 V enters dIa/dt
    xdot, s = jax.jit(lambda x: derivatives(CFG, p, x, t, jnp.zeros(3), None))(x)
    d = jax.jit(lambda ps, v: plant_derivatives(p, ps, v, t))(ps, s["v"])
    np.testing.assert_allclose(d.q, xdot.q, rtol=1e-14)
    np.testing.assert_allclose(d.qd, xdot.qd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d.ia, xdot.ia, rtol=1e-12, atol=1e-9)


def test_plant_step_matches_scipy_open_loop_under_constant_voltage():
    """A lax.scan of plant_step against solve_ivp (Radau, tight tolerances) of the
    SCARA + motor equations written independently in experiments/scipy_baseline.py."""
    from experiments import scipy_baseline as sb
    p = params()
    p = p._replace(scenario=p.scenario._replace(dist_amp=jnp.asarray(0.0)))
    cfg = jaxvcs.Config(controller="legendre", dt=1e-4, horizon=0.1)
    v = jnp.array([3.0, -2.0, 1.0])
    ps0 = PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3))

    @jax.jit
    def run(ps0):
        def body(ps, k):
            return plant_step(p, ps, v, k * cfg.dt, cfg), None
        return jax.lax.scan(body, ps0, jnp.arange(cfg.n_steps))[0]

    end = run(ps0)

    def rhs(t, z):
        q, qd, ia = z[0:3], z[3:6], z[6:9]
        m = sb.JM / sb.GEAR * np.eye(3) + sb.GEAR * sb.mass_matrix(q)
        qdd = np.linalg.solve(m, sb.KM * ia - sb.BM / sb.GEAR * qd
                              - sb.GEAR * sb.bias_forces(q, qd))
        dia = (np.asarray(v) - sb.R_A * ia - sb.KR * qd) / sb.L_A
        return np.concatenate([qd, qdd, dia])

    z0 = np.concatenate([np.asarray(p.q0), np.zeros(6)])
    ref = solve_ivp(rhs, (0.0, cfg.horizon), z0, method="Radau", rtol=1e-11, atol=1e-12).y[:, -1]
    got = np.concatenate([end.q, end.qd, end.ia])
    assert np.max(np.abs(got[3:] - z0[3:])) > 0.1   # the arm did move
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-8)


def test_measure_quantizes_encoders_within_half_a_count():
    p = params()
    counts = 500.0
    pq = p._replace(scenario=p.scenario._replace(encoder_counts=jnp.asarray(counts)))
    m_of = jax.jit(lambda prm, q: measure(prm, PlantState(q, jnp.zeros(3), jnp.zeros(3)),
                                          jnp.zeros(3), 0.0))
    rng = np.random.default_rng(0)
    res = 2 * np.pi * np.asarray(p.motors.r) / counts      # joint resolution, rad or m
    errs = []
    for _ in range(20):
        q = p.q0 + rng.uniform(-0.3, 0.3, 3)
        m = m_of(pq, q)
        err = np.abs(np.asarray(m.q) - np.asarray(q))
        assert np.all(err <= res / 2 * (1 + 1e-9))
        np.testing.assert_allclose(np.asarray(m.q) / res, np.round(np.asarray(m.q) / res),
                                   atol=1e-6)   # a whole number of counts
        errs.append(err / res)
        # X is the true kinematics at the encoder reading
        np.testing.assert_allclose(m.x, jaxvcs.forward_kinematics(true_plant(pq)[0], m.q),
                                   atol=1e-12)
        np.testing.assert_array_equal(m_of(p, q).q, q)   # counts 0: ideal encoders
    assert np.max(errs) > 0.3   # the bound is not vacuous: errors come near half a count


def test_measure_current_rate_is_the_plants():
    p = params()
    ps = _state(p)
    v = jnp.array([5.0, -3.0, 50.0])   # the last one is clipped to v_max = 40 V
    m = measure(p, ps, v, 4.5)
    np.testing.assert_allclose(m.ia_dot, plant_derivatives(p, ps, v, 4.5).ia, rtol=1e-14)
    np.testing.assert_array_equal(m.ia, ps.ia)
    np.testing.assert_array_equal(m.qd, ps.qd)


@pytest.mark.slow
def test_continuous_loop_voltages_replayed_under_a_zoh_converge_at_first_order():
    """The continuous loop varies v inside each RK4 step, so a replay of its recorded
    voltages (v at each step's start, held over the step) through plant_step is not
    exact: it differs at first order in dt, and only by that."""
    errs = []
    for dt in (1e-3, 5e-4):
        cfg = jaxvcs.Config(controller="legendre", dt=dt, horizon=0.2)
        p = jaxvcs.paper_params(cfg)
        r = jaxvcs.rollout(p, cfg)

        @jax.jit
        def replay(v):
            def body(ps, kv):
                k, vk = kv
                return plant_step(p, ps, vk, k * cfg.dt, cfg), ps.q
            ps0 = PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3))
            return jax.lax.scan(body, ps0, (jnp.arange(cfg.n_steps), v))[1]

        errs.append(float(np.max(np.abs(replay(r.trajectory.v) - r.trajectory.q))))
    assert errs[0] < 3e-4 and errs[1] < errs[0]
    assert 1.7 < errs[0] / errs[1] < 2.3, errs
