"""NavSim's PDM simulator from scratch: trajectory resampling, batch LQR tracker, batch kinematic bicycle."""

from eval.pdm.simulate.bicycle import propagate_state
from eval.pdm.simulate.config import SimulatorConfig
from eval.pdm.simulate.interpolate import trajectory_to_states
from eval.pdm.simulate.lqr import lqr_commands
from eval.pdm.simulate.profiles import fit_curvature_profile, fit_velocity_profile
from eval.pdm.simulate.simulator import simulate, simulate_states

__all__ = [
    "SimulatorConfig",
    "fit_curvature_profile",
    "fit_velocity_profile",
    "lqr_commands",
    "propagate_state",
    "simulate",
    "simulate_states",
    "trajectory_to_states",
]
