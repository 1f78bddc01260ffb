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
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from dreamerad_data.parallel import check_backend, ordered_map
from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import SCENE_SHARD_KIND, open_scene_shards, scene_writer
from dreamerad_data.schema import table_to_scenes
from dreamerad_data.shards import Manifest, ShardError, prepare_output_directory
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
    """Outcome of ``prepare_directory``: output directory, scenes written by this run, shard count, and (after
    ``resume``) the rows an interrupted run had written."""

    out: Path
    scenes: int
    shards: int
    resumed_rows: int = 0


@dataclass(frozen=True)
class PrepareUnit:
    """One unit of work: rows ``start ... stop - 1`` of row group ``row_group`` of the source shard ``path``, the
    source directory's rows ``first_row ...`` (a worker reads them itself)."""

    path: Path
    row_group: int
    start: int
    stop: int
    first_row: int

    @property
    def rows(self) -> int:
        """Rows of the unit."""
        return self.stop - self.start


def prepare_units(directory: Path, manifest: Manifest, batch_size: int = DEFAULT_BATCH_SIZE) -> list[PrepareUnit]:
    """The source's rows in order as units of at most ``batch_size`` rows, never across a row group, so every
    backend and worker count plans the same batches (``prepare_all`` over one unit)."""
    units, first_row = [], 0
    for entry in manifest.shards:
        path = directory / entry.file
        try:
            metadata = pq.ParquetFile(path).metadata
        except Exception as exc:  # pyarrow raises several types for a corrupt file
            raise ShardError(f"{path}: not a readable Parquet file ({exc})") from None
        for group in range(metadata.num_row_groups):
            rows = metadata.row_group(group).num_rows
            for start in range(0, rows, batch_size):
                stop = min(start + batch_size, rows)
                units.append(PrepareUnit(path, group, start, stop, first_row))
                first_row += stop - start
    return units


def prepare_unit(unit: PrepareUnit) -> list[Scene]:
    """Read a unit's rows from its shard and prepare them (``prepare_all``, one PDM-Closed batch)."""
    try:
        table = pq.ParquetFile(unit.path).read_row_group(unit.row_group).slice(unit.start, unit.rows)
    except Exception as exc:  # corrupt data pages surface as various pyarrow errors
        raise ShardError(f"{unit.path}: cannot read Parquet data ({exc})") from None
    scenes = table_to_scenes(table, str(unit.path))
    return list(prepare_all(scenes, batch_size=max(len(scenes), 1)))


def prepare_directory(
    scenes: str | Path,
    out: str | Path,
    shard_size: int = DEFAULT_SHARD_SIZE,
    overwrite: bool = False,
    progress: bool = False,
    resume: bool = False,
    workers: int = 0,
    backend: str = "local",
) -> PrepareResult:
    """Prepare every scene of the shard directory ``scenes`` into a new shard directory ``out``.

    The source rows go out as ``prepare_units`` (a row group, at most one PDM-Closed batch each) that the workers
    read from the Parquet files themselves, in this process (``workers`` 0) or on ``workers`` processes / Ray
    (``dreamerad_data.parallel``); results come back in order, so the shards are the same bytes whatever
    ``workers`` and ``backend``. ``resume`` continues an interrupted run at the writer's ``rows_done`` (the unit
    holding that row is prepared again and its rows already written dropped).
    """
    from tqdm import tqdm

    check_backend(backend, workers)
    source = Path(scenes)
    manifest = open_scene_shards(source)
    directory = prepare_output_directory(
        out, kind=SCENE_SHARD_KIND, resume=resume, overwrite=overwrite, inputs=[source]
    )
    config = {"prepared_from": source.name, "reference_kind": "pdm_closed", "shard_size": shard_size,
              "closed_config": dataclasses.asdict(DEFAULT_CLOSED_CONFIG)}
    count = 0
    with scene_writer(directory, config, shard_size, resume=resume, overwrite=overwrite, inputs=[source]) as writer:
        done = writer.rows_done
        if done > manifest.total_rows:
            raise ShardError(f"{directory}: --resume: holds {done} rows, the source {source} only {manifest.total_rows}")
        units = [u for u in prepare_units(source, manifest) if u.first_row + u.rows > done]
        results = ordered_map(prepare_unit, units, workers=workers, backend=backend)
        with closing(results), tqdm(total=manifest.total_rows, initial=done, desc="prepare", unit="scene",
                                    disable=not progress, mininterval=0.5) as bar:  # fmt: skip
            for prepared, unit in zip(results, units, strict=True):
                fresh = prepared[max(done - unit.first_row, 0) :]
                for scene in fresh:
                    writer.write(scene)
                    count += 1
                bar.update(len(fresh))
    return PrepareResult(directory, count, len(writer.manifest.shards), done)
