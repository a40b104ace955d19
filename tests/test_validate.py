"""Bad input gets a clear error naming the field, the value and the rule, before compiling."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import jaxvcs
from jaxvcs.model.robot import make_robot
from jaxvcs.model.robots.scara import DH, TABLE2, inertia_tensor
from jaxvcs.sim.validation import InputError, validate, validate_robot


@functools.lru_cache(maxsize=None)
def base():
    cfg = jaxvcs.Config(controller="legendre")
    return cfg, jaxvcs.paper_params(cfg)


def test_the_paper_case_is_valid():
    cfg, p = base()
    validate(p, cfg)


def _gains(p, **g):
    return p._replace(gains=jaxvcs.replace_named(p.gains, g))


def _conventional(p, **g):
    """The conventional controller's params: its own gains hold the bounds."""
    return _gains(jaxvcs.paper_params(jaxvcs.Config(controller="conventional")), **g)


CASES = {
    "negative gain": (lambda p: _gains(p, gamma=-5.0), r"gains\.gamma = -5\.0: must be > 0"),
    "zero kp": (lambda p: _gains(p, k1=0.0), r"gains\.k1 = 0\.0: must be > 0"),
    "negative bound": (lambda p: _conventional(p, l_bound=-1.0),
                       r"gains\.l_bound = -1\.0: must be >= 0"),
    "non-positive R": (lambda p: p._replace(motors=p.motors._replace(R=p.motors.R.at[0].set(0.0))),
                       r"motors\.R = \[0\.0, 1\.26, 1\.26\]: must be > 0"),
    "non-positive L": (lambda p: p._replace(motors=p.motors._replace(L=-p.motors.L)),
                       r"motors\.L = .*: must be > 0"),
    "non-positive r": (lambda p: p._replace(motors=p.motors._replace(r=0 * p.motors.r)),
                       r"motors\.r = .*: must be > 0"),
    "non-positive v_max": (lambda p: p._replace(motors=p.motors._replace(v_max=-p.motors.v_max)),
                           r"motors\.v_max = .*: must be > 0"),
    "negative mass": (lambda p: p._replace(robot=p.robot.replace(mass=p.robot.mass.at[1].set(-3.0))),
                      r"mass\[1\] = -3\.0: a link mass must be > 0"),
    "inertia not PSD": (lambda p: p._replace(robot=p.robot.replace(
        inertia=p.robot.inertia.at[0].set(jnp.diag(jnp.array([1.0, 1.0, -0.5]))))),
        r"inertia\[0\] has principal moments .*positive semi-definite"),
    "triangle inequality": (lambda p: p._replace(robot=p.robot.replace(
        inertia=p.robot.inertia.at[2].set(jnp.diag(jnp.array([0.1, 0.1, 1.0]))))),
        r"inertia\[2\] has principal moments .*triangle inequality"),
    "wrong table shape": (lambda p: p._replace(robot=p.robot.replace(com=p.robot.com[:, :2])),
                          r"robot\.com = shape \(4, 2\): must have shape \(4, 3\)"),
    "scale <= 0": (lambda p: p._replace(scenario=p.scenario._replace(jhat_scale=jnp.asarray(0.0))),
                   r"scenario\.jhat_scale = 0\.0: must be > 0"),
    "negative noise": (lambda p: p._replace(scenario=p.scenario._replace(noise_x=jnp.asarray(-1.0))),
                       r"scenario\.noise_x = -1\.0: must be >= 0"),
    "outside workspace": (lambda p: p._replace(task=p.task._replace(center=jnp.array([2.5, 0.0, 0.0]))),
                          r"task: Xd\(t=0\.000 s\) = .* outside the workspace"),
    "singular path": (lambda p: p._replace(task=p.task._replace(center=jnp.array([1.585, 0.0, 0.0]))),
                      r"task: Xd\(t=3\.000 s\) = .* near a singular Jacobian"),
    "p0 shape": (lambda p: p._replace(p0=p.p0[:5]), r"p0 = shape \(5,\): must have shape \(11,\)"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_rule_names_field_value_and_rule(name):
    cfg, p = base()
    make_bad, message = CASES[name]
    if name == "negative bound":
        cfg = jaxvcs.Config(controller="conventional")
    with pytest.raises(InputError, match=message):
        validate(make_bad(p), cfg)


def test_step_above_the_stability_limit_is_refused():
    cfg, p = base()
    with pytest.raises(InputError, match=r"Config\.dt = 0\.003: must be below the rk4 "
                                         r"stability limit 0\.00221 s"):
        validate(p, cfg.replace(dt=3e-3))
    with pytest.raises(InputError, match="euler stability limit 0.001587 s"):
        validate(p, cfg.replace(dt=2e-3, integrator="euler"))


def test_simulate_validates_before_compiling():
    cfg, p = base()
    with pytest.raises(InputError):
        jaxvcs.simulate(_gains(p, beta=-1.0), cfg)


def test_config_rules():
    with pytest.raises(ValueError, match="Config.controller = 'pid': must be one of"):
        jaxvcs.Config(controller="pid")
    with pytest.raises(ValueError, match="Config.basis = 'wavelet'"):
        jaxvcs.Config(basis="wavelet")
    with pytest.raises(ValueError, match="whole number of steps"):
        jaxvcs.Config(dt=7e-4, horizon=1.0)
    with pytest.raises(ValueError, match="n_terms"):
        jaxvcs.Config(n_terms=0)


def test_make_robot_rejects_unknown_joint_type():
    rows = [r[:3] for r in TABLE2]
    with pytest.raises(ValueError, match=r"joint_types\[1\] = 'spherical'"):
        make_robot(DH, [r[3] for r in TABLE2], rows,
                   [inertia_tensor(*r[4:]) for r in TABLE2],
                   ("revolute", "spherical", "prismatic", "locked"))


# ---------------------------------------------------------------- property tests

def _inertia_from(principal, angles):
    """R diag(principal) R^T: a valid tensor when the moments obey the triangle rule."""
    a, b, c = angles
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rx = np.array([[1, 0, 0], [0, np.cos(c), -np.sin(c)], [0, np.sin(c), np.cos(c)]])
    r = rz @ ry @ rx
    return r @ np.diag(principal) @ r.T


link = st.tuples(
    st.floats(0.1, 50.0),                                           # mass
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),         # com
    st.lists(st.floats(0.01, 5.0), min_size=2, max_size=2),         # two principal moments
    st.floats(0.0, 1.0),                                            # where the third lies
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),         # orientation
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),         # dh row
    st.sampled_from(["revolute", "prismatic"]),
)


def _robot(links):
    masses, coms, inertias, dh, types = [], [], [], [], []
    for m, com, (i1, i2), w, ang, row, jt in links:
        lo, hi = max(abs(i1 - i2), 0.01), i1 + i2
        i3 = lo + w * (hi - lo)      # inside the triangle rule, and > 0: D stays definite
        masses.append(m)
        coms.append(com)
        inertias.append(_inertia_from([i1, i2, i3], ang))
        dh.append(row)
        types.append(jt)
    return make_robot(dh, masses, coms, inertias, types)


@settings(max_examples=15, deadline=None)
@given(st.lists(link, min_size=2, max_size=4), st.integers(0, 2 ** 31 - 1))
@pytest.mark.slow
def test_random_valid_tables_give_spd_mass_matrix_and_consistent_energy(links, seed):
    robot = _robot(links)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1, 1, robot.n_dof)
    qd = rng.uniform(-1, 1, robot.n_dof)
    d = np.asarray(jaxvcs.mass_matrix(robot, q))
    np.testing.assert_allclose(d, d.T, atol=1e-12)
    assert np.linalg.eigvalsh(d).min() > 0
    # Power balance of the unactuated arm: d(KE + PE)/dt = qd . tau = 0 when
    # qdd = D^-1 (-(C qd + G)); checked through the directional derivative.
    import jax
    qdd = np.linalg.solve(d, -np.asarray(jaxvcs.bias_forces(robot, q, qd)))
    energy = lambda q_, qd_: (jaxvcs.kinetic_energy(robot, q_, qd_)
                              + jaxvcs.potential_energy(robot, q_))
    _, de = jax.jvp(energy, (jnp.asarray(q), jnp.asarray(qd)), (jnp.asarray(qd), jnp.asarray(qdd)))
    scale = abs(float(np.dot(qd, d @ qdd))) + 1.0
    assert abs(float(de)) < 1e-9 * scale


@settings(max_examples=15, deadline=None)
@given(st.lists(link, min_size=2, max_size=3), st.integers(0, 3), st.sampled_from(["mass", "psd", "triangle"]))
def test_random_invalid_tables_are_rejected_with_the_rule(links, which, kind):
    robot = _robot(links)
    i = which % robot.n_links
    if kind == "mass":
        bad, rule = robot.replace(mass=robot.mass.at[i].set(-1.0)), "a link mass must be > 0"
    elif kind == "psd":
        bad = robot.replace(inertia=robot.inertia.at[i].set(jnp.diag(jnp.array([1.0, 1.0, -1.0]))))
        rule = "positive semi-definite"
    else:
        bad = robot.replace(inertia=robot.inertia.at[i].set(jnp.diag(jnp.array([0.1, 0.2, 1.0]))))
        rule = "triangle inequality"
    with pytest.raises(InputError, match=rf"inertia\[{i}\]|mass\[{i}\]") as e:
        validate_robot(bad)
    assert rule in str(e.value)


@pytest.mark.parametrize("command", ["montecarlo", "tune"])
def test_commands_refuse_an_unstable_step_with_exit_2_and_one_line(command, capsys, tmp_path):
    from jaxvcs.cli import main
    argv = [command, "--horizon", "0.3", "--dt", "0.003", "--out", str(tmp_path / "r.json")]
    # montecarlo's default for legendre is the exponential integrator, which has no L/R
    # limit: ask for RK4, whose limit 3 ms breaks
    argv += (["--n", "4", "--integrator", "rk4"] if command == "montecarlo"
             else ["--train", "2", "--holdout", "2"])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "Config.dt = 0.003: must be below the rk4 stability limit" in err
    assert not (tmp_path / "r.json").exists()
