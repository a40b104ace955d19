"""Issue 28 item 3: a pose task's closed loop has no LAPACK custom call on its hot path
(the manipulability's 6x6 determinant is unrolled: jaxvcs.model.linalg.det_psd_lists on
the Gram, det_lists for any matrix), so jaxvcs.jobs.compile_cache may save and reload
it; both determinants against NumPy's LU, the Gram (jaxvcs.model.smallmat.sgram)
against the matrix product."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.jobs.compile_cache import custom_calls
from jaxvcs.model.linalg import det_lists, det_psd_lists
from jaxvcs.model.smallmat import mmul, mtrans, sgram
from jaxvcs.sim.prepare import det_measure
from jaxvcs.studies.loaders import load_robot, load_task

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("n", [2, 4, 6, 7])
def test_det_lists_matches_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(3):
        a = rng.normal(size=(n, n))
        got = float(det_lists([[jnp.asarray(v) for v in row] for row in a]))
        np.testing.assert_allclose(got, np.linalg.det(a), rtol=1e-12)


def test_det_lists_singular_is_zero_with_finite_gradient():
    # a zero column: every pivot candidate of column 0 is zero (LAPACK gives det 0 too)
    a = np.random.default_rng(0).normal(size=(6, 6))
    a[:, 0] = 0.0
    f = lambda m: det_lists([[m[i, j] for j in range(6)] for i in range(6)])
    assert float(f(jnp.asarray(a))) == 0.0
    g = np.asarray(jax.grad(f)(jnp.asarray(a)))
    assert np.all(np.isfinite(g))


def test_det_lists_gradient_is_the_cofactor_matrix():
    a = np.random.default_rng(2).normal(size=(6, 6))
    f = lambda m: det_lists([[m[i, j] for j in range(6)] for i in range(6)])
    g = np.asarray(jax.grad(f)(jnp.asarray(a)))
    np.testing.assert_allclose(g, np.linalg.det(a) * np.linalg.inv(a).T, rtol=1e-10)


@pytest.mark.parametrize("n", [2, 3, 4, 6, 7])
def test_det_psd_lists_matches_numpy_on_grams(n):
    rng = np.random.default_rng(10 + n)
    for cols in (n, n + 1, 2 * n):
        j = rng.normal(size=(n, cols))
        g = j @ j.T
        got = float(det_psd_lists([[jnp.asarray(v) for v in row] for row in g]))
        np.testing.assert_allclose(got, np.linalg.det(g), rtol=1e-11)


def test_det_psd_lists_of_a_singular_gram_is_zero_with_finite_gradient():
    """A rank-deficient Gram (a 6 x 7 Jacobian with a zero row, and one with two equal
    rows): det 0 (to rounding, never NaN), and a finite gradient; off the singular set
    the derivative along a symmetric direction E is det(G) tr(G^-1 E) (Jacobi's
    formula; the function reads one triangle, so only symmetric directions are its
    derivative's)."""
    rng = np.random.default_rng(3)
    f = lambda m: det_psd_lists([[m[i, j] for j in range(6)] for i in range(6)])
    for kind in ("zero row", "equal rows"):
        j = rng.normal(size=(6, 7))
        if kind == "zero row":
            j[2] = 0.0
        else:
            j[4] = j[1]
        g = jnp.asarray(j @ j.T)
        value = float(f(g))
        assert np.isfinite(value) and abs(value) <= 1e-10 * float(np.linalg.det(
            j[[0, 1, 3, 5]] @ j[[0, 1, 3, 5]].T)) + 1e-300, (kind, value)
        assert np.all(np.isfinite(np.asarray(jax.grad(f)(g)))), kind
    j = rng.normal(size=(6, 7))
    g = j @ j.T
    e = rng.normal(size=(6, 6))
    e = e + e.T
    _, got = jax.jvp(f, (jnp.asarray(g),), (jnp.asarray(e),))
    np.testing.assert_allclose(float(got), np.linalg.det(g) * np.trace(np.linalg.solve(g, e)),
                               rtol=1e-9)


@pytest.mark.parametrize("m, n", [(2, 5), (3, 3), (3, 7), (6, 7), (6, 6)])
def test_sgram_is_the_product_with_the_transpose(m, n):
    """Bit for bit the unrolled product (the same products in the same order), with one
    traced entry per pair (i, j): symmetric by construction; NumPy's product to
    rounding."""
    a = np.random.default_rng(m * n).normal(size=(m, n))
    rows = [[jnp.asarray(v) for v in row] for row in a]
    g = sgram(rows)
    assert all(g[i][j] is g[j][i] for i in range(m) for j in range(m))
    got = np.array([[float(v) for v in row] for row in g])
    want = np.array([[float(v) for v in row] for row in mmul(rows, mtrans(rows))])
    assert np.array_equal(got, want)
    np.testing.assert_allclose(got, a @ a.T, rtol=1e-13, atol=1e-13 * np.abs(a).max() ** 2)


def test_det_measure_of_a_pose_jacobian_is_the_manipulability():
    j = np.random.default_rng(1).normal(size=(6, 7))
    got = float(det_measure([[jnp.asarray(v) for v in row] for row in j]))
    np.testing.assert_allclose(got, np.sqrt(np.linalg.det(j @ j.T)), rtol=1e-12)


def test_pose_closed_loop_has_no_lapack_call():
    """The lowered closed loop of the UR5e's pose task (a few steps: the program's size
    does not depend on the horizon) names no custom call at all."""
    robot, motors, q_guess = load_robot(os.path.join(ROOT, "examples/robots/ur5e.urdf"))
    task = load_task(os.path.join(ROOT, "examples/tasks/ur5e_pose_circle.toml"))
    cfg = jaxvcs.Config(controller="legendre", integrator="etdrk4", dt=3e-3, horizon=0.03,
                        record="summary")
    p = jaxvcs.paper_params(cfg, robot=robot, motors=motors, task=task, q_guess=q_guess)
    text = jax.jit(lambda p: jaxvcs.cost(p, cfg)).lower(p).as_text()
    assert not [t for t in custom_calls(text) if "lapack" in t.lower()]
    assert custom_calls(text) == set()


# one process: enable the cache in argv[1], compile the UR5e pose loop's Cf through
# compile_traced (what the commands use), print Cf and the cache's counters
SCRIPT = """
import json, os, sys
import jax
jax.config.update("jax_enable_x64", True)
import jaxvcs
from jaxvcs.jobs import compile_cache
from jaxvcs.studies.loaders import load_robot, load_task
compile_cache.enable(sys.argv[1])
root = sys.argv[2]
robot, motors, q_guess = load_robot(os.path.join(root, "examples/robots/ur5e.urdf"))
task = load_task(os.path.join(root, "examples/tasks/ur5e_pose_circle.toml"))
cfg = jaxvcs.Config(controller="legendre", integrator="etdrk4", dt=3e-3, horizon=0.03,
                    record="summary")
p = jaxvcs.paper_params(cfg, robot=robot, motors=motors, task=task, q_guess=q_guess)
before = compile_cache.totals()
program = compile_cache.compile_traced(lambda p: jaxvcs.cost(p, cfg), (p,),
                                       "test-pose-saved", "the pose loop")
after = compile_cache.totals()
print(json.dumps(dict(cf=float(program(p)), totals={k: after[k] - before[k] for k in after})))
"""


@pytest.mark.slow
def test_pose_program_is_saved_and_reloaded(tmp_path):
    import json
    import subprocess
    import sys
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("JAXVCS_COMPILE_CACHE", None)

    def run():
        r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), ROOT],
                           capture_output=True, text=True, env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    first = run()
    programs = os.listdir(tmp_path / "programs")
    assert any(n.endswith(".jaxexport") for n in programs), programs
    assert any(n.endswith(".xlaexec") for n in programs), programs
    second = run()
    assert second["totals"]["executable_loads"] == 1 and second["totals"]["trace"] == 0
    assert second["cf"] == first["cf"] and np.isfinite(first["cf"])
