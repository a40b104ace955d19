"""The law's inputs, one builder for every loop and every task space (docs/task_spaces.md).

    terms_sf(prep, space, kin, q, qd, xd, xd_dot)        -> TaskTerms (m-sized)
    model_sf(params, prep, terms, xd_ddot)                -> Model (the law's knowledge)
    measurement_sf(terms, t, q, qd, ia, ia_dot, noise)    -> Measurement (the sensors)
    law_inputs_sf(params, prep, space, kin, t, q, qd, ia, ia_dot, ref, noise)
                                                          -> (Measurement, Model, TaskTerms)

The continuous loop (:mod:`jaxvcs.sim.closed_loop`), the sampled-data loop
(:mod:`jaxvcs.sim.sampled`), the sensors of a user's loop (:func:`jaxvcs.sim.plant.measure`),
the own-loop helpers (:mod:`jaxvcs.sim.own_loop`) and through them the piece check
(:mod:`jaxvcs.sim.pieces`) all hand a law what these give, so the law sees one thing in
every loop. The space is a static :class:`jaxvcs.model.task_space.TaskSpace`: its branches
are resolved while tracing, and the position task's terms are the loop's kinematics
themselves (no op added to the paper's program). All in scalar form (lists of scalars,
:mod:`jaxvcs.model.smallmat`); kin is :func:`jaxvcs.sim.plant.kinematics_sf` at the joint
reading q.
"""

from __future__ import annotations

from jaxvcs.control.controllers.common import Measurement, Model
from jaxvcs.model.fusion import materialize_for_default_fusion
from jaxvcs.model.kinematics import joint_trig, rotations_sf
from jaxvcs.model.smallmat import smul, vadd
from jaxvcs.model.task_space import TaskSpace, TaskTerms


def _plus(v, noise):
    return v if noise is None or v is None else vadd(v, noise)


def terms_sf(prep, space: TaskSpace, kin, q: list, qd: list, xd: list, xd_dot: list
             ) -> TaskTerms:
    """The :class:`TaskTerms` (m-sized) of the space from the kinematics kin at the joint
    reading q (rad or m) and the rates qd, against the trajectory's xd, xd_dot at the
    law's time (the pose: (p_d, r_d), (p_d_dot, omega_d); its Jacobian and Xd_dot depend
    on the error against them). The nominal robot's rotations are read only by a space
    with orientation (the true ones where the trig is shared: link lengths do not
    rotate)."""
    rots_nom = None
    if space.orientation:
        rots_nom = (kin.rots if prep.shared_trig else
                    rotations_sf(prep.table_nom, joint_trig(prep.joint_types, prep.table_nom,
                                                            q)))
    terms = space.terms_sf(prep.joint_types, kin.rots, rots_nom, kin.pos, kin.j_true,
                           kin.j_nom, kin.x_dot, qd, xd, xd_dot)
    if space.orientation or space.dim != 3:   # a pose or planar task (jaxvcs.model.fusion)
        terms = materialize_for_default_fusion(terms)
    return terms


def model_sf(params, prep, terms: TaskTerms, xd_ddot: list) -> Model:
    """The law's :class:`Model` from the task terms: Jhat = jhat_scale times the nominal
    task Jacobian (m x n), the true one, Krhat and the true Kr (n,), and the task's
    reference xd, xd_dot (m,; the pose's (p_d, 0) and exact rate) with the trajectory's
    xd_ddot."""
    sc = params.scenario
    return Model(jhat=[[smul(sc.jhat_scale, v) for v in row] for row in terms.j_nom],
                 krhat=prep.krhat, j_true=terms.j_true, kr_true=prep.kr_true, xd=terms.xd,
                 xd_dot=terms.xd_dot, xd_ddot=xd_ddot)


def measurement_sf(terms: TaskTerms, t, q: list, qd: list, ia: list, ia_dot, noise=None
                   ) -> Measurement:
    """The :class:`Measurement` a law reads at time t (s): the joint reading q, qd, the
    task's X and its rate from the terms (m,), the currents ia (A) and their rate ia_dot
    (A/s; None where the loop fills it in later). noise: None or the four samples
    (x (m,), x_dot (m,), ia (n,), ia_dot (n,)), each None or added."""
    n_x, n_xd, n_ia, n_iad = noise if noise is not None else (None,) * 4
    return Measurement(t=t, q=q, qd=qd, x=_plus(terms.x, n_x),
                       x_dot=_plus(terms.x_dot, n_xd), ia=_plus(ia, n_ia),
                       ia_dot=_plus(ia_dot, n_iad))


def law_inputs_sf(params, prep, space: TaskSpace, kin, t, q: list, qd: list, ia: list,
                  ia_dot, ref, noise=None) -> tuple[Measurement, Model, TaskTerms]:
    """(Measurement, Model, TaskTerms) of the law at time t from the kinematics kin at the
    joint reading q, the trajectory's ref = (xd, xd_dot, xd_ddot) at t (lists) and the
    sensors' noise (:func:`measurement_sf`)."""
    xd, xd_dot, xd_ddot = ref
    terms = terms_sf(prep, space, kin, q, qd, xd, xd_dot)
    model = model_sf(params, prep, terms, xd_ddot)
    return measurement_sf(terms, t, q, qd, ia, ia_dot, noise), model, terms


__all__ = ["law_inputs_sf", "measurement_sf", "model_sf", "terms_sf"]
