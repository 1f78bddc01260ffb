"""The inputs every traffic spawner shares (``lane_traffic.py``, ``roadside.py``, ``cross_traffic.py``), built once
per scene draw by ``agents.sample_agents``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig, TrafficConfig
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.roads import RoadLayout
from eval.pdm.inputs import FloatArray, VehicleParameters


@dataclass(frozen=True)
class SpawnContext:
    """What each spawner draws from and places against; its tracks are over ``times_s: [T]``."""

    #: The scene's generator; the spawners draw from it in a fixed order.
    rng: np.random.Generator
    #: The road whose frame (s, d) the tracks are in.
    layout: RoadLayout
    #: The world's ego at t = 0 (obstacles ahead are placed beyond its stopping distance).
    ego: EgoStart
    #: Roles, their probabilities, sizes, speeds and placement gaps.
    config: AgentConfig
    #: The ego's dimensions (bumper offsets from its rear axle) [m].
    vehicle: VehicleParameters
    #: Frame times on the 0.1 s grid, t = 0 the world's planning frame: [T] float64 [s].
    times_s: FloatArray
    #: The IDM that drives every vehicle longitudinally.
    traffic: TrafficConfig

    @property
    def num_frames(self) -> int:
        """T, the number of frames of every track."""
        return self.times_s.shape[0]
