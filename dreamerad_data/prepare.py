"""Scene preparation as NavSim's metric caching does it: the PDM-Closed reference and the stored map parts.

``prepare_reference(scene)`` runs ``eval.pdm.closed.plan`` and returns the scene with

* ``reference`` = PDM-Closed's 51-state trajectory (0 ... 5 s at 0.1 s; only x, y, heading non-zero, as
  ``MetricCache.trajectory``) and ``reference_kind = "pdm_closed"``;
* ``map`` = the drivable map within the radius in ``PDMDrivableMap`` order (``MetricCache.drivable_area_map``),
  followed by the scene's polygons of non-drivable layers (roadblock connectors, crosswalks, ...);
* ``route`` = the corrected route roadblocks, their lanes (``MetricCache.route_lane_ids``) and the Dijkstra
  centreline (``MetricCache.centerline``), and the uncorrected route's lanes whose red lights are obstacles
  (``Route.red_light_lane_ids``).

The lane graph, agents, lights and the human past / future are kept.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import SCENE_SHARD_KIND, open_scene_shards, read_scenes, scene_writer
from dreamerad_data.shards import prepare_output_directory
from eval.pdm.closed import DEFAULT_CLOSED_CONFIG, ClosedConfig, ClosedPlan, plan, plan_many
from eval.pdm.closed.planner import DEFAULT_BATCH_SIZE
from eval.pdm.inputs import DRIVABLE_MAP_LAYERS, MapPolygons, Polygons, SceneInputs

#: Rows per output shard unless told otherwise.
DEFAULT_SHARD_SIZE = 500


def _merged_map(original: MapPolygons, drivable: MapPolygons) -> MapPolygons:
    """The drivable map followed by the original's non-drivable-layer polygons (order kept)."""
    keep = np.flatnonzero(~np.isin(original.layers, DRIVABLE_MAP_LAYERS))
    rest = original.subset(keep)
    polygons = Polygons(
        vertices=np.concatenate([drivable.polygons.vertices, rest.polygons.vertices]),
        ring_offsets=np.concatenate(
            [drivable.polygons.ring_offsets, rest.polygons.ring_offsets[1:] + drivable.polygons.ring_offsets[-1]]
        ).astype(np.int64),
        polygon_offsets=np.concatenate(
            [drivable.polygons.polygon_offsets,
             rest.polygons.polygon_offsets[1:] + drivable.polygons.polygon_offsets[-1]]
        ).astype(np.int64),
    )
    return MapPolygons(
        np.concatenate([drivable.tokens, rest.tokens]).astype(str),
        np.concatenate([drivable.layers, rest.layers]).astype(str),
        polygons,
    )


def prepared_inputs(inputs: SceneInputs, closed: ClosedPlan) -> SceneInputs:
    """``inputs`` with PDM-Closed's reference, drivable map and route (see the module docstring)."""
    return dataclasses.replace(
        inputs,
        reference=closed.trajectory,
        reference_kind="pdm_closed",
        map=_merged_map(inputs.map, closed.drivable_map),
        route=closed.metric_cache_route(),
    )


def prepared_scene(scene: Scene, closed: ClosedPlan) -> Scene:
    """``scene`` with its PDM-Closed plan ``closed`` applied (``prepared_inputs``), validated."""
    prepared = dataclasses.replace(scene, inputs=prepared_inputs(scene.inputs, closed))
    prepared.validate()
    return prepared


def prepare_reference(scene: Scene, config: ClosedConfig = DEFAULT_CLOSED_CONFIG) -> Scene:
    """The scene with the PDM-Closed reference (``reference_kind = "pdm_closed"``) and metric-cache map parts.

    Raises ``InputError`` (naming the token) when PDM-Closed cannot run: no lane graph, unknown route roadblocks,
    no on-route lane near the ego.
    """
    return prepared_scene(scene, plan(scene.inputs, config))


def prepare_all(
    scenes: Iterable[Scene],
    config: ClosedConfig = DEFAULT_CLOSED_CONFIG,
    batch_size: int = DEFAULT_BATCH_SIZE,
) -> Iterator[Scene]:
    """``prepare_reference`` over many scenes, lazily and in order; PDM-Closed runs ``batch_size`` scenes at a
    time (``eval.pdm.closed.plan_many``: the same plans, a fraction of the time per scene). At most one batch of
    scenes is held."""
    scenes, planned = itertools.tee(scenes)
    plans = plan_many((scene.inputs for scene in planned), config, batch_size=batch_size)
    for scene, closed in zip(scenes, plans, strict=True):
        yield prepared_scene(scene, closed)


@dataclass(frozen=True)
class PrepareResult:
    """Outcome of ``prepare_directory``: output directory, scenes written, shard count."""

    out: Path
    scenes: int
    shards: int


def prepare_directory(
    scenes: str | Path,
    out: str | Path,
    shard_size: int = DEFAULT_SHARD_SIZE,
    overwrite: bool = False,
    progress: bool = False,
) -> PrepareResult:
    """Prepare every scene of the shard directory ``scenes`` into a new shard directory ``out``."""
    from tqdm import tqdm

    source = Path(scenes)
    total = open_scene_shards(source).total_rows
    directory = prepare_output_directory(out, kind=SCENE_SHARD_KIND, resume=False, overwrite=overwrite, inputs=[source])
    config = {"prepared_from": source.name, "reference_kind": "pdm_closed",
              "closed_config": dataclasses.asdict(DEFAULT_CLOSED_CONFIG)}
    count = 0
    with scene_writer(directory, config, shard_size, overwrite=overwrite, inputs=[source]) as writer:
        bar = tqdm(read_scenes(source), total=total, desc="prepare", unit="scene", disable=not progress,
                   mininterval=0.5)
        for scene in prepare_all(bar):
            writer.write(scene)
            count += 1
    return PrepareResult(directory, count, len(writer.manifest.shards))
