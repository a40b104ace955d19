"""The Scenario as sub-pytrees by concern (jaxvcs.sim.scenario) and the drive train as
typed effects (jaxvcs.model.drive_effects): the flat names of the files and of today's
calls through one table, the sampled streams bit-identical to the flat Scenario's, which
effects are on as structure, the rule Fs >= Fc in one place."""

import hashlib
import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvcs
from jaxvcs.core.errors import InputError
from jaxvcs.model import drive_effects as de
from jaxvcs.model import drive_train
from jaxvcs.model.friction import stribeck_torque
from jaxvcs.sim.params import Scenario, tree_astype
from jaxvcs.sim.scenario import CONCERNS, FLAT, Disturbance, Knowledge
from jaxvcs.studies.scenarios import STREAMS, sample_scenarios, validate_config

# The flat Scenario's fields in their order before the restructure: the order of the
# leaves and the number of each field's random stream.
OLD_FIELDS = ("jhat_scale", "krhat_scale", "link_scale", "r_scale", "l_scale", "km_scale",
              "payload", "dist_amp", "dist_onset", "q0_offset", "noise_x", "noise_xd",
              "noise_ia", "noise_ia_dot", "key", "encoder_counts", "fric_coulomb",
              "fric_static", "fric_stribeck", "fric_smooth", "lugre_stiffness",
              "lugre_damping", "current_limit", "cogging_amp", "cogging_poles",
              "cogging_phase", "thermal_rth", "thermal_tau", "thermal_alpha")

LUGRE = dict(seed=3, fric_coulomb={"uniform": [0.05, 0.1]}, fric_static={"uniform": [0.2, 0.3]},
             lugre_stiffness={"normal": [20.0, 1.0]}, thermal_rth={"uniform": [0.0, 2.0]},
             cogging_amp=0.01, noise_x={"uniform": [0.0, 1e-4]},
             q0_offset={"normal": [0.0, 0.01]})
# sha256 over every flat field (name, dtype, shape, bytes) of batches drawn by the flat
# Scenario's sampler (main at f3b6fb6): the restructure must draw the same bits
GOLDEN = {("robustness", 17): "98006ad87bd793c07b2f45cc2a32c131ebd02e4dabf2d786993a043af0b914d8",
          ("friction", 9): "439dde1f540c66f6c53c6e547f1b8f5ed3b37cf8610bc55d3942a16f7c5343c3",
          ("lugre", 5): "212d36f9c71b0e5cbe9433e79013b8a813ef0e8573226104fb7a5c185439a3c6"}


def digest(sc):
    h = hashlib.sha256()
    for f in OLD_FIELDS:
        a = np.ascontiguousarray(np.asarray(getattr(sc, f)))
        for part in (f, str(a.dtype), str(a.shape)):
            h.update(part.encode())
        h.update(a.tobytes())
    return h.hexdigest()


def test_six_concerns_and_the_flat_table_in_the_old_order():
    assert tuple(CONCERNS) == ("knowledge", "plant", "disturbance", "start", "sensors",
                               "drive_train")
    assert tuple(FLAT) == OLD_FIELDS == Scenario._fields
    assert [STREAMS[f] for f in OLD_FIELDS if f in STREAMS] == list(range(len(OLD_FIELDS)))
    sc = jaxvcs.paper_scenario()
    # the pytree's leaves come in FLAT's order (so a program's arguments keep theirs)
    leaves = jax.tree_util.tree_leaves(sc)
    assert len(leaves) == len(FLAT)
    for leaf, name in zip(leaves, FLAT):
        assert leaf is getattr(sc, name), name


@pytest.mark.parametrize("name, n", sorted(GOLDEN))
def test_sampled_scenarios_are_bit_identical_to_the_flat_scenarios(name, n):
    cfg = LUGRE if name == "lugre" else name
    assert digest(sample_scenarios(cfg, n)) == GOLDEN[(name, n)]


def test_flat_construction_equals_construction_by_concern():
    values = {f: np.asarray(i + 0.5) for i, f in enumerate(OLD_FIELDS)}
    a = Scenario(**values)
    b = Scenario.from_flat(values)
    c = Scenario(*(values[f] for f in OLD_FIELDS))
    assert a.knowledge == Knowledge(values["jhat_scale"], values["krhat_scale"])
    assert a.disturbance == Disturbance(values["dist_amp"], values["dist_onset"])
    assert a.drive_train.friction.coulomb is values["fric_coulomb"]
    assert a.drive_train.current_limit.i_max is values["current_limit"]
    d = Scenario(**{c_: getattr(a, c_) for c_ in CONCERNS})
    for s in (b, c, d):
        assert jax.tree_util.tree_structure(s) == jax.tree_util.tree_structure(a)
        for x, y in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(a)):
            assert x is y
    for f in OLD_FIELDS:   # the flat view reads what was given
        assert getattr(a, f) is values[f], f
    assert a.flat() == values


def test_flat_replace_writes_the_field_and_keeps_the_structure():
    sc = jaxvcs.paper_scenario()
    s2 = sc._replace(dist_amp=2.0, fric_coulomb=0.1, lugre_damping=0.3, noise_x=1e-3)
    assert s2.disturbance.amp == 2.0 and s2.dist_amp == 2.0
    assert s2.drive_train.friction.coulomb == 0.1 and s2.drive_train.lugre.damping == 0.3
    assert s2.sensors.noise_x == 1e-3
    assert s2.krhat_scale is sc.krhat_scale
    # values never switch an effect on: the structure is kept
    assert drive_train.effects_of(s2) == drive_train.effects_of(sc) == ()
    assert jax.tree_util.tree_structure(s2) == jax.tree_util.tree_structure(sc)
    on = s2.with_effects(("stribeck",))
    assert drive_train.effects_of(on) == ("stribeck",)
    assert jax.tree_util.tree_structure(on) != jax.tree_util.tree_structure(s2)
    with pytest.raises(ValueError, match="unknown field"):
        sc._replace(fric_colomb=0.1)
    with pytest.raises(AttributeError):
        sc.dist_amp = 3.0


def test_flat_construction_errors():
    with pytest.raises(TypeError, match="missing required"):
        Scenario(jhat_scale=0.8)
    values = jaxvcs.paper_scenario().flat()
    with pytest.raises(TypeError, match="unknown field"):
        Scenario(**values, fric_colomb=0.1)
    with pytest.raises(TypeError, match="whole"):
        Scenario(**values, disturbance=Disturbance(1.0, 2.0))


def test_which_effects_are_on_is_named_not_valued():
    # a file's (or flat constructor's) keys name the effects, whatever their values
    assert drive_train.effects_named(["fric_coulomb"]) == ("stribeck",)
    assert drive_train.effects_named(["fric_coulomb", "lugre_damping"]) == ("lugre",)
    assert drive_train.effects_named(["thermal_tau", "cogging_phase", "current_limit"]) == \
        ("current_limit", "cogging", "thermal")
    sc = sample_scenarios(dict(fric_coulomb=0.0, fric_static=0.0), 2)
    assert drive_train.effects_of(sc) == ("stribeck",)
    assert drive_train.effects_in_values(sc) == ()   # inert values: the guard sees none
    flat = jaxvcs.paper_scenario().flat()
    assert drive_train.effects_of(Scenario(**flat)) == \
        ("lugre", "current_limit", "cogging", "thermal")
    assert drive_train.effects_of(Scenario.from_flat(flat, effects=())) == ()
    # a base's effects carry into a batch drawn on it; LuGre takes Stribeck's place
    base = Scenario.from_flat(flat, effects=("stribeck",))
    lug = sample_scenarios(dict(lugre_stiffness=10.0), 2, base=base)
    assert drive_train.effects_of(lug) == ("lugre",)


def test_the_structure_survives_jit_vmap_astype_and_pickle():
    sc = sample_scenarios("friction", 4)
    assert drive_train.effects_of(sc) == ("stribeck", "current_limit")
    cast = tree_astype(sc, jnp.float64)
    assert drive_train.effects_of(cast) == ("stribeck", "current_limit")
    out = jax.jit(jax.vmap(lambda s: s._replace(dist_amp=2.0 * s.dist_amp)))(cast)
    assert drive_train.effects_of(out) == ("stribeck", "current_limit")
    np.testing.assert_array_equal(np.asarray(out.dist_amp), 2.0 * np.asarray(sc.dist_amp))
    back = pickle.loads(pickle.dumps(sc))
    assert digest(back) == digest(sc) and drive_train.effects_of(back) == sc.drive_train.effects


def test_each_effect_owns_its_fields_units_rules_and_law():
    seen = []
    for slot, cls in de.SLOTS.items():
        assert len(cls.PARAMS) == len(cls._fields), slot
        for field, p in zip(cls._fields, cls.PARAMS):
            assert FLAT[p.flat] == ("drive_train", slot, field)
            assert drive_train.UNITS[p.flat] == p.unit
            assert drive_train.DEFAULTS[p.flat] == cls._field_defaults[field]
            seen.append(p.flat)
    assert tuple(seen) == drive_train.FIELDS == OLD_FIELDS[16:]
    f = de.Friction(0.1, 0.2, 5.0, 0.5)
    for omega in (-3.0, 0.01, 7.0):
        assert float(f.torque(omega)) == float(stribeck_torque(omega, 0.1, 0.2, 5.0, 0.5))
    with pytest.raises(InputError, match="thermal_tau = 0: must be > 0 \\(s\\)"):
        de.Thermal(tau=0.0).check()


def test_the_static_above_coulomb_rule_is_one_rule_with_one_line():
    """A file's constants, a drawn batch and a Scenario's values are refused by the same
    rule (drive_effects.static_below_coulomb) with the same line."""
    tail = "the static (breakaway) friction must be >= the Coulomb level"
    lines = []
    with pytest.raises(InputError) as e:
        validate_config({"fric_coulomb": 0.3, "fric_static": 0.2})
    lines.append(str(e.value))
    with pytest.raises(InputError) as e:
        sample_scenarios({"fric_coulomb": {"uniform": [0.1, 0.3]},
                          "fric_static": {"uniform": [0.2, 0.4]}}, 64)
    lines.append(str(e.value))
    sc = jaxvcs.paper_scenario()._replace(fric_coulomb=0.3, fric_static=0.2)
    with pytest.raises(InputError) as e:
        drive_train.check_scenario(sc)
    lines.append(str(e.value))
    for line in lines:
        assert "\n" not in line and "fric_static" in line and "below Coulomb" in line
        assert line.split(": ")[-1] == tail, line
    assert de.static_below_coulomb([0.1, 0.3], [0.2, 0.2]) == (1,)
    assert de.static_below_coulomb([0.1, 0.2], [0.2, 0.2]) is None
