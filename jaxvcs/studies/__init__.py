"""Studies: what is run over the closed loop, and the inputs that describe it.

A study's set-up (robot, task, motors, scenarios, controllers, grids, sampling, dtype) is
one frozen :class:`~jaxvcs.studies.spec.StudySpec` and its ``build()``, shared by
``jaxvcs montecarlo``, ``tune`` and ``bound``; each scenario's result is one
:class:`~jaxvcs.studies.metrics.Metrics`.

Batched Monte Carlo (:mod:`~jaxvcs.studies.montecarlo`, its figure and the paths of its
re-run scenarios, :mod:`~jaxvcs.studies.montecarlo_paths`; its per-step traces
and their statistics, :mod:`~jaxvcs.studies.montecarlo_traces` and
:mod:`~jaxvcs.studies.montecarlo_stats`; the study figure and report.html,
:mod:`~jaxvcs.studies.montecarlo_study_figure` and
:mod:`~jaxvcs.studies.montecarlo_report`), uncertainty
scenarios and their files (:mod:`~jaxvcs.studies.scenarios`), robot, task and plug-in
files (:mod:`~jaxvcs.studies.loaders`), the physical limit by optimal control
(:mod:`~jaxvcs.studies.optimal_control`), the paper's setup (:mod:`~jaxvcs.studies.paper`)
and the figures' style. May import: :mod:`jaxvcs.sim` and every layer below it,
:mod:`jaxvcs.jobs`.
"""
