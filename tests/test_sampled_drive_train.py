"""The drive train in the sampled-data loop (issue 29 item 6): between samples the plant
is the same plant, friction, the driver's current limit and the winding's heating
integrated with q, qdot, Ia under the held voltage, the drive state carried.

Oracles: the continuous loop with the same friction (the sampled loop converges to it
at first order in the period, as tests/test_sampled.py checks without friction); a
user's lax.scan of plant_step under the drive train fed the loop's held commands (the
loop's plant is plant_step, drive state included); the current limit's bound |Ia| <=
Imax, which the same run without the limit breaks; and `jaxvcs montecarlo --scenarios
friction --control-rate`, refused before, runs.
"""

from __future__ import annotations

import pytest
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np

import jaxvcs
from jaxvcs.model import drive_train
from jaxvcs.sim.plant import PlantState, plant_step

DT = 5e-4
FRICTION = dict(fric_coulomb=0.2, fric_static=0.25, fric_stribeck=5.0, fric_smooth=1.0)
BASE = jaxvcs.Config(controller="legendre", dt=DT, horizon=0.2, drive_train=("stribeck",))


def _with(p, **values):
    return p._replace(scenario=p.scenario._replace(
        **{k: jnp.asarray(v, jnp.float64) for k, v in values.items()}))


@functools.lru_cache(maxsize=None)
def params():
    return _with(jaxvcs.paper_params(BASE), **FRICTION)


@functools.lru_cache(maxsize=None)
def cf(period: int, friction: bool = True) -> float:
    cfg = BASE.replace(control_period=period, record="summary",
                       drive_train=BASE.drive_train if friction else ())
    r = jaxvcs.rollout(params(), cfg)
    assert float(r.stats.failed) == 0.0
    return float(r.cf)


@pytest.mark.slow
def test_sampled_loop_with_friction_converges_to_the_continuous_one_at_first_order():
    """|Cf(T) - Cf(continuous)| halves with the period T = N dt, both with friction;
    and friction changes Cf by far more than the sampled loop's error at T = dt, so the
    limit is the loop with friction, not the one without."""
    jaxvcs.validate(params(), BASE.replace(control_period=2))   # no longer refused
    cont = cf(0)
    d = {n: abs(cf(n) - cont) for n in (2, 1)}
    assert d[1] > 0 and 1.6 < d[2] / d[1] < 2.5, d
    assert d[1] / cont < 2e-3
    frictionless = jaxvcs.rollout(params(), BASE.replace(drive_train=(), record="summary"))
    assert abs(float(frictionless.cf) - cont) > 10 * d[1]


EFFECTS = ("stribeck", "current_limit", "thermal")
LIMIT = 0.6   # A: below the paper loop's peak current (about 1.5 A over the first 0.1 s)


@functools.lru_cache(maxsize=None)
def limited(limit: float):
    """0.1 s sampled (period 2) with Stribeck friction, heating and a current limit."""
    cfg = BASE.replace(control_period=2, horizon=0.1, drive_train=EFFECTS)
    p = _with(params(), thermal_rth=3.0, thermal_tau=0.05, current_limit=limit)
    return p, cfg, jaxvcs.rollout(p, cfg)


@pytest.mark.slow
def test_the_current_limit_acts_in_the_sampled_loop():
    """|Ia| stays at or below Imax in the recorded trajectory, and the bridge voltage
    recorded (Outputs.v) leaves the clipped command where the limit holds; without the
    limit the same run's current passes Imax."""
    p, cfg, r = limited(LIMIT)
    ia = np.abs(np.asarray(r.trajectory.ia))
    assert ia.max() <= LIMIT * (1 + 1e-9)
    assert ia.max() > 0.99 * LIMIT   # it reaches the limit: the limit acts
    v_cmd = np.clip(np.asarray(r.trajectory.v_cmd), -40.0, 40.0)
    assert np.abs(np.asarray(r.trajectory.v) - v_cmd).max() > 1.0
    _, _, free = limited(drive_train.NO_LIMIT)
    assert np.abs(np.asarray(free.trajectory.ia)).max() > 1.5 * LIMIT
    # the heating state was carried and integrated from sample to sample
    temp = np.asarray(r.final_state.drive.temp)
    assert np.all(temp > 0) and np.all(np.isfinite(temp))


def test_the_sampled_loops_drive_train_plant_is_plant_step():
    """A user's lax.scan of plant_step (same drive train) fed the loop's held commands
    (plant_step clips them to +-v_max and applies the driver's limit, as the loop does)
    reproduces the loop's q, Ia and the final winding temperatures."""
    p, cfg, r = limited(LIMIT)
    v_held = r.trajectory.v_cmd

    @jax.jit
    def replay(v):
        def body(ps, kv):
            k, vk = kv
            return plant_step(p, ps, vk, k * DT, cfg), (ps.q, ps.ia)
        ps0 = PlantState(q=p.q0, qd=jnp.zeros(3), ia=jnp.zeros(3),
                         drive=drive_train.initial(EFFECTS, 3, jnp.float64))
        return jax.lax.scan(body, ps0, (jnp.arange(cfg.n_steps), v))

    end, (qs, ias) = replay(v_held)
    np.testing.assert_allclose(qs, r.trajectory.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ias, r.trajectory.ia, rtol=0, atol=1e-9)
    fin = r.final_state.drive
    np.testing.assert_allclose(end.drive.temp, fin.temp, rtol=1e-9, atol=1e-15)


def test_montecarlo_runs_friction_with_a_control_rate(tmp_path, capsys):
    """`jaxvcs montecarlo --scenarios friction --control-rate` (refused before: "not
    modelled there") runs every scenario with the drive train on."""
    from jaxvcs.cli import main
    out = tmp_path / "mc.json"
    code = main(["montecarlo", "--controller", "legendre", "--n", "2", "--chunk", "2",
                 "--horizon", "0.05", "--dt", "1e-3", "--integrator", "euler",
                 "--control-rate", "500", "--scenarios", "friction", "--quiet",
                 "--no-figure", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    res = json.loads(out.read_text())["controllers"]["legendre"]
    assert res["config"]["drive_train"] == ["stribeck", "current_limit"]
    assert res["config"]["control_period"] == 2
    assert res["summary"]["n_failed"] == 0 and not any(res["failed"])
