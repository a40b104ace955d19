"""Link-stacked form of RNEA and the mass matrix: a program that does not grow with the links.

:func:`jaxvcs.model.dynamics.rnea_sf` and :func:`~jaxvcs.model.dynamics.mass_matrix_sf`
unroll their recursions into scalars: right for the SCARA (4 links, a few hundred
operations), but for a 7-joint arm the mass matrix alone is ~2400 traced operations and
XLA's compile time grows faster than the program (issue 28). Here every per-link quantity
is one array over the links (shape ``(n_links, *S)``, S the scalars' own shape: ``()``
under vmap), and both recursions become prefix sums, with frames already known:

* forward: omega_i = sum_{k<=i} z_k qd_k; alpha_i and the frame origin's acceleration are
  prefix sums of increments that read omega (cumsum over the links);
* backward: the force on link i is the suffix sum of the links' m a_com; the moment about
  o_{i-1} is the suffix sum of (Euler's moment + p_com x f) less o_{i-1} x force (the
  moments of all links about the base origin, moved to o_{i-1} once);
* the mass matrix by composite bodies: the suffix sums of each link's mass, first moment
  m p_com and inertia about the base origin give the momentum W_i of links i.. moving with
  joint i's unit motion S_i; D_ji = S_j . W_i (j <= i), one outer product over the links.

The number of traced operations is the same for 6, 7 or 20 links. The formulas are those
of the recursions (sums in another order): they agree to rounding, which the tests check
against the unrolled form (1e-12) and Pinocchio. Lists of scalars in and out, so the
closed loop's scalar-form code around them is unchanged.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.model.robot import LOCKED, PRISMATIC, REVOLUTE, expand_to_links
from jaxvcs.model.smallmat import mmul, mtrans, mtvec, mvec, vadd, vcross, vdot, vscale, vsub


def array_shape(*trees) -> tuple:
    """The common shape S of every scalar in the nested lists (Python numbers: ())."""
    shapes = []

    def walk(x):
        if isinstance(x, (list, tuple)):
            for v in x:
                walk(v)
        else:
            shapes.append(jnp.shape(x))
    for t in trees:
        walk(t)
    return tuple(np.broadcast_shapes(*shapes)) if shapes else ()


def _stack(xs: list, shape: tuple):
    """n_links scalars -> one (n_links, *shape) array."""
    return jnp.stack([jnp.broadcast_to(jnp.asarray(x), shape) for x in xs])


def _mask(values: list, shape: tuple):
    """A per-link constant (NumPy, shape (n_links, 1, ...)) broadcasting against stacks."""
    return np.asarray(values, float).reshape((len(values),) + (1,) * len(shape))


def _cumsum(v: list) -> list:
    return [jnp.cumsum(c, axis=0) for c in v]


def _rcumsum(x):
    """Suffix sums over the links: out[i] = sum_{k >= i} x[k]."""
    return jnp.flip(jnp.cumsum(jnp.flip(x, 0), axis=0), 0)


class LinkStacks(NamedTuple):
    """The link stacks both algorithms read, each ``(n_links, *S)``: joint axes z_{i-1},
    origins o_{i-1} and o_i (m), link rotations R_i, masses (kg), centres of mass (link
    axes, m) and inertias (link axes, kg m^2); shape is S."""

    z: list
    o0: list
    o1: list
    r1: list
    mass: jax.Array
    com: list
    inertia: list
    shape: tuple


def link_stacks(inertials: list, rots: list, origins: list, shape: tuple) -> LinkStacks:
    """:class:`LinkStacks` of the frames 0..nl (lists) and the links' inertials. Each
    frame quantity is stacked once over the frames 0..nl and sliced (o_{i-1} and o_i,
    z_{i-1} and R_i are one stack's two ends), and the stacks are built once for the mass
    matrix and the bias forces together
    (:func:`jaxvcs.model.dynamics.mass_matrix_and_bias_sf`)."""
    nl = len(inertials)
    st = lambda xs: _stack(xs, shape)
    o_all = [st([origins[i][c] for i in range(nl + 1)]) for c in range(3)]
    r_all = [[st([rots[i][a][b] for i in range(nl + 1)]) for b in range(3)]
             for a in range(3)]
    z = [r_all[c][2][:-1] for c in range(3)]
    o0, o1 = [v[:-1] for v in o_all], [v[1:] for v in o_all]
    r1 = [[v[1:] for v in row] for row in r_all]
    mass = st([inertials[i][0] for i in range(nl)])
    com = [st([inertials[i][1][c] for i in range(nl)]) for c in range(3)]
    inertia = [[st([inertials[i][2][a][b] for i in range(nl)]) for b in range(3)]
               for a in range(3)]
    return LinkStacks(z, o0, o1, r1, mass, com, inertia, shape)


def _masks(joint_types: tuple, shape: tuple):
    """(revolute mask or None when every link is revolute, prismatic mask or None when
    none is): Python-level None keeps the all-revolute arm free of mask products."""
    rev = [float(jt == REVOLUTE) for jt in joint_types]
    pri = [float(jt == PRISMATIC) for jt in joint_types]
    return (None if all(rev) else _mask(rev, shape),
            _mask(pri, shape) if any(pri) else None)


def _rows(x, joint_types: tuple) -> list:
    """(n_links, *S) -> the active (non-locked) joints' entries as a list of scalars."""
    return [x[i] for i, jt in enumerate(joint_types) if jt != LOCKED]


def rnea_arrays(joint_types: tuple, inertials: list, rots: list, origins: list, qd: list,
                qdd: list, gravity: list) -> list:
    """Generalized forces (n_dof list), the same as :func:`jaxvcs.model.dynamics.rnea_sf`
    (same arguments: frames as lists, qd / qdd n_dof lists in rad/s, rad/s^2 or m/s,
    m/s^2, gravity m/s^2) computed with link-stacked prefix sums. qdd entries that are
    all literal zeros (the bias forces) drop their terms at trace time."""
    shape = array_shape(rots, origins, qd, qdd, gravity, inertials)
    return rnea_stacks(joint_types, link_stacks(inertials, rots, origins, shape), qd, qdd,
                       gravity)


def rnea_stacks(joint_types: tuple, links: LinkStacks, qd: list, qdd: list, gravity: list,
                barrier=None) -> list:
    """:func:`rnea_arrays` on link stacks already built (:func:`link_stacks`; their shape
    S must broadcast qd, qdd and gravity). barrier: None, or a function applied to the
    links' centre-of-mass forces, Euler terms and centres before the backward sums read
    them (as in :func:`mass_matrix_stacks`)."""
    shape = links.shape
    st = lambda xs: _stack(xs, shape)
    z, o0, o1, r1, mass, com, inertia = links[:7]
    rev, pri = _masks(joint_types, shape)
    qd_l = st(expand_to_links(joint_types, qd))
    no_qdd = all(isinstance(v, (int, float)) and v == 0 for v in qdd)
    qdd_l = None if no_qdd else st(expand_to_links(joint_types, qdd))
    r = vsub(o1, o0)
    w = vscale(qd_l if rev is None else qd_l * rev, z)          # omega's increments
    omega = _cumsum(w)
    inc_alpha = vcross(vsub(omega, w), w)                        # omega_{i-1} x z qd
    if qdd_l is not None:
        inc_alpha = vadd(inc_alpha, vscale(qdd_l if rev is None else qdd_l * rev, z))
    alpha = _cumsum(inc_alpha)
    inc_acc = vadd(vcross(alpha, r), vcross(omega, vcross(omega, r)))
    if pri is not None:
        slide = vscale(2.0 * pri * qd_l, vcross(omega, z))
        if qdd_l is not None:
            slide = vadd(slide, vscale(pri * qdd_l, z))
        inc_acc = vadd(inc_acc, slide)
    acc = [jnp.cumsum(c, axis=0) - g for c, g in zip(inc_acc, gravity)]
    c_off = mvec(r1, com)                                        # com - o_i, base axes
    a_com = vadd(vadd(acc, vcross(alpha, c_off)), vcross(omega, vcross(omega, c_off)))
    f_com = vscale(mass, a_com)
    wb, wdb = mtvec(r1, omega), mtvec(r1, alpha)                 # link axes
    euler = mvec(r1, vadd(mvec(inertia, wdb), vcross(wb, mvec(inertia, wb))))
    p_com = vadd(o1, c_off)
    if barrier is not None:
        f_com, euler, p_com = barrier((f_com, euler, p_com))
    force = [_rcumsum(c) for c in f_com]
    moment_base = [_rcumsum(c) for c in vadd(euler, vcross(p_com, f_com))]
    moment = vsub(moment_base, vcross(o0, force))                # about o_{i-1}
    tau = vdot(z, moment)
    if rev is not None:
        tau = tau * rev
    if pri is not None:
        tau = tau + pri * vdot(z, force)
    return _rows(tau, joint_types)


def mass_matrix_arrays(joint_types: tuple, inertials: list, rots: list, origins: list
                       ) -> list:
    """D(q) as an n_dof x n_dof list, the same as
    :func:`jaxvcs.model.dynamics.mass_matrix_sf`, by composite bodies (kg m^2 / kg)."""
    shape = array_shape(rots, origins, inertials)
    return mass_matrix_stacks(joint_types, link_stacks(inertials, rots, origins, shape))


def mass_matrix_stacks(joint_types: tuple, links: LinkStacks, barrier=None) -> list:
    """:func:`mass_matrix_arrays` on link stacks already built (:func:`link_stacks`).
    barrier: None, or a function applied to the (n, n) stack of all the entries before
    they are sliced out (the plant's
    :func:`jaxvcs.model.fusion.materialize_for_default_fusion`: XLA's default fusion
    would copy the suffix sums into the kernel of every entry)."""
    shape = links.shape
    z, o0, o1, r1, mass, com, inertia = links[:7]
    rev, pri = _masks(joint_types, shape)
    p = vadd(o1, mvec(r1, com))                                  # centre of mass, base
    iw = mmul(mmul(r1, inertia), mtrans(r1))                     # about it, base axes
    pp = vdot(p, p)
    # each link's inertia about the base origin, its first moment, then the composites
    i_o = [[iw[a][b] + mass * ((pp if a == b else 0.0) - p[a] * p[b]) for b in range(3)]
           for a in range(3)]
    mc = _rcumsum(mass)
    hc = [_rcumsum(mass * c) for c in p]
    ic = [[_rcumsum(v) for v in row] for row in i_o]
    # joint i's unit motion at the base origin: (omega, v_O) = (z, o x z) or (0, z)
    om_s = z if rev is None else vscale(rev, z)
    v_s = vcross(o0, z) if rev is None else vscale(rev, vcross(o0, z))
    if pri is not None:
        v_s = vadd(v_s, vscale(pri, z))
    lin = vadd(vscale(mc, v_s), vcross(om_s, hc))                # momentum of links i..
    ang = vadd(mvec(ic, om_s), vcross(hc, v_s))                  # angular, about O
    full = sum(a[:, None] * b[None, :] for a, b in zip(om_s + v_s, ang + lin))
    if barrier is not None:
        full = barrier(full)
    active = [i for i, jt in enumerate(joint_types) if jt != LOCKED]
    n = len(active)
    rows = [[None] * n for _ in range(n)]
    for j in range(n):
        for k in range(j, n):
            rows[j][k] = rows[k][j] = full[active[j], active[k]]
    return rows


__all__ = ["LinkStacks", "array_shape", "link_stacks", "mass_matrix_arrays",
           "mass_matrix_stacks", "rnea_arrays", "rnea_stacks"]
