"""The scene table: one versioned Arrow schema, one row per scene, and the lossless Scene <-> Arrow conversion.

Ragged arrays are stored as Arrow lists; fixed-width rows (ego states, poses, vertices) as fixed-size lists of
float64, so global coordinates keep full precision. Field-by-field documentation: ``datasets.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa

from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    STATE_SIZE,
    AgentTracks,
    EgoStates,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    TrafficLights,
    VehicleParameters,
    str_array,
)

SCENE_SCHEMA_VERSION = 2

_F64 = pa.float64()
_I64 = pa.int64()
_STR = pa.string()


def _fsl(width: int) -> pa.DataType:
    return pa.list_(_F64, width)


_VEHICLE_TYPE = pa.struct(
    [
        ("width_m", _F64),
        ("front_length_m", _F64),
        ("rear_length_m", _F64),
        ("wheel_base_m", _F64),
        ("cog_position_from_rear_axle_m", _F64),
        ("height_m", _F64),
        ("vehicle_name", _STR),
    ]
)

#: The scene table schema (version in its metadata). Order of fields = order of columns in every shard.
SCENE_SCHEMA: pa.Schema = pa.schema(
    [
        # identity
        pa.field("token", _STR, nullable=False),
        pa.field("log_name", _STR, nullable=False),
        pa.field("timestamp_us", _I64, nullable=False),
        pa.field("split", _STR, nullable=False),
        pa.field("kind", _STR, nullable=False),
        pa.field("previous_token", _STR),
        pa.field("stage", pa.int8()),
        pa.field("parent_token", _STR),
        # provenance
        pa.field("source", _STR, nullable=False),
        pa.field("generator", _STR, nullable=False),
        pa.field("seed", _I64),
        pa.field("tags", pa.list_(_STR), nullable=False),
        pa.field("description", _STR, nullable=False),
        # ego
        pa.field("ego_initial_state", _fsl(STATE_SIZE), nullable=False),
        pa.field("ego_past_time_us", pa.list_(_I64), nullable=False),
        pa.field("ego_past_states", pa.list_(_fsl(STATE_SIZE)), nullable=False),
        pa.field("human_future", pa.list_(_fsl(3)), nullable=False),
        pa.field("reference_kind", _STR, nullable=False),
        pa.field("reference_time_us", pa.list_(_I64), nullable=False),
        pa.field("reference_states", pa.list_(_fsl(STATE_SIZE)), nullable=False),
        pa.field("vehicle", _VEHICLE_TYPE, nullable=False),
        # map polygons (ragged, input order)
        pa.field("map_tokens", pa.list_(_STR), nullable=False),
        pa.field("map_layers", pa.list_(_STR), nullable=False),
        pa.field("map_vertices", pa.list_(_fsl(2)), nullable=False),
        pa.field("map_ring_offsets", pa.list_(_I64), nullable=False),
        pa.field("map_polygon_offsets", pa.list_(_I64), nullable=False),
        # lane graph
        pa.field("lane_ids", pa.list_(_STR), nullable=False),
        pa.field("lane_kinds", pa.list_(_STR), nullable=False),
        pa.field("lane_roadblock_ids", pa.list_(_STR), nullable=False),
        pa.field("lane_speed_limit_mps", pa.list_(_F64), nullable=False),
        pa.field("lane_baseline_vertices", pa.list_(_fsl(3)), nullable=False),
        pa.field("lane_baseline_offsets", pa.list_(_I64), nullable=False),
        pa.field("lane_successors", pa.list_(pa.list_(_I64, 2)), nullable=False),
        pa.field("lane_has_traffic_light", pa.list_(pa.bool_()), nullable=False),
        pa.field("roadblock_ids", pa.list_(_STR), nullable=False),
        pa.field("roadblock_kinds", pa.list_(_STR), nullable=False),
        # route
        pa.field("route_roadblock_ids", pa.list_(_STR), nullable=False),
        pa.field("route_lane_ids", pa.list_(_STR), nullable=False),
        pa.field("route_centerline", pa.list_(_fsl(3)), nullable=False),
        # lanes whose red lights are obstacles (the uncorrected route); null = the route's lanes
        pa.field("route_red_light_lane_ids", pa.list_(_STR), nullable=True),
        # agents over the scoring frames and past detections: [A][T][8]
        pa.field("agent_tokens", pa.list_(_STR), nullable=False),
        pa.field("agent_types", pa.list_(_STR), nullable=False),
        pa.field("agent_time_us", pa.list_(_I64), nullable=False),
        pa.field("agent_states", pa.list_(pa.list_(_fsl(AGENT_STATE_SIZE))), nullable=False),
        pa.field("agent_valid", pa.list_(pa.list_(pa.bool_())), nullable=False),
        pa.field("past_agent_tokens", pa.list_(_STR), nullable=False),
        pa.field("past_agent_types", pa.list_(_STR), nullable=False),
        pa.field("past_agent_time_us", pa.list_(_I64), nullable=False),
        pa.field("past_agent_states", pa.list_(pa.list_(_fsl(AGENT_STATE_SIZE))), nullable=False),
        pa.field("past_agent_valid", pa.list_(pa.list_(pa.bool_())), nullable=False),
        # traffic lights [K][T]
        pa.field("traffic_light_ids", pa.list_(_STR), nullable=False),
        pa.field("traffic_light_time_us", pa.list_(_I64), nullable=False),
        pa.field("traffic_light_status", pa.list_(pa.list_(pa.int8())), nullable=False),
    ],
    metadata={"schema_version": str(SCENE_SCHEMA_VERSION), "table": "scenes"},
)


class SchemaError(ValueError):
    """A table does not match the scene schema."""


# ---------------------------------------------------------------- Scene -> Arrow


def _list_of_rows(arrays: Sequence[np.ndarray], width: int | None, value_type: pa.DataType) -> pa.Array:
    """Per-scene arrays ``[n_i, width]`` (or ``[n_i]``) -> one Arrow list column (list of fixed-size lists)."""
    lengths = np.array([a.shape[0] for a in arrays], dtype=np.int64)
    return _list_of_rows_from_lengths(arrays, lengths, width, value_type)


def _list_of_lists(arrays: Sequence[np.ndarray], width: int | None, value_type: pa.DataType) -> pa.Array:
    """Per-scene arrays ``[A_i, T_i, width]`` (or ``[A_i, T_i]``) -> Arrow list<list<...>>."""
    outer_lengths = np.array([a.shape[0] for a in arrays], dtype=np.int64)
    inner_lengths = np.concatenate(
        [np.full(a.shape[0], a.shape[1], dtype=np.int64) for a in arrays] + [np.zeros(0, dtype=np.int64)]
    )
    inner = _list_of_rows_from_lengths(arrays, inner_lengths, width, value_type)
    outer_offsets = pa.array(np.concatenate([[0], np.cumsum(outer_lengths)]).astype(np.int32), type=pa.int32())
    return pa.ListArray.from_arrays(outer_offsets, inner)


def _list_of_rows_from_lengths(
    arrays: Sequence[np.ndarray], lengths: np.ndarray, width: int | None, value_type: pa.DataType
) -> pa.Array:
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32), type=pa.int32())
    flat = np.concatenate([np.ascontiguousarray(a).reshape(-1) for a in arrays]) if arrays else np.zeros(0)
    values = pa.array(flat, type=value_type)
    if width is not None:
        values = pa.FixedSizeListArray.from_arrays(values, width)
    return pa.ListArray.from_arrays(offsets, values)


def _strings(values: Sequence[np.ndarray]) -> pa.Array:
    return pa.array([v.tolist() for v in values], type=pa.list_(_STR))


def scenes_to_table(scenes: Sequence[Scene]) -> pa.Table:
    """Scenes -> one Arrow table in ``SCENE_SCHEMA`` (one row per scene, cast, never inferred)."""
    ids = [s.identity for s in scenes]
    prov = [s.provenance for s in scenes]
    inp = [s.inputs for s in scenes]
    vehicle_rows = [
        {
            "width_m": i.vehicle.width_m,
            "front_length_m": i.vehicle.front_length_m,
            "rear_length_m": i.vehicle.rear_length_m,
            "wheel_base_m": i.vehicle.wheel_base_m,
            "cog_position_from_rear_axle_m": i.vehicle.cog_position_from_rear_axle_m,
            "height_m": i.vehicle.height_m,
            "vehicle_name": i.vehicle.vehicle_name,
        }
        for i in inp
    ]
    columns: dict[str, Any] = {
        "token": pa.array([x.token for x in ids], _STR),
        "log_name": pa.array([x.log_name for x in ids], _STR),
        "timestamp_us": pa.array([x.timestamp_us for x in ids], _I64),
        "split": pa.array([x.split for x in ids], _STR),
        "kind": pa.array([x.kind for x in ids], _STR),
        "previous_token": pa.array([x.previous_token for x in ids], _STR),
        "stage": pa.array([x.stage for x in ids], pa.int8()),
        "parent_token": pa.array([x.parent_token for x in ids], _STR),
        "source": pa.array([p.source for p in prov], _STR),
        "generator": pa.array([p.generator for p in prov], _STR),
        "seed": pa.array([p.seed for p in prov], _I64),
        "tags": pa.array([list(p.tags) for p in prov], pa.list_(_STR)),
        "description": pa.array([p.description for p in prov], _STR),
        "ego_initial_state": pa.FixedSizeListArray.from_arrays(
            pa.array(np.concatenate([i.initial.states.reshape(-1) for i in inp]) if inp else np.zeros(0), _F64),
            STATE_SIZE,
        ),
        "ego_past_time_us": _list_of_rows([i.past.time_us for i in inp], None, _I64),
        "ego_past_states": _list_of_rows([i.past.states for i in inp], STATE_SIZE, _F64),
        "human_future": _list_of_rows([i.human_future for i in inp], 3, _F64),
        "reference_kind": pa.array([i.reference_kind for i in inp], _STR),
        "reference_time_us": _list_of_rows([i.reference.time_us for i in inp], None, _I64),
        "reference_states": _list_of_rows([i.reference.states for i in inp], STATE_SIZE, _F64),
        "vehicle": pa.array(vehicle_rows, _VEHICLE_TYPE),
        "map_tokens": _strings([i.map.tokens for i in inp]),
        "map_layers": _strings([i.map.layers for i in inp]),
        "map_vertices": _list_of_rows([i.map.polygons.vertices for i in inp], 2, _F64),
        "map_ring_offsets": _list_of_rows([i.map.polygons.ring_offsets for i in inp], None, _I64),
        "map_polygon_offsets": _list_of_rows([i.map.polygons.polygon_offsets for i in inp], None, _I64),
        "lane_ids": _strings([i.lanes.lane_ids for i in inp]),
        "lane_kinds": _strings([i.lanes.kinds for i in inp]),
        "lane_roadblock_ids": _strings([i.lanes.roadblock_ids for i in inp]),
        "lane_speed_limit_mps": _list_of_rows([i.lanes.speed_limit_mps for i in inp], None, _F64),
        "lane_baseline_vertices": _list_of_rows([i.lanes.baseline_vertices for i in inp], 3, _F64),
        "lane_baseline_offsets": _list_of_rows([i.lanes.baseline_offsets for i in inp], None, _I64),
        "lane_successors": _list_of_rows([i.lanes.successors for i in inp], 2, _I64),
        "lane_has_traffic_light": _list_of_rows([i.lanes.has_traffic_light for i in inp], None, pa.bool_()),
        "roadblock_ids": _strings([i.lanes.roadblock_table_ids for i in inp]),
        "roadblock_kinds": _strings([i.lanes.roadblock_kinds for i in inp]),
        "route_roadblock_ids": _strings([i.route.roadblock_ids for i in inp]),
        "route_lane_ids": _strings([i.route.lane_ids for i in inp]),
        "route_centerline": _list_of_rows([i.route.centerline for i in inp], 3, _F64),
        "route_red_light_lane_ids": pa.array(
            [None if i.route.red_light_lane_ids is None else [str(v) for v in i.route.red_light_lane_ids] for i in inp],
            pa.list_(_STR),
        ),
    }
    for prefix, tracks in (("agent", [i.agents for i in inp]), ("past_agent", [i.past_agents for i in inp])):
        columns[f"{prefix}_tokens"] = _strings([t.tokens for t in tracks])
        columns[f"{prefix}_types"] = _strings([t.types for t in tracks])
        columns[f"{prefix}_time_us"] = _list_of_rows([t.time_us for t in tracks], None, _I64)
        columns[f"{prefix}_states"] = _list_of_lists([t.states for t in tracks], AGENT_STATE_SIZE, _F64)
        columns[f"{prefix}_valid"] = _list_of_lists([t.valid for t in tracks], None, pa.bool_())
    columns["traffic_light_ids"] = _strings([i.traffic_lights.lane_connector_ids for i in inp])
    columns["traffic_light_time_us"] = _list_of_rows([i.traffic_lights.time_us for i in inp], None, _I64)
    columns["traffic_light_status"] = _list_of_lists([i.traffic_lights.status for i in inp], None, pa.int8())
    arrays = [columns[f.name].cast(f.type) for f in SCENE_SCHEMA]
    return pa.Table.from_arrays(arrays, schema=SCENE_SCHEMA)


# ---------------------------------------------------------------- Arrow -> Scene


class _Column:
    """Flat numpy views of one list column, so each row is a slice (no per-element Python objects)."""

    def __init__(self, column: pa.ChunkedArray | pa.Array, width: int | None, dtype: Any, depth: int = 1) -> None:
        arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
        self.outer = arr.offsets.to_numpy()
        values = arr.flatten()
        self.inner: np.ndarray | None = None
        if depth == 2:
            self.inner = values.offsets.to_numpy()
            values = values.flatten()
        if width is not None:
            values = values.flatten()
        self.values = values.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
        self.width = width

    def row(self, r: int) -> np.ndarray:
        """Row ``r`` as [n, width] / [n] (depth 1) or [A, T, width] / [A, T] (depth 2)."""
        start, stop = int(self.outer[r]), int(self.outer[r + 1])
        w = self.width or 1
        if self.inner is None:
            out = self.values[start * w : stop * w].copy()
            return out.reshape(-1, w) if self.width is not None else out
        a = stop - start
        lo, hi = int(self.inner[start]), int(self.inner[stop])
        t = (hi - lo) // a if a else 0
        out = self.values[lo * w : hi * w].copy()
        return out.reshape(a, t, w) if self.width is not None else out.reshape(a, t)


def _str_rows(column: pa.ChunkedArray) -> list[np.ndarray]:
    return [str_array(v) for v in column.to_pylist()]


def check_table_schema(table: pa.Table, source: str) -> None:
    """Raise SchemaError naming ``source`` when the table's schema or version differs from SCENE_SCHEMA."""
    meta = table.schema.metadata or {}
    version = meta.get(b"schema_version", b"?").decode()
    if version != str(SCENE_SCHEMA_VERSION):
        raise SchemaError(f"{source}: scene schema version {version}, this toolkit reads version {SCENE_SCHEMA_VERSION}")
    if not table.schema.equals(SCENE_SCHEMA, check_metadata=False):
        missing = [f.name for f in SCENE_SCHEMA if f.name not in table.schema.names]
        detail = f"missing column {missing[0]!r}" if missing else "column types differ from the scene schema"
        raise SchemaError(f"{source}: {detail}")


def _agent_tracks(
    columns: tuple[_Column, _Column, _Column], strs: dict[str, list[Any]], prefix: str, r: int
) -> AgentTracks:
    """Row ``r``'s AgentTracks from its (time, states, valid) columns and token/type strings."""
    time_col, state_col, valid_col = columns
    times = time_col.row(r)
    a = len(strs[f"{prefix}_tokens"][r])
    return AgentTracks(
        tokens=strs[f"{prefix}_tokens"][r],
        types=strs[f"{prefix}_types"][r],
        time_us=times,
        states=state_col.row(r).reshape(a, times.shape[0], AGENT_STATE_SIZE),
        valid=valid_col.row(r).reshape(a, times.shape[0]),
    )


def table_to_scenes(table: pa.Table, source: str = "table") -> list[Scene]:
    """Arrow table in SCENE_SCHEMA -> Scenes (exact inverse of ``scenes_to_table``)."""
    check_table_schema(table, source)
    n = table.num_rows
    col = table.column
    f64, i64 = np.float64, np.int64
    past_states = _Column(col("ego_past_states"), STATE_SIZE, f64)
    past_time = _Column(col("ego_past_time_us"), None, i64)
    human = _Column(col("human_future"), 3, f64)
    ref_states = _Column(col("reference_states"), STATE_SIZE, f64)
    ref_time = _Column(col("reference_time_us"), None, i64)
    map_vertices = _Column(col("map_vertices"), 2, f64)
    map_rings = _Column(col("map_ring_offsets"), None, i64)
    map_polys = _Column(col("map_polygon_offsets"), None, i64)
    speed = _Column(col("lane_speed_limit_mps"), None, f64)
    baseline = _Column(col("lane_baseline_vertices"), 3, f64)
    baseline_off = _Column(col("lane_baseline_offsets"), None, i64)
    succ = _Column(col("lane_successors"), 2, i64)
    lit = _Column(col("lane_has_traffic_light"), None, bool)
    centerline = _Column(col("route_centerline"), 3, f64)
    tl_time = _Column(col("traffic_light_time_us"), None, i64)
    tl_status = _Column(col("traffic_light_status"), None, np.int8, depth=2)
    strs = {
        name: _str_rows(col(name))
        for name in (
            "map_tokens", "map_layers", "lane_ids", "lane_kinds", "lane_roadblock_ids", "roadblock_ids",
            "roadblock_kinds", "route_roadblock_ids", "route_lane_ids", "agent_tokens", "agent_types",
            "past_agent_tokens", "past_agent_types", "traffic_light_ids",
        )
    }
    red_light_lanes = col("route_red_light_lane_ids").to_pylist()
    tracks = {
        prefix: (
            _Column(col(f"{prefix}_time_us"), None, i64),
            _Column(col(f"{prefix}_states"), AGENT_STATE_SIZE, f64, depth=2),
            _Column(col(f"{prefix}_valid"), None, bool, depth=2),
        )
        for prefix in ("agent", "past_agent")
    }
    initial = col("ego_initial_state").combine_chunks().flatten().to_numpy().reshape(n, STATE_SIZE)
    scalars = {name: col(name).to_pylist() for name in (
        "token", "log_name", "timestamp_us", "split", "kind", "previous_token", "stage", "parent_token", "source",
        "generator", "seed", "tags", "description", "reference_kind", "vehicle",
    )}
    scenes: list[Scene] = []
    for r in range(n):
        token = scalars["token"][r]

        tl_times = tl_time.row(r)
        vehicle = scalars["vehicle"][r]
        inputs = SceneInputs(
            token=token,
            initial=EgoStates(np.array([scalars["timestamp_us"][r]], dtype=i64), initial[r : r + 1].copy()),
            past=EgoStates(past_time.row(r), past_states.row(r)),
            human_future=human.row(r),
            reference=EgoStates(ref_time.row(r), ref_states.row(r)),
            reference_kind=scalars["reference_kind"][r],
            map=MapPolygons(
                tokens=strs["map_tokens"][r],
                layers=strs["map_layers"][r],
                polygons=Polygons(map_vertices.row(r), map_rings.row(r), map_polys.row(r)),
            ),
            lanes=LaneGraph(
                lane_ids=strs["lane_ids"][r],
                kinds=strs["lane_kinds"][r],
                roadblock_ids=strs["lane_roadblock_ids"][r],
                speed_limit_mps=speed.row(r),
                baseline_vertices=baseline.row(r),
                baseline_offsets=baseline_off.row(r),
                successors=succ.row(r),
                has_traffic_light=lit.row(r),
                roadblock_table_ids=strs["roadblock_ids"][r],
                roadblock_kinds=strs["roadblock_kinds"][r],
            ),
            route=Route(
                strs["route_roadblock_ids"][r], strs["route_lane_ids"][r], centerline.row(r),
                None if red_light_lanes[r] is None else str_array(red_light_lanes[r]),
            ),
            agents=_agent_tracks(tracks["agent"], strs, "agent", r),
            past_agents=_agent_tracks(tracks["past_agent"], strs, "past_agent", r),
            traffic_lights=TrafficLights(
                strs["traffic_light_ids"][r], tl_times, tl_status.row(r).reshape(-1, tl_times.shape[0])
            ),
            vehicle=VehicleParameters(**vehicle),
        )
        identity = SceneIdentity(
            token=token,
            log_name=scalars["log_name"][r],
            timestamp_us=scalars["timestamp_us"][r],
            split=scalars["split"][r],
            kind=scalars["kind"][r],
            previous_token=scalars["previous_token"][r],
            stage=scalars["stage"][r],
            parent_token=scalars["parent_token"][r],
        )
        provenance = Provenance(
            source=scalars["source"][r],
            generator=scalars["generator"][r],
            seed=scalars["seed"][r],
            tags=tuple(scalars["tags"][r]),
            description=scalars["description"][r],
        )
        scenes.append(Scene(identity=identity, inputs=inputs, provenance=provenance))
    return scenes
