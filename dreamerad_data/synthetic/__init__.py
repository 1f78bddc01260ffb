"""Synthetic driving scenes (straight, curved and S-curved roads, signalised junctions on straight or curved
approaches, IDM-driven traffic, an IDM human that turns through junction connectors and occasionally bends the rules;
previous frames and two-stage follow-ups), deterministic from a seed (docs/synthetic.md)."""

from dreamerad_data.synthetic.config import AgentConfig, EgoConfig, PlacementConfig, RoadConfig, SynthConfig
from dreamerad_data.synthetic.generator import (
    GENERATOR_NAME,
    generate_group,
    generate_scene,
    generate_scenes,
    group_size,
    scene_rng,
)

__all__ = [
    "GENERATOR_NAME",
    "AgentConfig",
    "EgoConfig",
    "PlacementConfig",
    "RoadConfig",
    "SynthConfig",
    "generate_group",
    "generate_scene",
    "group_size",
    "generate_scenes",
    "scene_rng",
]
