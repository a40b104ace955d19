"""The study set-up written once: StudySpec / build() for montecarlo, tune and bound, the
one Metrics record, the tuner's state and its pure update.

No rollout is compiled here: the specs build the paper's SCARA (cheap), the tuner runs
on a mock quadratic objective.
"""

import argparse
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.cli.study_options import study_spec
from jaxvcs.studies.metrics import METRICS, Metrics
from jaxvcs.studies.montecarlo import auto_grid, failure_reasons
from jaxvcs.studies.scenarios import sample_scenarios
from jaxvcs.studies.spec import StudySpec
from tuning.params import GainSpace
from tuning.tuner import TunerSettings, TunerState, init_state, tune, update

SPACE = GainSpace.for_controller("legendre")


def _args(command, **kw):
    base = dict(command=command, robot=None, task=None, motors=None, scenarios="robustness",
                horizon=1.0, control_rate=None, control_delay=0, encoder_counts=0,
                p0_seed=0, dtype="float32")
    return argparse.Namespace(**{**base, **kw})


def test_the_spec_is_frozen():
    spec = StudySpec()
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.horizon = 2.0
    assert spec.replace(horizon=2.0).horizon == 2.0 and spec.horizon == 6.0


def test_montecarlo_options_build_the_configs_and_template_it_built_by_hand():
    args = _args("montecarlo", controller="legendre", compare=["conventional"], n=8,
                 seed=None, integrator="auto", dt=None, gains=None)
    study = study_spec(args).build()
    assert study.names == ["legendre", "conventional"]
    assert study.seeds == {"scenarios": 0}   # the preset's own seed
    drawn = sample_scenarios("robustness", 8, seed=0)
    np.testing.assert_array_equal(study.batches["scenarios"].jhat_scale, drawn.jhat_scale)
    for name in study.names:
        run = study.runs[name]
        by_hand = jaxvcs.Config(controller=name, horizon=1.0, record="summary",
                                **auto_grid(name, 1.0))
        assert run.config == by_hand
        template = jaxvcs.paper_params(by_hand, dtype=jnp.float32)
        assert run.template.gains.__class__ is template.gains.__class__
        for a, b in zip(jaxvcs.named_leaves(run.template.gains).values(),
                        jaxvcs.named_leaves(template.gains).values()):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_tune_options_give_two_batches_and_two_grids_without_noise():
    args = _args("tune", controller="legendre", train=4, holdout=3, train_seed=1,
                 holdout_seed=2, dt=None, val_dt=2.5e-4, init=None)
    study = study_spec(args, schedule=None, nominal_cap=None).build()
    assert {k: v.jhat_scale.shape[0] for k, v in study.batches.items()} == \
        {"train": 4, "holdout": 3}
    configs = study.runs["legendre"].configs
    own = jaxvcs.Config(controller="legendre")
    assert configs["train"].dt == own.dt and configs["train"].integrator == own.integrator
    assert configs["val"].dt == 2.5e-4 and not configs["val"].noise
    study.validate()   # the path is checked on the training grid


def test_bound_options_give_the_draw_at_the_index_in_float64():
    from jaxvcs.cli.bound import scenario_runs
    args = _args("bound", index=3, seed=None, dt=1e-3, dtype=None)
    study, runs = scenario_runs(args, dt=1e-3)
    _, config, params = runs["none"]
    assert study.spec.dtype == "float64" and config.record == "full" and config.dt == 1e-3
    drawn = sample_scenarios("robustness", 4, seed=0)
    np.testing.assert_array_equal(np.asarray(params.scenario.jhat_scale),
                                  drawn.jhat_scale[3])


def test_a_bad_sampling_option_is_refused_in_the_options_words():
    args = _args("montecarlo", controller="legendre", compare=[], n=2, seed=None,
                 integrator="auto", dt=None, gains=None, control_delay=2)
    with pytest.raises(ValueError, match="--control-delay and --encoder-counts need "
                                         "--control-rate"):
        study_spec(args).build()


# ----------------------------------------------------------------------------- metrics

def test_metrics_columns_and_the_old_flag_name():
    m = Metrics(*range(len(METRICS)))
    assert tuple(m.columns()) == METRICS and m.v_soft is None
    old = dict(m.columns())
    old["non_finite"] = old.pop("frozen")   # a tuner record of before: the same flag
    assert Metrics.from_columns(old) == m
    cols = {k: np.zeros(3) for k in METRICS}
    cols["frozen"] = np.array([0, 1, 2])
    cols["cf"] = np.array([1.0, np.nan, np.nan])
    cols["det_min"] = np.ones(3)   # far from singular, the error 0: only the flag fails
    renamed = {("non_finite" if k == "frozen" else k): v for k, v in cols.items()}
    for given in (cols, renamed, Metrics.from_columns(cols)):
        failed, reasons = failure_reasons(given)
        assert failed.tolist() == [False, True, True]
        assert reasons["non_finite"].tolist() == [False, True, False]
        assert reasons["diverged"].tolist() == [False, False, True]


# ----------------------------------------------------------------------------- tuner state

def _quadratic(target):
    def f(z, it):
        d = z - target
        return jnp.sum(d * d), 2 * d, dict(constraint=jnp.asarray(1.0), n_failed=0)
    return f


def test_update_is_pure_and_the_loop_is_its_fold():
    settings = TunerSettings(steps=6, learning_rate=0.1, patience=0)
    z0 = SPACE.encode(jaxvcs.paper_gains())
    f = _quadratic(jnp.asarray(z0) + 0.3)
    state = init_state(z0, SPACE, settings)
    assert isinstance(state, TunerState) and state.iteration == 0 and state.history == ()
    states = [state]
    for _ in range(settings.steps):
        loss, grad, aux = f(states[-1].z, states[-1].iteration)
        states.append(update(states[-1], loss, grad, aux, SPACE, settings))
    assert states[0].history == () and states[0].iteration == 0   # not mutated
    np.testing.assert_array_equal(np.asarray(states[0].z), np.asarray(state.z))
    assert [s.iteration for s in states] == list(range(settings.steps + 1))
    res = tune(f, z0, SPACE, settings)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]
    assert strip(res.history) == strip(states[-1].history)
    np.testing.assert_array_equal(res.z_last, np.asarray(states[-1].z, float))


def test_a_rejected_update_leaves_z_and_adam_alone():
    settings = TunerSettings(steps=3)
    z0 = SPACE.encode(jaxvcs.paper_gains())
    state = init_state(z0, SPACE, settings)
    bad = update(state, 1.0, jnp.full(SPACE.size, jnp.nan), {}, SPACE, settings)
    assert bad.status == "non_finite" and bad.rejected == 1 and bad.history[-1]["rejected"]
    np.testing.assert_array_equal(np.asarray(bad.z), np.asarray(state.z))
    assert bad.opt_state is state.opt_state
