"""Small dense linear algebra written as unrolled scalar arithmetic.

Why: under ``jax.vmap`` a batch of tiny ``jnp.linalg`` calls (3x3 solves, SVDs) lowers to
slow batched library calls and compiles slowly; the same maths unrolled over the static
matrix size becomes a handful of fused elementwise kernels over the batch. Sizes are
static (Python ints), so the loops below unroll at trace time. Sums are written
out term by term rather than as reductions over a tiny axis: under vmap every scalar
becomes a batch-long vector and the whole expression is elementwise (measured 4x the
throughput of the reduction form at B = 256, experiments/PERFORMANCE.md).
"""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp
from jax import lax

# the one-value converters live with the tree-aware ones (jaxvcs.model.scalar_form);
# imported here too, where the scalar form's arithmetic is
from jaxvcs.model.scalar_form import as_scalar as as_scalar  # noqa: F401
from jaxvcs.model.scalar_form import from_list as from_list  # noqa: F401
from jaxvcs.model.scalar_form import to_list as to_list  # noqa: F401


def _sum(terms):
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def matvec(a: jax.Array, x: jax.Array) -> jax.Array:
    """a @ x for a (m, n) matrix and an (n,) vector."""
    m, n = a.shape
    return jnp.stack([_sum([a[i, k] * x[k] for k in range(n)]) for i in range(m)])


def vecmat(x: jax.Array, a: jax.Array) -> jax.Array:
    """x @ a for an (m,) vector and an (m, n) matrix."""
    m, n = a.shape
    return jnp.stack([_sum([x[k] * a[k, j] for k in range(m)]) for j in range(n)])


def matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b for small matrices (m, k) @ (k, n)."""
    m, kk = a.shape
    n = b.shape[1]
    return jnp.stack([jnp.stack([_sum([a[i, k] * b[k, j] for k in range(kk)])
                                 for j in range(n)]) for i in range(m)])


def dot(x: jax.Array, y: jax.Array) -> jax.Array:
    """x . y for small vectors."""
    return _sum([x[k] * y[k] for k in range(x.shape[0])])


# ---------------------------------------------------------------------------------------
# Scalar form: vectors as Python lists of scalars, matrices as lists of rows.
#
# Why: the closed loop's hot path is written on scalars, so that under ``jax.vmap`` every
# value is one length-B vector and XLA fuses whole expressions into a few elementwise
# kernels, with no stack / slice / concatenate of 3-vectors in between (the array form
# above spent most of a step on those). A Python number in a list is a *known* constant
# (the identity rotation of the base, the zero third row of a DH rotation, a zero
# acceleration): the helpers fold products with 0 and 1 at trace time, so structural
# zeros cost nothing. Folding is exact (0 * x = 0 for finite x; a non-finite state is
# caught and frozen by the closed loop anyway).
# ---------------------------------------------------------------------------------------

def _is_const(x, value) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and x == value


def _same_type(a, b) -> bool:
    """Both JAX values (arrays or tracers) of one type (shape, dtype, weak type): then
    ``a * b`` is ``lax.mul(a, b)`` exactly: the same equation, so the same program
    (jax.numpy's operators promote and broadcast first, nothing here, inside an inlined
    jit that costs about twice the op's own trace time: 3000 products traced in
    0.23-0.31 s against 0.07-0.15 s; the Panda pose loop calls it 19379 -> 3687 times)."""
    ta = getattr(a, "aval", None)
    return ta is not None and ta == getattr(b, "aval", None)


def smul(a, b):
    """a * b with 0 and 1 folded at trace time."""
    if _is_const(a, 0) or _is_const(b, 0):
        return 0.0
    if _is_const(a, 1):
        return b
    if _is_const(b, 1):
        return a
    if _is_const(a, -1):
        return sneg(b)
    if _is_const(b, -1):
        return sneg(a)
    return lax.mul(a, b) if _same_type(a, b) else a * b


def sadd(a, b):
    if _is_const(a, 0):
        return b
    if _is_const(b, 0):
        return a
    return lax.add(a, b) if _same_type(a, b) else a + b


def ssub(a, b):
    if _is_const(b, 0):
        return a
    if _is_const(a, 0):
        return sneg(b)
    return lax.sub(a, b) if _same_type(a, b) else a - b


def sneg(a):
    if _is_const(a, 0):
        return 0.0
    return lax.neg(a) if getattr(a, "aval", None) is not None else -a


def ssum(terms):
    """Left-to-right sum (the order of the array form above), zeros skipped."""
    out = 0.0
    for t in terms:
        out = sadd(out, t)
    return out


def vadd(u, v):
    return [sadd(a, b) for a, b in zip(u, v)]


def vsub(u, v):
    return [ssub(a, b) for a, b in zip(u, v)]


def vscale(s, v):
    return [smul(s, a) for a in v]


def vdot(u, v):
    return ssum([smul(a, b) for a, b in zip(u, v)])


def vcross(a, b):
    return [ssub(smul(a[1], b[2]), smul(a[2], b[1])),
            ssub(smul(a[2], b[0]), smul(a[0], b[2])),
            ssub(smul(a[0], b[1]), smul(a[1], b[0]))]


def mvec(m, x):
    """m @ x."""
    return [vdot(row, x) for row in m]


def mtvec(m, x):
    """m^T @ x (= x @ m)."""
    return [ssum([smul(x[k], m[k][j]) for k in range(len(m))]) for j in range(len(m[0]))]


def mmul(a, b):
    """a @ b."""
    n = len(b[0])
    return [[ssum([smul(row[k], b[k][j]) for k in range(len(b))]) for j in range(n)]
            for row in a]


def sgram(a):
    """a @ a^T (m x m lists) of an m x n list a, each entry below the diagonal computed
    once and shared with its mirror: the products of ``mmul(a, mtrans(a))`` in its order,
    so the same values, in about half the traced operations (a Gram's users, a Cholesky
    factor or an elimination, read one triangle)."""
    m = len(a)
    g = [[None] * m for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            g[i][j] = g[j][i] = ssum([smul(a[i][k], a[j][k]) for k in range(len(a[i]))])
    return g


def mtrans(a):
    return [list(col) for col in zip(*a)]


def mcol(a, j):
    return [row[j] for row in a]


def snorm(v):
    """Euclidean norm of a list with a zero (not NaN) gradient at 0 (as safe_norm)."""
    sq = ssum([smul(a, a) for a in v])
    if _is_const(sq, 0):
        return 0.0
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def sdet3(a):
    """det of a 3x3 list matrix (the one 3x3 determinant: the arrays' det is
    jaxvcs.model.linalg.det, built on it)."""
    return ssum([smul(a[0][0], ssub(smul(a[1][1], a[2][2]), smul(a[1][2], a[2][1]))),
                 sneg(smul(a[0][1], ssub(smul(a[1][0], a[2][2]), smul(a[1][2], a[2][0])))),
                 smul(a[0][2], ssub(smul(a[1][0], a[2][1]), smul(a[1][1], a[2][0])))])


def sadjugate3(a):
    """Adjugate of a 3x3 list matrix: inv(a) = adjugate / det."""
    c = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            r = [k for k in range(3) if k != i]
            s = [k for k in range(3) if k != j]
            minor = ssub(smul(a[r[0]][s[0]], a[r[1]][s[1]]), smul(a[r[0]][s[1]], a[r[1]][s[0]]))
            c[j][i] = minor if (i + j) % 2 == 0 else sneg(minor)
    return c


def sinv3(a):
    det = sdet3(a)
    return [[v if _is_const(v, 0) else v / det for v in row] for row in sadjugate3(a)]


def scho_factor(a):
    """Lower Cholesky factor (list of rows) of a symmetric positive definite a (lower
    triangle used)."""
    n = len(a)
    lower = [[None] * n for _ in range(n)]
    for j in range(n):
        s = ssub(a[j][j], ssum([smul(lower[j][k], lower[j][k]) for k in range(j)]))
        lower[j][j] = jnp.sqrt(s)
        for i in range(j + 1, n):
            s = ssub(a[i][j], ssum([smul(lower[i][k], lower[j][k]) for k in range(j)]))
            lower[i][j] = 0.0 if _is_const(s, 0) else s / lower[j][j]
    return lower


def scho_solve_factored(lower, b):
    """Solve L L^T x = b for the factor of :func:`scho_factor` (several right-hand sides
    share one factorization: the program holds it once)."""
    n = len(lower)
    y = []
    for i in range(n):
        y.append(ssub(b[i], ssum([smul(lower[i][k], y[k]) for k in range(i)])) / lower[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = ssub(y[i], ssum([smul(lower[k][i], x[k]) for k in range(i + 1, n)])) / lower[i][i]
    return x


def scho_solve_columns(lower, b):
    """Solve L L^T x = b for an n x k list b (rows), column by column on the one factor
    of :func:`scho_factor`; x is n x k (rows)."""
    cols = [scho_solve_factored(lower, [row[j] for row in b]) for j in range(len(b[0]))]
    return [[col[i] for col in cols] for i in range(len(lower))]


def scho_solve_spd(a, b):
    """Solve a x = b, a symmetric positive definite (lower triangle used), by Cholesky."""
    return scho_solve_factored(scho_factor(a), b)


def snorm_from_gram3(m):
    """sqrt(lambda_max(m)) of a symmetric positive semi-definite 3x3 list matrix m (a
    Gram matrix a^T a: the largest singular value of a), by the trigonometric solution
    of its characteristic cubic; 0 for m = 0. The degenerate case m = c I (all singular
    values equal) gives no NaN in value or gradient. The closed-form step of the one
    spectral norm, jaxvcs.model.linalg.spectral_norm_lists."""
    dtype = jnp.result_type(*[v for row in m for v in row if not isinstance(v, float)])
    q = (m[0][0] + m[1][1] + m[2][2]) / 3.0
    p1 = m[0][1] ** 2 + m[0][2] ** 2 + m[1][2] ** 2
    p2 = (m[0][0] - q) ** 2 + (m[1][1] - q) ** 2 + (m[2][2] - q) ** 2 + 2.0 * p1
    tiny = jnp.finfo(dtype).tiny ** 0.5
    degenerate = p2 <= tiny * (1.0 + q * q)
    p = jnp.sqrt(jnp.where(degenerate, 1.0, p2) / 6.0)
    b = [[(ssub(m[i][j], q) if i == j else m[i][j]) / p for j in range(3)] for i in range(3)]
    eps = jnp.finfo(dtype).eps
    r = jnp.clip(sdet3(b) / 2.0, -1.0 + eps, 1.0 - eps)
    lam_max = q + 2.0 * p * jnp.cos(jnp.arccos(r) / 3.0)
    lam_max = jnp.where(degenerate, q, lam_max)
    positive = lam_max > tiny
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, lam_max, 1.0)), 0.0)


def _reduce_materialize(vals):
    """Each value v as an output of one variadic reduce of stack([v, 0]) (exact: v + 0
    = v). A reduction is never fused into its consumers: its outputs are buffers, the
    shared work upstream is computed once, in one kernel. XLA:CPU's reduce emitter is
    scalar code, so this is the choice for unbatched (0-d) values."""
    out = list(vals)
    groups: dict = {}
    for i, v in enumerate(vals):
        groups.setdefault((v.shape, v.dtype), []).append(i)
    for (shape, dtype), members in groups.items():
        # XLA's simplifier rewrites a one-operand reduce over two entries as v + 0, then
        # as v, and the barrier is gone; over three entries it is kept
        pad = [jnp.zeros(shape, dtype)] * (1 if len(members) > 1 else 2)
        ops = [jnp.stack([vals[i], *pad]) for i in members]
        res = jax.lax.reduce(ops, [jnp.zeros((), dtype)] * len(ops),
                             lambda xs, ys: [a + b for a, b in zip(xs, ys)], (0,))
        for i, v in zip(members, res):
            out[i] = v
    return out


def _cond_materialize(clock, vals):
    """The values as the results of ``lax.cond(clock == clock, identity, nan)``: a
    conditional's operands and results are buffers, and the kernels that compute them
    stay vectorized (the choice for batched values). The predicate is unbatched and
    true unless the clock is NaN (when the NaN branch gives what a NaN time would)."""
    return jax.lax.cond(clock == clock, lambda v: list(v),
                        lambda v: [jnp.full_like(x, jnp.nan) for x in v], list(vals))


def _make_materialize_p():
    """The primitive behind :func:`materialize`: operands (clock?, *values), results the
    same; param ``has_clock``. Unbatched it lowers to :func:`_reduce_materialize`; its
    vmap rule emits :func:`_cond_materialize` instead."""
    from jax.extend.core import Primitive
    from jax.interpreters import ad, batching, mlir

    prim = Primitive("jaxvcs_materialize")
    prim.multiple_results = True

    def impl(*vals, has_clock):
        return _reduce_materialize(vals)

    prim.def_impl(impl)
    prim.def_abstract_eval(lambda *avals, has_clock: list(avals))
    mlir.register_lowering(prim, mlir.lower_fun(impl, multiple_results=True))

    def bind_linear(clock, xs):
        """Materialize the non-zero entries of xs (tangents or cotangents)."""
        idx = [i for i, x in enumerate(xs) if type(x) is not ad.Zero]
        out = list(xs)
        if not idx:
            return out
        head = [] if clock is None else [clock]
        res = prim.bind(*head, *[xs[i] for i in idx], has_clock=clock is not None)
        for i, v in zip(idx, res[len(head):]):
            out[i] = v
        return out

    def jvp(primals, tangents, *, has_clock):
        out = prim.bind(*primals, has_clock=has_clock)
        if has_clock:
            t_out = bind_linear(primals[0], list(tangents[1:]))
            return out, [ad.Zero(jax.typeof(primals[0]).to_tangent_aval())] + t_out
        return out, bind_linear(None, list(tangents))

    def transpose(cts, *args, has_clock):
        cts = [ad.Zero(a.aval) if type(c) is ad.Zero else c for c, a in zip(cts, args)]
        if has_clock:
            return [None] + bind_linear(args[0], cts[1:])
        return bind_linear(None, cts)

    def batch(args, dims, *, has_clock):
        # Under vmap: a conditional on the (unbatched) clock, emitted as an ordinary
        # lax.cond (its own batching / AD rules apply from here on); without a usable
        # clock the values pass through.
        args = [a if d is None else jnp.moveaxis(a, d, 0) for a, d in zip(args, dims)]
        out_dims = [None if d is None else 0 for d in dims]
        if has_clock and dims[0] is None:
            return [args[0]] + _cond_materialize(args[0], args[1:]), out_dims
        return args, out_dims

    ad.primitive_jvps[prim] = jvp
    ad.primitive_transposes[prim] = transpose
    batching.primitive_batchers[prim] = batch
    return prim


_materialize_p = _make_materialize_p()


_CLOCK = contextvars.ContextVar("jaxvcs_materialize_clock", default=None)


@contextlib.contextmanager
def materialize_clock(clock):
    """Trace-time context: :func:`materialize` calls without a clock use this one (the
    closed loop sets the simulation time, so that library functions such as the RNEA can
    mark their phase boundaries without taking a clock argument)."""
    token = _CLOCK.set(clock)
    try:
        yield
    finally:
        _CLOCK.reset(token)


def materialize(tree, clock=None):
    """Compute the traced values of a scalar-form pytree once, before their users.

    XLA's CPU fusion duplicates elementwise producers, sin and cos included, into every
    consumer kernel (by default it has no multi-output loop fusion); in a deep scalar DAG
    (frames -> Jacobians -> mass matrix -> ...) that multiplied the work (measured: 4.6x
    the jaxpr's op count, sin/cos 15x). ``optimization_barrier`` does not stop it on CPU
    (it becomes control dependencies before fusion). This primitive makes the values
    kernel outputs: unbatched through a reduction (:func:`_reduce_materialize`), under
    vmap through a conditional on ``clock`` (:func:`_cond_materialize`; a traced scalar
    that is never NaN and not batched, e.g. the simulation time; without one the batched
    values pass through). It is the identity for jvp, grad and vmap. Python constants
    (folded zeros) pass through untouched.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    idx = [i for i, v in enumerate(leaves) if not isinstance(v, (int, float))]
    if not idx:
        return tree
    vals = [jnp.asarray(leaves[i]) for i in idx]
    clock = _CLOCK.get() if clock is None else clock
    has_clock = clock is not None and not isinstance(clock, (int, float)) and jnp.ndim(clock) == 0
    if has_clock:
        vals = [jnp.asarray(clock)] + vals
    out = _materialize_p.bind(*vals, has_clock=has_clock)
    if has_clock:
        out = out[1:]
    for i, v in zip(idx, out):
        leaves[i] = v
    return jax.tree_util.tree_unflatten(treedef, leaves)
