"""The exponential integrator (Config(integrator="etdrk4")): its phi functions, exactness
on linear problems, RK4 where nothing is stiff, the closed loop beyond RK4's L/R limit,
and its derivatives (forward and reverse against finite differences)."""

import functools

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

import jaxvcs
from jaxvcs.sim.integrators import etdrk4, phi_functions, rk4
from jaxvcs.sim.validation import stable_step


@pytest.mark.parametrize("z", [-40.0, -6.3, -1.0 - 1e-12, -1.0 + 1e-12, -0.5, -1e-3,
                               -1e-9, 0.0, 0.7])
def test_phi_functions_against_their_integral_definition(z):
    """phi_k(z) = int_0^1 e^{(1 - s) z} s^{k-1} / (k-1)! ds, by mpmath quadrature."""
    mpmath.mp.dps = 30
    want = [mpmath.e ** z] + [
        mpmath.quad(lambda s, k=k: mpmath.e ** ((1 - s) * z) * s ** (k - 1)
                    / mpmath.factorial(k - 1), [0, 1]) for k in (1, 2, 3)]
    got = phi_functions(jnp.asarray(z, jnp.float64))
    np.testing.assert_allclose([float(g) for g in got], [float(w) for w in want], rtol=1e-13)
    got32 = phi_functions(jnp.asarray(z, jnp.float32))
    np.testing.assert_allclose([float(g) for g in got32], [float(w) for w in want], rtol=2e-6)


def _run(scheme, f, x0, dt, n):
    def body(k, x):
        return scheme(f, x, k * dt, dt)[0]
    return jax.jit(lambda x: jax.lax.fori_loop(0, n, body, x))(x0)


@pytest.mark.parametrize("stages", ["krogstad", "cox_matthews"])
def test_exact_for_a_linear_mode_with_constant_forcing(stages):
    """x' = lam x + b has x(t) = e^{lam t} x0 + (e^{lam t} - 1) b / lam: exact at any
    step, even lam dt = -50 (RK4 is unstable beyond -2.785)."""
    lam, b, x0, dt, n = -5000.0, 3.0, 1.5, 1e-2, 7
    f = lambda x, t: (dict(a=lam * x["a"] + b), 0.0)
    out = _run(lambda f_, x, t, h: etdrk4(f_, x, t, h, dict(a=lam), stages=stages), f,
               dict(a=jnp.asarray(x0)), dt, n)
    T = n * dt
    exact = np.exp(lam * T) * x0 + np.expm1(lam * T) * b / lam
    np.testing.assert_allclose(float(out["a"]), exact, rtol=1e-13)


def test_reduces_to_rk4_where_nothing_is_stiff_and_converges_at_fourth_order():
    def f(x, t):
        return dict(a=-50.0 * x["a"] + jnp.sin(3 * t) + x["b"], b=jnp.cos(t) * x["a"]), 0.0
    x0 = dict(a=jnp.asarray(1.0), b=jnp.asarray(0.5))
    # lam = 0 on every leaf: classical RK4, the same rounding
    e0 = _run(lambda f_, x, t, h: etdrk4(f_, x, t, h, dict(a=0.0, b=0.0)), f, x0, 0.01, 100)
    r0 = _run(rk4, f, x0, 0.01, 100)
    for k in e0:
        np.testing.assert_allclose(float(e0[k]), float(r0[k]), rtol=1e-14, atol=1e-16)
    ref = _run(rk4, f, x0, 1e-4, 10000)
    errs = []
    for dt in (0.1, 0.05, 0.025):
        e = _run(lambda f_, x, t, h: etdrk4(f_, x, t, h, dict(a=-50.0, b=0.0)), f, x0, dt,
                 int(round(1 / dt)))
        errs.append(abs(float(e["b"] - ref["b"])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.0), (errs, orders)   # lam dt = -5 .. -1.25: stiff regime


SHORT = 1.0


@functools.lru_cache(maxsize=None)
def small_l_case():
    """The paper's Legendre case with L at 0.3 of Table 3: RK4's limit is 0.66 ms."""
    cfg = jaxvcs.Config(controller="legendre", horizon=SHORT, record="summary")
    p = jaxvcs.paper_params(cfg)
    p = p._replace(scenario=p.scenario._replace(l_scale=jnp.asarray(0.3)))
    ref = float(jaxvcs.rollout(p, cfg.replace(dt=1.25e-4)).cf)
    return cfg, p, ref


@pytest.mark.slow
def test_closed_loop_beyond_the_rk4_limit():
    cfg, p, ref = small_l_case()
    assert stable_step(p, cfg) < 1e-3          # RK4 at 1 ms is beyond its limit here
    rk = jaxvcs.rollout(p, cfg.replace(dt=1e-3))
    assert float(rk.stats.failed) > 0               # diverges: frozen and flagged
    cfg_e = cfg.replace(dt=4e-3, integrator="etdrk4")
    jaxvcs.validate(p, cfg_e)                   # the L/R limit does not apply
    ex = jaxvcs.rollout(p, cfg_e)
    assert float(ex.stats.failed) == 0 and np.isfinite(float(ex.cf))
    assert abs(float(ex.cf) / ref - 1) < 1e-3


@pytest.mark.slow
def test_closed_loop_at_one_millisecond_is_close_to_rk4():
    cfg = jaxvcs.Config(controller="legendre", horizon=0.3, record="summary")
    p = jaxvcs.paper_params(cfg)
    rk = float(jaxvcs.rollout(p, cfg).cf)
    ex = float(jaxvcs.rollout(p, cfg.replace(integrator="etdrk4")).cf)
    assert 0 < abs(ex / rk - 1) < 1e-5   # a different scheme, the same limit


@pytest.mark.slow
def test_derivatives_forward_and_reverse_match_finite_differences():
    """d Cf / d (k1, gamma, L scale) at 2.5 ms (beyond RK4's limit at this L): jvp and
    the checkpointed reverse-mode gradient against central differences."""
    cfg, p, _ = small_l_case()
    cfg = cfg.replace(dt=2.5e-3, integrator="etdrk4", horizon=0.5)

    def cf(v):
        q = p._replace(gains=jaxvcs.replace_named(p.gains, dict(k1=v[0], gamma=v[1])),
                       scenario=p.scenario._replace(l_scale=v[2]))
        return jaxvcs.cost(q, cfg)

    v0 = jnp.asarray([200.0, 1000.0, 0.3])
    f = jax.jit(cf)
    fd = []
    for i in range(3):
        h = 1e-4 * float(v0[i])
        e = jnp.zeros(3).at[i].set(h)
        fd.append((float(f(v0 + e)) - float(f(v0 - e))) / (2 * h))
    fd = np.array(fd)
    fwd = np.asarray(jax.jit(jax.jacfwd(cf))(v0))
    seg = jaxvcs.sim.closed_loop.checkpoint_segment(cfg.n_steps)
    rev = np.asarray(jax.jit(jax.grad(lambda v: jaxvcs.sim.closed_loop.cost(
        p._replace(gains=jaxvcs.replace_named(p.gains, dict(k1=v[0], gamma=v[1])),
                   scenario=p.scenario._replace(l_scale=v[2])), cfg, seg,
        forward_max=0)))(v0))
    assert np.all(np.abs(fd) > 0)
    np.testing.assert_allclose(fwd, fd, rtol=1e-4)
    np.testing.assert_allclose(rev, fwd, rtol=1e-10)
