"""The fusion barriers that only XLA's default fusion needs (jaxvcs.model.fusion): the
frames along the chain, the stacked mass matrix, a long chain's reflected-inertia factor,
the law's basis, mu and Gram factor, a pose or planar task's terms and its orientation
error are materialized unless the process compiles with multi-output fusion. Structure
only: with and without them a loop gives the same Cf to rounding. The barrier itself
(jaxvcs.model.smallmat.materialize) holds for a single value, which XLA's simplifier once
folded away; an ETDRK4 stage reads its coefficients as one row of one table."""

import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.jobs.xla_flags import MULTI_OUTPUT_FUSION_FLAG, multi_output_fusion_on
from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.studies.loaders import load_robot, load_task

EX = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")


@pytest.fixture(autouse=True)
def _fresh_traces():
    """These tests trace under both settings; JAX's in-memory caches would hand the later
    files of this worker whichever was traced last, so they are emptied afterwards (the
    suite's compile cache on disk is keyed by the program itself and stays)."""
    yield
    jax.clear_caches()


def _flags(monkeypatch, mof: bool):
    """XLA_FLAGS as a process started with (or without) multi-output fusion reads them
    (the running backend keeps the suite's own flags: only the traced structure moves)."""
    flags = os.environ.get("XLA_FLAGS", "").replace(MULTI_OUTPUT_FUSION_FLAG, "")
    monkeypatch.setenv("XLA_FLAGS", f"{flags} {MULTI_OUTPUT_FUSION_FLAG}" if mof else flags)
    jax.clear_caches()   # no trace made under the other setting is reused


def test_the_barrier_is_the_identity_and_absent_with_multi_output_fusion(monkeypatch):
    tree = dict(a=[jnp.float64(1.5), 2.0], b=(jnp.arange(3.0),))
    _flags(monkeypatch, True)
    assert multi_output_fusion_on()
    assert materialize_for_default_fusion(tree) is tree
    _flags(monkeypatch, False)
    assert not multi_output_fusion_on()
    f = jax.jit(lambda t: materialize_for_default_fusion(t))
    out = f(tree)
    assert "jaxvcs_materialize" in str(jax.make_jaxpr(materialize_for_default_fusion)(tree))
    for x, y in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(tree)):
        np.testing.assert_array_equal(x, y)
    # the identity for forward and reverse mode
    g = lambda s: materialize_for_default_fusion([s * s, jnp.sin(s)])
    np.testing.assert_allclose(jax.jacfwd(lambda s: sum(g(s)))(0.3), 0.6 + np.cos(0.3))
    np.testing.assert_allclose(jax.grad(lambda s: sum(g(s)))(0.3), 0.6 + np.cos(0.3))


def _cost_and_text(p, cfg):
    f = jax.jit(lambda kp: jaxvcs.cost(p._replace(gains=p.gains._replace(kp=kp)), cfg))
    return f.lower(p.gains.kp).as_text(), float(f(p.gains.kp))


@pytest.mark.slow
def test_a_pose_loop_gives_the_same_cf_with_and_without_the_barriers(monkeypatch):
    robot, motors, q_guess = load_robot(os.path.join(EX, "robots", "ur5e.urdf"))
    cfg = jaxvcs.Config(controller="legendre", integrator="etdrk4", dt=3e-3, horizon=0.09)
    p = jaxvcs.paper_params(cfg, robot=robot, motors=motors, dtype=jnp.float64,
                            task=load_task(os.path.join(EX, "tasks", "ur5e_pose_circle.toml")),
                            q_guess=q_guess)
    _flags(monkeypatch, False)
    text_barriers, cf_barriers = _cost_and_text(p, cfg)
    _flags(monkeypatch, True)
    text_plain, cf_plain = _cost_and_text(p, cfg)
    assert text_barriers != text_plain            # the test can fail: two programs
    assert cf_plain > 0
    np.testing.assert_allclose(cf_barriers, cf_plain, rtol=1e-13)


def test_a_position_task_gives_the_same_cf_with_and_without_the_barriers(monkeypatch):
    cfg = jaxvcs.Config(controller="legendre", horizon=0.03)
    p = jaxvcs.paper_params(cfg)
    _flags(monkeypatch, False)
    text_barriers, cf_barriers = _cost_and_text(p, cfg)
    _flags(monkeypatch, True)
    text_plain, cf_plain = _cost_and_text(p, cfg)
    assert text_barriers != text_plain            # the chain's frames, xi, mu
    assert cf_plain > 0
    np.testing.assert_allclose(cf_barriers, cf_plain, rtol=1e-13)


def _count(text, op):
    """How many `op` instructions a compiled module's text holds."""
    return len(re.findall(rf" {op}\(", text))


def _compiled_count(f, args, op):
    return _count(jax.jit(f).lower(*args).compile().as_text(), op)


def test_one_materialized_value_is_computed_once():
    """XLA's simplifier turned a one-operand reduce over two entries into v + 0 and then
    v, so a lone materialized value (the freeze's acceptance flag) was copied into every
    kernel that read it; eight readers of a chain of eight sines: 8 sines, not 64."""
    from jaxvcs.model.smallmat import materialize

    def readers(chain, xs):
        return [jnp.where(chain > 0, x * 2.0 + i, x - 1.0) for i, x in enumerate(xs)]

    xs = [jnp.float64(i) for i in range(8)]
    chain = lambda xs: sum(jnp.sin(x) * 1.5 for x in xs)
    plain = _compiled_count(lambda xs: readers(chain(xs), xs), (xs,), "sine")
    assert plain == 64                      # the test can fail: XLA copies the chain
    once = _compiled_count(lambda xs: readers(materialize(chain(xs)), xs), (xs,), "sine")
    assert once == 8
    flag = lambda xs, t: readers(materialize(chain(xs) > 0, clock=t).astype(jnp.float64), xs)
    assert _compiled_count(flag, (xs, jnp.float64(0.1)), "sine") == 8   # a bool, with a clock
    out = jax.jit(lambda xs: materialize(chain(xs)))(xs)
    assert float(out) == float(chain(xs))


def test_the_pose_error_is_computed_once_and_its_terms_are_the_same(monkeypatch):
    """The pose task's error e (and the coefficient of the Jacobian inverses) are
    materialized: XLA's default fusion copied the tip's frame chain, through e, into
    every kernel of the terms (the Panda: 396 sines in the compiled terms without the
    barriers, 159 with them). The values agree to rounding (the kernels' boundaries move
    XLA's rounding: 1 ulp apart, measured)."""
    from jaxvcs.model import orientation as so3
    from jaxvcs.model.kinematics import frames_sf, jacobian_sf
    from jaxvcs.model.smallmat import to_list
    from jaxvcs.model.task_space import Pose

    robot, _, q_guess = load_robot(os.path.join(EX, "robots", "panda.urdf"))

    def terms(q, qd, xd, xd_dot):
        rots, origins = frames_sf(robot, to_list(q))
        lin = jacobian_sf(robot.joint_types, rots, origins)
        t = Pose().terms_sf(robot.joint_types, rots, rots, origins[-1], lin, lin, None,
                            to_list(qd), to_list(xd), to_list(xd_dot))
        return t.x, t.j_true, t.xd_dot

    args = (jnp.asarray(q_guess), jnp.linspace(0.1, 0.7, 7),
            jnp.asarray([0.3, 0.1, 0.5, 0.2, -0.1, 0.3]), jnp.linspace(-0.2, 0.3, 6))
    e = [jnp.float64(0.3), jnp.float64(-0.2), jnp.float64(0.1)]
    out = {}
    for mof in (False, True):
        _flags(monkeypatch, mof)
        barrier = "jaxvcs_materialize" in str(jax.make_jaxpr(
            so3.right_jacobian_inverse_sf)(e))
        assert barrier is not mof
        compiled = jax.jit(terms).lower(*args).compile()   # counted and run: one compile
        out[mof] = (_count(compiled.as_text(), "sine"), compiled(*args))
    assert 2 * out[False][0] < out[True][0]       # the test can fail: the copies
    for a, b in zip(jax.tree_util.tree_leaves(out[False][1]),
                    jax.tree_util.tree_leaves(out[True][1])):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)


def test_an_etdrk4_stage_reads_its_coefficients_as_one_row():
    """Each ETDRK4 stage indexes one row of one table of coefficients (one dynamic slice
    in the compiled step, where one per leaf and coefficient, each with its index clamp,
    was copied into the kernels that read it: 35 for these seven stiff leaves), and the
    step is the scheme of jaxvcs.sim.integrators.etdrk4_coefficients' docstring, written
    out here stage by stage."""
    from jaxvcs.sim.integrators import RK4_NODES, etdrk4, etdrk4_coefficients

    lam = [-400.0 * (i + 1) for i in range(7)]
    h, t0 = 2e-3, jnp.float64(0.25)

    def f(x, t):   # coupled: every leaf's forcing reads all of them
        total = sum(x)
        return [l * v + jnp.sin(total + t) - 0.3 * v * v for l, v in zip(lam, x)], {}

    x = [jnp.float64(0.05 * (i + 1)) for i in range(7)]
    step = jax.jit(lambda x: etdrk4(f, x, t0, h, lam)[0])
    assert _count(step.lower(x).compile().as_text(), "dynamic-slice") == 1

    coef = [etdrk4_coefficients(jnp.float64(l), h) for l in lam]
    nonlinear = lambda xs, t: [k - l * v for k, v, l in zip(f(xs, t)[0], xs, lam)]
    n_stages = []
    for j in range(4):
        xs = [c[1][j] * v + c[2][j] * (n_stages[-1][i] if j else 0.0)
              + c[3][j] * (n_stages[0][i] if j else 0.0)
              for i, (v, c) in enumerate(zip(x, coef))]
        n_stages.append(nonlinear(xs, t0 + RK4_NODES[j] * h))
    want = [c[0] * v + sum(c[4][j] * n_stages[j][i] for j in range(4))
            for i, (v, c) in enumerate(zip(x, coef))]
    np.testing.assert_allclose(step(x), want, rtol=1e-14, atol=1e-16)


def test_a_long_chain_factors_its_reflected_inertia_once(monkeypatch):
    """From CHAIN_BARRIER_MIN_LINKS joints the acceleration solve materializes its
    Cholesky factor (XLA's default fusion only); the SCARA's 3 x 3 solve is traced as
    before. Both solve (10)'s symmetric form: against numpy's solve."""
    from jaxvcs.model.fusion import CHAIN_BARRIER_MIN_LINKS
    from jaxvcs.model.motor import acceleration_solve_sf, motor_lists

    _flags(monkeypatch, False)
    for n, spec in ((3, "scara"), (7, os.path.join(EX, "robots", "panda.urdf"))):
        m = motor_lists(load_robot(spec)[1])
        rng = np.random.default_rng(n)
        a = rng.normal(size=(n, n))
        d = a @ a.T + n * np.eye(n)
        ia, qd, bias = (rng.normal(size=n) for _ in range(3))
        args = ([list(map(jnp.float64, row)) for row in d], list(map(jnp.float64, ia)),
                list(map(jnp.float64, qd)), list(map(jnp.float64, bias)))
        solve = lambda d, ia, qd, bias: acceleration_solve_sf(m, d, ia, qd, bias)
        traced = str(jax.make_jaxpr(solve)(*args))
        assert ("jaxvcs_materialize" in traced) is (n >= CHAIN_BARRIER_MIN_LINKS)
        rm = float(m["r_max"])
        lhs = rm * d + np.diag(np.asarray(m["jm_s"], float))   # jm_s = Jm r_max / r^2
        rhs = (np.asarray(m["km_s"], float) * ia - np.asarray(m["bm_s"], float) * qd
               - rm * bias)
        np.testing.assert_allclose(jax.jit(solve)(*args), np.linalg.solve(lhs, rhs),
                                   rtol=1e-12)
