"""The check both optimal-control test files make (tests/test_optimal_control.py for the
position task, tests/test_optimal_control_spaces.py for the planar one): the bound's
open-loop plant, fed a closed loop's applied voltages linearly interpolated, reproduces
that closed loop. The closed loop's voltage varies inside a step; linear interpolation
of its samples is O(dt^2) from it: Cf to ~1e-6 relative, the joints to ~1e-7."""

import jax
import numpy as np

import jaxvcs
from jaxvcs.studies import optimal_control as oc


def assert_open_loop_replays(params, cfg):
    """Roll out params under cfg, replay its voltages open loop and compare; returns
    (the rollout, the open-loop trajectory)."""
    r = jaxvcs.rollout(params, cfg)
    tr = r.trajectory
    sim = jax.jit(lambda v: oc.simulate_open_loop(params, cfg, v, hold="linear"))(tr.v)
    assert abs(float(sim.cf_final) / float(r.cf) - 1) < 1e-5
    np.testing.assert_allclose(np.asarray(sim.q), np.asarray(tr.q), atol=2e-6)
    np.testing.assert_allclose(np.asarray(sim.x), np.asarray(tr.x), atol=2e-6)
    np.testing.assert_allclose(np.asarray(sim.xd), np.asarray(tr.xd), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(sim.cf), np.asarray(tr.cf), rtol=1e-5, atol=1e-9)
    return r, sim
