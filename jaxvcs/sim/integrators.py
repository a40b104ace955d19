"""Fixed-step integrators over pytrees: explicit RK, and an exponential RK for a stiff
diagonal linear part.

``f(x, t) -> (x_dot, aux)``; each scheme returns ``(x_next, aux_at_t)`` where aux is what
the first stage (at t, on x) reported, so outputs are samples at the step's start.
Fixed steps keep a rollout a plain ``lax.scan`` (no adaptive control flow), which is
what batching and differentiating through it need. The step was chosen by the
convergence study in ``experiments/convergence.py`` (RK4 is the default).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from jaxvcs.core.loop_seed import seeded
from jaxvcs.model.fusion import materialize_for_default_fusion


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def euler(f, x, t, dt):
    k1, aux = f(x, t)
    return _axpy(dt, k1, x), aux


def heun(f, x, t, dt):
    k1, aux = f(x, t)
    k2, _ = f(_axpy(dt, k1, x), t + dt)
    return jax.tree_util.tree_map(lambda xi, a, b: xi + 0.5 * dt * (a + b), x, k1, k2), aux


RK4_NODES = (0.0, 0.5, 0.5, 1.0)
RK4_WEIGHTS = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


def rk4(f, x, t, dt, carry: str = "packed"):
    """Classical RK4. The four stages run as a loop over one traced copy of f: the
    compiled program holds the right-hand side once, not four times (compile time; the
    unrolled form also compiled 1.5-2x slower under jacfwd / grad, PERFORMANCE.md).

    carry: how the stage loop carries the stage sum and slope.
      ``packed``: flat vectors. With a pytree of scalars (the closed loop's scalar form)
      every leaf is its own loop buffer and XLA copies each of them every stage (32 copy
      kernels per stage); one vector is one buffer: a single rollout ~2x faster.
      ``tree``: the pytree itself. Under vmap each leaf is a contiguous batch vector,
      while a packed (B, n) matrix is read with stride n: a batch ~3x faster
      (experiments/PERFORMANCE.md).
    """
    if carry == "tree":
        return _rk4_tree(f, x, t, dt)
    if carry != "packed":
        raise ValueError(f"rk4 carry = {carry!r}: must be 'packed' or 'tree'")
    flat_x, unravel_x = ravel_pytree(x)
    aux_shape = jax.eval_shape(lambda: f(x, t)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    flat_aux0, unravel_aux = ravel_pytree(aux0)
    nodes = jnp.asarray(RK4_NODES, jnp.result_type(t))
    weights = jnp.asarray(RK4_WEIGHTS, jnp.result_type(t))

    def stage(i, carry):
        acc, k_prev, aux_first = carry
        k, aux = f(unravel_x(flat_x + nodes[i] * dt * k_prev), t + nodes[i] * dt)
        k = ravel_pytree(k)[0]
        acc = acc + weights[i] * dt * k
        aux_first = jnp.where(i == 0, ravel_pytree(aux)[0], aux_first)
        return acc, k, aux_first

    k0, flat_aux0 = seeded((jnp.zeros_like(flat_x), flat_aux0), flat_x)  # see etdrk4
    acc, _, aux = jax.lax.fori_loop(0, 4, stage, (flat_x, k0, flat_aux0))
    return unravel_x(acc), unravel_aux(aux)


def _rk4_tree(f, x, t, dt):
    zeros = jax.tree_util.tree_map(jnp.zeros_like, x)
    aux_shape = jax.eval_shape(lambda: f(x, t)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    zeros, aux0 = seeded((zeros, aux0), x)  # see etdrk4
    nodes = jnp.asarray(RK4_NODES, jnp.result_type(t))
    weights = jnp.asarray(RK4_WEIGHTS, jnp.result_type(t))

    def stage(i, carry):
        acc, k_prev, aux_first = carry
        k, aux = f(_axpy(nodes[i] * dt, k_prev, x), t + nodes[i] * dt)
        acc = _axpy(weights[i] * dt, k, acc)
        aux_first = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), aux, aux_first)
        return acc, k, aux_first

    x_next, _, aux = jax.lax.fori_loop(0, 4, stage, (x, zeros, aux0))
    return x_next, aux


SCHEMES = {"euler": euler, "heun": heun, "rk4": rk4}


# ---------------------------------------------------------------------------------------
# Exponential integrator for a stiff diagonal linear part
# ---------------------------------------------------------------------------------------

def phi_functions(z):
    """(e^z, phi1, phi2, phi3) of z (elementwise), phi_k(z) = sum_j z^j / (j + k)!.

    The closed forms phi1 = (e^z - 1)/z, phi2 = (e^z - 1 - z)/z^2, ... cancel badly for
    small |z| (phi3 at z = 1e-2 loses all of float32's digits), so |z| < 1 uses the
    Taylor series (18 terms: truncation < 1e-16) and the rest the closed forms on a safe
    argument; both branches are finite, so forward and reverse derivatives are too.
    """
    z = jnp.asarray(z)
    small = jnp.abs(z) < 1.0
    zs = jnp.where(small, -1.0, z)    # the closed form is used only where |z| >= 1
    ez = jnp.exp(z)
    p1c = (jnp.exp(zs) - 1.0) / zs
    p2c = (p1c - 1.0) / zs
    p3c = (p2c - 0.5) / zs
    zt = jnp.where(small, z, 0.0)
    p1t = p2t = p3t = jnp.zeros_like(zt)
    fact = [1.0]
    for j in range(1, 22):
        fact.append(fact[-1] * j)
    # Horner from the highest term: phi_k = sum_j zt^j / (j+k)!
    for j in reversed(range(18)):
        p1t = p1t * zt + 1.0 / fact[j + 1]
        p2t = p2t * zt + 1.0 / fact[j + 2]
        p3t = p3t * zt + 1.0 / fact[j + 3]
    return (ez, jnp.where(small, p1t, p1c), jnp.where(small, p2t, p2c),
            jnp.where(small, p3t, p3c))


def etdrk4_coefficients(lam, dt, stages: str = "krogstad"):
    """Per-stage coefficients of the fourth-order exponential Runge-Kutta method for
    x' = lam x + N(x, t): Krogstad's stages (default) or Cox and Matthews'.

    Stage inputs X_i = e_i x + p_i N_{i-1} + q_i N_0 and the update
    x+ = E x + sum_i w_i N_i, with h = dt, z = lam h, E = e^z, E2 = e^{z/2},
    P = h/2 phi1(z/2), phi_k = phi_k(z) and phi_k' = phi_k(z/2):

    * both: e = (1, E2, E2, E), w = h (phi1 - 3 phi2 + 4 phi3, 2 phi2 - 4 phi3,
      2 phi2 - 4 phi3, 4 phi3 - phi2);
    * ``krogstad`` (Krogstad 2005): p = (0, P, h phi2', 2 h phi2),
      q = (0, 0, P - h phi2', h phi1 - 2 h phi2);
    * ``cox_matthews`` (Cox & Matthews 2002): p = (0, P, P, 2P), q = (0, 0, 0, (E2 - 1) P).

    At lam = 0 both are classical RK4: e = 1, p = (0, h/2, h/2, h), q = 0,
    w = h (1, 2, 2, 1) / 6. Krogstad's stages lose less accuracy when the stiff mode
    is forced hard (measured on the closed loop, small-L scenario, 2 ms: Cf error
    5e-5 against Cox-Matthews' 3.6e-3). Returns (E, e, p, q, w); e, p, q, w have
    shape (4,) + lam.shape.
    """
    lam = jnp.asarray(lam)
    h = jnp.asarray(dt, lam.dtype)
    z = lam * h
    E, f1, f2, f3 = phi_functions(z)
    E2, h1, h2, _ = phi_functions(0.5 * z)
    P = 0.5 * h * h1
    one, zero = jnp.ones_like(z), jnp.zeros_like(z)
    e = jnp.stack([one, E2, E2, E])
    if stages not in ("krogstad", "cox_matthews"):
        raise ValueError(f"etdrk4 stages = {stages!r}: must be 'krogstad' or 'cox_matthews'")
    if stages == "krogstad":
        p = jnp.stack([zero, P, h * h2, 2.0 * h * f2])
        q = jnp.stack([zero, zero, P - h * h2, h * f1 - 2.0 * h * f2])
    else:
        p = jnp.stack([zero, P, P, 2.0 * P])
        q = jnp.stack([zero, zero, zero, (E2 - 1.0) * P])
    wa = h * (f1 - 3.0 * f2 + 4.0 * f3)
    wb = 2.0 * h * (f2 - 2.0 * f3)
    wc = h * (4.0 * f3 - f2)
    w = jnp.stack([wa, wb, wb, wc])
    return E, e, p, q, w


def _is_zero(v) -> bool:
    return isinstance(v, (int, float)) and v == 0


# From this many stiff leaves of one shape and dtype on (a motor current per joint: 6 for
# the UR5e, 7 for the Panda), their ETDRK4 coefficients are computed once on the stacked
# rates instead of leaf by leaf: the program then does not grow with the joints (the
# per-leaf phi functions were ~1650 of the Panda's ~11k traced operations, issue 28).
# Below it (the SCARA's 3 motors) the per-leaf form stays, bit for bit as before.
STACKED_COEFFICIENTS_MIN_LEAVES = 5


def _coefficients(leaves: list, lams: list, hh, stages: str) -> list:
    """Per leaf its :func:`etdrk4_coefficients` (None where lam is the number 0)."""
    coef = [None] * len(leaves)
    stiff = [i for i, ll in enumerate(lams) if not _is_zero(ll)]
    lam_arrays = {i: jnp.asarray(lams[i], jnp.result_type(leaves[i])) for i in stiff}
    kinds = {(lam_arrays[i].shape, lam_arrays[i].dtype) for i in stiff}
    if len(stiff) >= STACKED_COEFFICIENTS_MIN_LEAVES and len(kinds) == 1:
        E, e, p, q, w = etdrk4_coefficients(jnp.stack([lam_arrays[i] for i in stiff]), hh,
                                            stages)
        for k, i in enumerate(stiff):
            coef[i] = (E[k], e[:, k], p[:, k], q[:, k], w[:, k])
        return coef
    for i in stiff:
        coef[i] = etdrk4_coefficients(lam_arrays[i], hh, stages)
    return coef


def etdrk4(f, x, t, dt, lam, stages: str = "krogstad"):
    """Fourth-order exponential Runge-Kutta ("ETDRK4", Krogstad's stages by default; see
    :func:`etdrk4_coefficients`) for x' = lam x + N(x, t).

    ``lam`` is a pytree like ``x`` of diagonal linear coefficients (1/s, <= 0 for a
    decaying mode); a leaf that is the Python number 0 is not stiff and is integrated by
    classical RK4's formulas exactly. ``f(x, t)`` is the full right-hand side: the scheme
    takes N = f - lam x, so the caller's right-hand side does not change.

    Why this scheme for the closed loop: the motors' electrical equation
    L dIa/dt = v - R Ia - Kr qdot - phi is linear in Ia with the fast, known,
    state-independent rate -R/L (1260 1/s for Table 3); that diagonal mode is what caps
    RK4 at 2.785 L/R = 2.21 ms. An exponential integrator solves it exactly (the factors
    e^{-R dt/L} and the phi functions are computed once per step, a few scalars per
    motor), is exact for a constant forcing, needs no linear solve (an IMEX or
    Rosenbrock scheme would solve with the Jacobian of the coupled system at every
    stage) and costs the same four right-hand sides per step as RK4, to which it reduces
    on every non-stiff leaf. A Lawson (integrating-factor) RK4 would also be stable,
    but its error grows with (dt R/L)^k times the forcing's variation; ETD's does not.

    Returns (x_next, aux_at_t) like the other schemes; the four stages run as one loop
    over one traced copy of f (compile time, as :func:`rk4`).
    """
    leaves, tree = jax.tree_util.tree_flatten(x)
    lams = tree.flatten_up_to(lam)
    dtype = jnp.result_type(t)
    hh = jnp.asarray(dt, dtype)
    nodes = jnp.asarray(RK4_NODES, dtype)
    coef = _coefficients(leaves, lams, hh, stages)
    # every stage's coefficients as one row of one (4, K) table: the stage reads its row
    # once (one dynamic slice, materialized under XLA's default fusion), instead of one
    # dynamic slice per leaf and coefficient, each copied with its index clamp into
    # every kernel that reads it (issue 28: ~800 of the Panda's jacfwd instructions)
    rk_p = jnp.asarray((0.0, 0.5, 0.5, 1.0), dtype) * hh
    rk_w = jnp.asarray(RK4_WEIGHTS, dtype) * hh
    columns = [nodes * hh, rk_p, rk_w]
    for c in coef:
        if c is not None:
            columns.extend(c[1:])
    # ravel_pytree promotes the columns to one dtype; its unravel casts each value back
    rows = [ravel_pytree([col[j] for col in columns]) for j in range(4)]
    table, split = jnp.stack([row for row, _ in rows]), rows[0][1]

    def nonlinear(k_leaves, x_leaves):
        return [k if c is None else k - ll * xl
                for k, xl, ll, c in zip(k_leaves, x_leaves, lams, coef)]

    aux_shape = jax.eval_shape(lambda: f(x, t)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape)
    # the stage loop's carries start as zeros that depend on x (jaxvcs.core.loop_seed):
    # jacfwd / vmap then transform the stage (the whole right-hand side) once, not twice
    zeros, aux0 = seeded(([jnp.zeros_like(v) for v in leaves], aux0), leaves)
    acc0 = [v if c is None else c[0] * v for v, c in zip(leaves, coef)]

    def stage(i, carry):
        acc, n_prev, n_first, aux_first = carry
        row = split(materialize_for_default_fusion(
            jax.lax.dynamic_index_in_dim(table, i, keepdims=False)))
        dt_i, rk_p_i, rk_w_i = row[:3]
        stiff = iter(zip(*[iter(row[3:])] * 4))      # (e_i, p_i, q_i, w_i) per stiff leaf
        ci = [None if c is None else next(stiff) for c in coef]
        xi = []
        for v, np_, n0, c in zip(leaves, n_prev, n_first, ci):
            if c is None:
                xi.append(v + rk_p_i * np_)
            else:
                e, p, q, _ = c
                xi.append(e * v + p * np_ + q * n0)
        xi = materialize_for_default_fusion(xi)
        k, aux = f(tree.unflatten(xi), t + dt_i)
        k, aux = materialize_for_default_fusion((k, aux))
        n_i = nonlinear(tree.flatten_up_to(k), xi)
        acc = [a + (rk_w_i if c is None else c[3]) * n
               for a, n, c in zip(acc, n_i, ci)]
        n_first = [jnp.where(i == 0, n, n0) for n, n0 in zip(n_i, n_first)]
        aux_first = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), aux,
                                           aux_first)
        return acc, n_i, n_first, aux_first

    acc, _, _, aux = jax.lax.fori_loop(0, 4, stage, (acc0, zeros, zeros, aux0))
    return tree.unflatten(acc), aux
