"""Permanent-magnet DC motors with gears, one per joint (docs/model.md, section 2, eqs. 10 and 12).

Mechanical coupling (10), joint side, all n x n diagonal motor matrices:

    (Jm r^-1 + r D(q)) qdd + (Bm r^-1 + r C(q, qd)) qd + r G(q) = Km Ia

Electrical (12):

    R Ia + L dIa/dt + Kb r^-1 qd + phi(t) = v,   v = clip(v_cmd, -v_max, v_max)

Gear: q = r * theta_motor (r in rad/rad for revolute, m/rad for prismatic joints).

Row i of (10) is scaled by r_i, so with unequal gears its matrix is not symmetric. It is
solved in the symmetric form (row i of (10) divided by r_i), times one common scale
r_max = max_i r_i (a common factor keeps the matrix symmetric positive definite; with
equal gears r_max / r_i = 1 exactly and the system is (10) itself, bit for bit):

    r_max (D + Jm r^-2) qdd = r_max (Km r^-1 Ia - Bm r^-2 qd - (C qd + G))
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.core.host_arrays import host_array
from jaxvcs.model.fusion import CHAIN_BARRIER_MIN_LINKS, materialize_for_default_fusion
from jaxvcs.model.smallmat import scho_factor, scho_solve_factored, scho_solve_spd


class Motors(NamedTuple):
    """Per-motor parameters, each an (n,) array.

    R: armature resistance, ohm. L: armature inductance, H. Km: torque constant, N m/A.
    Kb: back-emf constant, V s/rad. Jm: rotor inertia, kg m^2. Bm: viscous damping,
    N m s/rad. r: gear ratio (q = r theta_motor). v_max: voltage limit, V.
    """

    R: jax.Array
    L: jax.Array
    Km: jax.Array
    Kb: jax.Array
    Jm: jax.Array
    Bm: jax.Array
    r: jax.Array
    v_max: jax.Array

    @property
    def kr(self) -> jax.Array:
        """Kr = Kb r^-1 (n,), V s/m or V s/rad: back-emf seen from the joint side."""
        return self.Kb / self.r


POSITIVE_FIELDS = ("R", "L", "Km", "Kb", "r", "v_max")


def has_text(value) -> bool:
    """A bool, a string or None anywhere in a (nested) list: not a number."""
    if isinstance(value, (list, tuple)):
        return any(has_text(v) for v in value)
    return isinstance(value, (bool, str)) or value is None


def make_motors(n: int, R=1.26, L=0.001, Km=0.26, Kb=0.26, Jm=0.0002, Bm=0.001, r=0.01,
                v_max=40.0, dtype=None) -> Motors:
    """n identical (or per-motor, if arrays are given) motors; defaults are Table 3.

    Raises:
      ValueError: a non-positive R, L, Km, Kb, r or v_max, a negative Jm or Bm, or a
        shape that is neither scalar nor (n,).
    """
    values = dict(R=R, L=L, Km=Km, Kb=Kb, Jm=Jm, Bm=Bm, r=r, v_max=v_max)
    dt = dtype or jnp.result_type(float)
    out = {}
    for name, value in values.items():
        try:
            if has_text(value):   # np.asarray would turn "2.0" into 2.0 silently
                raise TypeError
            np.asarray(value, float)
        except (TypeError, ValueError):
            raise InputError(f"motor {name} = {value!r}: must be a number or a list of {n} "
                             "numbers") from None
        arr = np.broadcast_to(np.asarray(value, float), (n,)) if np.ndim(value) == 0 \
            else np.asarray(value, float)
        if arr.shape != (n,):
            raise InputError(f"motor {name} has shape {arr.shape}: expected a scalar or ({n},)")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"motor {name} = {arr.tolist()}: must be finite")
        if name in POSITIVE_FIELDS and not np.all(arr > 0):
            raise InputError(f"motor {name} = {arr.tolist()}: must be > 0")
        if not np.all(arr >= 0):
            raise InputError(f"motor {name} = {arr.tolist()}: must be >= 0")
        out[name] = host_array(arr, dt)   # no compiled conversions
    return Motors(**out)


def reflected_inertia(motors: Motors, d: jax.Array) -> jax.Array:
    """Jm r^-1 + r D(q): the joint-side inertia of (10)."""
    return jnp.diag(motors.Jm / motors.r) + motors.r[:, None] * d


# Scalar form (lists of per-motor scalars; see jaxvcs.model.smallmat) for the closed loop.

def joint_inertia(motors: Motors, d: jax.Array) -> jax.Array:
    """D(q) + Jm r^-2, kg m^2 (kg for a prismatic joint): the symmetric joint-side
    inertia, (10) with row i divided by r_i (the motor's reflected inertia, "armature",
    added to the diagonal)."""
    return d + jnp.diag(motors.Jm / motors.r ** 2)


def motor_lists(motors: Motors) -> dict:
    """Per-motor constants as lists, with the derived Kr = Kb/r, Jm/r and Bm/r, and the
    symmetric form's (module docs) r_max = max r, jm_s = Jm r_max / r^2, km_s = Km r_max
    / r, bm_s = Bm r_max / r^2: built once per rollout (nothing here depends on the
    state)."""
    n = motors.R.shape[0]
    kr, jm_r, bm_r = motors.kr, motors.Jm / motors.r, motors.Bm / motors.r
    r_max = jnp.max(motors.r)
    s = r_max / motors.r          # 1.0 exactly where r_i = r_max
    jm_s, km_s, bm_s = jm_r * s, motors.Km * s, bm_r * s
    return dict(R=[motors.R[i] for i in range(n)], L=[motors.L[i] for i in range(n)],
                Km=[motors.Km[i] for i in range(n)], kr=[kr[i] for i in range(n)],
                jm_r=[jm_r[i] for i in range(n)], bm_r=[bm_r[i] for i in range(n)],
                r=[motors.r[i] for i in range(n)], v_max=[motors.v_max[i] for i in range(n)],
                r_max=r_max, jm_s=[jm_s[i] for i in range(n)],
                km_s=[km_s[i] for i in range(n)], bm_s=[bm_s[i] for i in range(n)],
                s=[s[i] for i in range(n)])


def saturate_sf(v_cmd: list, v_max: list) -> list:
    return [jnp.clip(v, -vm, vm) for v, vm in zip(v_cmd, v_max)]


def current_rate_sf(m: dict, ia: list, qd: list, v: list, phi: list) -> list:
    """dIa/dt of (12), A/s, per motor."""
    return [(v[i] - m["R"][i] * ia[i] - m["kr"][i] * qd[i] - phi[i]) / m["L"][i]
            for i in range(len(v))]


def reflected_inertia_sf(m: dict, d: list) -> list:
    """r_max (D(q) + Jm r^-2) as a list matrix: the symmetric positive definite matrix
    of (10) in the symmetric form (module docs; with equal gears Jm r^-1 + r D(q))."""
    n = len(d)
    rm = m["r_max"]
    return [[(m["jm_s"][i] + rm * d[i][j]) if i == j else rm * d[i][j]
             for j in range(n)] for i in range(n)]


def joint_force_rhs_sf(m: dict, ia: list, qd: list, bias: list) -> list:
    """r_max (Km r^-1 Ia - Bm r^-2 qd - (C qd + G)), per joint: the right-hand side of
    (10) in the symmetric form (with equal gears Km Ia - Bm r^-1 qd - r (C qd + G))."""
    rm = m["r_max"]
    return [m["km_s"][i] * ia[i] - m["bm_s"][i] * qd[i] - rm * bias[i]
            for i in range(len(ia))]


def acceleration_solve_sf(m: dict, d: list, ia: list, qd: list, bias: list,
                          tau_load=None) -> list:
    """qdd (n,) of (10) from the mass matrix d (lists), the currents ia (A), the rates qd
    and the bias forces C qd + G: the symmetric form by Cholesky. tau_load: None, or
    motor-side load torques (N m per motor: friction, cogging; jaxvcs.model.drive_train)
    taken from Km Ia, so in the symmetric form's row i scaled by r_max / r_i (exactly 1
    with equal gears)."""
    rhs = joint_force_rhs_sf(m, ia, qd, bias)
    if tau_load is not None:
        rhs = [f - s * tl for f, s, tl in zip(rhs, m["s"], tau_load)]
    a = reflected_inertia_sf(m, d)
    # on a long chain the factor is computed once, before both substitutions read it
    # (XLA's default fusion only, jaxvcs.model.fusion); the SCARA's 3 x 3 stays as it was
    if len(a) < CHAIN_BARRIER_MIN_LINKS:
        return scho_solve_spd(a, rhs)
    return scho_solve_factored(materialize_for_default_fusion(scho_factor(a)), rhs)
