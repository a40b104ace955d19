"""What a control law sees, for your own control loop (README, "Your own control loop").

    controller_model(params, meas)                     -> Model at the measurement
    control_law(config, params, ctrl_state, meas)      -> (v_cmd, d ctrl_state/dt, aux)

The closed loop hands a law a :class:`~jaxvcs.control.controllers.common.Measurement` and a
:class:`~jaxvcs.control.controllers.common.Model`: the controller's knowledge (its Jacobian Jhat =
jhat_scale J_nominal(q), its Kr estimate Krhat = krhat_scale Kr, the true J and Kr for the
laws that docs/model.md says are told them) and the reference Xd, its rate and
acceleration from the trajectory. :func:`controller_model` builds that Model at a
measurement's q (the encoder reading) and t, with the same operations as the built-in
loops; :func:`control_law` then calls any registered law (``Config.controller``,
built-in or a plug-in) as the sampled-data loop does, a Kp schedule override
(``params.kp``) and ``Config.nominal_cap`` included. With :func:`jaxvcs.plant_step` and
:func:`jaxvcs.measure`, a loop of your own reproduces ``rollout`` with
``Config(control_period=1)`` (tests/test_own_loop.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxvcs.control import controllers
from jaxvcs.control.controllers.common import Measurement, Model
from jaxvcs.sim.params import Config, Params
from jaxvcs.model.task_space import task_space
from jaxvcs.sim.law_inputs import model_sf, terms_sf
from jaxvcs.sim.plant import kinematics_sf
from jaxvcs.sim.prepare import prepare
from jaxvcs.sim.nominal_cap import effective_params
from jaxvcs.model.scalar_form import as_scalar, from_sf, to_list, to_sf
from jaxvcs.model.smallmat import materialize_clock


def _prepared(params: Params, prep):
    if prep is not None:
        return prep
    return prepare(params)


def _model_sf(params: Params, prep, meas: Measurement) -> Model:
    """The Model in scalar form (lists) at meas.q, meas.t, in the task's space: the
    loops' own builder (:mod:`jaxvcs.sim.law_inputs`)."""
    q, qd = to_sf(meas.q), to_sf(meas.qd)
    kin = kinematics_sf(prep, q, qd)
    xd, xd_dot, xd_ddot = (to_list(jnp.asarray(v)) for v in params.task.evaluate(meas.t))
    task = terms_sf(prep, task_space(params.task), kin, q, qd, xd, xd_dot)
    return model_sf(params, prep, task, xd_ddot)


def controller_model(params: Params, meas: Measurement, prep=None) -> Model:
    """The :class:`~jaxvcs.control.controllers.common.Model` a controller sees at ``meas``
    (arrays), m the task space's coordinates (3 for the paper's position, 2 planar, 6
    pose): jhat (m, n) the controller's task Jacobian at meas.q (the position's m/rad, m/m
    for a prismatic joint), krhat (n,) its Kr estimate, V s/rad, j_true (m, n) and
    kr_true (n,) the true plant's, xd, xd_dot (m,) the task's reference at meas.t as the
    built-in loops hand it (the position's m, m/s; the pose: xd = (p_d, 0) and the exact
    rate of the error, docs/task_spaces.md), xd_ddot the trajectory's. prep:
    ``jaxvcs.prepare(params)`` to reuse (built if None). Pure; jit, vmap, grad apply."""
    prep = _prepared(params, prep)
    dtype = jnp.result_type(jnp.asarray(meas.q))
    with materialize_clock(jnp.asarray(meas.t, dtype)):
        m = _model_sf(params, prep, meas)
    return from_sf(m, dtype)


def control_law(config: Config, params: Params, ctrl_state, meas: Measurement, prep=None):
    """The law ``config.controller`` at ``meas``, as the closed loop calls it:
    (v_cmd (n,) V, the time derivative of ctrl_state (like it), aux dict).

    ctrl_state: the law's state (``jaxvcs.control.controllers.get(config.controller).init(config,
    params)`` at t = 0; ``()`` for a static law). meas: a Measurement of arrays, e.g.
    from :func:`jaxvcs.measure`. The Model is :func:`controller_model`'s.
    """
    prep = _prepared(params, prep)
    controller = controllers.get(config.controller)
    dtype = jnp.result_type(jnp.asarray(meas.q))
    t = jnp.asarray(meas.t, dtype)
    with materialize_clock(t):
        model = _model_sf(params, prep, meas)
        ms = to_sf(meas, matrices=True)
        law_params = effective_params(config, params, model, ms.x, meas.t)
        state = to_sf(ctrl_state, matrices=True)
        v_cmd, state_dot, aux = controller.control_sf(config, law_params, state, ms, model)
    # in the state's shapes; a folded Python constant becomes a 0-d array of dtype
    state_dot = jax.tree_util.tree_map(
        lambda d, s: jnp.reshape(as_scalar(d, dtype), jnp.shape(s)), from_sf(state_dot, dtype),
        ctrl_state)
    return from_sf(v_cmd, dtype), state_dot, aux


__all__ = ["control_law", "controller_model"]
