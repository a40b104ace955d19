"""Reverse mode by forward mode for a function of a few inputs (docs/differentiating.md).

``jax.grad`` of a rollout keeps every step's intermediates for the backward pass (or
recomputes them from checkpoints), and its backward program is the adjoint of the whole
unrolled scalar-form step: on the Panda's pose task XLA took minutes to compile it and
its peak memory passed 17 GB (issue 28), where ``jax.jacfwd`` of the same cost compiled
in tens of seconds and stored nothing along the horizon. When a function has few inputs
(a cost of a controller's ~10 gains), its Jacobian by forward mode is also the cheaper
way to its gradient.

:func:`forward_jacobian_rule` wraps such a function in a ``jax.custom_jvp`` whose rule,
when the function is being linearized for reverse mode (``jax.grad``, ``jax.vjp``,
``jax.jacrev``, ``jax.hessian``, ``jax.linearize``: the tangents are unknown values to
be transposed later), computes the Jacobian with respect to the inputs that carry a
tangent (the others are symbolic zeros: constants of this differentiation) by forward
mode and returns ``J @ tangent``: J is computed in the forward pass (one vmap of jvp
over the live inputs' directions, as ``jax.jacfwd``), only J is kept, and the backward
pass is ``J^T @ cotangent``. Under forward mode (``jax.jvp``, ``jax.jacfwd``) the rule is
the function's own JVP, so those programs are what they were: one direction costs one
tangent pass.

The rule is also the function's own JVP above ``max_scalars`` live input scalars (a
gradient with respect to a whole parameter set keeps the checkpointed reverse path), and
where the linearization happens on a traced program rather than on the call (the call
inside a ``lax.scan`` body or a ``jax.checkpoint`` that is then differentiated): there
reverse mode is exactly what it would be without the wrapper. ``max_scalars=0`` returns
the function itself. Values are those of the plain derivative to rounding
(tests/test_forward_rule.py).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

# Live input scalars up to which the forward Jacobian is used: a judgement from what was
# measured at 7 gains (the SCARA's checkpointed gradient of 1.2 s: 0.074 s to run against
# reverse mode's 0.231 s, 11.6 s to compile against 19.7 s; the Panda's 72 s against
# past 600 s; experiments/PERFORMANCE.md). Forward mode's run time grows with the inputs
# (one tangent pass each), reverse mode's does not, so past a few tens of inputs reverse
# mode with checkpoints is the better way.
MAX_FORWARD_SCALARS = 32


def _is_zero(t) -> bool:
    return isinstance(t, SymbolicZero)


def _live(t) -> bool:
    return not _is_zero(t) and jnp.result_type(t) != jax.dtypes.float0


try:   # the tracer of a linearization (partial evaluation): tangents known only later
    from jax.interpreters.partial_eval import JaxprTracer as _Linearizing
except ImportError:   # pragma: no cover - moved in a later JAX: take the forward
    _Linearizing = object   # Jacobian under every mode (right, one direction costs more)


def _linearizing(ts) -> bool:
    return any(isinstance(t, _Linearizing) for t in ts)


def forward_jacobian_rule(fun, max_scalars: int = MAX_FORWARD_SCALARS):
    """``fun`` (pytrees of arrays -> a pytree of arrays) with its derivatives computed by
    forward mode over the inputs that carry a tangent, when those hold at most
    ``max_scalars`` scalars; otherwise by ``fun``'s own JVP. Same values as ``fun``."""
    if isinstance(max_scalars, bool) or not (isinstance(max_scalars, int)
                                             and max_scalars >= 0):
        raise ValueError(f"forward_jacobian_rule: max_scalars = {max_scalars!r} must be an "
                         "int >= 0")
    if max_scalars == 0:
        return fun

    @jax.custom_jvp
    def wrapped(*args):
        return fun(*args)

    def rule(primals, tangents):
        flat_p, tree = jax.tree_util.tree_flatten(primals)
        flat_t = jax.tree_util.tree_leaves(tangents, is_leaf=_is_zero)
        live = [i for i, t in enumerate(flat_t) if _live(t)]

        def of_leaves(leaves):
            return fun(*tree.unflatten(leaves))

        if not live:
            out = of_leaves(flat_p)
            return out, jax.tree_util.tree_map(jnp.zeros_like, out)

        def of_live(*xs):   # the inputs without a tangent are constants here
            leaves = list(flat_p)
            for i, x in zip(live, xs):
                leaves[i] = x
            return of_leaves(leaves)

        xs, ts = [flat_p[i] for i in live], [flat_t[i] for i in live]
        if (not _linearizing(ts)
                or sum(math.prod(jnp.shape(x)) for x in xs) > max_scalars):
            return jax.jvp(of_live, tuple(xs), tuple(ts))

        jac, out = jax.jacfwd(lambda *x: (of_live(*x),) * 2, argnums=tuple(range(len(xs))),
                              has_aux=True)(*xs)

        def contract(j_leaf):   # j_leaf: per live input, out.shape + input.shape
            return sum(jnp.tensordot(j, t, axes=jnp.ndim(t)) for j, t in zip(j_leaf, ts))

        out_tree = jax.tree_util.tree_structure(out)
        jac_leaves = out_tree.flatten_up_to(jac)
        return out, out_tree.unflatten([contract(j) for j in jac_leaves])

    wrapped.defjvp(rule, symbolic_zeros=True)
    return wrapped


__all__ = ["MAX_FORWARD_SCALARS", "forward_jacobian_rule"]
