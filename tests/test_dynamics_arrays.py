"""The link-stacked RNEA and mass matrix (jaxvcs.model.dynamics_arrays, traced where
Config.dynamics asks for it: stacked, or auto on chains of STACKED_FROM_LINKS links or
more) against the unrolled scalar form, to 1e-12 relative, on
the shipped arms (the Panda, the UR5e, the Puma 560 as DH and URDF) and the SCARA (its
prismatic and locked joints, forced through the stacked form); both under vmap, and
their derivatives (jacfwd) too. Pinocchio checks the default (unrolled) form
(tests/test_dynamics_pinocchio.py)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvcs.model.dynamics import (inertials_sf, mass_matrix_sf,
                                   mass_matrix_unrolled_sf, rnea_sf, rnea_unrolled_sf)
from jaxvcs.model.dynamics_arrays import mass_matrix_arrays, rnea_arrays
from jaxvcs.model.kinematics import frames_sf
from jaxvcs.model.smallmat import from_list, to_list
from jaxvcs.studies.loaders import load_robot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARMS = ["examples/robots/panda.urdf", "examples/robots/ur5e.urdf",
        "examples/robots/puma560.urdf", "puma560", "scara"]


def _robot(spec):
    return load_robot(spec if "/" not in spec else os.path.join(ROOT, spec))[0]


def _both(robot, q, qd, qdd, zero_qdd=False):
    """(unrolled, stacked): tau and D at (q, qd, qdd) as arrays."""
    rots, origins = frames_sf(robot, to_list(q))
    ine, g, jt = inertials_sf(robot), to_list(robot.gravity), robot.joint_types
    acc = [0.0] * robot.n_dof if zero_qdd else to_list(qdd)
    out = []
    for rnea, mm in ((rnea_unrolled_sf, mass_matrix_unrolled_sf),
                     (rnea_arrays, mass_matrix_arrays)):
        out.append((from_list(rnea(jt, ine, rots, origins, to_list(qd), acc, g), q.dtype),
                    from_list(mm(jt, ine, rots, origins), q.dtype)))
    return out


@pytest.mark.parametrize("spec", ARMS)
@pytest.mark.slow
def test_stacked_equals_unrolled(spec):
    robot = _robot(spec)
    rng = np.random.default_rng(len(spec))
    for _ in range(3):
        q, qd, qdd = (jnp.asarray(rng.normal(size=robot.n_dof)) for _ in range(3))
        for zero_qdd in (False, True):
            (t0, d0), (t1, d1) = _both(robot, q, qd, qdd, zero_qdd)
            np.testing.assert_allclose(t1, t0, rtol=0, atol=1e-12 * float(jnp.abs(t0).max()))
            np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-12 * float(jnp.abs(d0).max()))
            assert np.array_equal(d1, d1.T)


@pytest.mark.parametrize("form", ["unrolled", "auto", "stacked"])
def test_dispatch_by_form(form):
    """The dynamics argument picks the form, bit for bit: unrolled (the default of the
    scalar-form functions) every arm unrolled; auto: the SCARA (4 links) unrolled, the
    Panda (7) stacked; stacked: every arm stacked."""
    from jaxvcs.model.dynamics import STACKED_FROM_LINKS, stacked_form
    assert STACKED_FROM_LINKS == 5
    for spec, stacked in (("scara", form == "stacked"),
                          ("examples/robots/panda.urdf", form != "unrolled")):
        robot = _robot(spec)
        q = jnp.linspace(0.1, 0.7, robot.n_dof)
        rots, origins = frames_sf(robot, to_list(q))
        ine, g, jt = inertials_sf(robot), to_list(robot.gravity), robot.joint_types
        want = (rnea_arrays if stacked else rnea_unrolled_sf)(jt, ine, rots, origins,
                                                                to_list(q), to_list(q), g)
        assert stacked_form(form, len(jt)) == stacked
        got = rnea_sf(jt, ine, rots, origins, to_list(q), to_list(q), g, form)
        assert np.array_equal(from_list(got, q.dtype), from_list(want, q.dtype))
        want_d = (mass_matrix_arrays if stacked else mass_matrix_unrolled_sf)(jt, ine, rots,
                                                                               origins)
        got_d = mass_matrix_sf(jt, ine, rots, origins, form)
        assert np.array_equal(from_list(got_d, q.dtype), from_list(want_d, q.dtype))
        if form == "unrolled":   # the default of the scalar-form functions
            assert np.array_equal(from_list(rnea_sf(jt, ine, rots, origins, to_list(q),
                                                    to_list(q), g), q.dtype),
                                  from_list(want, q.dtype))
            assert np.array_equal(from_list(mass_matrix_sf(jt, ine, rots, origins), q.dtype),
                                  from_list(want_d, q.dtype))


@pytest.mark.parametrize("form", ["unrolled", "stacked"])
def test_mass_matrix_and_bias_together_equal_each_alone(form):
    """The forward-dynamics pair (one set of link stacks in the stacked form) is bit for
    bit the mass matrix and the bias forces (RNEA at qdd = 0) computed alone, and the
    barrier is applied to each."""
    from jaxvcs.model.dynamics import mass_matrix_and_bias_sf
    for spec in ("scara", "examples/robots/panda.urdf", "puma560"):
        robot = _robot(spec)
        q, qd = jnp.linspace(0.1, 0.7, robot.n_dof), jnp.linspace(-0.4, 0.9, robot.n_dof)
        rots, origins = frames_sf(robot, to_list(q))
        ine, g, jt = inertials_sf(robot), to_list(robot.gravity), robot.joint_types
        seen = []
        d, bias = mass_matrix_and_bias_sf(jt, ine, rots, origins, to_list(qd), g, form,
                                          barrier=lambda t: seen.append(t) or t)
        assert len(seen) == 2 and seen[0] is d and seen[1] is bias
        want_d = mass_matrix_sf(jt, ine, rots, origins, form)
        want_b = rnea_sf(jt, ine, rots, origins, to_list(qd), [0.0] * robot.n_dof, g, form)
        assert np.array_equal(from_list(d, q.dtype), from_list(want_d, q.dtype))
        assert np.array_equal(from_list(bias, q.dtype), from_list(want_b, q.dtype))


def test_an_unknown_form_is_refused():
    from jaxvcs.model.dynamics import stacked_form
    with pytest.raises(ValueError, match="dynamics = 'scalar': must be one of"):
        stacked_form("scalar", 7)


@pytest.mark.slow
def test_stacked_under_vmap_and_jacfwd_equals_unrolled():
    robot = _robot("examples/robots/panda.urdf")
    rng = np.random.default_rng(7)
    qs = jnp.asarray(rng.normal(size=(4, robot.n_dof)))

    def tau(which, q):
        (t0, d0), (t1, d1) = _both(robot, q, jnp.cos(q), jnp.sin(q))
        return (t0, d0) if which == 0 else (t1, d1)

    for fn in (lambda w: jax.vmap(lambda q: tau(w, q)),
               lambda w: jax.vmap(jax.jacfwd(lambda q: tau(w, q)))):
        a, b = fn(0)(qs), fn(1)(qs)
        for x, y in zip(a, b):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * float(jnp.abs(x).max()))
