"""Write scenes (and their scored candidates) to one MCAP file in the layout of ``layout.py``."""

from __future__ import annotations

import io
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from dreamerad_data.labels.schema import METRIC_COLUMNS
from dreamerad_data.mcap_io import layout
from dreamerad_data.mcap_io.messages import (
    agents_update,
    candidates_update,
    ego_update,
    frame_transform,
    lights_update,
    map_update,
    poses_in_frame,
    require_foxglove,
)
from dreamerad_data.render.candidates import CandidateScores, failing_frames
from dreamerad_data.render.geometry import ego_poses_over_horizon
from dreamerad_data.scene import Scene
from dreamerad_data.schema import SCENE_SCHEMA_VERSION, scenes_to_table
from eval.pdm.frames import ego_to_global
from eval.pdm.inputs import NUM_SCORING_FRAMES

#: JSON schema of a TOPIC_LABELS message (one per horizon).
LABEL_CURVE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "dreamerad.LabelCurve",
    "properties": {
        "token": {"type": "string"},
        "horizon_s": {"type": "number"},
        "source": {"type": "string"},
        "candidates": {"type": "integer"},
        **{f"best_{m}": {"type": "number"} for m in ("epdms",) + METRIC_COLUMNS},
        **{f"mean_{m}": {"type": "number"} for m in ("epdms",) + METRIC_COLUMNS},
    },
}


@dataclass(frozen=True)
class McapSummary:
    """What was written: the file, scenes, messages per topic."""

    out: Path
    scenes: int
    messages: dict[str, int]


def scene_row_bytes(scene: Scene) -> bytes:
    """The scene's one-row scene table (SCENE_SCHEMA) as an Arrow IPC stream."""
    table = scenes_to_table([scene])
    sink = io.BytesIO()
    with pa.ipc.new_stream(sink, table.schema) as stream:
        stream.write_table(table)
    return sink.getvalue()


def _metrics(scores: CandidateScores) -> tuple[np.ndarray, np.ndarray]:
    """[P, H, 9] values (epdms then METRIC_COLUMNS) and [P, H] first failing frame of any metric."""
    values = np.concatenate([scores.score[..., None], scores.sub_scores], axis=-1)
    fails = np.stack([failing_frames(scores, "epdms", float(h)) for h in scores.horizons_s], axis=-1)
    return values, fails


def _candidate_metadata(scores: CandidateScores) -> list[dict[str, str]]:
    values, fails = _metrics(scores)
    names = ("epdms",) + METRIC_COLUMNS
    out = []
    for p in range(values.shape[0]):
        meta = {"index": str(p), "source": scores.source}
        for h, horizon in enumerate(scores.horizons_s):
            for j, name in enumerate(names):
                meta[f"{name}@{horizon:g}s"] = f"{values[p, h, j]:.6g}"
            meta[f"fail_frame@{horizon:g}s"] = str(int(fails[p, h]))
        out.append(meta)
    return out


def label_curves(token: str, scores: CandidateScores) -> list[dict[str, Any]]:
    """One JSON-ready dict per horizon: best and mean of the score and of each sub-score over the candidates."""
    values, _ = _metrics(scores)
    names = ("epdms",) + METRIC_COLUMNS
    curves = []
    for h, horizon in enumerate(scores.horizons_s):
        row: dict[str, Any] = {"token": token, "horizon_s": float(horizon), "source": scores.source,
                               "candidates": int(values.shape[0])}
        for j, name in enumerate(names):
            row[f"best_{name}"] = float(np.nanmax(values[:, h, j]))
            row[f"mean_{name}"] = float(np.nanmean(values[:, h, j]))
        curves.append(row)
    return curves


class _Channels:
    """Lazily registered schemas and channels of one mcap Writer; counts messages per topic."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.ids: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def _write(self, topic: str, channel_id: int, data: bytes, time_ns: int) -> None:
        self.writer.add_message(channel_id=channel_id, log_time=time_ns, publish_time=time_ns, data=data,
                                sequence=self.counts.get(topic, 0))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def protobuf(self, topic: str, message: Any, time_ns: int) -> None:
        from mcap_protobuf.schema import register_schema

        if topic not in self.ids:
            name = type(message).DESCRIPTOR.full_name
            if name not in self.schemas:
                self.schemas[name] = register_schema(self.writer, type(message))
            schema_id = self.schemas[name]
            self.ids[topic] = self.writer.register_channel(topic=topic, message_encoding="protobuf",
                                                           schema_id=schema_id)
        self._write(topic, self.ids[topic], message.SerializeToString(), time_ns)

    def scene_row(self, data: bytes, time_ns: int) -> None:
        topic = layout.TOPIC_SCENE
        if topic not in self.ids:
            self.ids[topic] = self.writer.register_channel(
                topic=topic, message_encoding=layout.SCENE_MESSAGE_ENCODING, schema_id=0,
                metadata={"scene_schema_version": str(SCENE_SCHEMA_VERSION),
                          "layout_version": str(layout.LAYOUT_VERSION)},
            )
        self._write(topic, self.ids[topic], data, time_ns)

    def json(self, topic: str, payload: dict[str, Any], time_ns: int) -> None:
        if topic not in self.ids:
            schema_id = self.writer.register_schema(name=LABEL_CURVE_SCHEMA["title"], encoding="jsonschema",
                                                    data=json.dumps(LABEL_CURVE_SCHEMA).encode())
            self.ids[topic] = self.writer.register_channel(topic=topic, message_encoding="json",
                                                           schema_id=schema_id)
        self._write(topic, self.ids[topic], json.dumps(payload).encode(), time_ns)


def _write_scene(channels: _Channels, scene: Scene, scores: CandidateScores | None, start_ns: int) -> None:
    """All messages of one scene from ``start_ns`` on, in time order."""
    inputs = scene.inputs
    origin = inputs.initial_state[:3]
    channels.scene_row(scene_row_bytes(scene), start_ns)
    channels.protobuf(layout.TOPIC_MAP, map_update(inputs, start_ns), start_ns)
    human = ego_to_global(origin, inputs.human_future)
    channels.protobuf(layout.TOPIC_HUMAN, poses_in_frame(np.vstack([origin, human]), start_ns), start_ns)
    curves_at: dict[int, dict[str, Any]] = {}
    if scores is not None and scores.poses.shape[0]:
        paths = np.concatenate([np.broadcast_to(origin, (scores.poses.shape[0], 1, 3)),
                                ego_to_global(origin, scores.poses)], axis=1)
        values = scores.score[:, -1]
        channels.protobuf(layout.TOPIC_CANDIDATES,
                          candidates_update(paths, values, _candidate_metadata(scores), start_ns), start_ns)
        for p in np.argsort(np.nan_to_num(values, nan=-1.0), kind="stable"):
            channels.protobuf(layout.TOPIC_CANDIDATE_POSES, poses_in_frame(paths[p], start_ns), start_ns)
        for curve in label_curves(scene.token, scores):
            curves_at[round(curve["horizon_s"] * 1e9 / layout.FRAME_STEP_NS)] = curve
    ego_track = ego_poses_over_horizon(inputs)
    for frame in range(NUM_SCORING_FRAMES):
        t = start_ns + frame * layout.FRAME_STEP_NS
        channels.protobuf(layout.TOPIC_TF, frame_transform(ego_track[frame], t), t)
        channels.protobuf(layout.TOPIC_EGO, ego_update(inputs, t), t)
        channels.protobuf(layout.TOPIC_AGENTS, agents_update(inputs, frame, t), t)
        channels.protobuf(layout.TOPIC_TRAFFIC_LIGHTS, lights_update(inputs, frame, t), t)
        if frame in curves_at:
            channels.json(layout.TOPIC_LABELS, curves_at[frame], t)


def write_mcap(items: Iterable[tuple[Scene, CandidateScores | None]], out: str | Path) -> McapSummary:
    """Write (scene, candidates) pairs back to back (scene k at first timestamp + k x 5 s) -> summary. The file
    appears only when complete (written under ``<out>.tmp`` and renamed)."""
    require_foxglove()
    from mcap.writer import Writer

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".tmp")
    count = 0
    try:
        with open(partial, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library="dreamerad")
            channels = _Channels(writer)
            base_ns = None
            for scene, scores in items:
                if base_ns is None:
                    base_ns = int(scene.identity.timestamp_us) * 1000
                _write_scene(channels, scene, scores, base_ns + count * layout.SCENE_SPACING_NS)
                count += 1
            writer.add_metadata(layout.METADATA_NAME, {"layout_version": str(layout.LAYOUT_VERSION),
                                                       "scenes": str(count)})
            writer.finish()
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
    return McapSummary(path, count, dict(channels.counts))
