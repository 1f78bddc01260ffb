"""Import NavSim metric caches as Scenes, without nuplan / navsim and without running code from the pickles.

A cache folder holds ``metadata/*.csv`` (one absolute ``.../<log>/<type>/<token>/metric_cache.pkl`` path per line
after a header) and the ``metric_cache.pkl`` files (xz container of a pickle). Index entries are resolved by their
last four path components relative to the cache folder, so a cache can be read wherever it was copied to.
The field mapping MetricCache -> Scene is documented in ``docs/navsim_import.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import lzma
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np

from dreamerad_data.importers import navsim_objects as no
from dreamerad_data.importers import unpickle as up
from dreamerad_data.scene import SPLITS, Provenance, Scene, SceneIdentity
from eval.pdm.frame_pairs import adjacent_frames
from eval.pdm.inputs import (
    FRAME_INTERVAL_US,
    AgentTracks,
    EgoStates,
    InputError,
    IntArray,
    LaneGraph,
    MapPolygons,
    Route,
    SceneInputs,
    TrafficLights,
    TrafficLightStatus,
    str_array,
)

#: File name of one cached scene and the folder holding the index.
CACHE_FILE_NAME = "metric_cache.pkl"
METADATA_DIR = "metadata"
#: Magic bytes of an .xz container.
XZ_MAGIC = b"\xfd7zXZ\x00"
#: Past detection frames of a cache, if their objects carry no common timestamp: 0.5 s apart, ending 0.5 s before t0.
PAST_DETECTION_STEP_US = 500_000
#: What non-red frames of a red-light connector are set to: the cache only says "not red" (see the docs).
NOT_RED_STATUS = TrafficLightStatus.UNKNOWN
IMPORTER = "dreamerad_data.importers.navsim"
#: Provenance tag of a scene imported from a cache of NavSim scene type SYNTHETIC (never paired for EC).
SYNTHETIC_FRAME_TAG = "navsim_synthetic_frame"


class CacheError(ValueError):
    """A cache entry that cannot be imported; the message names the token (where known) and the file."""

    def __init__(self, problem: str, path: str | Path, token: str | None = None) -> None:
        where = f"token {token} ({path})" if token else str(path)
        super().__init__(f"{where}: {problem}")
        self.problem = problem
        self.path = Path(path)
        self.token = token


@dataclass(frozen=True)
class CacheEntry:
    """One indexed scene: token, log name, scenario type and the resolved path of its ``metric_cache.pkl``."""

    token: str
    log_name: str
    scenario_type: str
    path: Path


@dataclass(frozen=True)
class CacheIndex:
    """A cache folder's index: the CSVs read, the entries in index order, and cache files the index does not list."""

    root: Path
    index_files: tuple[Path, ...]
    entries: tuple[CacheEntry, ...]
    unlisted: tuple[Path, ...]


@dataclass(frozen=True)
class BadEntry:
    """A cache entry that was not imported and why (``token`` None when unknown)."""

    token: str | None
    path: Path
    reason: str

    @staticmethod
    def from_error(error: CacheError) -> BadEntry:
        """The report line of a CacheError."""
        return BadEntry(error.token, error.path, error.problem)


# ---------------------------------------------------------------- index


def _entry_from_line(root: Path, line: str, index_file: Path, line_number: int) -> CacheEntry:
    """An index path -> entry resolved under ``root`` by its last four components."""
    raw = line.strip()
    pure: PurePath = PureWindowsPath(raw) if "\\" in raw and "/" not in raw else PurePosixPath(raw)
    parts = pure.parts
    if len(parts) < 4 or not parts[-1].endswith(".pkl"):
        raise CacheError(
            f"line {line_number}: expected <log>/<type>/<token>/{CACHE_FILE_NAME}, got {raw!r}", index_file
        )
    log_name, scenario_type, token, file_name = parts[-4:]
    return CacheEntry(token, log_name, scenario_type, root / log_name / scenario_type / token / file_name)


def read_cache_index(cache_dir: str | Path) -> CacheIndex:
    """Read every ``metadata/*.csv`` (sorted; NavSim reads only the first, which is the same for one-node caches),
    skipping each header line, and list the cache files on disk that no index line names."""
    root = Path(cache_dir)
    metadata = root / METADATA_DIR
    if not metadata.is_dir():
        raise CacheError(f"no {METADATA_DIR}/ folder (not a NavSim metric cache)", root)
    index_files = tuple(sorted(p for p in metadata.iterdir() if ".csv" in p.name and p.is_file()))
    if not index_files:
        raise CacheError("no cache index (*.csv) in the metadata folder", metadata)
    entries: list[CacheEntry] = []
    seen: dict[str, Path] = {}
    for index_file in index_files:
        with open(index_file, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
        for number, row in enumerate(rows[1:], start=2):
            if not row or not row[0].strip():
                continue
            entry = _entry_from_line(root, row[0], index_file, number)
            if entry.token in seen:
                raise CacheError(f"token listed twice (also in {seen[entry.token]})", index_file, entry.token)
            seen[entry.token] = index_file
            entries.append(entry)
    listed = {e.path.resolve() for e in entries}
    on_disk = sorted(root.glob(f"*/*/*/{CACHE_FILE_NAME}"))
    unlisted = tuple(p for p in on_disk if p.resolve() not in listed)
    return CacheIndex(root, index_files, tuple(entries), unlisted)


# ---------------------------------------------------------------- loading


def read_pickle_bytes(path: Path, token: str | None = None) -> bytes:
    """The pickle inside a cache file: xz-decompressed (a raw pickle starting with PROTO is accepted as is)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CacheError("listed in the cache index but missing on disk", path, token) from None
    except OSError as exc:
        raise CacheError(f"cannot read: {exc}", path, token) from None
    if data.startswith(XZ_MAGIC):
        try:
            return lzma.decompress(data, format=lzma.FORMAT_XZ)
        except (lzma.LZMAError, EOFError) as exc:
            raise CacheError(f"truncated or corrupt xz stream: {exc}", path, token) from None
    if data[:1] == b"\x80":
        return data
    raise CacheError("neither an xz container nor a pickle", path, token)


def load_metric_cache(path: str | Path, token: str | None = None) -> Any:
    """Unpickle one ``metric_cache.pkl`` through the allow-list -> the MetricCache stand-in."""
    path = Path(path)
    data = read_pickle_bytes(path, token)
    try:
        cache = up.safe_loads(data)
    except up.UnsafePickleError as exc:
        raise CacheError(str(exc), path, token) from None
    # any failure of a malformed stream (pickle, numpy, shapely) is this file's problem
    except Exception as exc:  # noqa: BLE001
        raise CacheError(f"corrupt pickle: {type(exc).__name__}: {exc}", path, token) from None
    if not isinstance(cache, up.MetricCache):
        raise CacheError(f"top-level object is {type(cache).__name__}, not a NavSim MetricCache", path, token)
    return cache


# ---------------------------------------------------------------- conversion


def _frame_times(start_us: int, count: int) -> IntArray:
    return start_us + FRAME_INTERVAL_US * np.arange(count, dtype=np.int64)


def _observation_frames(observation: Any) -> list[Any]:
    no.expect(observation, up.PDMObservation, "observation")
    interval = no.number(observation.get("_sample_interval"), "observation.sample_interval")
    resolution = no.integer(observation.get("_observation_sample_res"), "observation.observation_sample_res")
    if abs(interval * 1e6 - FRAME_INTERVAL_US) > 1e-3 or resolution != 1:
        raise up.UnsafePickleError(
            f"observation: sampled every {interval} s at resolution {resolution}; only 0.1 s at resolution 1 "
            "(NavSim's metric caching) is supported"
        )
    return no.sequence(observation.get("_detections_tracks"), "observation.detections_tracks")


def _past_tracks(frames: list[Any], start_us: int) -> AgentTracks:
    """Past DetectionsTracks -> AgentTracks; frame times from the objects' common timestamp where they have one."""
    times = []
    for i, frame in enumerate(frames):
        stamps = {
            obj.get("_metadata").__dict__.get("timestamp_us")
            for obj in no.tracked_objects(frame, f"past_detections_tracks[{i}]")
            if isinstance(obj, (up.Agent, up.StaticObject))
            and isinstance(obj.get("_metadata"), up.SceneObjectMetadata)
        }
        fallback = start_us - PAST_DETECTION_STEP_US * (len(frames) - i)
        stamp = stamps.pop() if len(stamps) == 1 else None
        times.append(stamp if isinstance(stamp, int) and not isinstance(stamp, bool) else fallback)
    times_us = np.array(times, dtype=np.int64)
    if times_us.size and not (np.all(np.diff(times_us) > 0) and times_us[-1] < start_us):
        times_us = start_us - PAST_DETECTION_STEP_US * np.arange(len(frames), 0, -1, dtype=np.int64)
    return no.agent_tracks(frames, times_us, "past_detections_tracks")


def _map_polygons(drivable_map: Any) -> MapPolygons:
    no.expect(drivable_map, up.PDMDrivableMap, "drivable_area_map")
    tokens = [
        no.expect(t, str, "drivable_area_map.tokens[]")
        for t in no.sequence(drivable_map.get("tokens"), "drivable_area_map.tokens")
    ]
    layers = [
        no.enum_name(m, "SemanticMapLayer", "drivable_area_map.map_types[]")
        for m in no.sequence(drivable_map.get("map_types"), "drivable_area_map.map_types")
    ]
    geometries = list(drivable_map.get("geometries"))
    if not len(tokens) == len(layers) == len(geometries):
        raise up.UnsafePickleError(
            f"drivable_area_map: {len(tokens)} tokens, {len(layers)} map types, {len(geometries)} geometries"
        )
    return MapPolygons(
        str_array(tokens), str_array(layers), no.polygons(geometries, "drivable_area_map.geometries")
    )


def _red_light_tokens(observation: Any, frame_count: int) -> tuple[list[list[Any]], str]:
    """Per frame, the red-light tokens of the observation (``_occupancy_maps_tl``; caches without it: the
    ``red_light``-prefixed tokens of ``_occupancy_maps``), and the ``red_light_`` prefix."""
    prefix = f"{no.expect(observation.get('_red_light_token'), str, 'observation.red_light_token')}_"
    tl_frames = observation.__dict__.get("_occupancy_maps_tl")
    if tl_frames is not None:
        frames = no.sequence(tl_frames, "observation.occupancy_maps_tl")
        tokens = [
            no.sequence(
                f.get("tokens") if isinstance(f, up.PDMOccupancyMap) else no.sequence(f, "tl frame")[0],
                f"tl[{t}]",
            )
            for t, f in enumerate(frames)
        ]
        where = "observation.occupancy_maps_tl"
    else:
        maps = observation.__dict__.get("_occupancy_maps")
        frames = no.sequence(maps, "observation.occupancy_maps") if maps is not None else [None] * frame_count
        tokens = [
            [
                tok
                for tok in no.sequence(m.get("tokens"), f"occupancy_maps[{t}]")
                if str(tok).startswith(prefix)
            ]
            if isinstance(m, up.PDMOccupancyMap)
            else []
            for t, m in enumerate(frames)
        ]
        where = "observation.occupancy_maps"
    if len(tokens) != frame_count:
        raise up.UnsafePickleError(f"{where}: {len(tokens)} frames, detections have {frame_count}")
    for t, frame in enumerate(tokens):
        for light in frame:
            if not isinstance(light, str) or not light.startswith(prefix):
                raise up.UnsafePickleError(f"{where}[{t}]: red-light token {light!r} lacks {prefix!r}")
    return tokens, prefix


def _traffic_lights(
    observation: Any, times_us: IntArray, map_polygons: MapPolygons, path: Path, token: str
) -> TrafficLights:
    """Red-light occupancy entries ``red_light_<id>`` per frame -> RED in those frames, NOT_RED_STATUS elsewhere;
    connectors in order of first appearance. A red connector missing from the map's LANE_CONNECTORs is an error."""
    frames, prefix = _red_light_tokens(observation, times_us.shape[0])
    connectors = set(map_polygons.tokens[map_polygons.layers == "LANE_CONNECTOR"].tolist())
    ids: list[str] = []
    for frame in frames:
        for light in frame:
            cid = light[len(prefix) :]
            if cid not in connectors:
                raise CacheError(
                    f"red light {light!r}: no LANE_CONNECTOR {cid!r} in the drivable map", path, token
                )
            if cid not in ids:
                ids.append(cid)
    status = np.full((len(ids), times_us.shape[0]), int(NOT_RED_STATUS), dtype=np.int8)
    for t, frame in enumerate(frames):
        for light in frame:
            status[ids.index(light[len(prefix) :]), t] = int(TrafficLightStatus.RED)
    return TrafficLights(str_array(ids), times_us.copy(), status)


def _check_identity(cache: Any, entry: CacheEntry) -> None:
    stored = cache.__dict__.get("file_path")
    if isinstance(stored, PurePath) and len(stored.parts) >= 2 and stored.parts[-2] != entry.token:
        raise CacheError(f"the pickle was written for token {stored.parts[-2]!r}", entry.path, entry.token)
    log_name = no.expect(cache.get("log_name"), str, "log_name")
    if log_name != entry.log_name:
        raise CacheError(
            f"the pickle's log name {log_name!r} differs from its folder", entry.path, entry.token
        )


def metric_cache_to_scene(cache: Any, entry: CacheEntry, split: str = "test") -> Scene:
    """One unpickled MetricCache -> a validated Scene; CacheError naming the token and file on any problem."""
    try:
        _check_identity(cache, entry)
        scene = _convert(cache, entry, split)
        scene.validate()
    except (up.UnsafePickleError, InputError) as exc:
        raise CacheError(str(exc), entry.path, entry.token) from None
    except (ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
        if isinstance(exc, CacheError):
            raise
        raise CacheError(f"malformed cache: {type(exc).__name__}: {exc}", entry.path, entry.token) from None
    return scene


def _convert(cache: Any, entry: CacheEntry, split: str) -> Scene:
    start_us = no.time_us(cache.get("timepoint"), "timepoint")
    ego = cache.get("ego_state")
    ego_time, ego_row = no.ego_state(ego, "ego_state")
    if ego_time != start_us:
        raise up.UnsafePickleError(f"ego_state time {ego_time} differs from timepoint {start_us}")
    initial = EgoStates(np.array([ego_time], dtype=np.int64), ego_row[None, :])
    frames = _observation_frames(cache.get("observation"))
    times_us = _frame_times(start_us, len(frames))
    map_polygons = _map_polygons(cache.get("drivable_area_map"))
    centerline_path = no.expect(cache.get("centerline"), up.PDMPath, "centerline")
    centerline = [
        no.se2(s, f"centerline[{i}]")
        for i, s in enumerate(no.sequence(centerline_path.get("discrete_path"), "centerline"))
    ]
    route_ids = [
        no.expect(r, str, "route_lane_ids[]")
        for r in no.sequence(cache.get("route_lane_ids"), "route_lane_ids")
    ]
    inputs = SceneInputs(
        token=entry.token,
        initial=initial,
        past=no.interpolated_trajectory(cache.get("past_human_trajectory"), "past_human_trajectory"),
        human_future=no.poses(cache.get("human_trajectory"), "human_trajectory"),
        reference=no.interpolated_trajectory(cache.get("trajectory"), "trajectory"),
        reference_kind="navsim_metric_cache",
        map=map_polygons,
        lanes=LaneGraph.empty(),
        route=Route(
            roadblock_ids=np.zeros(0, dtype="<U1"),
            lane_ids=str_array(route_ids),
            centerline=np.array(centerline, dtype=np.float64).reshape(-1, 3),
        ),
        agents=no.agent_tracks(frames, times_us, "observation.detections_tracks"),
        past_agents=_past_tracks(
            no.sequence(cache.get("past_detections_tracks"), "past_detections_tracks"), start_us
        ),
        traffic_lights=_traffic_lights(
            cache.get("observation"), times_us, map_polygons, entry.path, entry.token
        ),
        vehicle=no.vehicle_parameters(ego, "ego_state"),
    )
    scene_type = no.enum_name(cache.get("scene_type"), "SceneFrameType", "scene_type")
    map_parameters = cache.__dict__.get("map_parameters")
    map_name = (
        map_parameters.__dict__.get("map_name", "?") if isinstance(map_parameters, up.MapParameters) else "?"
    )
    return Scene(
        identity=SceneIdentity(entry.token, entry.log_name, start_us, split, "navsim", previous_token=None),
        inputs=inputs,
        provenance=Provenance(
            source="navsim_cache",
            generator=IMPORTER,
            seed=None,
            tags=(SYNTHETIC_FRAME_TAG,) if scene_type == "SYNTHETIC" else (),
            description=f"NavSim metric cache, map {map_name}, scene type {scene_type}",
        ),
    )


# ---------------------------------------------------------------- whole caches


def import_entry(entry: CacheEntry, split: str = "test") -> Scene:
    """Load and convert one indexed cache file."""
    return metric_cache_to_scene(load_metric_cache(entry.path, entry.token), entry, split)


def link_previous_frames(scenes: Sequence[Scene]) -> list[Scene]:
    """``scenes`` with ``identity.previous_token`` set as NavSim's one-stage scoring pairs frames for EC
    (``eval.pdm.frame_pairs``): the previous ORIGINAL frame of the same log among ``scenes`` when it started less
    than 0.55 s earlier, else None. A frame whose predecessor is not among ``scenes`` (a missing or bad cache)
    is left unpaired, as NavSim leaves it."""
    original = [s for s in scenes if SYNTHETIC_FRAME_TAG not in s.provenance.tags]
    pairs = adjacent_frames(
        [s.token for s in original], [s.identity.log_name for s in original], [s.identity.timestamp_us for s in original]
    )
    linked = []
    for scene in scenes:
        pair = pairs.get(scene.token)
        previous = pair.previous if pair else None
        linked.append(dataclasses.replace(scene, identity=dataclasses.replace(scene.identity, previous_token=previous)))
    return linked


def log_groups(entries: Sequence[CacheEntry]) -> list[list[CacheEntry]]:
    """Index entries grouped by log: logs in order of first appearance, each log's entries in index order."""
    groups: dict[str, list[CacheEntry]] = {}
    for entry in entries:
        groups.setdefault(entry.log_name, []).append(entry)
    return list(groups.values())


def import_log(entries: Sequence[CacheEntry], split: str = "test", skip_bad: bool = False) -> list[Scene | BadEntry]:
    """The entries of one log as Scenes with their EC links (``link_previous_frames``), in index order; a bad entry
    raises CacheError, or with ``skip_bad`` takes its place as a BadEntry."""
    items: list[Scene | BadEntry] = []
    for entry in entries:
        try:
            items.append(import_entry(entry, split))
        except CacheError as exc:
            if not skip_bad:
                raise
            items.append(BadEntry.from_error(exc))
    linked = iter(link_previous_frames([item for item in items if isinstance(item, Scene)]))
    return [next(linked) if isinstance(item, Scene) else item for item in items]


@dataclass(frozen=True)
class ImportUnit:
    """One unit of work for a worker: a log's entries (``import_log``), or with ``recheck`` the entries an
    interrupted ``--skip-bad`` import did not write, read again for their report lines."""

    entries: tuple[CacheEntry, ...]
    split: str
    skip_bad: bool
    recheck: bool = False


def import_unit(unit: ImportUnit) -> list[Scene | BadEntry]:
    """Run one ``ImportUnit`` (in a worker: the cache files are read and unpickled there). A rechecked entry that
    imports now raises CacheError: the cache changed since the interrupted run."""
    if not unit.recheck:
        return import_log(unit.entries, unit.split, unit.skip_bad)
    bad: list[Scene | BadEntry] = []
    for entry in unit.entries:
        try:
            import_entry(entry, unit.split)
        except CacheError as exc:
            bad.append(BadEntry.from_error(exc))
        else:
            raise CacheError(CHANGED_SINCE_INTERRUPTED, entry.path, entry.token)
    return bad


#: The problem of an entry that an interrupted ``--skip-bad`` import skipped and that imports now.
CHANGED_SINCE_INTERRUPTED = (
    "bad in the interrupted import, readable now: the cache changed since (use --overwrite instead of --resume)"
)


@dataclass(frozen=True)
class ResumePoint:
    """Where an interrupted import continues. Log ``first_log`` (an index into ``log_groups``) is imported again
    whole, as its EC links need the whole log; its first ``entries_done`` entries were written or skipped as bad by
    the interrupted run. ``skipped`` are the entries of the logs before it that it did not write (bad entries of a
    ``--skip-bad`` run, to report again)."""

    first_log: int
    entries_done: int
    skipped: tuple[CacheEntry, ...]


def resume_point(groups: Sequence[Sequence[CacheEntry]], written_tokens: Sequence[str]) -> ResumePoint | None:
    """The ``ResumePoint`` of an import whose shards hold ``written_tokens`` (in row order), or None when they are
    not a sub-sequence of the index's entries in ``log_groups`` order (the shards were not written from it)."""
    if not written_tokens:
        return ResumePoint(0, 0, ())
    position, skipped = 0, []
    for number, entries in enumerate(groups):
        unmatched = []
        for done, entry in enumerate(entries, start=1):
            if entry.token == written_tokens[position]:
                position += 1
                if position == len(written_tokens):
                    return ResumePoint(number, done, tuple(skipped))
            else:
                unmatched.append(entry)
        skipped.extend(unmatched)
    return None


def iter_cache(
    cache_dir: str | Path, split: str = "test", skip_bad: bool = False
) -> Iterator[Scene | BadEntry]:
    """Yield a Scene per index entry, log by log (``log_groups``), then one BadEntry per unlisted file on disk.

    Without ``skip_bad`` the first problem raises CacheError (an unlisted file before anything is read); with it
    every problem is yielded as a BadEntry (never dropped silently). Unlisted files are never imported.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    index = read_cache_index(cache_dir)
    unlisted = [
        CacheError("cache file on disk is not listed in the cache index", path, path.parent.name)
        for path in index.unlisted
    ]
    if unlisted and not skip_bad:
        raise unlisted[0]
    for entries in log_groups(index.entries):
        yield from import_log(entries, split, skip_bad)
    for error in unlisted:
        yield BadEntry.from_error(error)


def import_cache(cache_dir: str | Path, split: str = "test") -> list[Scene]:
    """Every scene of a cache folder, log by log (CacheError on the first problem)."""
    return [item for item in iter_cache(cache_dir, split) if isinstance(item, Scene)]
