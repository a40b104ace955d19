"""Sim: the closed loop in time.

Its configuration by concern (:mod:`~jaxvcs.sim.config`) and parameters
(:mod:`~jaxvcs.sim.params`), the true plant
(:mod:`~jaxvcs.sim.plant`), the continuous closed loop and its rollout
(:mod:`~jaxvcs.sim.closed_loop`), the sampled-data loop (:mod:`~jaxvcs.sim.sampled`), the
integrators (:mod:`~jaxvcs.sim.integrators`), the saturation-aware nominal term
(:mod:`~jaxvcs.sim.nominal_cap`), failure freezing (:mod:`~jaxvcs.sim.freeze`), the step
stability estimate (:mod:`~jaxvcs.sim.stability`) and the checks of a setup before a run
(:mod:`~jaxvcs.sim.validation`). May import: :mod:`jaxvcs.control`, :mod:`jaxvcs.model`,
:mod:`jaxvcs.core`.
"""
