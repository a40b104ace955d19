"""Config by concern (jaxvcs.sim.config): the parts (Grid, Graded, Sampling, Guard) and
today's flat keywords are two spellings of one Config (equal, same hash, same grid); every
flat field reads as before; replace takes both; refusals stay one line; the repr, which
fingerprints a run, is today's flat one."""

import dataclasses
import pickle

import jax
import jax.numpy as jnp
import pytest

import jaxvcs
from jaxvcs.core.errors import InputError
from jaxvcs.sim.config import FLAT, PARTS, Config, Graded, Grid, Guard, Sampling

# every flat keyword of today's Config, none at its default
ALL_FLAT = dict(controller="conventional", basis="chebyshev", n_terms=7, dt=5e-4,
                horizon=0.8, integrator="etdrk4", ia_dot="previous_step",
                ia_dot_iterations=4, kinematic_bound="triangle", record="summary",
                noise=True, ia_dot_solver="newton", stage_carry="tree", control_period=0,
                control_delay=0, divergence_error=5.0, divergence_current=50.0,
                nominal_cap=9.0, transient_time=0.2, transient_integrator="rk4",
                transient_dt=2.5e-4, drive_train=("stribeck", "current_limit"))
ALL_PARTS = dict(controller="conventional", basis="chebyshev", n_terms=7,
                 ia_dot="previous_step", ia_dot_iterations=4, kinematic_bound="triangle",
                 record="summary", noise=True, ia_dot_solver="newton", nominal_cap=9.0,
                 drive_train=("stribeck", "current_limit"),
                 grid=Grid(dt=5e-4, horizon=0.8, integrator="etdrk4", stage_carry="tree",
                           graded=Graded(time=0.2, integrator="rk4", dt=2.5e-4)),
                 guard=Guard(error=5.0, current=50.0))
# today's Config() field by field (main at 62537f2), the controller's step resolved
TODAY_DEFAULTS = dict(controller="legendre", basis="legendre", n_terms=11, dt=1e-3,
                      horizon=6.0, integrator="rk4", ia_dot="algebraic",
                      ia_dot_iterations=30, kinematic_bound="true_jacobian", record="full",
                      noise=False, ia_dot_solver="fixed_point", stage_carry="auto",
                      control_period=0, control_delay=0, divergence_error=10.0,
                      divergence_current=100.0, nominal_cap=None, transient_time=0.0,
                      transient_integrator="rk4", transient_dt=None, drive_train=())


def test_flat_table_covers_todays_22_fields_in_order():
    assert list(FLAT) == list(TODAY_DEFAULTS)
    assert len(FLAT) == 22
    top = [f.name for f in jaxvcs.Config.__dataclass_fields__.values()]
    assert len(top) < 22 and set(PARTS) <= set(top)


def test_defaults_read_as_today():
    cfg = Config()
    for name, value in TODAY_DEFAULTS.items():
        assert getattr(cfg, name) == value, name
    assert cfg.flat() == TODAY_DEFAULTS
    assert cfg.grid == Grid(dt=1e-3) and cfg.sampling is None and cfg.guard == Guard()


def test_every_flat_field_reads_what_it_was_given():
    cfg = Config(**ALL_FLAT)
    for name, value in ALL_FLAT.items():
        assert getattr(cfg, name) == value, name
    assert list(cfg.flat()) == list(FLAT)
    s = Config(**dict(ALL_FLAT, transient_time=0.0, transient_dt=None, integrator="rk4",
                      control_period=4, control_delay=2))
    assert (s.control_period, s.control_delay) == (4, 2)
    assert s.sampling == Sampling(period=4, delay=2) and s.grid.graded is None


def test_flat_and_structured_are_one_config():
    flat, parts = Config(**ALL_FLAT), Config(**ALL_PARTS)
    assert flat == parts and hash(flat) == hash(parts)
    assert flat.n_steps == parts.n_steps == 800 + 1200
    assert flat.steps_of_dt == parts.steps_of_dt
    a = Config(controller="legendre", dt=3e-3, integrator="etdrk4", horizon=1.5,
               control_period=5, control_delay=1, divergence_current=20.0)
    b = Config(controller="legendre", grid=Grid(dt=3e-3, integrator="etdrk4", horizon=1.5),
               sampling=Sampling(period=5, delay=1), guard=Guard(current=20.0))
    assert a == b and hash(a) == hash(b) and a.n_steps == b.n_steps == 500
    assert repr(a) == repr(b) and a.flat() == b.flat()
    assert a != a.replace(control_delay=0)


def test_the_controllers_default_step_resolves_in_both_spellings():
    for controller, integrator, dt in (("legendre", "rk4", 1e-3), ("legendre", "etdrk4", 3e-3),
                                       ("conventional", "rk4", 5e-4),
                                       ("conventional", "etdrk4", 5e-4)):
        flat = Config(controller=controller, integrator=integrator)
        parts = Config(controller=controller, grid=Grid(integrator=integrator))
        assert flat.dt == parts.dt == dt and flat == parts
        assert flat.grid.dt == dt


def test_one_way_of_storing_continuous_control_and_one_grid():
    """Sampling(period=0) and a flat control_period=0 are continuous control, stored as
    None; transient_time 0 with transient_dt None is one grid whatever
    transient_integrator says (it was unused then, as before)."""
    assert Config(sampling=Sampling(0)) == Config() == Config(control_period=0)
    assert Config(sampling=Sampling(0)).sampling is None
    one = Config(transient_time=0, transient_integrator="etdrk4", transient_dt=None)
    assert one == Config() and one.grid.graded is None


def test_replace_takes_flat_names_and_parts():
    cfg = Config(controller="legendre", horizon=0.3, integrator="etdrk4", dt=1e-3)
    assert cfg.replace(dt=2e-3).dt == 2e-3
    assert cfg.replace(dt=2e-3) == cfg.replace(grid=Grid(dt=2e-3, horizon=0.3,
                                                          integrator="etdrk4"))
    graded = cfg.replace(transient_time=0.1, transient_integrator="rk4", transient_dt=5e-4)
    assert graded.grid.graded == Graded(0.1, "rk4", 5e-4) and graded.n_steps == 200 + 200
    assert graded.replace(transient_time=0.0, transient_dt=None) == cfg
    assert cfg.replace(control_period=3).sampling == Sampling(3)
    assert cfg.replace(sampling=Sampling(3, 1)) == cfg.replace(control_period=3,
                                                               control_delay=1)
    # a part, then flat names on top of it
    both = cfg.replace(guard=Guard(error=2.0), divergence_current=7.0)
    assert (both.divergence_error, both.divergence_current) == (2.0, 7.0)
    # dt=None asks for the controller's default again; other fields keep their values
    assert cfg.replace(dt=None).dt == 3e-3
    assert cfg.replace(record="summary").flat() == dict(cfg.flat(), record="summary")
    with pytest.raises(TypeError, match="unexpected keyword"):
        cfg.replace(step=1e-3)


def test_dataclasses_replace_and_flat_names_on_top_of_a_part():
    """dataclasses.replace passes every part whole beside the change: the flat names
    go on top of the part, so it still means what it did."""
    cfg = Config(horizon=0.3, integrator="etdrk4", dt=1e-3, control_period=2)
    for changes in (dict(dt=2e-3), dict(horizon=0.6), dict(control_delay=1),
                    dict(transient_time=0.1, transient_dt=5e-4, control_period=0),
                    dict(controller="conventional"), dict(divergence_error=1.0)):
        new = dataclasses.replace(cfg, **changes)
        assert new == cfg.replace(**changes)
        assert new.flat() == dict(cfg.flat(), **changes), changes
    assert Config(grid=Grid(horizon=0.3), dt=2e-3).grid == Grid(dt=2e-3, horizon=0.3)
    with pytest.raises(TypeError, match="unexpected keyword"):
        Config(step=1e-3)
    with pytest.raises(TypeError, match="must be a Grid"):
        Config(grid=dict(dt=1e-3))
    with pytest.raises(TypeError, match="must be None or a Sampling"):
        Config(sampling=5)


@pytest.mark.parametrize("build, message", [
    (lambda: Config(dt=-1.0), "Config.dt = -1.0: must be a finite number > 0 (s)"),
    (lambda: Grid(dt=-1.0), "Config.dt = -1.0: must be a finite number > 0 (s)"),
    (lambda: Config(integrator="rk5"), "Config.integrator = 'rk5': must be one of"),
    (lambda: Grid(integrator="rk5"), "Config.integrator = 'rk5': must be one of"),
    (lambda: Config(horizon=1.0, dt=3e-4), "Config.horizon / dt = "),
    (lambda: Config(stage_carry="flat"), "Config.stage_carry = 'flat'"),
    (lambda: Graded(0.1, "rk4", None), "Config.transient_dt = None: must be a finite"),
    (lambda: Graded(0.1, "rk9", 1e-3), "Config.transient_integrator = 'rk9'"),
    (lambda: Grid(dt=1e-3, horizon=0.3, graded=Graded(0.5, "rk4", 1e-3)),
     "below the horizon (0.3 s)"),
    (lambda: Config(control_delay=1), "a measurement delay needs sampled-data control"),
    (lambda: Sampling(0, 1), "a measurement delay needs sampled-data control"),
    (lambda: Sampling(-1), "Config.control_period = -1: must be an int >= 0"),
    (lambda: Sampling(2, 65), "must be at most 64 samples"),
    (lambda: Config(horizon=0.01, control_period=20), "must not be longer than the horizon"),
    (lambda: Config(horizon=0.3, dt=1e-3, integrator="etdrk4", transient_time=0.1,
                    transient_dt=5e-4, control_period=2), "sampled-data control"),
    (lambda: Config(sampling=Sampling(2), grid=Grid(
        dt=1e-3, horizon=0.3, integrator="etdrk4", graded=Graded(0.1, "rk4", 5e-4))),
     "sampled-data control"),
    (lambda: Config(divergence_error=0.0), "Config.divergence_error = 0.0"),
    (lambda: Guard(current=float("inf")), "Config.divergence_current = inf"),
    (lambda: Config(n_terms=0), "Config.n_terms = 0: must be an int >= 1"),
    (lambda: Config(noise=1), "Config.noise = 1: must be True or False"),
    (lambda: Config(nominal_cap=-2.0), "Config.nominal_cap = -2.0"),
    (lambda: Config(controller="nonesuch"), "Config.controller = 'nonesuch'"),
    (lambda: Config(drive_train=("nonesuch",)), "nonesuch"),
])
def test_refusals_are_one_line(build, message):
    with pytest.raises(InputError) as e:
        build()
    assert message in str(e.value) and "\n" not in str(e.value)


def test_repr_is_todays_flat_one():
    """A Monte-Carlo resume log's and a tuning run's fingerprint hash repr(config): the
    string is today's (main at 62537f2), so a run resumes across the change."""
    assert repr(Config()) == (
        "Config(controller='legendre', basis='legendre', n_terms=11, dt=0.001, "
        "horizon=6.0, integrator='rk4', ia_dot='algebraic', ia_dot_iterations=30, "
        "kinematic_bound='true_jacobian', record='full', noise=False, "
        "ia_dot_solver='fixed_point', stage_carry='auto', control_period=0, "
        "control_delay=0, divergence_error=10.0, divergence_current=100.0, "
        "nominal_cap=None, transient_time=0.0, transient_integrator='rk4', "
        "transient_dt=None, drive_train=())")
    cfg = Config(**ALL_FLAT)
    assert eval(repr(cfg), {"Config": Config}) == cfg
    assert pickle.loads(pickle.dumps(cfg)) == cfg


def test_spellings_share_one_compiled_program():
    """A Config is a static jit argument: both spellings hit one trace."""
    traces = []

    def n(x, cfg):
        traces.append(cfg)
        return x * cfg.n_steps
    f = jax.jit(n, static_argnums=1)
    a = Config(horizon=0.5, control_period=2)
    b = Config(grid=Grid(horizon=0.5), sampling=Sampling(2))
    assert float(f(jnp.ones(()), a)) == float(f(jnp.ones(()), b)) == 500
    assert len(traces) == 1


def test_readme_flat_calls():
    """README's first example and its sampled-data / drive-train spellings."""
    cfg = jaxvcs.Config(controller="legendre", horizon=1.0)
    assert cfg.n_steps == 1000 and cfg == Config(grid=Grid(horizon=1.0))
    s = jaxvcs.Config(control_period=2, control_delay=1)
    assert s.sampling == Sampling(2, 1)
    d = jaxvcs.Config(drive_train=("stribeck", "current_limit"))
    assert d.drive_train == ("stribeck", "current_limit")
    assert jaxvcs.sim.params.Config is Config


def test_a_results_files_config_builds_the_same_config():
    """montecarlo / tune record config.flat() as JSON; building a Config from it (as a
    rerun does) gives the same Config."""
    import json
    for cfg in (Config(**ALL_FLAT), Config(control_period=3, control_delay=1, horizon=0.5)):
        again = Config(**json.loads(json.dumps(cfg.flat())))
        assert again == cfg and repr(again) == repr(cfg)


def test_dynamics_is_a_keyword_field_outside_the_flat_table():
    """Config.dynamics (issue 28): the traced form of the rigid body, default auto; not
    one of FLAT's 22, so at its default repr (fingerprints, resume keys) and flat()
    (results files) are today's; set, both name it, and it builds again from them."""
    from jaxvcs.sim.config import LATER_FIELDS
    assert LATER_FIELDS == {"dynamics": "auto"} and "dynamics" not in FLAT
    assert Config().dynamics == "auto"
    assert Config(dynamics="auto") == Config() and hash(Config(dynamics="auto")) == hash(Config())
    assert repr(Config(dynamics="auto")) == repr(Config())
    assert "dynamics" not in repr(Config(**ALL_FLAT)) and "dynamics" not in Config().flat()
    import json
    for form in ("unrolled", "stacked"):
        cfg = Config(**ALL_FLAT, dynamics=form)
        assert cfg != Config(**ALL_FLAT) and hash(cfg) != hash(Config(**ALL_FLAT))
        assert repr(cfg) == repr(Config(**ALL_FLAT))[:-1] + f", dynamics={form!r})"
        assert list(cfg.flat()) == list(FLAT) + ["dynamics"] and cfg.flat()["dynamics"] == form
        assert eval(repr(cfg), {"Config": Config}) == cfg
        assert Config(**json.loads(json.dumps(cfg.flat()))) == cfg
        assert pickle.loads(pickle.dumps(cfg)) == cfg
        assert Config(**ALL_PARTS, dynamics=form) == cfg
    with pytest.raises(TypeError):
        Config(*TODAY_DEFAULTS.values(), "stacked")   # keyword only: past FLAT's 22


def test_replace_keeps_and_sets_dynamics():
    cfg = Config(horizon=0.3, dynamics="stacked")
    assert cfg.replace(dt=2e-3).dynamics == "stacked"
    assert dataclasses.replace(cfg, horizon=0.6).dynamics == "stacked"
    assert cfg.replace(grid=Grid(horizon=0.6)).dynamics == "stacked"
    assert cfg.replace(dynamics="auto") == Config(horizon=0.3)
    assert repr(cfg.replace(dynamics="auto")) == repr(Config(horizon=0.3))
    assert Config(horizon=0.3).replace(dynamics="unrolled").dynamics == "unrolled"


@pytest.mark.parametrize("value", ["scalar", None, 5])
def test_dynamics_refusal_is_one_line(value):
    with pytest.raises(InputError) as e:
        Config(dynamics=value)
    assert str(e.value) == (f"Config.dynamics = {value!r}: must be one of "
                            "('auto', 'unrolled', 'stacked')")
