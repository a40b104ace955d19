"""jaxvcs: differentiable simulation and gain tuning of robust task-space voltage control
of electrically driven robot manipulators (Khorashadizadeh & Fateh, Nonlinear Dyn. 2015).

Float64 is not switched on here: call ``jax.config.update("jax_enable_x64", True)``.
"""

from jaxvcs.closed_loop import (Outputs, Rollout, cost, derivatives, initial_state,
                                rollout, step, true_plant)
from jaxvcs.dynamics import (bias_forces, gravity_forces, inverse_dynamics,
                             kinetic_energy, mass_matrix, potential_energy)
from jaxvcs.kinematics import forward_kinematics, inverse_kinematics, jacobian, link_frames
from jaxvcs.motor import Motors, make_motors
from jaxvcs.paper import paper_gains, paper_params, paper_scenario, random_p0
from jaxvcs.params import Config, Gains, Params, Scenario, State, Stats
from jaxvcs.robot import Robot, make_robot, with_payload
from jaxvcs.robots import puma560, scara
from jaxvcs.errors import InputError
from jaxvcs.validate import simulate, validate

__version__ = "0.1.0"

__all__ = [
    "Config", "Gains", "InputError", "Motors", "Outputs", "Params", "Robot", "Rollout", "Scenario",
    "State", "Stats", "bias_forces", "cost", "derivatives", "forward_kinematics",
    "gravity_forces", "initial_state", "inverse_dynamics", "inverse_kinematics",
    "jacobian", "kinetic_energy", "link_frames", "make_motors", "make_robot",
    "mass_matrix", "paper_gains", "paper_params", "paper_scenario", "potential_energy",
    "puma560", "random_p0", "rollout", "scara", "simulate", "step", "true_plant", "validate", "with_payload",
]
