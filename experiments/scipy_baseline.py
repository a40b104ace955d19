"""Plain NumPy/SciPy baseline of the closed loop (independent of ``jaxvcs``).

This is "what a researcher would write by hand": the SCARA dynamics are typed in
closed form (Lagrange), the controller is evaluated inside the right-hand side and
the full state ``(q, qd, Ia, P, Cf)`` is integrated by ``scipy.integrate.solve_ivp``
(default LSODA, rtol 1e-6, atol 1e-9).  It serves as a speed baseline and as an
independent check of the JAX simulator; it must not import ``jaxvcs``.

Model (docs/model.md, sections 1-4)
-------------------------
* SCARA, first three joints ``q = (theta1, theta2, d3)``, joint 4 locked at 0
  (link 4 rides rigidly on link 3, d4 = 0.05).  Standard DH
  ``T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``; centres of mass and inertia tensors
  (about the COM, link-frame axes) from the paper's Table 2 (docs/model.md); gravity 9.81 along -z0.
  Closed-form result (derived by hand, checked against Pinocchio in
  ``tests/test_scipy_baseline.py``)::

      rho  = (a2 + x_c2, -y_c2)              # link-2 COM in the arm plane, frame-2 -> plane
      m34  = m3 + m4                         # links 3 and 4 move as one point mass at the wrist
      h    = a1 (m2 (rho_x c2 - rho_y s2) + m34 a2 c2),   h' = dh/dtheta2
      D11  = m1((a1+x_c1)^2 + y_c1^2) + Izz1 + m2(a1^2 + |rho|^2) + Izz2
             + m34 (a1^2 + a2^2) + Izz3 + 2 h
      D12  = m2 |rho|^2 + Izz2 + m34 a2^2 + Izz3 + h
      D22  = m2 |rho|^2 + Izz2 + m34 a2^2 + Izz3,   D33 = m34,   D13 = D23 = 0
      C qd = (h' (2 qd1 qd2 + qd2^2), -h' qd1^2, 0)
      G    = (0, 0, -g m34)                  # d3 points down (alpha2 = pi)

* Motors, eq. (10) and (12)::

      (Jm/r + r D) qdd + (Bm/r) qd + r (C qd + G) = Km Ia
      L dIa/dt = v - R Ia - (Kb/r) qd - phi,       v = clip(v_cmd, -40, 40)

  ``phi = disturbance`` (V, every motor) for ``t >= onset``.  The run is split
  at the onset (solve_ivp restarted) so the step does not fool the step-size
  control.
* Controllers: ``v_cmd = Krhat Jhat^-1 (Xd_dot + Kp Xtilde) + u_r`` with
  ``Jhat = jhat_scale J``, ``Krhat = krhat_scale Kr``, ``Kr = Kb/r``,
  ``mu = Xtilde^T Jhat Krhat^-1``, ``y = eta mu^T``,
  ``u_r = y eta / (||y|| + lam exp(-beta t))``.

  - ``"legendre"``: ``eta = P^T xi(sin(omega t))`` (Legendre psi_0..psi_{m-1}),
    ``dP/dt = gamma ||mu|| xi``.  ``P(0) = p0`` (default
    ``numpy.random.default_rng(0).uniform(0, 1, n_terms)``).
  - ``"none"``: ``u_r = 0``.
  - ``"conventional"``: the bound (16)
    ``eta = 1.3 ||Ia|| + 0.002 ||dIa/dt|| + ||Kr J^-1 - Krhat Jhat^-1||_2 ||J qd|| + 2``
    with the TRUE J at the current q.

Choice for the conventional controller's algebraic loop
--------------------------------------------------------
``dIa/dt`` depends on ``v``, which depends on ``eta``, which depends on
``dIa/dt``.  This baseline solves the loop *in continuous time*: at every RHS
evaluation it finds ``eta`` with ``eta = a + 0.002 ||dIa/dt(v(eta))||``
(``a`` = the other three terms) by fixed-point iteration, starting from
``eta = a`` (the value with ``dIa/dt = 0``), stopping when the change is below
1e-12 (absolute) or raising ``RuntimeError`` after 100 iterations.  The JAX
simulator's default instead uses the ``dIa/dt`` measured one integration step
earlier; both converge to the same continuous-time system as the step goes to 0
(when the fixed point exists and is attracting).

Cost ``Cf = int_0^horizon ||Xtilde|| dt`` is an extra ODE state.

Run ``python -m experiments.scipy_baseline`` for the paper's table.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

# ---------------------------------------------------------------------------
# Robot tables (docs/model.md, section 1)
# ---------------------------------------------------------------------------
A1, A2 = 0.621, 1.064          # DH a1, a2
D4 = 0.05                      # DH d4 (link 4 rigid on link 3)
GRAV = 9.81

# (x, y, z, m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz), COM in link frame, inertia about COM
LINKS = np.array([
    [-0.308, -0.001, -0.14, 95.23, 1.62, 7.31, 7.6, 0.02, -0.002, 0.0001],
    [-0.674, 0.001, -0.19, 158.09, 3.74, 22.64, 21.68, 0.0135, 2.1, -0.001],
    [0.0, 0.0, -0.54, 16.62, 1.63, 1.63, 0.04, 0.0, -0.0004, 0.0],
    [0.0, 0.0, -0.025, 0.106, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
])
# DH rows (theta_offset, d, a, alpha, kind) for links 1..4 (joint 4 locked at 0)
DH = [(0.0, 0.0, A1, 0.0, "R"), (0.0, 0.0, A2, math.pi, "R"),
      (0.0, 0.0, 0.0, 0.0, "P"), (0.0, D4, 0.0, 0.0, "R")]

# Motors (docs/model.md, section 2), identical on every joint
R_A, L_A, KM, KB, JM, BM, GEAR, VMAX = 1.26, 0.001, 0.26, 0.26, 0.0002, 0.001, 0.01, 40.0
KR = KB / GEAR                 # = 26
# Bounds used by the conventional controller (16)
R_BOUND, L_BOUND, PHI_BOUND = 1.3, 0.002, 2.0

# ---------------------------------------------------------------------------
# Closed-form dynamics constants
# ---------------------------------------------------------------------------
_x1, _y1, _m1, _izz1 = LINKS[0, 0], LINKS[0, 1], LINKS[0, 3], LINKS[0, 6]
_x2, _y2, _m2, _izz2 = LINKS[1, 0], LINKS[1, 1], LINKS[1, 3], LINKS[1, 6]
_izz3 = LINKS[2, 6] + LINKS[3, 6]
M34 = LINKS[2, 3] + LINKS[3, 3]
_RHO_X, _RHO_Y = A2 + _x2, -_y2          # link-2 COM in frame-2 -> arm plane (Rx(pi) flips y)
_RHO2 = _RHO_X ** 2 + _RHO_Y ** 2
_HA = A1 * (_m2 * _RHO_X + M34 * A2)     # h = HA cos th2 + HB sin th2
_HB = -A1 * _m2 * _RHO_Y
_D22 = _m2 * _RHO2 + _izz2 + M34 * A2 ** 2 + _izz3
_D11_0 = _m1 * ((A1 + _x1) ** 2 + _y1 ** 2) + _izz1 + _m2 * A1 ** 2 + M34 * A1 ** 2 + _D22


def mass_matrix(q):
    """Joint-space inertia D(q) (3x3) of the SCARA, closed form."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    h = _HA * c2 + _HB * s2
    return np.array([[_D11_0 + 2.0 * h, _D22 + h, 0.0],
                     [_D22 + h, _D22, 0.0],
                     [0.0, 0.0, M34]])


def bias_forces(q, qd):
    """C(q, qd) qd + G(q), closed form."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    hp = -_HA * s2 + _HB * c2
    return np.array([hp * (2.0 * qd[0] * qd[1] + qd[1] ** 2),
                     -hp * qd[0] ** 2,
                     -GRAV * M34])


def forward_kinematics(q):
    """Task position X = origin of frame 4."""
    t1, t12 = q[0], q[0] + q[1]
    return np.array([A1 * math.cos(t1) + A2 * math.cos(t12),
                     A1 * math.sin(t1) + A2 * math.sin(t12),
                     -q[2] - D4])


def jacobian(q):
    """Analytic 3x3 Jacobian dX/dq; raises near a singularity (Assumption 2)."""
    t1, t12 = q[0], q[0] + q[1]
    s1, c1, s12, c12 = math.sin(t1), math.cos(t1), math.sin(t12), math.cos(t12)
    if abs(math.sin(q[1])) < 1e-6:
        raise FloatingPointError(f"SCARA Jacobian singular at q = {q} (theta2 ~ 0 or pi)")
    return np.array([[-A1 * s1 - A2 * s12, -A2 * s12, 0.0],
                     [A1 * c1 + A2 * c12, A2 * c12, 0.0],
                     [0.0, 0.0, -1.0]])


def inverse_kinematics(x, elbow_up=True):
    """(theta1, theta2, d3) reaching task position x, theta2 > 0 branch by default."""
    px, py, pz = x
    c2 = (px ** 2 + py ** 2 - A1 ** 2 - A2 ** 2) / (2.0 * A1 * A2)
    if abs(c2) >= 1.0:
        raise ValueError("target out of reach or at the singular boundary")
    t2 = math.acos(c2) * (1.0 if elbow_up else -1.0)
    t1 = math.atan2(py, px) - math.atan2(A2 * math.sin(t2), A1 + A2 * math.cos(t2))
    return np.array([t1, t2, -pz - D4])


def legendre_basis(x, n_terms):
    """psi_0(x) .. psi_{n_terms-1}(x) by the three-term recursion."""
    psi = np.empty(n_terms)
    psi[0] = 1.0
    if n_terms > 1:
        psi[1] = x
    for i in range(1, n_terms - 1):
        psi[i + 1] = ((2 * i + 1) * x * psi[i] - i * psi[i - 1]) / (i + 1)
    return psi


def desired(t):
    """Xd(t), Xd_dot(t): circle of radius 0.1 about (0.75, 0.75, 0), period 6 s."""
    w = math.pi / 3.0
    c, s = math.cos(w * t), math.sin(w * t)
    return (np.array([0.75 - 0.1 * c, 0.75 - 0.1 * s, 0.0]),
            np.array([0.1 * w * s, -0.1 * w * c, 0.0]))


def gain(t, k0, k1, T):
    s = min(t / T, 1.0)
    return k0 + (k1 - k0) * (3.0 * s * s - 2.0 * s ** 3)


def initial_joint_state():
    return inverse_kinematics((0.75, 0.75, 0.0))


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------
class _Loop:
    """Right-hand side and controller of one scenario."""

    def __init__(self, controller, jhat_scale, krhat_scale, gamma, n_terms, omega,
                 lam, beta, k0, k1, T, disturbance, onset):
        if controller not in ("legendre", "none", "conventional"):
            raise ValueError(f"unknown controller {controller!r}")
        self.controller = controller
        self.js, self.ks = jhat_scale, krhat_scale
        self.gamma, self.n_terms, self.omega = gamma, n_terms, omega
        self.lam, self.beta = lam, beta
        self.k0, self.k1, self.T = k0, k1, T
        self.dist, self.onset = disturbance, onset
        self.krhat = krhat_scale * KR * np.eye(3)
        self.krhat_inv = np.eye(3) / (krhat_scale * KR)
        self.kr = KR * np.eye(3)
        self.n_p = n_terms if controller == "legendre" else 0
        self.n_state = 9 + self.n_p + 1
        self.n_rhs = 0
        self.max_fp_iter = 0

    def phi(self, t, seg_dist):
        return seg_dist * np.ones(3)

    def control(self, t, q, qd, ia, p, phi):
        """Returns (v_cmd, v, dIa/dt, X, Xd, Xtilde, mu)."""
        x = forward_kinematics(q)
        xd, xd_dot = desired(t)
        xt = xd - x
        jac = jacobian(q)
        jhat = self.js * jac
        nominal = self.krhat @ np.linalg.solve(jhat, xd_dot + gain(t, self.k0, self.k1, self.T) * xt)
        mu = xt @ jhat @ self.krhat_inv                     # row vector (3,)
        back = R_A * ia + KR * qd + phi                      # L dIa/dt = v - back
        damp = self.lam * math.exp(-self.beta * t)

        def robust(eta):
            y = eta * mu
            return y * eta / (np.linalg.norm(y) + damp)

        if self.controller == "none":
            v_cmd = nominal
        elif self.controller == "legendre":
            eta = p @ legendre_basis(math.sin(self.omega * t), self.n_terms)
            v_cmd = nominal + robust(eta)
        else:  # conventional, algebraic loop solved by fixed-point iteration
            xdot = jac @ qd
            kin = np.linalg.norm(self.kr @ np.linalg.inv(jac) - self.krhat @ np.linalg.inv(jhat), 2)
            a = R_BOUND * np.linalg.norm(ia) + kin * np.linalg.norm(xdot) + PHI_BOUND
            eta = a
            for it in range(100):
                v = np.clip(nominal + robust(eta), -VMAX, VMAX)
                eta_new = a + L_BOUND * np.linalg.norm((v - back) / L_A)
                if abs(eta_new - eta) < 1e-12:
                    eta = eta_new
                    break
                eta = eta_new
            else:
                raise RuntimeError(f"conventional eta fixed point did not converge at t={t}"
                                   f" (last change {abs(eta_new - eta):.3e})")
            self.max_fp_iter = max(self.max_fp_iter, it + 1)
            v_cmd = nominal + robust(eta)
        v = np.clip(v_cmd, -VMAX, VMAX)
        dia = (v - back) / L_A
        return v_cmd, v, dia, x, xd, xt, mu

    def rhs(self, t, z, seg_dist):
        self.n_rhs += 1
        q, qd, ia = z[0:3], z[3:6], z[6:9]
        p = z[9:9 + self.n_p]
        phi = self.phi(t, seg_dist)
        _, _, dia, _, _, xt, mu = self.control(t, q, qd, ia, p, phi)
        m = JM / GEAR * np.eye(3) + GEAR * mass_matrix(q)
        qdd = np.linalg.solve(m, KM * ia - BM / GEAR * qd - GEAR * bias_forces(q, qd))
        dz = np.empty(self.n_state)
        dz[0:3] = qd
        dz[3:6] = qdd
        dz[6:9] = dia
        if self.n_p:
            dz[9:9 + self.n_p] = self.gamma * np.linalg.norm(mu) * legendre_basis(
                math.sin(self.omega * t), self.n_terms)
        dz[-1] = np.linalg.norm(xt)
        return dz


def simulate(controller="legendre", *, jhat_scale=0.8, krhat_scale=0.9, gamma=1000.0,
             n_terms=11, p0=None, omega=2.0, lam=1.0, beta=1.0, k0=5.0, k1=200.0, T=2.0,
             disturbance=1.0, onset=4.0, horizon=6.0, method="LSODA", rtol=1e-6, atol=1e-9,
             dense_output=False):
    """Simulate one scenario; see the module docstring for the model.

    Returns a dict with ``cf`` (float), ``t`` (solver steps of all segments,
    concatenated; the onset time appears twice, once per side of the step),
    ``q``, ``qd``, ``ia``, ``x``, ``xd``, ``v_cmd``, ``v`` (arrays (len(t), 3)),
    ``p`` (legendre only), ``n_rhs`` (RHS evaluations, finite-difference
    Jacobian calls included), ``wall_s`` (solver wall time), ``status`` and,
    with ``dense_output=True``, ``sol`` (callable t -> state, the right-continuous
    segment chosen at the onset).
    """
    loop = _Loop(controller, jhat_scale, krhat_scale, gamma, n_terms, omega, lam, beta,
                 k0, k1, T, disturbance, onset)
    z0 = np.zeros(loop.n_state)
    z0[0:3] = initial_joint_state()
    if loop.n_p:
        if p0 is None:
            p0 = np.random.default_rng(0).uniform(0.0, 1.0, n_terms)
        p0 = np.asarray(p0, dtype=float)
        if p0.shape != (n_terms,):
            raise ValueError(f"p0 must have shape ({n_terms},)")
        z0[9:9 + n_terms] = p0

    if 0.0 < onset < horizon:
        segments = [(0.0, onset, 0.0), (onset, horizon, disturbance)]
    else:
        segments = [(0.0, horizon, disturbance if onset <= 0.0 else 0.0)]

    ts, zs, sols, dists = [], [], [], []
    t0 = time.perf_counter()
    z = z0
    for (ta, tb, dist) in segments:
        sol = solve_ivp(loop.rhs, (ta, tb), z, method=method, rtol=rtol, atol=atol,
                        args=(dist,), dense_output=dense_output)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp failed on [{ta}, {tb}]: {sol.message}")
        ts.append(sol.t)
        zs.append(sol.y.T)
        sols.append(sol.sol)
        dists.append(np.full(sol.t.shape, dist))
        z = sol.y[:, -1]
    wall = time.perf_counter() - t0
    n_rhs = loop.n_rhs

    t = np.concatenate(ts)
    zz = np.concatenate(zs)
    dd = np.concatenate(dists)
    out = {k: np.empty((len(t), 3)) for k in ("x", "xd", "v_cmd", "v")}
    for i, (ti, zi, di) in enumerate(zip(t, zz, dd)):
        v_cmd, v, _, x, xd, _, _ = loop.control(ti, zi[0:3], zi[3:6], zi[6:9],
                                                zi[9:9 + loop.n_p], loop.phi(ti, di))
        out["x"][i], out["xd"][i], out["v_cmd"][i], out["v"][i] = x, xd, v_cmd, v
    res = dict(cf=float(zz[-1, -1]), t=t, q=zz[:, 0:3], qd=zz[:, 3:6], ia=zz[:, 6:9],
               n_rhs=n_rhs, wall_s=wall, n_steps=len(t), **out)
    if loop.n_p:
        res["p"] = zz[:, 9:9 + loop.n_p]
    if controller == "conventional":
        res["max_fixed_point_iter"] = loop.max_fp_iter
    if dense_output:
        bounds = [s[0] for s in segments[1:]]

        def dense(tq):
            k = int(np.searchsorted(bounds, tq, side="right"))
            return sols[k](tq)
        res["sol"] = dense
    return res


SCENARIOS = [
    ("conventional 0.8J/0.9Kr", "conventional", {}, 0.03797),
    ("legendre 11 terms g=1000", "legendre", {}, 0.03709),
    ("legendre g=8000", "legendre", {"gamma": 8000.0}, 0.02589),
    ("legendre 0.5J/0.25Kr", "legendre", {"jhat_scale": 0.5, "krhat_scale": 0.25}, 0.06892),
    ("no robust term", "none", {}, 0.06941),
]


def main():
    print(f"{'scenario':28s} {'Cf':>9s} {'paper':>9s} {'wall s':>8s} {'n_rhs':>8s} "
          f"{'steps':>6s} {'max|v_cmd|':>10s} {'sat %':>6s}")
    for name, ctrl, kw, paper in SCENARIOS:
        r = simulate(ctrl, **kw)
        sat = 100.0 * np.mean(np.any(np.abs(r["v_cmd"]) > VMAX, axis=1))
        print(f"{name:28s} {r['cf']:9.5f} {paper:9.5f} {r['wall_s']:8.2f} {r['n_rhs']:8d} "
              f"{r['n_steps']:6d} {np.abs(r['v_cmd']).max():10.2f} {sat:6.1f}", flush=True)
    print("\nBaseline accuracy (legendre 11 terms g=1000):")
    for rtol, atol in ((1e-6, 1e-9), (1e-9, 1e-12)):
        r = simulate("legendre", rtol=rtol, atol=atol)
        print(f"  rtol={rtol:.0e} atol={atol:.0e}: Cf = {r['cf']:.8f}  wall {r['wall_s']:.2f} s"
              f"  n_rhs {r['n_rhs']}", flush=True)


if __name__ == "__main__":
    main()
