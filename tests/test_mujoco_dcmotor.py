"""Parity with MuJoCo's dcmotor actuator (experiments/mujoco_dcmotor.py; issue 23): the
paper's SCARA built in MuJoCo (its mass matrix and bias forces equal the closed form of
experiments/scipy_baseline.py), three dcmotor actuators with the paper's motor, the same
held voltages. MuJoCo's current is first order in its step, so its small-step limit
(extrapolated from h and h / 2) is compared with jaxvcs's converged plant; where the two
models differ (thermal: MuJoCo keeps L / R fixed, so its inductance grows with R(T)) the
difference is checked at the level of the right-hand side."""

import mujoco
import numpy as np
import pytest

from experiments import mujoco_dcmotor as md
from experiments import scipy_baseline as sb


def test_mujoco_scara_has_the_papers_rigid_body():
    model, data = md.build({}, 1e-4, md.Q0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, qd = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        m = np.zeros((3, 3))
        mujoco.mj_fullM(model, data, m)
        d = sb.mass_matrix(q) + sb.JM / sb.GEAR ** 2 * np.eye(3)   # + motor armature
        np.testing.assert_allclose(m, d, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(data.qfrc_bias, sb.bias_forces(q, qd), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(data.site_xpos[model.site("tool").id],
                                   sb.forward_kinematics(q), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", ["none", "lugre", "cogging"])
@pytest.mark.slow
def test_mujoco_small_step_limit_matches_jaxvcs(case):
    vals = md.EFFECTS[case]
    ref = md.run_jaxvcs(vals, 2e-5, md.Q0)
    coarse, fine = (md.mujoco_arrays(vals, h, md.Q0) for h in (1e-4, 5e-5))
    for k in [k for k in md.QUANTITIES if ref[k] is not None]:
        raw = [md.relative(coarse[k], ref[k]), md.relative(fine[k], ref[k])]
        limit = md.relative(2 * fine[k] - coarse[k], ref[k])
        assert 1.6 < raw[0] / raw[1] < 2.4, (k, raw)    # MuJoCo: first order in h
        assert limit < raw[1] / 5, (k, raw, limit)      # its limit is jaxvcs's
    assert md.relative(2 * fine["q"] - coarse["q"], ref["q"]) < 3e-7


def test_mujoco_thermal_model_differs_only_by_its_inductance():
    """MuJoCo's winding temperature rate is ours; its current rate is (v - R(T) i) /
    (R(T) te) with te = L / R fixed, ours (v - R(T) i) / L: its inductance grows with
    R(T), which is why the thermal rows of the parity table converge to a difference."""
    vals = md.EFFECTS["thermal"]
    model, data = md.build(vals, 1e-4, md.Q0)
    temp, ia, v = 50.0, 5.0, 3.0
    data.act[:] = [temp, ia, 0.0, 0.0, 0.0, 0.0]
    data.ctrl[:] = [v, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    r_hot = sb.R_A * (1 + vals["thermal_alpha"] * temp)
    ours_temp = (vals["thermal_rth"] * r_hot * ia ** 2 - temp) / vals["thermal_tau"]
    np.testing.assert_allclose(data.act_dot[0], ours_temp, rtol=1e-12)
    te = sb.L_A / sb.R_A
    np.testing.assert_allclose(data.act_dot[1], (v - r_hot * ia) / (r_hot * te), rtol=1e-12)
    assert abs(data.act_dot[1] - (v - r_hot * ia) / sb.L_A) > 0.1 * abs(data.act_dot[1])
