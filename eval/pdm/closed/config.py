"""PDM-Closed's configuration exactly as NavSim's metric caching builds it.

Sources: ``navsim/planning/metric_caching/metric_cache_processor.py`` (``MetricCacheProcessor.__init__``),
``pdm_planner/observation/pdm_observation.py``, ``observation/pdm_object_manager.py``, ``proposal/pdm_generator.py``,
``utils/route_utils.py``, ``abstract_pdm_planner.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from eval.pdm.idm import IDMConfig


@dataclass(frozen=True)
class ClosedConfig:
    """PDM-Closed parameters; every default is NavSim's metric-caching value (units in the names)."""

    #: ``BatchIDMPolicy`` of ``MetricCacheProcessor``: fractions 0.2 ... 1.0, fallback 15 m/s, gap 1 m, headway
    #: 1.5 s, accel 1.5, decel 3.0.
    idm: IDMConfig = field(default_factory=IDMConfig)
    #: ``lateral_offsets=[-1.0, 1.0]``; positive = left of the centreline (heading + pi/2).
    lateral_offsets_m: tuple[float, ...] = (-1.0, 1.0)
    #: ``map_radius`` (half side of the drivable-map box and the observation radius) [m].
    map_radius_m: float = 100.0
    #: ``proposal_sampling`` (40 poses) and ``trajectory_sampling`` (50 poses), both at 0.1 s.
    proposal_num_poses: int = 40
    trajectory_num_poses: int = 50
    interval_s: float = 0.1
    #: ``PDMObservation(observation_sample_res=2)``: one occupancy map per 0.2 s.
    observation_sample_res: int = 2
    #: ``PDMGenerator(leading_agent_update_rate=2)``: the leader is searched at even steps only.
    leading_agent_update_rate: int = 2
    #: ``MAX_DYNAMIC_OBJECTS`` (vehicle, pedestrian, bicycle) and ``MAX_STATIC_OBJECTS`` of ``pdm_object_manager``.
    max_dynamic_objects: tuple[tuple[str, int], ...] = (("VEHICLE", 50), ("PEDESTRIAN", 25), ("BICYCLE", 10))
    max_static_objects: int = 50
    #: ``get_current_roadblock_candidates``: box half size around the rear axle [m], heading / displacement limits.
    roadblock_search_radius_m: float = 1.0
    roadblock_heading_error_rad: float = float(np.pi / 4)
    roadblock_displacement_error_m: float = 3.0
    #: ``route_roadblock_correction`` BFS depths (backward, forward).
    search_depth_backward: int = 15
    search_depth_forward: int = 30
    #: ``remove_route_loops``: overlap area of two route connectors that marks a loop [m^2].
    route_loop_area_m2: float = 1.0
    #: ``_get_discrete_centerline(search_depth=30)``: route roadblocks ahead of the start considered by Dijkstra.
    centerline_search_depth: int = 30
    #: ``PDMPath.interpolate`` clips distances to [this, path length] [m].
    path_min_distance_m: float = 1e-5
    #: ``PDMOccupancyMap`` STRtree node capacity (fixes the order of spatial queries).
    strtree_node_capacity: int = 10
    #: Red-light obstacle token prefix (``PDMObservation._red_light_token``).
    red_light_token_prefix: str = "red_light"

    @property
    def proposal_horizon_s(self) -> float:
        """Proposal horizon [s] (4 s)."""
        return self.proposal_num_poses * self.interval_s

    @property
    def trajectory_horizon_s(self) -> float:
        """Trajectory horizon [s] (5 s)."""
        return self.trajectory_num_poses * self.interval_s


DEFAULT_CLOSED_CONFIG = ClosedConfig()
