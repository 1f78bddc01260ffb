"""Constants of NavSim's PDM simulator (batch LQR tracker + batch kinematic bicycle), in one frozen config."""

from __future__ import annotations

import math
from dataclasses import dataclass

from eval.pdm.inputs import InputError


@dataclass(frozen=True)
class SimulatorConfig:
    """Tracker gains, fit penalties, motion-model limits and the proposal sampling of NavSim's ``PDMSimulator``."""

    # Proposal sampling: PDMScorerConfig / pdm_scorer.yaml `proposal_sampling` (num_poses=40, interval_length=0.1).
    num_poses: int = 40
    interval_s: float = 0.1

    # BatchLQRTracker.__init__ defaults (batch_lqr.py).
    q_longitudinal_velocity: float = 10.0  # q_longitudinal = [10.0]
    r_longitudinal_acceleration: float = 1.0  # r_longitudinal = [1.0]
    q_lateral_error: float = 1.0  # q_lateral[0]
    q_heading_error: float = 10.0  # q_lateral[1]
    q_steering_angle: float = 0.0  # q_lateral[2]
    r_lateral_steering_rate: float = 1.0  # r_lateral = [1.0]
    tracking_horizon_steps: int = 10  # tracking_horizon (look-ahead in discretisation steps)
    jerk_penalty: float = 1e-4  # jerk_penalty (velocity / acceleration fit)
    curvature_rate_penalty: float = 1e-2  # curvature_rate_penalty (curvature fit)
    stopping_proportional_gain_1_s: float = 0.5  # stopping_proportional_gain
    stopping_velocity_m_s: float = 0.2  # stopping_velocity

    # batch_lqr_utils.py INITIAL_CURVATURE_PENALTY (regulariser of the initial curvature).
    initial_curvature_penalty: float = 1e-10

    # BatchKinematicBicycleModel.__init__ defaults (batch_kinematic_bicycle.py).
    max_steering_angle_rad: float = math.pi / 3.0  # max_steering_angle
    accel_time_constant_s: float = 0.2  # accel_time_constant (first-order lag on acceleration)
    steering_angle_time_constant_s: float = 0.05  # steering_angle_time_constant (lag on steering angle)

    @property
    def horizon_s(self) -> float:
        """Simulated horizon [s] (nuPlan ``TrajectorySampling.time_horizon = num_poses * interval_length``)."""
        return self.num_poses * self.interval_s

    @property
    def step_us(self) -> int:
        """Simulation step [us] (nuPlan ``TimeDuration.from_s(interval_length)``)."""
        return int(self.interval_s * 1_000_000)

    @property
    def motion_step_s(self) -> float:
        """Step the bicycle integrates over [s]: the ``TimePoint`` difference's ``time_s = time_us * 1e-6``."""
        return self.step_us * 1e-6

    def validate(self) -> None:
        """Positive, finite parameters (the assertions of NavSim's constructors)."""
        checks = {
            "num_poses": self.num_poses >= 1,
            "interval_s": math.isfinite(self.interval_s) and self.interval_s > 0 and self.step_us > 0,
            "tracking_horizon_steps": self.tracking_horizon_steps > 1,
            "jerk_penalty": self.jerk_penalty > 0,
            "curvature_rate_penalty": self.curvature_rate_penalty > 0,
            "initial_curvature_penalty": self.initial_curvature_penalty > 0,
            "stopping_proportional_gain_1_s": self.stopping_proportional_gain_1_s > 0,
            "stopping_velocity_m_s": self.stopping_velocity_m_s > 0,
            "max_steering_angle_rad": self.max_steering_angle_rad > 0,
            "accel_time_constant_s": self.accel_time_constant_s >= 0,
            "steering_angle_time_constant_s": self.steering_angle_time_constant_s >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise InputError(f"simulator_config.{name}", f"invalid value {getattr(self, name)!r}")
