"""jaxvcs: differentiable simulation and gain tuning of robust task-space voltage control
of electrically driven robot manipulators (Khorashadizadeh & Fateh, Nonlinear Dyn. 2015).

Extension points, one file each (README, "Your own trajectory, controller and robot"):
a trajectory is any pytree with ``evaluate(t)`` (:mod:`jaxvcs.control.reference`), a controller a
:class:`Controller` subclass (:mod:`jaxvcs.control.controllers`), a robot a table file
(:mod:`jaxvcs.studies.loaders`).

The package is laid out in layers, each importing only the ones below it (the contract
in ``pyproject.toml``, checked by import-linter in CI): :mod:`jaxvcs.cli` (commands) over
``tuning`` (the gain tuner) over :mod:`jaxvcs.studies` (Monte Carlo, scenarios, the bound,
the paper's setup) over :mod:`jaxvcs.sim` (plant, closed loop, integrators) over
:mod:`jaxvcs.control` (laws, trajectories, gain schedules) over :mod:`jaxvcs.model`
(robots, kinematics, dynamics, motors) and :mod:`jaxvcs.jobs` (files, caches, signals),
both over :mod:`jaxvcs.core` (errors, pytree names, plug-in import).

Float64 is not switched on here: call ``jax.config.update("jax_enable_x64", True)``.
"""

from jaxvcs.core.version import __version__  # noqa: F401
from jaxvcs.core.errors import InputError
from jaxvcs.core.named import leaf_names, named_leaves, replace_named
from jaxvcs.model.dynamics import (bias_forces, gravity_forces, inverse_dynamics,
                                   kinetic_energy, mass_matrix, potential_energy)
from jaxvcs.model.kinematics import (forward_kinematics, geometric_jacobian, inverse_kinematics,
                                     jacobian, link_frames)
from jaxvcs.model import drive_train, linalg
from jaxvcs.model.motor import Motors, make_motors
from jaxvcs.model.robot import JointLimits, Robot, as_joint_frames, make_robot, with_payload
from jaxvcs.model.robots import puma560, scara
from jaxvcs.control import controllers, reference, schedules
from jaxvcs.control.controllers import (AdaptiveJacobianParams, Controller, ConventionalGains,
                                        LegendreGains, Measurement, Model, NominalGains,
                                        register)
from jaxvcs.control.reference import (Circle, FromFunction, Lissajous, Polyline, Spline,
                                      figure_eight, line)
from jaxvcs.control.schedules import Smoothstep
from jaxvcs.sim import sampled
from jaxvcs.sim.closed_loop import Outputs, Rollout, cost, initial_state, rollout, step
from jaxvcs.sim.prepare import prepare, true_plant
from jaxvcs.sim.params import Config, Params, Scenario, State
# internals, kept importable for existing code (not in __all__; their modules are the place)
from jaxvcs.sim.closed_loop import (GradedStep, array_state, derivatives,  # noqa: F401
                                    grid_step, scalar_state, scan_steps, step_scalar)
from jaxvcs.sim.params import Stats  # noqa: F401
from jaxvcs.sim.prepare import Prepared  # noqa: F401
from jaxvcs.sim.plant import PlantState, measure, plant_derivatives, plant_step
from jaxvcs.sim.own_loop import control_law, controller_model
from jaxvcs.sim.validation import simulate, validate
from jaxvcs.studies import loaders, montecarlo, scenarios
from jaxvcs.studies.urdf import robot_from_urdf
from jaxvcs.studies.paper import paper_circle, paper_gains, paper_params, paper_scenario, random_p0

# The user API: what the README, docs/ and examples/ call. The hot path's stepping
# internals (step_scalar, scan_steps, grid_step, scalar_state, array_state, GradedStep,
# the array-form right-hand side derivatives, the Stats and Prepared records) stay
# importable here for existing code but live in their modules
# (jaxvcs.sim.closed_loop, jaxvcs.sim.params, jaxvcs.sim.prepare), not in __all__.
__all__ = [
    # set-up: configuration, parameters, the paper's case
    "Config", "Params", "Scenario", "InputError", "paper_circle", "paper_gains",
    "paper_params", "paper_scenario", "random_p0",
    # simulate and differentiate
    "Rollout", "Outputs", "State", "cost", "initial_state", "rollout", "simulate", "step",
    "validate",
    # the plant and the law, one call each
    "PlantState", "control_law", "controller_model", "measure", "plant_derivatives",
    "plant_step", "prepare", "true_plant",
    # controllers and their gains
    "AdaptiveJacobianParams", "Controller", "ConventionalGains", "LegendreGains",
    "Measurement", "Model", "NominalGains", "register",
    # trajectories and schedules
    "Circle", "FromFunction", "Lissajous", "Polyline", "Spline", "Smoothstep", "figure_eight",
    "line",
    # robots, motors and their physics
    "JointLimits", "Motors", "Robot", "as_joint_frames", "bias_forces", "forward_kinematics",
    "geometric_jacobian", "gravity_forces", "inverse_dynamics", "inverse_kinematics",
    "jacobian", "kinetic_energy", "link_frames", "make_motors", "make_robot", "mass_matrix",
    "potential_energy", "puma560", "robot_from_urdf", "scara", "with_payload",
    # gains as named leaves (tuning)
    "leaf_names", "named_leaves", "replace_named",
    # modules
    "controllers", "drive_train", "linalg", "loaders", "montecarlo", "reference", "sampled",
    "scenarios", "schedules",
]
