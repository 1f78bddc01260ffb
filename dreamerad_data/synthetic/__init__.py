"""Synthetic driving scenes (straight and curved multi-lane roads with traffic), deterministic from a seed."""

from dreamerad_data.synthetic.config import AgentConfig, EgoConfig, PlacementConfig, RoadConfig, SynthConfig
from dreamerad_data.synthetic.generator import GENERATOR_NAME, generate_scene, generate_scenes, scene_rng

__all__ = [
    "GENERATOR_NAME",
    "AgentConfig",
    "EgoConfig",
    "PlacementConfig",
    "RoadConfig",
    "SynthConfig",
    "generate_scene",
    "generate_scenes",
    "scene_rng",
]
