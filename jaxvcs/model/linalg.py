"""Small dense linear algebra for your own control law: fast under ``jax.vmap``.

    jaxvcs.model.linalg.solve(a, b)             a x = b, a (n, n), b (n,) or (n, k)
    jaxvcs.model.linalg.inv(a)                  a^-1
    jaxvcs.model.linalg.det(a)                  det a
    jaxvcs.model.linalg.dpinv(a, damping=0.0)   damped pseudo-inverse, a (m, n)
    jaxvcs.model.linalg.spectral_norm(a)        largest singular value (an upper bound
                                                for min(m, n) > 3), a (m, n)

Why not ``jnp.linalg``: a control law runs at every right-hand-side evaluation of every
scenario of a batch. Under vmap a batch of tiny ``jnp.linalg`` calls becomes a batched
LAPACK custom call (an opaque kernel on small matrices: with ``pinv``'s SVD a task-space
PD took 5.7x the time of the built-in law, with ``solve`` 1.7x; benchmark section
plugin_speed). These functions unroll the arithmetic over the static size instead (n <= 3 in closed form: adjugate over determinant; larger n
by Gaussian elimination with partial pivoting, unrolled), so under vmap every entry is one
batch vector and XLA fuses the whole computation into a few elementwise kernels, with no
custom call (which also keeps a compiled program safe to save and reload). jit, vmap,
grad and jvp apply.

Sizes are for small matrices (the unrolled work grows as n^3: fine to n ~ 8). Inputs: jax
or NumPy arrays, float32 or float64; the result has the input's dtype. A singular ``a``
gives inf or NaN entries, as division by zero does (no check inside a traced law); the
damped pseudo-inverse is the choice near a singular Jacobian.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxvcs.core.errors import InputError
from jaxvcs.model.scalar_form import as_scalar, from_list, to_list
from jaxvcs.model.smallmat import (mmul, mtrans, mvec, sadjugate3, scho_factor,
                                   scho_solve_columns, sdet3, smul, snorm_from_gram3, ssum)


def _real(x, name: str, what: str):
    """x as an array, InputError if it is complex (the functions are for real matrices:
    a conjugate transpose is never taken)."""
    x = jnp.asarray(x)
    if jnp.iscomplexobj(x):
        raise InputError(f"jaxvcs.model.linalg.{what}: {name} has dtype {x.dtype}: must be "
                         "real (float32 / float64); complex matrices are not supported")
    return x


def _square(a, what: str):
    a = _real(a, "a", what)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise InputError(f"jaxvcs.model.linalg.{what}: a has shape {a.shape}: must be a square "
                         "(n, n) matrix, n >= 1")
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    return a


def _matrix(a, what: str):
    """a as a floating (m, n) array, m, n >= 1; InputError naming the function otherwise."""
    a = _real(a, "a", what)
    if a.ndim != 2 or 0 in a.shape:
        raise InputError(f"jaxvcs.model.linalg.{what}: a has shape {a.shape}: must be an "
                         "(m, n) matrix")
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    return a


def _adjugate(a: list) -> list:
    n = len(a)
    if n == 1:
        return [[1.0]]
    if n == 2:
        return [[a[1][1], -a[0][1]], [-a[1][0], a[0][0]]]
    return sadjugate3(a)


def _det_closed(a: list):
    n = len(a)
    if n == 1:
        return a[0][0]
    if n == 2:
        return a[0][0] * a[1][1] - a[0][1] * a[1][0]
    return sdet3(a)


def _eliminate(a: list, b: list):
    """Gaussian elimination with partial pivoting, unrolled (a: n x n lists, b: n rows of
    k scalars). The pivot search swaps each lower row into place when its entry is larger
    in magnitude (a where per entry: no data-dependent control flow). Returns (the upper
    triangle, the transformed b); the determinant is :func:`det_lists`'s."""
    n = len(a)
    a = [list(r) for r in a]
    b = [list(r) for r in b]
    for k in range(n):
        for i in range(k + 1, n):
            swap = jnp.abs(a[i][k]) > jnp.abs(a[k][k])
            a[k], a[i] = ([jnp.where(swap, u, w) for u, w in zip(a[i], a[k])],
                          [jnp.where(swap, w, u) for u, w in zip(a[i], a[k])])
            b[k], b[i] = ([jnp.where(swap, u, w) for u, w in zip(b[i], b[k])],
                          [jnp.where(swap, w, u) for u, w in zip(b[i], b[k])])
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            a[i] = [a[i][j] - f * a[k][j] if j > k else 0.0 for j in range(n)]
            b[i] = [u - f * w for u, w in zip(b[i], b[k])]
    return a, b


def det_lists(a: list):
    """det a in scalar form (a: n x n list of rows), with no custom call: closed form for
    n <= 3, else Gaussian elimination with partial pivoting, unrolled. A zero pivot (the
    rest of its column zero too: a singular a) gives det 0, as LAPACK's LU does, never a
    0/0 NaN; the guard is a where on the divisor, so grad stays finite off the singular
    set."""
    n = len(a)
    if n <= 3:
        return _det_closed(a)
    a = [list(r) for r in a]
    sign = 1.0
    for k in range(n):
        for i in range(k + 1, n):
            swap = jnp.abs(a[i][k]) > jnp.abs(a[k][k])
            a[k], a[i] = ([jnp.where(swap, u, w) for u, w in zip(a[i], a[k])],
                          [jnp.where(swap, w, u) for u, w in zip(a[i], a[k])])
            sign = jnp.where(swap, -sign, sign)
        zero = a[k][k] == 0
        pivot = jnp.where(zero, 1.0, a[k][k])
        for i in range(k + 1, n):
            f = jnp.where(zero, 0.0, a[i][k] / pivot)
            a[i] = [a[i][j] - f * a[k][j] if j > k else 0.0 for j in range(n)]
    det = sign
    for k in range(n):
        det = det * a[k][k]
    return det


def det_psd_lists(a: list):
    """det a of a symmetric positive semi-definite a (n x n list of rows, e.g. a Gram
    J J^T) in scalar form, with no custom call: closed form for n <= 3, else Gaussian
    elimination without pivoting on the upper triangle. For such a matrix no pivot is
    needed (the elimination is backward stable, and a pivot that is zero has its row and
    column zero too: det 0, never a 0/0 NaN; the guard is a where on the divisor). About
    half of :func:`det_lists`' operations for n = 6 (no row swaps, one triangle: 166
    against 299 StableHLO ops of a 6 x 6 input)."""
    n = len(a)
    if n <= 3:
        return _det_closed(a)
    u = [list(r) for r in a]
    det = 1.0
    for k in range(n):
        d = u[k][k]
        det = det * d
        positive = d > 0
        pivot = jnp.where(positive, d, 1.0)
        f = [jnp.where(positive, u[k][i] / pivot, 0.0) for i in range(k + 1, n)]
        for a_i, i in enumerate(range(k + 1, n)):
            for j in range(i, n):
                u[i][j] = u[i][j] - f[a_i] * u[k][j]
    return det


def _back_substitute(u: list, y: list) -> list:
    n = len(u)
    x = [None] * n
    for i in reversed(range(n)):
        row = list(y[i])
        for j in range(i + 1, n):
            row = [r - u[i][j] * xj for r, xj in zip(row, x[j])]
        x[i] = [r / u[i][i] for r in row]
    return x


def solve_lists(a: list, b: list) -> list:
    """a x = b in scalar form (a: n x n list of rows; b: n rows of k scalars)."""
    n = len(a)
    if n <= 3:
        det = _det_closed(a)
        adj = _adjugate(a)
        cols = [mvec(adj, [r[j] for r in b]) for j in range(len(b[0]))]
        return [[cols[j][i] / det for j in range(len(cols))] for i in range(n)]
    u, y = _eliminate(a, b)
    return _back_substitute(u, y)


def _columns(b, n: int, dtype):
    b = jnp.asarray(_real(b, "b", "solve"), dtype)
    if b.ndim not in (1, 2) or b.shape[0] != n:
        raise InputError(f"jaxvcs.model.linalg.solve: b has shape {b.shape}: must be ({n},) or "
                         f"({n}, k) for a of shape ({n}, {n})")
    return b


def solve(a, b) -> jax.Array:
    """x with a x = b: a (n, n), b (n,) or (n, k); x has b's shape. Closed form for
    n <= 3, pivoted elimination above (module docs)."""
    a = _square(a, "solve")
    n = a.shape[0]
    b = _columns(b, n, a.dtype)
    rows = to_list(b[:, None] if b.ndim == 1 else b)
    x = from_list(solve_lists(to_list(a), rows), a.dtype)
    return x[:, 0] if b.ndim == 1 else x


def inv(a) -> jax.Array:
    """a^-1 for a (n, n)."""
    a = _square(a, "inv")
    n = a.shape[0]
    if n <= 3:
        al = to_list(a)
        det = _det_closed(al)
        return from_list([[as_scalar(v, a.dtype) / det for v in row]
                          for row in _adjugate(al)], a.dtype)
    return solve(a, jnp.eye(n, dtype=a.dtype))


def det(a) -> jax.Array:
    """det a for a (n, n) (:func:`det_lists`: a singular a gives 0)."""
    a = _square(a, "det")
    return jnp.asarray(det_lists(to_list(a)), a.dtype)


def dpinv(a, damping=0.0) -> jax.Array:
    """Damped pseudo-inverse of a (m, n), shape (n, m):

        a^T (a a^T + damping^2 I)^-1   (m <= n: a wide Jacobian, e.g. 3 x 6)
        (a^T a + damping^2 I)^-1 a^T   (m > n)

    damping = 0 (default) gives the Moore-Penrose pseudo-inverse of a full-rank a (the
    inverse when a is square); damping > 0 (same units as a's entries, e.g. m for a
    Jacobian in m/rad) keeps it bounded near singular poses, at a relative error
    damping^2 / sigma^2 along a singular direction sigma (the damped least squares of
    robotics; the built-in laws use 1e-2 m for n != 3 joints,
    ``jaxvcs.control.controllers.common.PINV_DAMPING``).
    """
    a = _matrix(a, "dpinv")
    m, n = a.shape
    al = to_list(a)
    damping = _real(damping, "damping", "dpinv")
    if damping.shape != ():
        raise InputError(f"jaxvcs.model.linalg.dpinv: damping has shape {damping.shape}: "
                         "must be a scalar (shape ()), in the units of a's entries")
    rho2 = jnp.asarray(damping, a.dtype) ** 2
    wide = m <= n
    gram = mmul(al, mtrans(al)) if wide else mmul(mtrans(al), al)
    gram = [[v + rho2 if i == j else v for j, v in enumerate(row)]
            for i, row in enumerate(gram)]
    rhs = al if wide else mtrans(al)
    if len(gram) <= 3:
        x = solve_lists(gram, rhs)
    else:
        # the Gram is symmetric positive definite (damped, or a of full rank): Cholesky,
        # not pivoted elimination, whose chains of pivot selects XLA:CPU's multi-output
        # fusion recomputed (a 6 x 7 pose Jacobian's 20-step rollout: 80 s against ms)
        x = scho_solve_columns(scho_factor(gram), rhs)
    if wide:      # a^T g^-1 = (g^-1 a)^T  (g symmetric)
        return from_list(mtrans(x), a.dtype)
    return from_list(x, a.dtype)


def _gram_sym(a: list) -> list:
    """The smaller Gram matrix of a list matrix, k x k, k = min(m, n): a^T a (m >= n) or
    a a^T (m < n), each off-diagonal entry computed once (the two are the same scalar;
    the products and their order are mmul(mtrans(a), a)'s, so the value is too), with
    smallmat's folding of structural zeros."""
    if len(a) >= len(a[0]):
        a = mtrans(a)
    k = len(a)
    g = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            g[i][j] = g[j][i] = ssum([smul(u, v) for u, v in zip(a[i], a[j])])
    return g


def _sym_square(c: list) -> list:
    """c c for a symmetric list matrix c (symmetric; the upper triangle computed)."""
    k = len(c)
    out = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            out[i][j] = out[j][i] = sum(c[i][l] * c[l][j] for l in range(k))
    return out


def spectral_norm_lists(a: list, squarings: int = 10):
    """Largest singular value of a list matrix (m x n, scalar form; :func:`spectral_norm`).

    k = min(m, n) <= 3: exact, in closed form (the largest root of the Gram matrix's
    characteristic polynomial). k > 3: the upper bound

        sigma_max <= (tr G^p)^(1 / 2p) <= k^(1 / 2p) sigma_max,   G the Gram matrix,

    p = 2^squarings (tr G^p = sum lambda_i^p lies between lambda_max^p and k lambda_max^p),
    by repeated squaring of G normalized by its trace (no overflow). The factor is
    k^(1/2p) only when all k singular values are equal; with a simple top one the bound
    is within (1 + (sigma_2 / sigma_1)^(2p))^(1/2p) of it. squarings = 10: at most 1.0009
    for k = 6. An upper bound, not an estimate from below, so that a robust bound
    (the conventional controller's eta) stays a bound.
    """
    g = _gram_sym(a)
    k = len(g)
    if k == 1:
        return jnp.sqrt(g[0][0])
    if k == 3:
        return snorm_from_gram3(g)
    dtype = jnp.result_type(*[v for row in g for v in row])
    tiny = jnp.finfo(dtype).tiny ** 0.5
    tr = sum(g[i][i] for i in range(k))
    nonzero = tr > tiny
    tr_safe = jnp.where(nonzero, tr, 1.0)
    if k == 2:   # lambda_max = tr / 2 + sqrt(((g00 - g11) / 2)^2 + g01^2), exact
        half = 0.5 * (g[0][0] - g[1][1])
        disc = half * half + g[0][1] * g[0][1]
        pos = disc > 0
        lam = 0.5 * tr + jnp.where(pos, jnp.sqrt(jnp.where(pos, disc, 1.0)), 0.0)
        return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, lam, 1.0)), 0.0)
    c = [[v / tr_safe for v in row] for row in g]        # eigenvalues mu_i, sum 1
    log_c = 0.0                                           # log tr(C0^(2^j)), running
    for j in range(squarings):
        c = _sym_square(c)
        t = sum(c[i][i] for i in range(k))                # in [1/k, 1] for a PSD c
        t = jnp.maximum(t, 1.0 / k)                       # rounding cannot go below
        c = [[v / t for v in row] for row in c]
        log_c = 2.0 * log_c + jnp.log(t)
    lam = tr_safe * jnp.exp(log_c / 2.0 ** squarings)     # >= lambda_max(G)
    return jnp.where(nonzero, jnp.sqrt(lam), 0.0)


def spectral_norm(a, squarings: int = 10) -> jax.Array:
    """Largest singular value ||a||_2 of a (m, n): exact for min(m, n) <= 3, else a tight
    upper bound (:func:`spectral_norm_lists`); no eigensolver, so no custom call."""
    a = _matrix(a, "spectral_norm")
    return jnp.asarray(spectral_norm_lists(to_list(a), squarings), a.dtype)


__all__ = ["det", "det_lists", "det_psd_lists", "dpinv", "inv", "solve", "solve_lists",
           "spectral_norm", "spectral_norm_lists"]
