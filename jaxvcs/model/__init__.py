"""Model: the physics of the arm and its drives, with no controller and no loop in it.

Robot tables (:mod:`~jaxvcs.model.robot`, the shipped arms in :mod:`~jaxvcs.model.robots`),
forward kinematics and Jacobians (:mod:`~jaxvcs.model.kinematics`), rigid-body dynamics by
RNEA (:mod:`~jaxvcs.model.dynamics`), the permanent-magnet DC motors
(:mod:`~jaxvcs.model.motor`), the small-matrix algebra of the hot path
(:mod:`~jaxvcs.model.smallmat`) and its fusion barriers (:mod:`~jaxvcs.model.fusion`).
May import: :mod:`jaxvcs.core`.
"""
