"""Structural identities of the rigid-body dynamics, for the SCARA and the Puma 560.

These hold for any correct serial-chain model whatever its numbers: D(q) symmetric positive
definite, Ddot - 2C skew-symmetric for the Christoffel C, conservation of energy of the
unactuated arm, J = dX/dq, batching and differentiation consistency, and the exact effect
of a point-mass payload.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.model.robot import PRISMATIC, with_payload

N_SAMPLES = 10

ROBOTS = {"scara": jaxvcs.scara(), "puma560": jaxvcs.puma560()}
ROBOT_IDS = sorted(ROBOTS)


jit = jax.jit   # the compile-fast XLA settings come from tests/conftest.py (process-wide)


mass_matrix = jit(jaxvcs.mass_matrix)
inverse_dynamics = jit(jaxvcs.inverse_dynamics)
jacobian = jit(jaxvcs.jacobian)
jacfwd_fk = jit(jax.jacfwd(jaxvcs.forward_kinematics, argnums=1))
batched_mass_matrix = jit(jax.vmap(jaxvcs.mass_matrix, in_axes=(None, 0)))


bias_forces = jit(jaxvcs.bias_forces)
gravity_forces = jit(jaxvcs.gravity_forces)


@jit
def mass_matrix_derivatives(robot, q, qd):
    """dD/dq ([i, j, k] = dD_ij / dq_k, by jacfwd) and Ddot = dD/dq [qd] (by jvp)."""
    dd = jax.jacfwd(jaxvcs.mass_matrix, argnums=1)(robot, q)
    ddot = jax.jvp(lambda x: jaxvcs.mass_matrix(robot, x), (q,), (qd,))[1]
    return dd, ddot


def christoffel_c(dd, qd):
    """C(q, qd) from the Christoffel symbols of the first kind of D.

    C_ij = sum_k c_ijk qd_k,  c_ijk = (dD_ij/dq_k + dD_ik/dq_j - dD_jk/dq_i) / 2.
    """
    c = 0.5 * (dd + np.transpose(dd, (0, 2, 1)) - np.transpose(dd, (2, 1, 0)))
    return np.einsum("ijk,k->ij", c, qd)


def random_states(robot, rng, n, qd_scale=2.0):
    nd = robot.n_dof
    prismatic = np.array([robot.joint_types[i] == PRISMATIC for i in robot.active])
    q = rng.uniform(-np.pi, np.pi, (n, nd))
    q[:, prismatic] = rng.uniform(-0.5, 0.5, (n, int(prismatic.sum())))
    qd = rng.uniform(-qd_scale, qd_scale, (n, nd))
    qdd = rng.uniform(-5.0, 5.0, (n, nd))
    return q, qd, qdd


def rel_err(value, reference):
    value, reference = np.asarray(value), np.asarray(reference)
    return np.linalg.norm(value - reference) / max(np.linalg.norm(reference), 1e-300)


# --- (a) D(q) symmetric positive definite ---------------------------------------------


@pytest.mark.parametrize("name", ROBOT_IDS)
def test_mass_matrix_spd(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(1)
    n = robot.n_dof
    for q, _, _ in zip(*random_states(robot, rng, N_SAMPLES)):
        d = np.asarray(mass_matrix(robot, q))
        # mass_matrix symmetrizes its RNEA columns; check the raw columns are symmetric:
        # D e_k = tau(q, 0, e_k) - tau(q, 0, 0)
        zero = np.zeros(n)
        grav = np.asarray(inverse_dynamics(robot, q, zero, zero))
        raw = np.stack([np.asarray(inverse_dynamics(robot, q, zero, e)) - grav
                        for e in np.eye(n)], axis=1)
        scale = np.abs(d).max() + np.abs(grav).max()
        np.testing.assert_allclose(raw, raw.T, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(raw, d, rtol=0, atol=1e-13 * scale)
        eig = np.linalg.eigvalsh(d)
        assert eig.min() > 1e-8 * eig.max(), (name, q, eig)


# --- (b) Ddot - 2C skew-symmetric, C qd = bias - G -----------------------------------


@pytest.mark.parametrize("name", ROBOT_IDS)
@pytest.mark.slow
def test_christoffel_skew_symmetry(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(2)
    worst_skew = worst_cqd = 0.0
    for q, qd, _ in zip(*random_states(robot, rng, N_SAMPLES)):
        dd, ddot = map(np.asarray, mass_matrix_derivatives(robot, q, qd))
        c = christoffel_c(dd, qd)
        # Ddot from the same derivative tensor: a consistency check of jvp vs jacfwd
        np.testing.assert_allclose(ddot, dd @ qd, rtol=0, atol=1e-12 * np.abs(ddot).max())
        n = ddot - 2.0 * c
        worst_skew = max(worst_skew, np.linalg.norm(n + n.T) / np.linalg.norm(ddot))
        cqd = np.asarray(bias_forces(robot, q, qd)) - np.asarray(gravity_forces(robot, q))
        worst_cqd = max(worst_cqd, rel_err(c @ qd, cqd))
    print(f"{name}: |N + N^T| / |Ddot| <= {worst_skew:.1e}, C qd vs bias - G {worst_cqd:.1e}")
    assert worst_skew < 1e-12
    assert worst_cqd < 1e-12


# --- (c) energy of the unactuated arm is conserved ----------------------------------


RK4_NODE = (0.0, 0.5, 0.5, 1.0)           # stage s evaluates f at x + NODE[s] dt k_{s-1}
RK4_WEIGHT = (1 / 6, 2 / 6, 2 / 6, 1 / 6)  # x_next = x + dt sum_s WEIGHT[s] k_s


def _free_arm(robot, x):
    """xdot of the unactuated arm, qdd = D^-1 (-(C qd + G)), and (kinetic, potential) energy."""
    n = robot.n_dof
    q, qd = x[:n], x[n:]
    d = jaxvcs.mass_matrix(robot, q)
    qdd = jnp.linalg.solve(d, -jaxvcs.bias_forces(robot, q, qd))
    return jnp.concatenate([qd, qdd]), 0.5 * qd @ d @ qd, jaxvcs.potential_energy(robot, q)


@functools.partial(jax.jit, static_argnums=(3,))
def energies_along_rk4(robot, x0, dt, steps):
    """(kinetic, potential) energy at t = 0, dt, ..., steps dt of classical RK4, fixed step.

    The scan runs over the 4 stages of each step (and one last stage-0 evaluation), so the
    dynamics appear once in the compiled graph instead of four times (compile time is what
    costs here); the energies are those of the stage-0 evaluations, i.e. at the steps.
    """
    node = jnp.asarray(RK4_NODE, x0.dtype)
    weight = jnp.asarray(RK4_WEIGHT, x0.dtype)

    def stage(carry, s):
        x, k_prev, acc = carry
        k, kinetic, potential = _free_arm(robot, x + node[s] * dt * k_prev)
        acc = jnp.where(s == 0, 0.0, acc) + weight[s] * k
        x = jnp.where(s == 3, x + dt * acc, x)
        return (x, k, acc), (kinetic, potential)

    stages = jnp.concatenate([jnp.tile(jnp.arange(4), steps), jnp.zeros(1, int)])
    zero = jnp.zeros_like(x0)
    _, (kinetic, potential) = jax.lax.scan(stage, (x0, zero, zero), stages)
    return kinetic[::4], potential[::4]


@pytest.mark.parametrize("name", ROBOT_IDS)
@pytest.mark.slow
def test_energy_conserved_rk4(name):
    """Total energy of the free arm over 1 s of RK4, from a random state.

    Scale: the largest kinetic energy on the path (the energy exchanged with gravity; the
    potential's zero is arbitrary). RK4 is 4th order, so the energy drift over a fixed
    horizon is C dt^4 + round-off: we run dt = 10 ms and 5 ms (the same 200-step scan, the
    first one read up to t = 1 s) and require (i) drift(5 ms) < 5e-7 relative and (ii) the
    drift ratio 2^4 = 16 within [12, 20], i.e. the drift is the truncation error of a
    conservative system. A wrong C or G gives an O(1) drift that does not shrink with dt
    (ratio ~1). Measured (seeded state): SCARA 1.4e-13 at 5 ms, ratio 16.3; Puma 8.8e-8 at
    5 ms, ratio 14.8 (the Puma's light wrist moves fastest and sets C). The SCARA stays
    above the round-off floor (~1e-15 here) so its ratio is meaningful too.
    """
    robot = ROBOTS[name]
    q, qd, _ = random_states(robot, np.random.default_rng(3), 1, qd_scale=1.0)
    x0 = jnp.asarray(np.concatenate([q[0], qd[0]]))
    drifts = {}
    for dt, horizon_steps in ((0.01, 100), (0.005, 200)):
        kinetic, potential = map(np.asarray, energies_along_rk4(robot, x0, dt, 200))
        kinetic, potential = kinetic[:horizon_steps + 1], potential[:horizon_steps + 1]
        e = kinetic + potential
        drifts[dt] = np.abs(e - e[0]).max() / kinetic.max()
    ratio = drifts[0.01] / drifts[0.005]
    print(f"{name}: relative energy drift over 1 s {drifts[0.005]:.2e} (dt = 5 ms), "
          f"{drifts[0.01]:.2e} (dt = 10 ms), ratio {ratio:.1f}")
    assert drifts[0.005] < 5e-7
    assert 12.0 < ratio < 20.0


# --- (d) J = dX/dq ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOT_IDS)
def test_jacobian_is_derivative_of_fk(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(4)
    for q, _, _ in zip(*random_states(robot, rng, N_SAMPLES)):
        ref = jacfwd_fk(robot, q)
        assert rel_err(jacobian(robot, q), ref) < 1e-13


# --- (e) vmap == loop -----------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOT_IDS)
def test_vmap_mass_matrix(name):
    robot = ROBOTS[name]
    q, _, _ = random_states(robot, np.random.default_rng(5), N_SAMPLES)
    batch = np.asarray(batched_mass_matrix(robot, q))
    loop = np.stack([np.asarray(mass_matrix(robot, qi)) for qi in q])
    np.testing.assert_allclose(batch, loop, rtol=1e-13, atol=1e-13 * np.abs(loop).max())


# --- (f) gradients vs central finite differences --------------------------------------


def _scalar_of_bias(robot, q, qd, w):
    return jnp.dot(w, jaxvcs.bias_forces(robot, q, qd))


grad_scalar_of_bias = jit(jax.grad(_scalar_of_bias, argnums=(0, 1, 2)))
scalar_of_bias = jit(_scalar_of_bias)


@pytest.mark.slow
def test_grad_bias_forces_vs_finite_differences():
    """d/dq, d/dqd and d/d(every table entry) of w . (C qd + G), along random directions.

    SCARA only: it has all three joint types (revolute, prismatic, locked), and compiling
    the reverse-mode graph of the 6-link Puma alone costs ~15-30 s of CPU on this machine
    (the forward-mode derivatives of both robots are checked in the tests above).

    Central differences with h = 1e-5 (relative): truncation ~h^2 f''' ~ 1e-10, round-off
    ~eps |f| / h ~ 1e-11, so 1e-6 relative is a safe bound that still catches any error
    in a derivative term.
    """
    name = "scara"
    robot = ROBOTS[name]
    rng = np.random.default_rng(6)
    q, qd, _ = random_states(robot, rng, 3)
    for qi, qdi in zip(q, qd):
        w = rng.standard_normal(robot.n_dof)
        g_robot, g_q, g_qd = grad_scalar_of_bias(robot, qi, qdi, w)
        checks = [("q", g_q, lambda t, v: scalar_of_bias(robot, qi + t * v, qdi, w),
                   qi.shape, 1.0),
                  ("qd", g_qd, lambda t, v: scalar_of_bias(robot, qi, qdi + t * v, w),
                   qdi.shape, 1.0)]
        for field in ("dh", "mass", "com", "inertia", "gravity"):
            leaf = getattr(robot, field)
            scale = float(jnp.abs(leaf).max())

            def f(t, v, field=field, leaf=leaf):
                return scalar_of_bias(robot.replace(**{field: leaf + t * v}), qi, qdi, w)

            checks.append((field, getattr(g_robot, field), f, leaf.shape, scale))
        for label, grad, f, shape, scale in checks:
            v = rng.standard_normal(shape) * scale
            h = 1e-5
            fd = (float(f(h, v)) - float(f(-h, v))) / (2 * h)
            ad = float(jnp.sum(grad * v))
            assert abs(ad - fd) <= 1e-6 * max(abs(fd), abs(ad), 1e-3), (name, label, ad, fd)


# --- (g) a point-mass payload ---------------------------------------------------------


add_payload = jit(with_payload)
jacobian_rate_times_qd = jit(  # Jdot qd, Jdot = dJ/dq [qd]
    lambda robot, q, qd: jax.jvp(lambda x: jaxvcs.jacobian(robot, x), (q,), (qd,))[1] @ qd)
dmass_dpayload = jit(jax.jacfwd(
    lambda robot, m, q: jaxvcs.mass_matrix(with_payload(robot, m), q), argnums=1))


@pytest.mark.parametrize("name", ROBOT_IDS)
@pytest.mark.slow
def test_payload_point_mass(name):
    """A point mass m at the last frame origin X adds exactly m J^T J to D and
    m J^T (Xddot - g) = m J^T (J qdd + Jdot qd - g) to the inverse dynamics."""
    robot = ROBOTS[name]
    m = 2.5
    loaded = add_payload(robot, m)
    # mass and first moment (about the last frame origin) preserved, inertia PSD
    np.testing.assert_allclose(loaded.mass[-1], robot.mass[-1] + m, rtol=1e-15)
    np.testing.assert_allclose(loaded.mass[-1] * loaded.com[-1],
                               robot.mass[-1] * robot.com[-1], rtol=1e-14, atol=1e-15)
    assert np.linalg.eigvalsh(np.asarray(loaded.inertia[-1])).min() > -1e-14
    rng = np.random.default_rng(7)
    g = np.asarray(robot.gravity)
    for q, qd, qdd in zip(*random_states(robot, rng, N_SAMPLES)):
        j = np.asarray(jacobian(robot, q))
        d0, d1 = np.asarray(mass_matrix(robot, q)), np.asarray(mass_matrix(loaded, q))
        np.testing.assert_allclose(d1 - d0, m * j.T @ j, rtol=0,
                                   atol=1e-13 * np.abs(d1).max())
        acc = j @ qdd + np.asarray(jacobian_rate_times_qd(robot, q, qd))
        t0 = np.asarray(inverse_dynamics(robot, q, qd, qdd))
        t1 = np.asarray(inverse_dynamics(loaded, q, qd, qdd))
        np.testing.assert_allclose(t1 - t0, m * j.T @ (acc - g), rtol=0,
                                   atol=1e-12 * np.abs(t1).max())
        # the payload mass is a traced parameter: dD/dm = J^T J at any m
        np.testing.assert_allclose(dmass_dpayload(robot, m, q), j.T @ j, rtol=0,
                                   atol=1e-12 * np.abs(j.T @ j).max())
