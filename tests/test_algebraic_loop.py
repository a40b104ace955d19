"""The conventional controller's dIa/dt algebraic loop: Config(ia_dot_solver="direct")
against the converged fixed-point iteration, the root checked through the loop's open
path, derivatives against finite differences, float32, and Cf of Simulation 1."""

import pytest
import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from experiments.cases import CASES
from jaxvcs.sim import closed_loop
from jaxvcs.sim.closed_loop import Continuous

BASE = jaxvcs.Config(controller="conventional")
N = 200


@functools.lru_cache(maxsize=None)
def params(dtype=jnp.float64):
    return jaxvcs.paper_params(BASE, dtype=dtype)


@functools.lru_cache(maxsize=None)
def evaluator(config):
    """jit(vmap) of the loop's samples (eta, v, dIa/dt) at given states and guesses."""
    def one(p, q, qd, ia, t, guess):
        x = Continuous(q, qd, ia, (), jnp.zeros((), q.dtype))
        xdot, s = closed_loop.derivatives(config, p, x, t, guess, None)
        return s["eta"], s["v"], xdot.ia
    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0)))


def states(seed=0, spread=0.02):
    """Random states around the start of the path, and the cold guess 0: half with joint
    offsets of `spread` rad, rates ~0.5 rad/s, currents ~3 A and t in [0, 6] s (the path
    then is far: most of them saturate some motor), half 100 times smaller and t in
    [0, 0.06] s (most of them do not)."""
    rng = np.random.default_rng(seed)
    scale = np.where(np.arange(N) < N // 2, 1.0, 0.01)[:, None]
    q = np.asarray(params().q0) + scale * rng.normal(0, spread, (N, 3))
    return (q, scale * rng.normal(0, 0.5, (N, 3)), scale * rng.normal(0, 3.0, (N, 3)),
            6.0 * scale[:, 0] * rng.uniform(0, 1, N), np.zeros((N, 3)))


def residual(eta, ia_dot, st):
    """The loop's open path (ia_dot="previous_step": eta from the given dIa/dt, then
    the voltage and the motors' dIa/dt): a root reproduces its own eta and dIa/dt."""
    open_loop = evaluator(BASE.replace(ia_dot="previous_step"))
    eta2, _, ia_dot2 = open_loop(params(), *st[:4], ia_dot)
    return (np.abs(np.asarray(eta2) - np.asarray(eta)),
            np.max(np.abs(np.asarray(ia_dot2) - np.asarray(ia_dot)), axis=1))


@pytest.mark.slow
def test_direct_is_the_converged_fixed_point_and_a_root_where_it_does_not_converge():
    st = states()
    eta_d, v_d, iad_d = evaluator(BASE.replace(ia_dot_solver="direct"))(params(), *st)
    eta_f, v_f, iad_f = evaluator(BASE.replace(ia_dot_iterations=200))(params(), *st)
    d_eta_f, _ = residual(eta_f, iad_f, st)
    converged = d_eta_f < 1e-12 * np.asarray(eta_f)
    saturated = np.any(np.abs(np.asarray(v_f)) >= 40.0 - 1e-9, axis=1)
    assert converged.sum() > N // 2 and (converged & saturated).sum() > 20
    assert (converged & ~saturated).sum() > 5
    c = converged
    np.testing.assert_allclose(np.asarray(eta_d)[c], np.asarray(eta_f)[c], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(v_d)[c], np.asarray(v_f)[c], rtol=0, atol=1e-9)
    # every direct solution is a root of the loop, also where the fixed-point iteration
    # oscillates (G' < -1 at the root) and does not converge
    d_eta, d_iad = residual(eta_d, iad_d, st)
    assert np.max(d_eta / np.asarray(eta_d)) < 1e-10
    assert np.max(d_iad / (1 + np.max(np.abs(np.asarray(iad_d)), axis=1))) < 1e-10
    if (~converged).any():
        assert np.max(d_eta_f[~converged]) > 1e-6   # the fixed point there is no root


def test_direct_warm_started_near_the_root():
    """As in the closed loop: the guess is the previous step's dIa/dt, near the root."""
    st = states(seed=1, spread=0.005)
    _, _, iad = evaluator(BASE.replace(ia_dot_solver="direct"))(params(), *st)
    rng = np.random.default_rng(2)
    warm = st[:4] + (np.asarray(iad) * (1 + 0.3 * rng.normal(size=(N, 3))),)
    eta_d, v_d, _ = evaluator(BASE.replace(ia_dot_solver="direct"))(params(), *warm)
    eta_f, v_f, iad_f = evaluator(BASE.replace(ia_dot_iterations=200))(params(), *warm)
    c = residual(eta_f, iad_f, warm)[0] < 1e-12 * np.asarray(eta_f)
    assert c.sum() > N // 2
    np.testing.assert_allclose(np.asarray(eta_d)[c], np.asarray(eta_f)[c], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(v_d)[c], np.asarray(v_f)[c], rtol=0, atol=1e-9)


def _eta_of(theta, st, i, which):
    """eta at state i as a function of one scalar: a joint offset or the gain l_bound."""
    q, qd, ia, t, g = (jnp.asarray(x[i:i + 1]) for x in st)
    p = params()
    if which == "q":
        q = q + theta * jnp.array([1.0, -0.5, 0.2])
    else:
        p = p._replace(gains=p.gains._replace(l_bound=p.gains.l_bound + theta))
    return evaluator(BASE.replace(ia_dot_solver="direct"))(p, q, qd, ia, t, g)[0][0]


@pytest.mark.slow
def test_direct_derivatives_match_finite_differences():
    st = states(seed=3, spread=0.005)
    _, v, _ = evaluator(BASE.replace(ia_dot_solver="direct"))(params(), *st)
    sat = np.any(np.abs(np.asarray(v)) >= 40.0 - 1e-9, axis=1)
    picks = [int(np.argmax(sat)), int(np.argmax(~sat))]    # one saturated, one not
    for i in picks:
        for which, h in (("q", 1e-6), ("l", 1e-7)):
            f = functools.partial(_eta_of, st=st, i=i, which=which)
            fd = (f(h) - f(-h)) / (2 * h)
            _, fwd = jax.jvp(f, (0.0,), (1.0,))
            rev = jax.grad(f)(0.0)
            np.testing.assert_allclose(float(fwd), float(fd), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(float(rev), float(fd), rtol=1e-5, atol=1e-6)


def test_direct_in_float32():
    st = states(seed=4, spread=0.005)
    eta64, v64, _ = evaluator(BASE.replace(ia_dot_solver="direct"))(params(), *st)
    st32 = tuple(np.asarray(x, np.float32) for x in st)
    eta32, v32, _ = evaluator(BASE.replace(ia_dot_solver="direct"))(params(jnp.float32), *st32)
    assert np.asarray(eta32).dtype == np.float32 and np.all(np.isfinite(np.asarray(eta32)))
    np.testing.assert_allclose(np.asarray(eta32), np.asarray(eta64), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(v32), np.asarray(v64), rtol=0, atol=2e-3)


@pytest.mark.slow
def test_simulation_1_cf_direct_equals_converged_fixed_point():
    case = CASES["sim1_conventional"]
    cf = {}
    for name, kw in (("direct", dict(ia_dot_solver="direct")),
                     ("fixed_point", dict(ia_dot_solver="fixed_point", ia_dot_iterations=200))):
        cfg = case.config(horizon=1.0, dt=5e-4, record="summary", **kw)
        cf[name] = float(jaxvcs.rollout(case.params(cfg), cfg).cf)
    assert abs(cf["direct"] / cf["fixed_point"] - 1) < 1e-6
