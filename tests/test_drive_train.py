"""The drive train (jaxvcs.model.drive_train; issue 23): friction (smoothed Stribeck, LuGre),
the current-limited driver, cogging and thermal drift of R, each against an independent
model written here (the SCARA's rigid body from experiments/scipy_baseline.py, the
motor, friction, driver and thermal equations below) solved by SciPy's solve_ivp at
rtol 1e-10, to 1e-8 relative, stick-slip included; the gradient of Cf with respect to
every new parameter (forward mode) against central finite differences; bad values
refused with one line; off by default (the paper's loop unchanged)."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxvcs
from experiments import scipy_baseline as sb
from jaxvcs.core.errors import InputError
from jaxvcs.sim.plant import PlantState, plant_step
from jaxvcs.studies.scenarios import sample_scenarios, validate_config

EFF_STRIBECK = ("stribeck", "current_limit", "cogging", "thermal")
EFF_LUGRE = ("lugre", "current_limit", "cogging", "thermal")
SEG = 0.01        # s, each open-loop voltage is held for SEG (10-12 segments)
OFF = dict(fric_coulomb=0.0, fric_static=0.0, fric_stribeck=10.0, fric_smooth=1.0,
           lugre_stiffness=0.0, lugre_damping=0.0, current_limit=1000.0, cogging_amp=0.0,
           cogging_poles=0.0, cogging_phase=0.0, thermal_rth=0.0, thermal_tau=60.0,
           thermal_alpha=0.00393)
# Joint 3 (prismatic, vertical) carries ~1.6 N m of gravity at the motor: ~8 V holds it.
V_SLIP = np.array([[8.0, 6.0, 12.0], [8.0, 6.0, 12.0], [0.6, -0.4, 8.0], [0.6, -0.4, 8.0],
                   [-8.0, 6.0, 4.0], [-8.0, 6.0, 4.0], [-0.5, 0.3, 8.0], [0.9, 0.3, 8.5],
                   [8.0, -6.0, 12.0], [0.0, 0.0, 8.0], [0.0, 0.0, 8.0], [0.0, 0.0, 8.0]])
V_STRONG = np.array([[10.0, -8.0, 12.0]] * 3 + [[-6.0, 9.0, 4.0]] * 4 + [[4.0, 4.0, 8.0]] * 3)

CASES = {
    # name: (effects, parameters, voltages)
    "stribeck": (EFF_STRIBECK, dict(fric_coulomb=0.2, fric_static=0.25, fric_stribeck=5.0,
                                    fric_smooth=1.0), V_STRONG),
    "stick_slip_stribeck": (EFF_STRIBECK, dict(fric_coulomb=0.2, fric_static=0.25,
                                               fric_stribeck=0.5, fric_smooth=0.05), V_SLIP),
    "stick_slip_lugre": (EFF_LUGRE, dict(fric_coulomb=0.2, fric_static=0.25,
                                         fric_stribeck=0.5, lugre_stiffness=20.0,
                                         lugre_damping=0.02), V_SLIP),
    "current_limit": (EFF_STRIBECK, dict(current_limit=[3.0, 4.0, 10.0]), V_STRONG),
    "cogging": (EFF_STRIBECK, dict(cogging_amp=0.08, cogging_poles=6.0, cogging_phase=0.3),
                V_SLIP),
    "thermal": (EFF_STRIBECK, dict(thermal_rth=5.0, thermal_tau=0.05, thermal_alpha=0.00393),
                V_STRONG),
    "all_lugre": (EFF_LUGRE, dict(fric_coulomb=0.1, fric_static=0.2, fric_stribeck=8.0,
                                  lugre_stiffness=30.0, lugre_damping=0.01,
                                  current_limit=6.0, cogging_amp=0.03, cogging_poles=4.0,
                                  cogging_phase=-0.5, thermal_rth=3.0, thermal_tau=0.08),
                  V_STRONG),
}


@functools.lru_cache(maxsize=None)
def base_params():
    p = jaxvcs.paper_params(jaxvcs.Config(controller="none", horizon=0.1))
    return p._replace(scenario=p.scenario._replace(dist_amp=jnp.asarray(0.0)))


def with_drive(p, values):
    vals = dict(OFF, **values)
    return p._replace(scenario=p.scenario._replace(
        **{k: jnp.asarray(v, jnp.float64) for k, v in vals.items()}))


@functools.lru_cache(maxsize=None)
def open_loop(effects, dt):
    """Jitted: (params, voltages (segments, 3)) -> plant states at the segment ends."""
    cfg = jaxvcs.Config(controller="none", dt=dt, horizon=0.1, drive_train=effects)
    per_seg = int(round(SEG / dt))

    @jax.jit
    def run(p, volts):
        ps0 = PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3),
                         drive=jaxvcs.model.drive_train.initial(effects, 3, jnp.float64))

        def seg(ps, kv):
            k0, v = kv

            def body(ps, j):
                return plant_step(p, ps, v, (k0 + j) * dt, cfg), None
            ps = jax.lax.scan(body, ps, jnp.arange(per_seg))[0]
            return ps, ps
        return jax.lax.scan(seg, ps0, (jnp.arange(volts.shape[0]) * per_seg, volts))[1]
    return run


def flat(ps):
    """(segments, k) rows: q, qd, ia[, z][, dT]."""
    parts = [ps.q, ps.qd, ps.ia]
    if ps.drive != ():
        parts += [a for a in (ps.drive.z, ps.drive.temp) if not isinstance(a, tuple)]
    return np.concatenate([np.asarray(a) for a in parts], axis=1)


MAX_SEGMENTS = max(len(V_SLIP), len(V_STRONG))


def states(effects, p, volts, dt):
    """flat(open_loop(effects, dt)(p, volts)), the voltages padded with zero rows to
    MAX_SEGMENTS: V_SLIP and V_STRONG then run one compiled program per (effects, dt, parameter
    shapes) instead of two. The rows kept are exactly the unpadded run's (the padded
    segments come after them)."""
    n = volts.shape[0]
    padded = jnp.concatenate([volts, jnp.zeros((MAX_SEGMENTS - n, volts.shape[1]))])
    return flat(open_loop(effects, dt)(p, padded))[:n]


@functools.lru_cache(maxsize=None)
def case_states(case, dt):
    """states() of CASES[case] at dt, computed once (the open-loop and stick-slip tests
    read the same run)."""
    effects, values, volts = CASES[case]
    return states(effects, with_drive(base_params(), values), jnp.asarray(volts), dt)


def extrapolated(case, dt=1e-4):
    """RK4 at dt and dt / 2, Richardson-extrapolated (error ~ dt^5)."""
    coarse = case_states(case, dt)
    fine = case_states(case, dt / 2)
    return fine + (fine - coarse) / 15.0


# ----------------------------------------------------------- the independent model
@functools.lru_cache(maxsize=None)
def bare_reference(volts_name, q0):
    """reference() with no effect, for the voltages V_SLIP or V_STRONG (named: hashable)
    from q0 (a tuple): computed once per pair (several cases share their voltages)."""
    return reference((), {}, globals()[volts_name], np.asarray(q0))


def reference(effects, values, volts, q0):
    """solve_ivp (LSODA, rtol 1e-13, atol 1e-16) of the drive train written out here,
    restarted at every voltage change; states at the segment ends. Against Radau at the
    same tolerances (measured: cogging / stick-slip LuGre within 4e-13 / 2e-12 of it)
    this is tighter than the Radau at rtol 1e-10 used before (1e-12 / 5e-11) and ~10x
    faster: the stiff motor mode makes Radau's Python-side Newton steps the cost."""
    prm = dict(OFF, **values)
    val = {k: np.broadcast_to(np.asarray(v, float), (3,)) for k, v in prm.items()}
    lugre, thermal = "lugre" in effects, "thermal" in effects

    def rhs(t, y, v):
        q, qd, ia = y[0:3], y[3:6], y[6:9]
        rest = y[9:]
        z = rest[0:3] if lugre else np.zeros(3)
        temp = rest[-3:] if thermal else np.zeros(3)
        w = qd / sb.GEAR
        g = val["fric_coulomb"] + (val["fric_static"] - val["fric_coulomb"]) * np.exp(
            -(w / val["fric_stribeck"]) ** 2)
        if lugre:
            zdot = w - val["lugre_stiffness"] * np.abs(w) * z / g
            tf = val["lugre_stiffness"] * z + val["lugre_damping"] * zdot
        else:
            zdot = np.zeros(3)
            tf = g * np.tanh(w / val["fric_smooth"])
        tc = val["cogging_amp"] * np.sin(val["cogging_poles"] * q / sb.GEAR
                                         + val["cogging_phase"])
        res = sb.R_A * (1.0 + (val["thermal_alpha"] * temp if thermal else 0.0))
        back = sb.KR * qd
        vb = np.clip(v, -sb.VMAX, sb.VMAX)
        vb = np.minimum(np.maximum(vb, back - res * val["current_limit"]),
                        back + res * val["current_limit"])
        dia = (vb - res * ia - back) / sb.L_A
        m = sb.JM / sb.GEAR * np.eye(3) + sb.GEAR * sb.mass_matrix(q)
        qdd = np.linalg.solve(m, sb.KM * ia - sb.BM / sb.GEAR * qd
                              - sb.GEAR * sb.bias_forces(q, qd) - tf + tc)
        dtemp = (val["thermal_rth"] * res * ia ** 2 - temp) / val["thermal_tau"]
        out = [qd, qdd, dia] + ([zdot] if lugre else []) + ([dtemp] if thermal else [])
        return np.concatenate(out)

    y = np.concatenate([q0, np.zeros(6 + 3 * lugre + 3 * thermal)])
    rows = []
    for k, v in enumerate(volts):
        sol = solve_ivp(rhs, (k * SEG, (k + 1) * SEG), y, method="LSODA", rtol=1e-13,
                        atol=1e-16, args=(np.asarray(v, float),))
        assert sol.success, sol.message
        y = sol.y[:, -1]
        rows.append(y.copy())
    return np.array(rows)


def relative_error(got, ref):
    """max over state groups (q, qd, ia[, z][, dT]) of max |got - ref| / max |ref|."""
    errs = []
    for lo in range(0, got.shape[1], 3):
        scale = np.max(np.abs(ref[:, lo:lo + 3]))
        diff = np.max(np.abs(got[:, lo:lo + 3] - ref[:, lo:lo + 3]))
        errs.append(diff / scale if scale > 0 else diff)   # a state that stays 0: exactly
    return max(errs), errs


# RK4 step per case: extrapolated from dt and dt / 2 where the right-hand side is smooth;
# LuGre's |omega| has a kink at every velocity reversal, where RK4 drops to low order, so
# those cases use a plain short step instead (measured: 9e-8 at 1e-5, 4e-9 at 2.5e-6).
# (One step for all extrapolated cases: two compiled programs.)
STEPS = dict(stribeck=("extrapolated", 5e-5), stick_slip_stribeck=("extrapolated", 5e-5),
             current_limit=("extrapolated", 5e-5), cogging=("extrapolated", 5e-5),
             thermal=("extrapolated", 5e-5), stick_slip_lugre=("plain", 2.5e-6),
             all_lugre=("plain", 2.5e-6))


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.slow
def test_open_loop_matches_independent_scipy_model(case):
    effects, values, volts = CASES[case]
    p = with_drive(base_params(), values)
    how, dt = STEPS[case]
    got = extrapolated(case, dt) if how == "extrapolated" else case_states(case, dt)
    ref = reference(effects, values, volts, np.asarray(p.q0))
    worst, errs = relative_error(got, ref)
    assert worst < 1e-8, (case, errs)
    # the effect acts: the same run without it differs by far more than the tolerance
    volts_name = "V_SLIP" if volts is V_SLIP else "V_STRONG"
    assert volts is globals()[volts_name]
    bare = bare_reference(volts_name, tuple(np.asarray(p.q0).tolist()))[:, :9]
    assert np.max(np.abs(bare - ref[:, :9])) / np.max(np.abs(ref[:, :9])) > 1e-3
    if case == "current_limit":
        lim = np.asarray(values["current_limit"])
        ia = ref[:, 6:9]
        assert np.all(np.abs(ia) <= lim * (1 + 1e-9))
        assert np.max(np.abs(bare[:, 6:9]) - lim) > 1.0     # unlimited it passes the limit
    if case == "thermal":
        assert np.max(ref[:, -3:]) > 10.0   # the winding heats by > 10 K


@pytest.mark.parametrize("case", ["stick_slip_stribeck", "stick_slip_lugre"])
@pytest.mark.slow
def test_stick_slip_case_sticks_and_slips(case):
    """In the stick-slip cases joint 2 slips (motor speed > 4 x the Stribeck velocity)
    and sticks: over its last segment (0 V) it moves less than 5 % of its largest move
    in one segment (LuGre's bristle lets it oscillate in place, presliding)."""
    values = CASES[case][1]
    rows = case_states(case, STEPS[case][1])
    w2 = np.abs(rows[:, 4]) / sb.GEAR
    assert w2.max() > 4 * values["fric_stribeck"]
    moves = np.abs(np.diff(rows[:, 1]))
    assert moves[-1] < 0.05 * moves.max(), moves


# ----------------------------------------------------------- gradients of Cf
GRAD_VALUES = dict(fric_coulomb=0.1, fric_static=0.15, fric_stribeck=5.0, fric_smooth=1.0,
                   lugre_stiffness=20.0, lugre_damping=0.01, current_limit=6.0,
                   cogging_amp=0.05, cogging_poles=6.0, cogging_phase=0.3, thermal_rth=5.0,
                   thermal_tau=0.5, thermal_alpha=0.004)
GRAD_SETS = {"stribeck": (EFF_STRIBECK, jaxvcs.Config(controller="legendre", horizon=0.3,
                                                      record="summary",
                                                      drive_train=EFF_STRIBECK)),
             "lugre": (EFF_LUGRE, jaxvcs.Config(controller="legendre", horizon=0.3,
                                                record="summary", integrator="etdrk4",
                                                drive_train=EFF_LUGRE))}


@functools.lru_cache(maxsize=None)
def cf_functions(which):
    """(names, Cf(theta) jitted, its forward-mode gradient jitted) on the closed loop."""
    effects, cfg = GRAD_SETS[which]
    names = tuple(k for e in effects for k in jaxvcs.model.drive_train.USES[e])
    names = tuple(dict.fromkeys(names))
    p0 = jaxvcs.paper_params(cfg)

    def cf(theta):
        sc = p0.scenario._replace(**{k: theta[i] for i, k in enumerate(names)})
        return jaxvcs.cost(p0._replace(scenario=sc), cfg)
    return names, jax.jit(cf), jax.jit(jax.jacfwd(cf))


@pytest.mark.parametrize("which", sorted(GRAD_SETS))
@pytest.mark.slow
def test_cf_gradient_matches_central_differences_for_every_new_parameter(which):
    names, cf, grad = cf_functions(which)
    theta = jnp.asarray([GRAD_VALUES[k] for k in names], jnp.float64)
    g = np.asarray(grad(theta))
    base = float(cf(theta))
    assert np.isfinite(base)
    for i, name in enumerate(names):
        # fourth-order central differences, relative step 1e-4; smaller where Cf bends
        # fast: cogging's sin(poles q / r) oscillates fast in poles (q / r ~ 100 rad),
        # and the current limit's clip switches inside some steps, where Cf(Imax) is
        # only piecewise smooth
        rel = {"cogging_poles": 1e-7, "current_limit": 1e-6}.get(name, 1e-4)
        h = rel * abs(float(theta[i]))
        f = lambda k: float(cf(theta.at[i].add(k * h)))
        fd = (f(-2) - 8 * f(-1) + 8 * f(1) - f(2)) / (12 * h)
        assert abs(g[i] - fd) <= 1e-5 * abs(fd) + 1e-10 * base, (name, g[i], fd)
        assert abs(g[i]) * abs(float(theta[i])) > 1e-9 * base, (name, g[i])   # it acts


# ----------------------------------------------------------- bad values, one line each
def one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg


@pytest.mark.parametrize("spec, words", [
    ({"fric_coulomb": -0.1}, ("fric_coulomb", ">= 0")),
    ({"fric_static": {"uniform": [-0.2, 0.3]}}, ("fric_static", ">= 0")),
    ({"lugre_damping": -1.0}, ("lugre_damping", ">= 0")),
    ({"fric_coulomb": 0.3, "fric_static": 0.2}, ("fric_static", "below", "Coulomb")),
    ({"fric_stribeck": 0.0}, ("fric_stribeck", "> 0")),
    ({"fric_smooth": 0.0}, ("fric_smooth", "> 0")),
    ({"current_limit": 0.0}, ("current_limit", "> 0")),
    ({"current_limit": -5.0}, ("current_limit", "> 0")),
    ({"current_limit": float("nan")}, ("current_limit", "finite")),
    ({"fric_coulomb": float("nan")}, ("fric_coulomb", "finite")),
    ({"thermal_tau": 0.0}, ("thermal_tau", "> 0")),
    ({"fric_coulomb": [0.1, 0.2]}, ("fric_coulomb", "list of 3")),
])
def test_bad_scenario_file_values_are_refused_with_one_line(spec, words):
    with pytest.raises(InputError) as e:
        validate_config(spec)
    one_line(e, *words)


def test_drawn_static_below_coulomb_is_refused():
    with pytest.raises(InputError) as e:
        sample_scenarios({"fric_coulomb": {"uniform": [0.1, 0.3]},
                          "fric_static": {"uniform": [0.2, 0.4]}}, 64)
    one_line(e, "fric_static", "below Coulomb")


@pytest.mark.parametrize("field, value, words", [
    ("fric_coulomb", -0.1, ("scenario.fric_coulomb", ">= 0")),
    ("fric_static", 0.05, ("scenario.fric_static", "below")),
    ("fric_stribeck", 0.0, ("scenario.fric_stribeck", "> 0")),
    ("current_limit", 0.0, ("scenario.current_limit", "> 0")),
    ("current_limit", float("nan"), ("scenario.current_limit", "finite")),
    ("lugre_stiffness", 0.0, ("lugre_stiffness", "needs a bristle stiffness")),
])
def test_bad_params_are_refused_by_validate_with_one_line(field, value, words):
    cfg = jaxvcs.Config(controller="none", horizon=0.1, drive_train=EFF_LUGRE)
    p = with_drive(jaxvcs.paper_params(cfg), dict(fric_coulomb=0.1, fric_static=0.2,
                                                   lugre_stiffness=10.0))
    p = p._replace(scenario=p.scenario._replace(**{field: jnp.asarray(value)}))
    with pytest.raises(InputError) as e:
        jaxvcs.validate(p, cfg, check_path=False)
    one_line(e, *words)


@pytest.mark.parametrize("kw, words", [
    (dict(drive_train=("coulomb",)), ("unknown effect", "coulomb")),
    (dict(drive_train="stribeck"), ("must be a tuple",)),
    (dict(drive_train=("stribeck", "lugre")), ("choose one",)),
])
def test_bad_drive_train_configs_are_refused(kw, words):
    with pytest.raises(InputError) as e:
        jaxvcs.Config(controller="none", horizon=0.1, **kw)
    one_line(e, *words)


# ----------------------------------------------------------- off by default
@pytest.mark.slow
def test_effects_with_inert_values_reproduce_the_paper_loop():
    """Every effect on but inert (no friction, a limit far above the stall current, no
    cogging, Rth = 0): the closed loop's Cf equals the paper model's to rounding, and
    the default Config has no effect and no extra state."""
    assert jaxvcs.Config().drive_train == ()
    assert jaxvcs.initial_state(jaxvcs.paper_params(jaxvcs.Config())).drive == ()
    cfg = jaxvcs.Config(controller="legendre", horizon=0.3, record="summary")
    p = jaxvcs.paper_params(cfg)
    ref = float(jax.jit(lambda p: jaxvcs.cost(p, cfg))(p))
    on = cfg.replace(drive_train=EFF_STRIBECK)
    got = float(jax.jit(lambda p: jaxvcs.cost(p, on))(with_drive(p, {})))
    assert abs(got - ref) <= 1e-12 * ref


def test_effects_of_turns_on_what_a_friction_batch_needs():
    sc = sample_scenarios("friction", 8)
    assert jaxvcs.model.drive_train.effects_of(sc) == ("stribeck", "current_limit")
    assert jaxvcs.model.drive_train.effects_of(sample_scenarios("paper", 2)) == ()
    lug = sample_scenarios(dict(fric_coulomb=0.1, fric_static=0.2, lugre_stiffness=10.0,
                                thermal_rth=2.0, cogging_amp=0.01), 2)
    assert jaxvcs.model.drive_train.effects_of(lug) == ("lugre", "cogging", "thermal")


@pytest.mark.slow
def test_montecarlo_cli_runs_the_friction_preset(tmp_path, capsys):
    """`jaxvcs montecarlo --scenarios friction` turns the effects on and runs."""
    from jaxvcs.cli import main
    out = tmp_path / "mc.json"
    code = main(["montecarlo", "--controller", "legendre", "--n", "2", "--chunk", "2",
                 "--horizon", "0.2", "--dt", "1e-3", "--integrator", "euler",
                 "--scenarios", "friction", "--quiet", "--out", str(out)])
    capsys.readouterr()
    assert code == 0
    res = json.loads(out.read_text())["controllers"]["legendre"]
    assert res["config"]["drive_train"] == ["stribeck", "current_limit"]
    assert res["summary"]["n_failed"] == 0 and not any(res["failed"])


def test_measure_reads_the_limited_current_rate():
    """measure() under the drive train: dIa/dt is the plant's (driver limit, R(T))."""
    from jaxvcs.sim.plant import measure, plant_derivatives
    effects = ("current_limit", "thermal")
    cfg = jaxvcs.Config(controller="none", horizon=0.1, drive_train=effects)
    p = with_drive(base_params(), dict(current_limit=2.0, thermal_rth=3.0))
    ps = PlantState(q=p.q0, qd=jnp.array([0.3, -0.2, 0.05]), ia=jnp.array([1.5, -0.7, 2.0]),
                    drive=jaxvcs.model.drive_train.DriveState(temp=jnp.array([10.0, 20.0, 5.0])))
    v = jnp.array([30.0, -30.0, 30.0])
    m = measure(p, ps, v, 0.05, cfg)
    d = plant_derivatives(p, ps, v, 0.05, effects=effects)
    np.testing.assert_allclose(m.ia_dot, d.ia, rtol=1e-14)
    free = plant_derivatives(p, ps, v, 0.05)
    assert np.all(np.abs(np.asarray(d.ia)) < 0.5 * np.abs(np.asarray(free.ia)))


@pytest.mark.slow
def test_batched_equals_looped_with_the_drive_train():
    """A vmapped batch (tree stage carry) of scenarios with different friction, limits,
    cogging and heating equals each run alone (packed carry)."""
    effects = EFF_LUGRE
    cfg = jaxvcs.Config(controller="legendre", horizon=0.1, record="summary",
                        integrator="etdrk4", dt=1e-3, drive_train=effects)
    p = jaxvcs.paper_params(cfg)
    rows = [dict(GRAD_VALUES), dict(GRAD_VALUES, fric_coulomb=0.2, fric_static=0.3,
                                    current_limit=4.0, cogging_amp=0.0, thermal_rth=1.0)]
    scs = [with_drive(p, r).scenario for r in rows]
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(x) for x in a]), *scs)
    cost = lambda sc, c: jaxvcs.cost(p._replace(scenario=sc), c)
    tree = cfg.replace(stage_carry="tree")
    got = np.asarray(jax.jit(jax.vmap(lambda sc: cost(sc, tree)))(batch))
    one = jax.jit(lambda sc: cost(sc, cfg.replace(stage_carry="packed")))
    ref = np.array([float(one(sc)) for sc in scs])
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert abs(ref[0] - ref[1]) > 1e-6 * ref[0]


def test_lugre_template_without_friction_validates_and_stays_finite():
    """The command line validates the paper's template (no friction) under the effects
    its scenarios need: LuGre with Fs = 0 is no friction, finite, and accepted."""
    cfg = jaxvcs.Config(controller="none", horizon=0.1, drive_train=("lugre",))
    p = jaxvcs.paper_params(cfg)
    jaxvcs.validate(p, cfg, check_path=False)
    ps = PlantState(q=p.q0, qd=jnp.array([0.3, -0.2, 0.05]), ia=jnp.zeros(3),
                    drive=jaxvcs.model.drive_train.initial(("lugre",), 3, jnp.float64))
    d = jaxvcs.plant_derivatives(p, ps, jnp.zeros(3), 0.0, effects=("lugre",))
    bare = jaxvcs.plant_derivatives(p, ps._replace(drive=()), jnp.zeros(3), 0.0)
    np.testing.assert_array_equal(d.qd, bare.qd)
    assert np.all(np.isfinite(np.asarray(d.drive.z)))
