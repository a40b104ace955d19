"""The speed choices change speed only: every layout, solver and checkpointing scheme
gives the same numbers as its plain counterpart (short horizons: the identities do not
need 6 s)."""

import json
import os
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.sim.closed_loop import batched, checkpoint_segment
from jaxvcs.core.named import leaf_names, named_leaves, replace_named
from jaxvcs.studies.scenarios import sample_scenarios


def _cf(cfg, p):
    return float(jaxvcs.rollout(p, cfg).cf)


@pytest.mark.slow
def test_stage_carry_layouts_give_the_same_rollout():
    cfg = jaxvcs.Config(controller="legendre", horizon=0.2, record="summary")
    p = jaxvcs.paper_params(cfg)
    packed = jaxvcs.rollout(p, cfg.replace(stage_carry="packed"))
    tree = jaxvcs.rollout(p, cfg.replace(stage_carry="tree"))
    for a, b in zip(jax.tree_util.tree_leaves(packed), jax.tree_util.tree_leaves(tree)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)
    assert batched(cfg).stage_carry == "tree"
    assert batched(cfg.replace(stage_carry="packed")).stage_carry == "packed"  # user's choice
    with pytest.raises(ValueError, match="stage_carry"):
        jaxvcs.Config(stage_carry="diagonal")


@pytest.mark.slow
def test_newton_and_fixed_point_solve_the_same_algebraic_loop():
    """The conventional controller's dIa/dt loop: 6 Newton steps, a fixed-point iteration
    run far past convergence and the default (30 fixed-point iterations) agree."""
    cfg = jaxvcs.Config(controller="conventional", horizon=0.1)
    assert cfg.ia_dot_solver == "fixed_point" and cfg.ia_dot_iterations == 30
    newton_cfg = cfg.replace(ia_dot_solver="newton", ia_dot_iterations=None)
    assert newton_cfg.ia_dot_iterations == 6
    p = jaxvcs.paper_params(cfg)
    newton = jaxvcs.rollout(p, newton_cfg)
    fixed = jaxvcs.rollout(p, cfg.replace(ia_dot_iterations=200))
    default = jaxvcs.rollout(p, cfg)
    np.testing.assert_allclose(float(newton.cf), float(fixed.cf), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(newton.trajectory.v_cmd),
                               np.asarray(fixed.trajectory.v_cmd), rtol=0, atol=1e-8)
    np.testing.assert_allclose(float(default.cf), float(fixed.cf), rtol=1e-7)


@pytest.mark.parametrize("n", [1, 7, 12, 100, 6000, 97])
def test_checkpoint_segment_is_near_sqrt(n):
    s = checkpoint_segment(n)
    assert 1 <= s <= n
    if n % s == 0:
        assert abs(s - n ** 0.5) <= max(2.0, 0.75 * n ** 0.5)
    else:  # a prime-ish n: round(sqrt(n)) with a tail scan
        assert s == max(1, round(n ** 0.5))


@pytest.mark.slow
def test_checkpointed_reverse_gradient_equals_forward_mode(horizon=0.097):
    """<grad, v> from two-level-checkpointed reverse mode equals the forward-mode
    directional derivative along a random direction v over all gains (one jvp: an
    identity that fails for any wrong cotangent, at a fraction of jacfwd's compile).
    97 steps: segments of 10 and a tail scan of 7, so both paths are differentiated.
    (forward_max=0: reverse mode itself, not the forward Jacobian jaxvcs.cost uses for a
    few gains, tests/test_forward_rule.py.)"""
    cfg = batched(jaxvcs.Config(controller="legendre", horizon=horizon, record="summary"))
    tpl = jaxvcs.paper_params(cfg)
    sc = jax.tree_util.tree_map(jnp.asarray, sample_scenarios("robustness", 2, seed=3))
    names = leaf_names(tpl.gains)
    g0 = jnp.stack([named_leaves(tpl.gains)[f] for f in names])
    seg = checkpoint_segment(cfg.n_steps)
    v = jnp.asarray(np.random.default_rng(0).normal(size=g0.shape)) * g0

    def loss(gv, segment=None):
        p = tpl._replace(gains=replace_named(tpl.gains, dict(zip(names, gv))))
        return jnp.mean(jax.vmap(
            lambda s: jaxvcs.cost(p._replace(scenario=s), cfg, segment, forward_max=0))(sc))

    value, directional = jax.jit(lambda g: jax.jvp(loss, (g,), (v,)))(g0)
    value_ckpt, grad = jax.jit(jax.value_and_grad(lambda g: loss(g, seg)))(g0)
    assert np.count_nonzero(np.asarray(grad)) >= 5   # the test can fail: gains move Cf
    np.testing.assert_allclose(float(grad @ v), float(directional), rtol=1e-9)
    np.testing.assert_allclose(float(value_ckpt), float(value), rtol=1e-14)


def test_xla_flag_helpers_refuse_once_jax_runs_and_never_combine():
    from jaxvcs.jobs import xla_flags
    jnp.zeros(1).block_until_ready()            # the backend is running now
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert xla_flags.use_host_devices(3, warn=False) is False
        assert xla_flags.use_fast_compile() is True     # conftest set them: nothing to do
    with pytest.warns(RuntimeWarning, match="before JAX starts"):
        assert xla_flags.use_host_devices(3) is False
    # conftest's compile-fast flags are set: multi-output fusion is refused (they crash
    # XLA:CPU together)
    with pytest.warns(RuntimeWarning, match="crash XLA"):
        assert xla_flags.use_multi_output_fusion() is False


def _cf_by_scenario(path):
    body = json.loads(path.read_text())
    res = body["controllers"]["legendre"]
    return np.asarray(res["metrics"]["cf"], float)


@pytest.mark.slow
def test_montecarlo_command_uses_every_core_by_default(tmp_path):
    """``jaxvcs montecarlo`` in a fresh process: multi-output fusion on, one host device
    per core, the chunk sharded over them; the same Cf as this process's plain run."""
    from jaxvcs.cli import main
    # --no-figure: what is asserted is the flags, the devices and Cf; the figure (and the
    # full-record path runs and traces drawn for it) are other tests' (test_montecarlo_figure)
    args = ["montecarlo", "--n", "4", "--chunk", "4", "--horizon", "0.05", "--no-figure"]
    fresh, plain = tmp_path / "fresh.json", tmp_path / "plain.json"
    code = ("import os, sys; from jaxvcs.cli import main;"
            f"rc = main({args + ['--host-devices', '2', '--out', str(fresh)]!r});"
            "print('FLAGS', os.environ['XLA_FLAGS']); sys.exit(rc)")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "xla_cpu_use_multi_output_fusion" in r.stdout
    assert "--xla_force_host_platform_device_count=2" in r.stdout
    assert json.loads(fresh.read_text())["n_devices"] == 2
    assert main(args + ["--out", str(plain)]) == 0      # this process: 1 device, no fusion
    a, b = _cf_by_scenario(fresh), _cf_by_scenario(plain)
    assert a.shape == (4,) and np.all(a > 0)
    np.testing.assert_allclose(a, b, rtol=2e-5)         # float32 runs: rounding only


@pytest.mark.parametrize("group", [1, 3, 4, 10, 16])   # 10 = 3 + 3 + 3 + 1 padded, ...
@pytest.mark.slow
def test_grouped_forward_jacobian_equals_jacfwd(group):
    from jaxvcs.core.autodiff import value_and_jacfwd

    def fun(x):
        return jnp.sin(x) @ jnp.cos(x[::-1]) * x[0], dict(square=x ** 2)

    x = jnp.linspace(0.1, 2.0, 10)
    (value, aux), jac = jax.jit(lambda z: value_and_jacfwd(fun, z, group, has_aux=True))(x)
    np.testing.assert_allclose(jac, jax.jacfwd(lambda z: fun(z)[0])(x), rtol=1e-13)
    np.testing.assert_allclose(value, fun(x)[0], rtol=1e-15)
    np.testing.assert_allclose(aux["square"], x ** 2, rtol=1e-15)
    v2, jac2 = value_and_jacfwd(lambda z: jnp.outer(z, z), x, group)   # matrix output
    np.testing.assert_allclose(jac2, jax.jacfwd(lambda z: jnp.outer(z, z))(x), rtol=1e-15)
    with pytest.raises(ValueError, match="group"):
        value_and_jacfwd(fun, x, 0)
