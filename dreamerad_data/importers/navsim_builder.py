"""Scenes from NavSim logs and nuPlan maps, as NavSim's metric caching builds them, without nuplan / navsim.

NavSim's ``run_metric_caching.py`` reads a log (``SceneLoader``), cuts it into scenes, opens the scene's map
(``NavSimScenario`` on nuPlan's GeoPackage maps) and runs ``MetricCacheProcessor``: PDM-Closed (route correction,
drivable map, Dijkstra centreline, proposals, scoring) and the observation. ``build_log`` does the same for one log:

1. ``read_log`` + ``cut_scenes`` (``navsim_logs``): identity, ego past / future, agents, lights, raw route.
2. Per scene, the map objects PDM-Closed reads (``scene_map``): the roadblocks and roadblock connectors within
   NavSim's 100 m box around the ego centre, those of the raw route, and those NavSim's route correction reaches
   (computed on the whole map, so the neighbourhood holds every roadblock the correction's searches return);
   their lanes and lane connectors as the scene's ``LaneGraph``; their polygons, the intersections and car parks
   in the box, and (layer TRAFFIC_LIGHT) the red raw-route connectors outside the box, as the scene's map.
3. ``prepare_all``: our PDM-Closed on the log's scenes in batches -> the 51-state reference, the drivable map
   in ``PDMDrivableMap`` order, the corrected route with its lanes and centreline, the raw route's lanes for the
   red lights (``Route.red_light_lane_ids``).

The result is the scene ``import navsim-cache`` reads from NavSim's cache of the same token (``docs/navsim_import.md``,
"From logs and maps", lists what differs by design). Within a route-correction search a restricted graph returns
what the whole map returns whenever the whole map's path lies inside it (the search queue is a sub-sequence of the
whole map's), which step 2 guarantees; so the neighbourhood never changes a result.

Bad input is a ``LogError`` naming the log, the token and the field: a log ``read_log`` refuses, a log whose
frames name another log than its file, a missing map root / file / location, a route roadblock the map lacks, a
scene PDM-Closed refuses.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dreamerad_data.importers.navsim_logs import (
    NUM_HISTORY_FRAMES,
    LogError,
    LogScene,
    cut_scenes,
    read_log,
    scene_windows,
    selected_windows,
)
from dreamerad_data.maps import MapError, NuPlanMap, NuPlanMaps, lane_graph, polygons_from_shapely
from dreamerad_data.prepare import prepare_all
from dreamerad_data.scene import Provenance, Scene
from eval.pdm.closed import DEFAULT_CLOSED_CONFIG, ClosedConfig
from eval.pdm.closed.lane_map import LaneMap, box_intersects, build_lane_map
from eval.pdm.closed.route import correct_route, load_route, roadblock_candidates
from eval.pdm.frame_pairs import adjacent_frames
from eval.pdm.geometry import ego_centers
from eval.pdm.inputs import (
    AgentTracks,
    EgoStates,
    InputError,
    IntArray,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    StrArray,
    TrafficLights,
    TrafficLightStatus,
    index_ranges,
    str_array,
)

IMPORTER = "dreamerad_data.importers.navsim_builder"
#: ``Provenance.source`` of a scene built from a log.
SOURCE = "navsim_logs"
#: Map layers the planner's lane map reads polygons from, in the order of the scene map's rows.
BLOCK_LAYERS: tuple[str, ...] = ("ROADBLOCK", "ROADBLOCK_CONNECTOR")
LANE_LAYERS: tuple[str, ...] = ("LANE", "LANE_CONNECTOR")
#: Layer of a red raw-route connector outside the drivable box: an obstacle for the scorer, not drivable area
#: (NavSim's observation takes a red connector's polygon from the map wherever it lies).
RED_LIGHT_LAYER = "TRAFFIC_LIGHT"


@dataclass(frozen=True)
class BadScene:
    """A log or scene that was not built: log file, log name, token (None for the whole log), one-line reason."""

    path: Path
    log_name: str
    token: str | None
    reason: str

    @staticmethod
    def from_error(path: Path, error: LogError) -> BadScene:
        """The report line of a LogError."""
        return BadScene(path, error.log_name, error.token, str(error))


# ---------------------------------------------------------------- one map, indexed once per process


def _map_inputs(location: str, polygons: MapPolygons, lanes: LaneGraph) -> SceneInputs:
    """A SceneInputs holding only a map and a lane graph (what ``build_lane_map`` reads)."""
    one = EgoStates(np.zeros(1, dtype=np.int64), np.zeros((1, 11)))
    none = AgentTracks.empty(one.time_us)
    return SceneInputs(
        token=f"map {location}", initial=one, past=one, human_future=np.zeros((0, 3)), reference=one,
        reference_kind="human", map=polygons, lanes=lanes,
        route=Route(str_array([]), str_array([]), np.zeros((0, 3))), agents=none, past_agents=none,
        traffic_lights=TrafficLights(str_array([]), one.time_us, np.zeros((0, 1), dtype=np.int8)),
    )  # fmt: skip


@dataclass(frozen=True)
class MapIndex:
    """A nuPlan map as the scene builder uses it, built once per map and process.

    ``lanes``: the whole map's ``LaneGraph`` (lanes then connectors in table order); ``polygons``: its ROADBLOCK,
    ROADBLOCK_CONNECTOR, LANE, LANE_CONNECTOR, INTERSECTION and CARPARK_AREA polygons in table order;
    ``lane_map``: the planner's index of both (route correction, box queries; its ``*_map_rows`` are rows of
    ``polygons``, -1 for a connector without a polygon).
    """

    nuplan_map: NuPlanMap
    lanes: LaneGraph
    polygons: MapPolygons
    lane_map: LaneMap

    @staticmethod
    def build(nuplan_map: NuPlanMap) -> MapIndex:
        """Index ``nuplan_map``: its lane graph, its polygons as one ``MapPolygons``, the planner's lane map."""
        lanes = lane_graph(nuplan_map)
        m = nuplan_map
        parts = [
            ("ROADBLOCK", m.roadblocks.ids, m.roadblocks.polygons),
            ("ROADBLOCK_CONNECTOR", m.roadblock_connectors.ids, m.roadblock_connectors.polygons),
            ("LANE", m.lanes.ids, m.lanes.polygons),
            ("LANE_CONNECTOR", m.lane_connectors.ids, m.lane_connectors.polygons),
            ("INTERSECTION", m.intersections.ids, m.intersections.geometries),
            ("CARPARK_AREA", m.carpark_areas.ids, m.carpark_areas.geometries),
        ]
        tokens, layers, geometries = [], [], []
        for layer, ids, geoms in parts:
            for object_id, geometry in zip(ids.tolist(), geoms.tolist()):
                if geometry is not None:  # a connector without a polygon row; the planner names it if it needs it
                    tokens.append(str(object_id))
                    layers.append(layer)
                    geometries.append(geometry)
        polygons = MapPolygons(
            str_array(tokens), str_array(layers), polygons_from_shapely(np.array(geometries + [None], object)[:-1])
        )
        return MapIndex(m, lanes, polygons, build_lane_map(_map_inputs(m.location, polygons, lanes)))


class MapIndexes:
    """The maps of one nuPlan map root, each read (``NuPlanMaps``) and indexed (``MapIndex``) once."""

    def __init__(self, root: str | Path, map_version: str) -> None:
        self.maps = NuPlanMaps(root, map_version)
        self._indexes: dict[str, MapIndex] = {}
        self._lock = threading.Lock()

    def get(self, location: str) -> MapIndex:
        """The index of ``location`` (``MapError`` when the root lacks it)."""
        with self._lock:
            if location not in self._indexes:
                self._indexes[location] = MapIndex.build(self.maps.get(location))
            return self._indexes[location]


#: The process's map indexes per (root, version): a worker reads and indexes each map once, whatever its units.
_PROCESS_MAPS: dict[tuple[str, str], MapIndexes] = {}
_PROCESS_LOCK = threading.Lock()


def process_maps(root: str | Path, map_version: str) -> MapIndexes:
    """This process's ``MapIndexes`` of ``root`` (made on first use; a map file changed later is not read again
    by this process)."""
    key = (str(Path(root).resolve()), map_version)
    with _PROCESS_LOCK:
        if key not in _PROCESS_MAPS:
            _PROCESS_MAPS[key] = MapIndexes(root, map_version)
        return _PROCESS_MAPS[key]


# ---------------------------------------------------------------- one scene's map objects


def sub_lane_graph(lanes: LaneGraph, rows: IntArray) -> LaneGraph:
    """The lanes ``rows`` (ascending) of ``lanes`` with the edges among them and their owners' table entries:
    ``lane_graph(map, ids)`` of those lanes, taken from the whole map's graph."""
    rows = np.asarray(rows, dtype=np.int64)
    position = np.full(lanes.lane_ids.shape[0], -1, dtype=np.int64)
    position[rows] = np.arange(rows.shape[0])
    edges = position[lanes.successors].reshape(-1, 2)
    edges = edges[(edges >= 0).all(axis=1)]
    starts, stops = lanes.baseline_offsets[rows], lanes.baseline_offsets[rows + 1]
    owners = lanes.roadblock_ids[rows]
    table = np.isin(lanes.roadblock_table_ids, owners)
    return LaneGraph(
        lane_ids=lanes.lane_ids[rows],
        kinds=lanes.kinds[rows],
        roadblock_ids=owners,
        speed_limit_mps=lanes.speed_limit_mps[rows],
        baseline_vertices=lanes.baseline_vertices[index_ranges(starts, stops)],
        baseline_offsets=np.concatenate([[0], np.cumsum(stops - starts)]).astype(np.int64),
        successors=edges.astype(np.int64),
        has_traffic_light=lanes.has_traffic_light[rows],
        roadblock_table_ids=lanes.roadblock_table_ids[table],
        roadblock_kinds=lanes.roadblock_kinds[table],
    )


def _fail(scene: LogScene, field_name: str, problem: str) -> LogError:
    return LogError(scene.log_name, field_name, problem, scene.token)


@dataclass(frozen=True)
class Neighbourhood:
    """Where a scene stands in its map (``MapIndex.lane_map`` indices): the raw route's blocks and lanes, the blocks
    meeting the drivable box and their lanes, and every block of the neighbourhood (ascending)."""

    raw_blocks: IntArray
    raw_lanes: IntArray
    boxed_blocks: IntArray
    boxed_lanes: IntArray
    blocks: IntArray


def _lanes_of(lane_map: LaneMap, blocks: IntArray) -> IntArray:
    return np.concatenate([np.zeros(0, np.int64), *(lane_map.block_lanes[b] for b in blocks.tolist())])


def neighbourhood(index: MapIndex, scene: LogScene, config: ClosedConfig = DEFAULT_CLOSED_CONFIG) -> Neighbourhood:
    """The scene's neighbourhood: the blocks meeting the drivable box, the raw route, the start candidates and every
    block the route correction returns on the whole map before its loop cut (module docstring, step 2)."""
    lane_map = index.lane_map
    state = scene.initial.states[0]
    raw_ids = [str(r) for r in scene.roadblock_ids.tolist()]
    location, tables = index.nuplan_map.location, index.nuplan_map.rows
    for block_id in raw_ids:
        if lane_map.block_index(block_id) is None:
            known = block_id in tables["ROADBLOCK"] or block_id in tables["ROADBLOCK_CONNECTOR"]
            problem = "has no lanes" if known else "is not"
            raise _fail(scene, "roadblock_ids", f"roadblock {block_id!r} {problem} in map {location}")
    raw = load_route(lane_map, raw_ids)
    _, candidates = roadblock_candidates(lane_map, state[:3], raw.blocks, config)
    uncut = correct_route(lane_map, state[:3], raw, dataclasses.replace(config, route_loop_area_m2=float("inf")))
    boxed = box_intersects(lane_map.block_polygons, ego_centers(state, scene.vehicle), config.map_radius_m)
    corrected = [lane_map.block_index(b) for b in uncut]
    blocks = np.unique(np.concatenate([boxed, raw.blocks, candidates, corrected]).astype(np.int64))
    return Neighbourhood(raw.blocks, raw.lanes, boxed, _lanes_of(lane_map, boxed), blocks)


def _red_connectors(lights: TrafficLights) -> StrArray:
    """Connectors RED in some frame, in table order."""
    return lights.lane_connector_ids[(lights.status == int(TrafficLightStatus.RED)).any(axis=1)]


def scene_map(
    index: MapIndex, scene: LogScene, config: ClosedConfig = DEFAULT_CLOSED_CONFIG
) -> tuple[MapPolygons, LaneGraph]:
    """The map polygons and lane graph PDM-Closed needs for ``scene`` (module docstring, step 2). Map rows:
    ROADBLOCK, ROADBLOCK_CONNECTOR, LANE, LANE_CONNECTOR polygons of the neighbourhood, the INTERSECTION and
    CARPARK_AREA polygons meeting the box, then the red raw-route connectors outside it as TRAFFIC_LIGHT."""
    lane_map = index.lane_map
    near = neighbourhood(index, scene, config)
    lanes = np.sort(_lanes_of(lane_map, near.blocks))
    center = ego_centers(scene.initial.states[0], scene.vehicle)
    areas = box_intersects(lane_map.area_polygons, center, config.map_radius_m)
    boxed = set(lane_map.lane_ids[near.boxed_lanes].tolist())
    on_route = set(lane_map.lane_ids[near.raw_lanes].tolist())
    outside = [c for c in _red_connectors(scene.traffic_lights).tolist() if c in on_route and c not in boxed]
    lane_pos = {str(t): k for k, t in enumerate(lane_map.lane_ids.tolist())}
    red_rows = lane_map.lane_map_rows[[lane_pos[c] for c in outside]] if outside else np.zeros(0, np.int64)
    if (red_rows < 0).any():
        missing = outside[int(np.flatnonzero(red_rows < 0)[0])]
        raise _fail(scene, "traffic_lights", f"red connector {missing!r} has no polygon in the map")
    block_kinds, lane_kinds = lane_map.block_kinds[near.blocks], lane_map.lane_kinds[lanes]
    rows = [lane_map.block_map_rows[near.blocks[block_kinds == kind]] for kind in BLOCK_LAYERS]
    rows += [lane_map.lane_map_rows[lanes[lane_kinds == kind]] for kind in LANE_LAYERS]
    rows += [lane_map.area_map_rows[areas]]
    kept = np.concatenate(rows)
    polygons = index.polygons.subset(kept[kept >= 0])
    if outside:
        red = index.polygons.subset(red_rows)
        polygons = _concat(polygons, MapPolygons(red.tokens, str_array([RED_LIGHT_LAYER] * len(outside)),
                                                 red.polygons))  # fmt: skip
    return polygons, sub_lane_graph(index.lanes, lanes)


def _concat(a: MapPolygons, b: MapPolygons) -> MapPolygons:
    """``a`` followed by ``b``."""
    pa, pb = a.polygons, b.polygons
    return MapPolygons(
        np.concatenate([a.tokens, b.tokens]).astype(np.str_),
        np.concatenate([a.layers, b.layers]).astype(np.str_),
        Polygons(
            np.concatenate([pa.vertices, pb.vertices]),
            np.concatenate([pa.ring_offsets, pb.ring_offsets[1:] + pa.ring_offsets[-1]]).astype(np.int64),
            np.concatenate([pa.polygon_offsets, pb.polygon_offsets[1:] + pa.polygon_offsets[-1]]).astype(np.int64),
        ),
    )


def unprepared_scene(
    index: MapIndex, scene: LogScene, split: str, config: ClosedConfig = DEFAULT_CLOSED_CONFIG
) -> Scene:
    """The scene before PDM-Closed: the log's parts, the neighbourhood's map and lane graph, the raw route; the
    reference is the initial state (``prepare_all`` replaces it, the map's drivable part and the route)."""
    polygons, lanes = scene_map(index, scene, config)
    route = Route(scene.roadblock_ids.copy(), str_array([]), np.zeros((0, 3)))
    inputs = scene.scene_inputs(polygons, lanes, route, scene.initial, "human")
    provenance = Provenance(
        source=SOURCE, generator=IMPORTER, seed=None, tags=(),
        description=f"NavSim log {scene.log_name}, map {scene.map_location}",
    )  # fmt: skip
    return Scene(scene.identity(split), inputs, provenance)


# ---------------------------------------------------------------- one log


def _relinked(scenes: Sequence[Scene]) -> list[Scene]:
    """``previous_token`` by NavSim's one-stage pairing among the scenes that were built (a scene whose previous
    frame was bad is left unpaired, as NavSim, which has no row for it, leaves it)."""
    pairs = adjacent_frames(
        [s.token for s in scenes], [s.identity.log_name for s in scenes], [s.identity.timestamp_us for s in scenes]
    )
    return [
        dataclasses.replace(s, identity=dataclasses.replace(s.identity, previous_token=pairs[s.token].previous
                                                            if s.token in pairs else None))
        for s in scenes
    ]  # fmt: skip


def _as_log_error(scene: LogScene, error: ValueError) -> LogError:
    """A problem of one scene as a LogError naming its log, token and field."""
    if isinstance(error, LogError):
        return error
    if isinstance(error, InputError):
        problem = str(error).split(f"{error.field_name}: ", 1)[-1]
        return _fail(scene, error.field_name, problem)
    return _fail(scene, "map", str(error))


def _prepare_one(scene: Scene, log_scene: LogScene, config: ClosedConfig) -> Scene | LogError:
    try:
        return next(prepare_all([scene], config, batch_size=1))
    except ValueError as exc:
        return _as_log_error(log_scene, exc)


def build_log(
    path: str | Path,
    maps: MapIndexes,
    split: str = "test",
    skip_bad: bool = False,
    config: ClosedConfig = DEFAULT_CLOSED_CONFIG,
    tokens: Collection[str] | None = None,
    limit: int | None = None,
) -> list[Scene | BadScene]:
    """Every scene of the log at ``path``, built from it and its map (module docstring), in log order with their
    EC links. The first problem raises ``LogError``; with ``skip_bad`` a bad log is one ``BadScene`` (token None
    unless the problem is a scene's) and a bad scene takes its place as one. ``tokens`` / ``limit``: only the
    windows NavSim's scene filter keeps (``selected_windows``); EC links are among the scenes built, as NavSim
    pairs only the frames it cached."""
    path = Path(path)
    try:
        log = read_log(path)
        if log.log_name != path.stem:
            raise LogError(path.stem, "log_name", f"the frames name log {log.log_name!r}, the file is {path.name}",
                           str(log.tokens[0]))  # fmt: skip
        cut = cut_scenes(log)
        cut = [cut[k] for k in selected_windows([s.token for s in cut], tokens, limit)]
        if not cut:
            return []
        try:
            index = maps.get(log.map_location)
        except MapError as exc:
            raise LogError(log.log_name, "map_location", str(exc), cut[0].token) from None
        except ValueError as exc:  # a map file the reader opens but cannot index (a lane without baseline ...)
            raise LogError(log.log_name, "map", f"map {log.map_location}: {exc}", cut[0].token) from None
    except LogError as exc:
        if not skip_bad:
            raise
        return [BadScene.from_error(path, exc)]
    items: list[Scene | LogError] = []
    for log_scene in cut:
        try:
            items.append(unprepared_scene(index, log_scene, split, config))
        except ValueError as exc:
            items.append(_as_log_error(log_scene, exc))
    ready = [item for item in items if isinstance(item, Scene)]
    try:
        prepared = iter(list(prepare_all(ready, config)))
    except ValueError:  # one of them PDM-Closed refuses: prepare them one by one to tell which
        by_token = {s.token: s for s in cut}
        prepared = iter([_prepare_one(s, by_token[s.token], config) for s in ready])
    results = [next(prepared) if isinstance(item, Scene) else item for item in items]
    errors = [item for item in results if isinstance(item, LogError)]
    if errors and not skip_bad:
        raise errors[0]
    linked = iter(_relinked([item for item in results if isinstance(item, Scene)]))
    return [next(linked) if isinstance(item, Scene) else BadScene.from_error(path, item) for item in results]


# ---------------------------------------------------------------- units of work


@dataclass(frozen=True)
class LogUnitSettings:
    """What every unit of one import shares (sent to each worker once): the map root and version, the split,
    ``skip_bad``, the scene filter's tokens (None: every window)."""

    maps_root: Path
    map_version: str
    split: str
    skip_bad: bool
    tokens: frozenset[str] | None = None


@dataclass(frozen=True)
class LogUnit:
    """One log to build (``written``: the tokens of it an interrupted run wrote, dropped by the caller), or with
    ``check`` a log before the resume point, read again for the report lines of its bad scenes. ``limit``: only
    the first ``limit`` windows the token filter keeps (what ``max_scenes`` leaves for this log; None: all)."""

    path: Path
    written: tuple[str, ...] = ()
    check: bool = False
    limit: int | None = None


def window_tokens(
    path: Path, tokens: Collection[str] | None = None, limit: int | None = None
) -> list[str] | None:
    """The tokens of the scenes the log cuts and the filter keeps (its windows only: no scene, map or plan), or
    None when it cannot be read."""
    try:
        log = read_log(path)
    except LogError:
        return None
    cut = [str(log.tokens[start + NUM_HISTORY_FRAMES - 1]) for start in scene_windows(log)]
    return [cut[k] for k in selected_windows(cut, tokens, limit)]


def build_unit(unit: LogUnit, settings: LogUnitSettings) -> list[Scene | BadScene]:
    """Run one ``LogUnit`` (in a worker: the log and its map are read there, the map once per process). A checked
    log whose scenes are not the ones written before and reported bad then raises ``LogError``: it changed."""
    maps = process_maps(settings.maps_root, settings.map_version)
    if not unit.check:
        return build_log(unit.path, maps, settings.split, settings.skip_bad, tokens=settings.tokens, limit=unit.limit)
    if window_tokens(unit.path, settings.tokens, unit.limit) == list(unit.written):
        return []
    items = build_log(unit.path, maps, settings.split, skip_bad=True, tokens=settings.tokens, limit=unit.limit)
    if [item.token for item in items if isinstance(item, Scene)] != list(unit.written):
        raise LogError(unit.path.stem, "log", "changed since the interrupted import (its scenes differ from the "
                       "written ones); use --overwrite instead of --resume")  # fmt: skip
    return [item for item in items if isinstance(item, BadScene)]


def map_identity(root: str | Path, map_version: str) -> dict[str, object]:
    """The maps' identity for a manifest, as nuPlan names maps: the version file's name and the version of each
    location it lists. ``MapError`` naming ``--maps`` when the version file is missing or unreadable."""
    index = Path(root) / f"{map_version}.json"
    if not index.is_file():
        raise MapError(f"--maps {root}: no {index.name} in it (not a nuPlan map root)")
    try:
        versions = NuPlanMaps(root, map_version).versions()
    except MapError as exc:
        raise MapError(f"--maps: {exc}") from None
    return {"map_version": map_version, "map_versions": dict(sorted(versions.items()))}
