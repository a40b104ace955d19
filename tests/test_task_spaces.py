"""Task spaces (issue 22 item 3): planar (2-D), position (3-D) and pose (6-D).

Kinematics against independent references: SciPy's rotations for exp / log, finite
differences for the SO(3) Jacobians and the task Jacobians, Pinocchio loading the same
URDF for the tip pose and the geometric Jacobian. Then the closed loop in each space
(short horizons) and the refusals.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from jaxvcs.control import task_paths as tp
from jaxvcs.control.reference import Circle
from jaxvcs.model import orientation as so3
from jaxvcs.model import task_space as ts
from jaxvcs.studies.urdf import robot_from_urdf

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTS = os.path.join(ROOT, "examples", "robots")
TASKS = os.path.join(ROOT, "examples", "tasks")

task_error = jax.jit(ts.task_error, static_argnums=2)
task_jacobian = jax.jit(ts.task_jacobian, static_argnums=2)
task_value = jax.jit(ts.task_value, static_argnums=2)


def _rotvecs(seed, k, scale=1.0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        axis = rng.normal(size=3)
        out.append(axis / np.linalg.norm(axis) * rng.uniform(0.0, 3.0) * scale)
    return out


# ------------------------------------------------------------------------- SO(3) pieces

def test_exp_log_match_scipy():
    for r in _rotvecs(0, 8) + [np.zeros(3), np.array([1e-5, -2e-5, 3e-6])]:
        rot = np.asarray(so3.exp(jnp.asarray(r)))
        np.testing.assert_allclose(rot, Rotation.from_rotvec(r).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(np.asarray(so3.log(jnp.asarray(rot))), r, atol=1e-12)


def test_log_and_exp_have_finite_gradients_at_identity():
    g = jax.grad(lambda r: jnp.sum(so3.log(so3.exp(r)) ** 2))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))
    j = jax.jacfwd(lambda r: so3.log(so3.exp(r)))(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(j), np.eye(3), atol=1e-14)


def test_inverse_jacobians_give_the_rate_of_log():
    """d/dt log(exp(w t) R) = J_l^-1 w and d/dt log(R exp(w t)) = J_r^-1 w (central
    differences, h = 1e-6)."""
    h = 1e-6
    rng = np.random.default_rng(1)
    for r in _rotvecs(2, 6):
        rot = Rotation.from_rotvec(r).as_matrix()
        w = rng.normal(size=3)
        dw = lambda s: Rotation.from_rotvec(w * s).as_matrix()
        log = lambda m: Rotation.from_matrix(m).as_rotvec()
        fd_l = (log(dw(h) @ rot) - log(dw(-h) @ rot)) / (2 * h)
        fd_r = (log(rot @ dw(h)) - log(rot @ dw(-h))) / (2 * h)
        jl = np.array(so3.left_jacobian_inverse_sf(list(jnp.asarray(r))), float)
        jr = np.array(so3.right_jacobian_inverse_sf(list(jnp.asarray(r))), float)
        np.testing.assert_allclose(jl @ w, fd_l, atol=1e-7)
        np.testing.assert_allclose(jr @ w, fd_r, atol=1e-7)


# ------------------------------------------------------------------ task kinematics

def _robot(name):
    return robot_from_urdf(os.path.join(ROBOTS, f"{name}.urdf"))


def _random_q(robot, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.limits.lower), np.asarray(robot.limits.upper)
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    return lo + (hi - lo) * rng.uniform(0.1, 0.9, robot.n_dof), rng.normal(size=robot.n_dof)


@pytest.mark.parametrize("name", ["ur5e", "panda"])
def test_pose_value_and_jacobian_match_pinocchio(name):
    """Tip position and rotation vector, and the pose Jacobian at zero error (the
    geometric one), against Pinocchio on the same URDF."""
    robot, info = _robot(name)
    model = pin.buildModelFromUrdf(os.path.join(ROBOTS, f"{name}.urdf"))
    data = model.createData()
    tip = model.getFrameId(info.tip_link)
    for seed in range(3):
        q, _ = _random_q(robot, seed)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        placement = data.oMf[tip]
        x = np.asarray(task_value(robot, jnp.asarray(q), "pose"))
        np.testing.assert_allclose(x[:3], placement.translation, atol=1e-12)
        np.testing.assert_allclose(x[3:], pin.log3(placement.rotation), atol=1e-10)
        j_pin = pin.computeFrameJacobian(model, data, q, tip, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(np.asarray(task_jacobian(robot, jnp.asarray(q), "pose")),
                                   j_pin, atol=1e-12)


@pytest.mark.parametrize("name,space", [("planar2", "planar_xz"), ("ur5e", "pose"),
                                        ("panda", "pose"), ("panda", "position"),
                                        ("panda", "planar")])
@pytest.mark.slow
def test_task_jacobian_is_the_rate_of_the_task_error(name, space):
    """With xd fixed, dX~/dt = -J(q, xd) qdot exactly (the pose: J = [J_v; J_r^-1 J_w] at
    the current error): central differences of X~ along q + s qdot."""
    robot, _ = _robot(name)
    h = 1e-6
    for seed in range(3):
        q, qd = _random_q(robot, 10 + seed)
        q_ref, _ = _random_q(robot, 20 + seed)   # a desired pose some way off
        xd = task_value(robot, jnp.asarray(q_ref), space)
        err = lambda s: np.asarray(task_error(robot, jnp.asarray(q + s * qd), space, xd))
        fd = (err(h) - err(-h)) / (2 * h)
        jac = np.asarray(task_jacobian(robot, jnp.asarray(q), space, xd))
        np.testing.assert_allclose(-jac @ qd, fd, atol=2e-7)


def test_planar_rows_are_the_position_jacobians():
    robot, _ = _robot("planar2")
    q, _ = _random_q(robot, 3)
    j3 = np.asarray(task_jacobian(robot, jnp.asarray(q), "position"))
    for space, rows in [("planar", [0, 1]), ("planar_xz", [0, 2]), ("planar_yz", [1, 2])]:
        np.testing.assert_array_equal(
            np.asarray(task_jacobian(robot, jnp.asarray(q), space)), j3[rows])


@pytest.mark.parametrize("name,space", [("planar2", "planar_xz"), ("ur5e", "pose")])
def test_task_inverse_kinematics_reaches_the_target(name, space):
    robot, _ = _robot(name)
    q_ref, _ = _random_q(robot, 5)
    xd = np.asarray(task_value(robot, jnp.asarray(q_ref), space))
    q = ts.task_inverse_kinematics(robot, space, xd, q_ref + 0.1)
    assert np.abs(np.asarray(task_error(robot, jnp.asarray(q), space, jnp.asarray(xd)))).max() < 1e-9


@pytest.mark.parametrize("name,space", [("planar2", "planar_xz"), ("ur5e", "pose")])
def test_newton_functions_are_the_task_error_and_jacobian(name, space):
    """The Newton steps' pair (one program for X~ and J, the last q's result kept) gives
    task_error and task_jacobian at every q it is asked, in any order."""
    robot, _ = _robot(name)
    q_ref, _ = _random_q(robot, 7)
    xd = task_value(robot, jnp.asarray(q_ref), space)
    err, jac = ts.resolve(space).newton_functions(robot, xd)
    qs = [_random_q(robot, 30 + k)[0] for k in range(3)]
    for q, other in zip(qs, qs[1:] + qs[:1]):
        for fn, ref, at in ((err, task_error, q), (jac, task_jacobian, q),
                            (jac, task_jacobian, other), (err, task_error, other)):
            np.testing.assert_allclose(np.asarray(fn(at)),
                                       np.asarray(ref(robot, jnp.asarray(at), space, xd)),
                                       rtol=1e-13, atol=1e-14)


def test_pose_inverse_kinematics_compiles_one_program():
    """A pose start's Newton steps lower one program, the error and the Jacobian together
    (before: the two apart, and under the commands' multi-output fusion the 7-joint
    Jacobian alone compiled in 1.7 s and ran 8 ms a call). The robot under a name of its
    own (a static field: a program no other test of the run has compiled)."""
    import dataclasses
    robot, _ = _robot("ur5e")
    robot = dataclasses.replace(robot, name="test_pose_inverse_kinematics_compiles_one")
    q_ref, _ = _random_q(robot, 5)
    xd = np.asarray(task_value(robot, jnp.asarray(q_ref), "pose"))
    lowered = []

    def listen(event, seconds, **kw):
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            lowered.append(kw.get("fun_name"))
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        q = ts.task_inverse_kinematics(robot, "pose", xd, q_ref + 0.1)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert lowered == ["jit(error_and_jacobian)"]
    assert np.abs(np.asarray(task_error(robot, jnp.asarray(q), "pose",
                                        jnp.asarray(xd)))).max() < 1e-9


# ------------------------------------------------------------------------ trajectories

def _fd(fn, t, h=1e-5):
    return (np.asarray(fn(t + h)) - np.asarray(fn(t - h))) / (2 * h)


def _omega_fd(rotvec_of_t, t, h=1e-5):
    """vee(dR/dt R^T) by central differences of R(t) = exp(r(t))."""
    rot = lambda s: Rotation.from_rotvec(np.array(rotvec_of_t(s))).as_matrix()
    w = (rot(t + h) - rot(t - h)) / (2 * h) @ rot(t).T
    return np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2


def test_slerp_orientation_rates_and_waypoints():
    rv = np.array(_rotvecs(4, 3, scale=0.6))
    path = tp.SlerpOrientation(rotvecs=jnp.asarray(rv), times=jnp.asarray([0.0, 1.0, 2.5]))
    for k, t in enumerate([0.0, 1.0, 2.5]):
        r, w, _ = path.evaluate(jnp.asarray(t))
        np.testing.assert_allclose(Rotation.from_rotvec(np.array(r)).as_matrix(),
                                   Rotation.from_rotvec(rv[k]).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(np.asarray(w), 0.0, atol=1e-12)   # at rest there
    for t in [0.3, 0.7, 1.4, 2.2]:
        r, w, w_dot = path.evaluate(jnp.asarray(t))
        np.testing.assert_allclose(np.asarray(w),
                                   _omega_fd(lambda s: path.evaluate(jnp.asarray(s))[0], t),
                                   atol=1e-8)
        np.testing.assert_allclose(np.asarray(w_dot),
                                   _fd(lambda s: path.evaluate(jnp.asarray(s))[1], t), atol=1e-7)
    # the rotation between waypoints is the geodesic: one fixed axis (r0 a) throughout
    r0 = Rotation.from_rotvec(rv[0]).as_matrix()
    rel = Rotation.from_matrix(r0.T @ Rotation.from_rotvec(rv[1]).as_matrix()).as_rotvec()
    w = np.asarray(path.evaluate(jnp.asarray(0.4))[1])
    np.testing.assert_allclose(np.cross(w, r0 @ rel), 0.0, atol=1e-12)


def test_orientation_function_rates():
    fn = lambda t: so3.exp(jnp.stack([0.3 * jnp.sin(t), 0.2 * t, 0.1 * t * t]))
    path = tp.OrientationFunction(fn)
    for t in [0.2, 1.1]:
        r, w, w_dot = path.evaluate(jnp.asarray(t))
        np.testing.assert_allclose(np.asarray(so3.exp(r)), np.asarray(fn(jnp.asarray(t))),
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(w), _omega_fd(
            lambda s: np.asarray(so3.log(fn(jnp.asarray(s)))), t), atol=1e-8)
        np.testing.assert_allclose(np.asarray(w_dot),
                                   _fd(lambda s: path.evaluate(jnp.asarray(s))[1], t), atol=1e-7)


def test_planar_and_pose_paths_name_their_space():
    c = Circle(center=jnp.asarray([0.3, 0.2, 0.0]), radius=jnp.asarray(0.1),
               rate=jnp.asarray(1.0))
    assert ts.space_of(c) == "position"
    assert ts.space_of(tp.Planar(c)) == "planar"
    assert ts.space_of(tp.Planar(c, "xz")) == "planar_xz"
    np.testing.assert_array_equal(np.asarray(tp.Planar(c, "xz").evaluate(jnp.asarray(0.5))[0]),
                                  np.asarray(c.evaluate(jnp.asarray(0.5))[0][::2]))
    pose = tp.Pose(c, tp.HeldOrientation(jnp.asarray([0.1, 0.2, 0.3])))
    assert ts.space_of(pose) == "pose"
    xd, xd_dot, _ = pose.evaluate(jnp.asarray(0.5))
    assert xd.shape == (6,) and xd_dot.shape == (6,)
    np.testing.assert_array_equal(np.asarray(xd[3:]), [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.asarray(tp.Planar(c).evaluate(jnp.asarray(0.5))[0]),
                                  np.asarray(c.evaluate(jnp.asarray(0.5))[0][:2]))


# ------------------------------------------------------------------ the closed loop

import jaxvcs  # noqa: E402
from jaxvcs.core.errors import InputError  # noqa: E402
from jaxvcs.sim.params import Config  # noqa: E402
from jaxvcs.studies.loaders import load_robot, load_task  # noqa: E402
from jaxvcs.studies.paper import paper_params, paper_scenario  # noqa: E402

HORIZON = 0.1
CASES = {"planar2": "planar2_circle.toml", "ur5e": "ur5e_pose_circle.toml"}


def _params(name, controller="none", horizon=HORIZON, task=None, dt=2.5e-4):
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, f"{name}.urdf"))
    task = load_task(os.path.join(TASKS, CASES[name])) if task is None else task
    config = Config(controller=controller, horizon=horizon, dt=dt, integrator="rk4")
    params = paper_params(config, robot=robot, motors=motors, task=task, q_guess=q_guess,
                          scenario=paper_scenario(robot.n_links, robot.n_dof))
    return params, config, robot


def _reference_rollout(name, params, config):
    """The nominal law v = Krhat Jhat^-1 (Xd_dot + Kp X~) in the task space, written
    independently: X~ from Pinocchio's forward kinematics and SciPy's rotations, the task
    Jacobian and Xd_dot by central differences of X~ (in q, and in t with q fixed), the
    plant by Pinocchio (CRBA, nonLinearEffects) with the motors of docs/model.md (10),
    (12), integrated by solve_ivp (DOP853, rtol 1e-10). Returns (q(T), Cf(T))."""
    from scipy.integrate import solve_ivp
    model = pin.buildModelFromUrdf(os.path.join(ROBOTS, f"{name}.urdf"))
    data = model.createData()
    tip = model.getFrameId(_robot(name)[1].tip_link)
    m = {k: np.asarray(getattr(params.motors, k), float) for k in params.motors._fields}
    kr = m["Kb"] / m["r"]
    krhat = float(params.scenario.krhat_scale) * kr
    jscale = float(params.scenario.jhat_scale)
    space = ts.space_of(params.task)
    rows = ts.PLANE_AXES.get(space)

    h = 1e-6

    @jax.jit
    def evaluate(t):
        """Xd(t), Kp(t), Xd(t + h), Xd(t - h): one call per right-hand side (the
        reference's time was mostly per-call overhead)."""
        return (params.task.evaluate(t)[0], params.gains.kp.evaluate(t),
                params.task.evaluate(t + h)[0], params.task.evaluate(t - h)[0])

    def placement(q):
        pin.framesForwardKinematics(model, data, q)
        pl = data.oMf[tip]
        return np.array(pl.translation), np.array(pl.rotation)

    def xtildes(places, xds):
        """X~ of each tip placement against its Xd: the same arithmetic as one call per
        pair, with the pose's rotation errors in one stacked SciPy call (elementwise
        identical; the reference's time was almost all per-call overhead of SciPy's
        Rotation and of Pinocchio)."""
        if rows is not None:
            return np.stack([xd - p[list(rows)] for (p, _), xd in zip(places, xds)])
        rds = {id(xd): Rotation.from_rotvec(np.array(xd[3:])).as_matrix() for xd in xds}
        rotvecs = Rotation.from_matrix(np.stack([rds[id(xd)] @ r.T for (_, r), xd
                                                 in zip(places, xds)])).as_rotvec()
        return np.concatenate([np.stack([xd[:3] - p for (p, _), xd in zip(places, xds)]),
                               rotvecs], axis=1)

    n = model.nv

    def rhs(t, z):
        q, qd, ia = z[:n], z[n:2 * n], z[2 * n:3 * n]
        # Xd and Kp from one call; the tip placements at q,
        # then q + h e_k and q - h e_k for each k (q's once: X~ at t +- h reuses it)
        xd, kp_t, xd_plus, xd_minus = (np.array(a, float) for a in evaluate(t))
        places = [placement(q)] + [placement(q + s * h * np.eye(n)[k])
                                   for k in range(n) for s in (1, -1)]
        es = xtildes(places + [places[0], places[0]],
                     [xd] * len(places) + [xd_plus, xd_minus])
        e = es[0]
        jac = np.stack([-(es[1 + 2 * k] - es[2 + 2 * k]) / (2 * h) for k in range(n)], axis=1)
        xd_rate = (es[-2] - es[-1]) / (2 * h)
        w = np.linalg.solve(jscale * jac, xd_rate + float(kp_t) * e)
        v = np.clip(krhat * w, -m["v_max"], m["v_max"])
        ia_dot = (v - m["R"] * ia - kr * qd) / m["L"]
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        bias = pin.nonLinearEffects(model, data, q, qd)
        qdd = np.linalg.solve(mass + np.diag(m["Jm"] / m["r"] ** 2),
                              m["Km"] * ia / m["r"] - m["Bm"] * qd / m["r"] ** 2 - bias)
        return np.concatenate([qd, qdd, ia_dot, [np.linalg.norm(e)]])

    z0 = np.concatenate([np.asarray(params.q0, float), np.zeros(2 * n + 1)])
    sol = solve_ivp(rhs, (0.0, config.horizon), z0, method="DOP853", rtol=1e-10, atol=1e-12)
    return sol.y[:n, -1], sol.y[-1, -1]


@pytest.mark.parametrize("name", ["planar2", "ur5e"])
@pytest.mark.slow
def test_nominal_loop_matches_an_independent_solve_ivp(name):
    """The closed loop in a planar and a pose task (RK4, 0.25 ms) against the reference
    above: the task space's error, Jacobian and desired rate enter the law as written."""
    params, config, _ = _params(name)
    assert ts.space_of(params.task) == {"planar2": "planar_xz", "ur5e": "pose"}[name]
    out = jaxvcs.rollout(params, config)
    q_ref, cf_ref = _reference_rollout(name, params, config)
    assert float(out.stats.failed) == 0.0
    np.testing.assert_allclose(np.asarray(out.final_state.q), q_ref, atol=1e-8)
    np.testing.assert_allclose(float(out.cf), cf_ref, rtol=1e-6)


def _write(tmp_path, text):
    path = tmp_path / "task.toml"
    path.write_text(text)
    return str(path)


CIRCLE = 'kind = "circle"\ncenter = [0.5, 0.0, 0.3]\nradius = 0.1\nrate = 1.0\n'


@pytest.mark.parametrize("text,message", [
    ('space = "joint"\n' + CIRCLE, "space = 'joint' must be one of"),
    ('space = "pose"\n' + CIRCLE, "needs an [orientation] table"),
    ('space = "position"\n' + CIRCLE + '[orientation]\nkind = "held"\nrotvec = [0, 0, 0]\n',
     "an [orientation] table needs space"),
    ('space = "pose"\n' + CIRCLE + '[orientation]\nkind = "spin"\n', "kind = 'spin' must be"),
    ('space = "pose"\n' + CIRCLE + '[orientation]\nkind = "slerp"\nrotvecs = [[0, 0, 0]]\n'
     'times = [0.0]\n', "rotvecs must be (k, 3) with k >= 2"),
    ('space = "planar"\nplane = "xw"\n' + CIRCLE, "plane = 'xw' must be one of"),
    ('plane = "xz"\n' + CIRCLE, "needs space = \"planar\""),
])
def test_bad_task_space_files_are_one_line_errors(tmp_path, text, message):
    with pytest.raises(ValueError) as e:
        load_task(_write(tmp_path, text))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_too_few_joints_and_unsupported_loops_are_refused(tmp_path):
    robot, motors, q_guess = load_robot(os.path.join(ROBOTS, "planar2.urdf"))
    pose = load_task(os.path.join(TASKS, "ur5e_pose_circle.toml"))
    with pytest.raises(InputError, match="a 6-D pose task .* needs at least 6 joints"):
        paper_params(Config(controller="none"), robot=robot, motors=motors, task=pose,
                     q_guess=q_guess)
    params, config, _ = _params("planar2", horizon=0.1)
    # the sampled-data loop takes any space (tests/test_sampled_task_spaces.py)
    jaxvcs.validate(params, config.replace(control_period=2), check_path=False)


@pytest.mark.slow
def test_slerped_pose_task_file_runs(tmp_path):
    """A pose task with a slerped orientation from a file (a 0.3 rad turn in 0.3 s, then
    held): the Legendre controller follows it; at 1 s the pose error is under a tenth of
    the error of standing still at q0."""
    text = ('space = "pose"\nkind = "circle"\ncenter = [-0.5, -0.13, 0.35]\nradius = 0.1\n'
            'rate = 1.0471975511965976\n[orientation]\nkind = "slerp"\n'
            'rotvecs = [[2.221441469079183, 2.221441469079183, 0.0], '
            '[2.3, 2.1, 0.2]]\ntimes = [0.0, 0.3]\n')
    task = load_task(_write(tmp_path, text))
    params, config, robot = _params("ur5e", controller="legendre", horizon=1.0, task=task)
    jaxvcs.validate(params, config)
    out = jaxvcs.rollout(params, config)
    assert float(out.stats.failed) == 0.0
    xd_end = params.task.evaluate(jnp.asarray(1.0))[0]
    still = float(jnp.linalg.norm(task_error(robot, params.q0, "pose", xd_end)))
    assert still > 0.15 and float(out.final_error) < 0.1 * still


@pytest.mark.slow
def test_cost_gradient_in_the_planar_and_pose_spaces():
    """What the tuner differentiates: dCf/dk0 of the Legendre controller's Kp schedule
    in a planar task (reverse mode) and a pose task (forward mode) against central
    differences."""
    for name, horizon in [("planar2", 0.1), ("ur5e", 0.05)]:
        params, config, _ = _params(name, controller="legendre", horizon=horizon)

        def cf(k1):
            g = params.gains
            return jaxvcs.cost(params._replace(gains=g._replace(kp=g.kp._replace(k0=k1))),
                               config)

        k1 = params.gains.kp.k0
        # reverse mode (the tuner's) for the planar task; forward mode for the pose task,
        # whose reverse-mode compile alone takes a minute on CI's two cores. Both return
        # Cf beside its derivative: the differences below read that value, so each task
        # compiles one program, not a second for Cf alone
        value_and_derivative = jax.jit(
            jax.value_and_grad(cf) if name == "planar2" else
            lambda k: jax.jvp(cf, (k,), (jnp.ones_like(k),)))
        grad = float(value_and_derivative(k1)[1])
        f = lambda k: float(value_and_derivative(k)[0])
        h = 1e-3
        fd = (f(k1 + h) - f(k1 - h)) / (2 * h)
        assert abs(grad) > 0
        np.testing.assert_allclose(grad, fd, rtol=1e-5)
