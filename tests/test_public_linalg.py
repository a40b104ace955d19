"""jaxvcs.model.linalg (the public small-matrix helpers) against numpy.linalg: values for
n = 1..6 in float64 and float32, pivoting, batched == looped, derivatives against the
identity d(a^-1) = -a^-1 da a^-1, the damped pseudo-inverse against its formula and
NumPy's pinv, and no LAPACK custom call in a vmapped program."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.core.errors import InputError

L = jaxvcs.model.linalg
SIZES = (1, 2, 3, 4, 5, 6)


def _well_conditioned(rng, n, k=None):
    """A random matrix with condition number <= 10 (random orthogonal factors)."""
    u, _ = np.linalg.qr(rng.normal(size=(n, n)))
    v, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return u @ np.diag(rng.uniform(1.0, 10.0, n)) @ v


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.slow
def test_solve_inv_det_match_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        a = _well_conditioned(rng, n)
        b, bm = rng.normal(size=n), rng.normal(size=(n, 2))
        assert rel(L.solve(a, b), np.linalg.solve(a, b)) < 1e-13
        assert rel(L.solve(a, bm), np.linalg.solve(a, bm)) < 1e-13
        assert rel(L.inv(a), np.linalg.inv(a)) < 1e-13
        assert abs(float(L.det(a)) / np.linalg.det(a) - 1) < 1e-13
        assert L.solve(a, b).shape == (n,) and L.solve(a, bm).shape == (n, 2)


@pytest.mark.parametrize("n", SIZES)
def test_float32(n):
    rng = np.random.default_rng(10 + n)
    a = _well_conditioned(rng, n).astype(np.float32)
    b = rng.normal(size=n).astype(np.float32)
    x = L.solve(a, b)
    assert x.dtype == jnp.float32 and L.inv(a).dtype == jnp.float32
    assert rel(x, np.linalg.solve(a.astype(float), b.astype(float))) < 1e-5


@pytest.mark.parametrize("n", (4, 5, 6))
def test_pivoting_zero_leading_entries(n):
    """A permuted well-conditioned matrix with zeros on the diagonal needs row swaps."""
    rng = np.random.default_rng(20 + n)
    perm = np.roll(np.eye(n), 1, axis=0)                 # zero diagonal
    a = perm @ np.diag(rng.uniform(1, 3, n)) + 1e-3 * rng.normal(size=(n, n)) * perm.T
    np.fill_diagonal(a, 0.0)
    b = rng.normal(size=n)
    assert rel(L.solve(a, b), np.linalg.solve(a, b)) < 1e-12
    assert abs(float(L.det(a)) / np.linalg.det(a) - 1) < 1e-12


@pytest.mark.parametrize("n", (3, 5))
def test_batched_equals_looped(n):
    rng = np.random.default_rng(30 + n)
    a = np.stack([_well_conditioned(rng, n) for _ in range(6)])
    b = rng.normal(size=(6, n))
    batched = jax.jit(jax.vmap(L.solve))(a, b)
    looped = np.stack([np.asarray(L.solve(a[i], b[i])) for i in range(6)])
    np.testing.assert_allclose(batched, looped, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(jax.vmap(L.inv)(a), np.linalg.inv(a), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("n", (2, 3, 4))
def test_derivative_of_the_inverse(n):
    rng = np.random.default_rng(40 + n)
    a, da = _well_conditioned(rng, n), rng.normal(size=(n, n))
    _, tangent = jax.jvp(L.inv, (jnp.asarray(a),), (jnp.asarray(da),))
    ai = np.linalg.inv(a)
    assert rel(tangent, -ai @ da @ ai) < 1e-12
    b = rng.normal(size=n)
    g = jax.grad(lambda m: jnp.sum(L.solve(m, b)))(jnp.asarray(a))
    # d/da sum(a^-1 b) = -(a^-T 1) (a^-1 b)^T
    expect = -np.outer(np.linalg.solve(a.T, np.ones(n)), np.linalg.solve(a, b))
    assert rel(g, expect) < 1e-12


@pytest.mark.parametrize("shape", [(3, 3), (3, 6), (6, 3), (2, 4)])
def test_dpinv(shape):
    rng = np.random.default_rng(sum(shape))
    a = rng.normal(size=shape)
    assert rel(L.dpinv(a), np.linalg.pinv(a)) < 1e-12
    rho = 0.1
    m, n = shape
    expect = (a.T @ np.linalg.inv(a @ a.T + rho ** 2 * np.eye(m)) if m <= n
              else np.linalg.inv(a.T @ a + rho ** 2 * np.eye(n)) @ a.T)
    d = L.dpinv(a, damping=rho)
    assert d.shape == (n, m) and rel(d, expect) < 1e-12


def test_no_custom_call_under_vmap():
    a = jnp.ones((8, 3, 3)) + jnp.eye(3)
    b = jnp.ones((8, 3))
    for fn, args in ((jax.vmap(L.solve), (a, b)), (jax.vmap(L.inv), (a,)),
                     (jax.vmap(lambda m: L.dpinv(m, 0.01)), (jnp.ones((8, 3, 6)),)),
                     (jax.vmap(L.solve), (jnp.ones((8, 5, 5)) + jnp.eye(5), jnp.ones((8, 5))))):
        text = jax.jit(fn).lower(*args).as_text()
        assert "custom_call" not in text
    assert "custom_call" in jax.jit(jax.vmap(jnp.linalg.solve)).lower(a, b).as_text()


def test_bad_shapes_are_one_line_errors():
    with pytest.raises(InputError, match=r"jaxvcs.model.linalg.solve: a has shape \(2, 3\)"):
        L.solve(np.ones((2, 3)), np.ones(2))
    with pytest.raises(InputError, match=r"b has shape \(4,\): must be \(3,\) or \(3, k\)"):
        L.solve(np.eye(3), np.ones(4))
    with pytest.raises(InputError, match="jaxvcs.model.linalg.inv"):
        L.inv(np.ones(3))
    with pytest.raises(InputError, match="jaxvcs.model.linalg.dpinv"):
        L.dpinv(np.ones(3))


# ------------------------------------------------------------------ spectral_norm
# (the conventional controller's bound for planar and pose tasks, m = 2 and 6)

@pytest.mark.parametrize("shape", [(1, 4), (2, 2), (7, 2), (3, 3), (6, 3), (4, 4), (6, 6),
                                   (7, 6), (6, 7)])
@pytest.mark.slow
def test_spectral_norm_matches_svd(shape):
    """Against NumPy's SVD over six decades of scale; never below it by more than
    rounding (an upper bound for min(m, n) > 3, exact in closed form below)."""
    rng = np.random.default_rng(sum(shape))
    f = jax.jit(L.spectral_norm)
    for _ in range(20):
        a = rng.normal(size=shape) * 10.0 ** rng.uniform(-3, 3)
        s = np.linalg.svd(a, compute_uv=False)[0]
        assert abs(float(f(a)) / s - 1) < 1e-13


def test_spectral_norm_bound_at_equal_singular_values():
    """All six singular values equal: the trace-power bound is off by exactly
    6^(1/2p), p = 2^squarings, and from above."""
    a = 2.0 * np.eye(6)
    for k in (4, 10):
        assert float(L.spectral_norm(a, squarings=k)) == pytest.approx(
            2.0 * 6.0 ** (1.0 / 2.0 ** (k + 1)), rel=1e-14)
    # two equal top values and a smaller rest: between the value and 2^(1/2p) above it
    u, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(6, 6)))
    b = u @ np.diag([3.0, 3.0, 1.0, 0.5, 0.2, 0.1]) @ u.T
    v = float(L.spectral_norm(b))
    assert 3.0 <= v * (1 + 1e-14) and v <= 3.0 * 2.0 ** (1.0 / 2048) * (1 + 1e-14)
    assert float(L.spectral_norm(np.zeros((6, 7)))) == 0.0


@pytest.mark.slow
def test_spectral_norm_gradient_and_float32():
    """d sigma_max / d a = u v^T (a simple top singular value), float32 within 1e-6."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(7, 6))
    u, s, vt = np.linalg.svd(a)
    g = np.asarray(jax.grad(L.spectral_norm)(jnp.asarray(a)))
    assert np.abs(g - np.outer(u[:, 0], vt[0])).max() < 1e-10
    a32 = a.astype(np.float32)
    assert L.spectral_norm(a32).dtype == jnp.float32
    assert abs(float(L.spectral_norm(a32)) / s[0] - 1) < 1e-6


def test_spectral_norm_has_no_custom_call():
    """No eigensolver: a vmapped program has no LAPACK custom call (safe to cache)."""
    a = jnp.ones((4, 7, 6))
    text = jax.jit(jax.vmap(L.spectral_norm)).lower(a).as_text()
    assert "custom_call" not in text


# ------------------------------------------------------------------ one kernel each
# (one 3x3 determinant, smallmat.sdet3; one spectral norm, linalg.spectral_norm_lists, the
# conventional law's bound in every task space)

def test_the_one_determinant_and_spectral_norm_match_numpy():
    from jaxvcs.model.smallmat import mmul, mtrans, sdet3, snorm_from_gram3
    rng = np.random.default_rng(29)
    for shape in ((3, 3), (7, 3), (3, 7), (2, 5), (6, 6)):
        a = rng.normal(size=shape)
        a[0, 1] = 0.0
        # scalar form with a structural zero (a Python float, folded at trace time)
        al = [[0.0 if (i, j) == (0, 1) else jnp.asarray(a[i, j]) for j in range(shape[1])]
              for i in range(shape[0])]
        s = np.linalg.svd(a, compute_uv=False)[0]
        got = float(L.spectral_norm_lists(al))
        assert abs(got / s - 1) < (1e-13 if min(shape) <= 3 else 1.1e-3) and got >= s * (1 - 1e-13)
        if shape[1] == 3:   # m = 3: the closed form on M^T M, the paper's arithmetic
            assert got == float(snorm_from_gram3(mmul(mtrans(al), al)))
        if shape == (3, 3):
            assert abs(float(sdet3(al)) / np.linalg.det(a) - 1) < 1e-13
            assert float(L.det(a)) == float(sdet3(al))


@pytest.mark.parametrize("n", (4, 6))
def test_det_of_a_singular_matrix_is_zero(n):
    """det (n > 3) is det_lists, the manipulability's: a zero pivot gives 0, not NaN."""
    a = np.ones((n, n))
    assert float(L.det(a)) == 0.0
    b = np.random.default_rng(n).normal(size=(n, n))
    assert abs(float(L.det(b)) / np.linalg.det(b) - 1) < 1e-12


def test_dpinv_of_a_pose_jacobian_solves_its_gram_without_pivot_selects():
    """The 6 x 6 Gram of a 6 x 7 Jacobian is symmetric positive definite: dpinv solves it
    by Cholesky. The pivoted elimination's chains of selects (jnp.where per entry and
    pivot) made XLA:CPU's multi-output fusion recompute them: a 20-step rollout of the
    README's plug-in law on the Panda's pose task ran 80 s instead of milliseconds."""
    from jaxvcs.model.linalg import dpinv
    a = np.random.default_rng(3).normal(size=(6, 7))
    jaxpr = jax.make_jaxpr(lambda m: dpinv(m, 1e-2))(jnp.asarray(a))
    prims = {e.primitive.name for e in jaxpr.jaxpr.eqns}
    assert "select_n" not in prims and "sqrt" in prims
    want = a.T @ np.linalg.inv(a @ a.T + 1e-4 * np.eye(6))
    np.testing.assert_allclose(np.asarray(dpinv(jnp.asarray(a), 1e-2)), want, rtol=1e-10,
                               atol=1e-12)
