"""The documented MCAP channel layout (``docs/mcap.md``): topic names, frames, encodings and the timeline."""

from __future__ import annotations

#: Version of this layout, written to the file's ``dreamerad`` metadata record and every scene channel.
LAYOUT_VERSION = 1
#: Name of the MCAP metadata record describing the file.
METADATA_NAME = "dreamerad"

#: Exact scene arrays: one message per scene, the Arrow IPC stream of its one-row scene table.
TOPIC_SCENE = "/dreamerad/scene"
#: Message encoding of TOPIC_SCENE (no schema record; the Arrow schema travels inside each message).
SCENE_MESSAGE_ENCODING = "arrow.ipc.stream"
#: Per-horizon label curves: JSON, one message per horizon at scene start + horizon.
TOPIC_LABELS = "/dreamerad/labels"

#: foxglove.SceneUpdate: map polygons and lane baselines, once per scene.
TOPIC_MAP = "/map"
#: foxglove.SceneUpdate: traffic-light status per lit connector, every frame.
TOPIC_TRAFFIC_LIGHTS = "/traffic_lights"
#: foxglove.SceneUpdate: agent boxes, every frame.
TOPIC_AGENTS = "/agents"
#: foxglove.SceneUpdate: the ego box (frame ``ego``), every frame.
TOPIC_EGO = "/ego"
#: foxglove.SceneUpdate: candidate paths coloured by score, per-candidate metrics as metadata, once per scene.
TOPIC_CANDIDATES = "/candidates"
#: foxglove.FrameTransform: ``map`` -> ``ego``, every frame.
TOPIC_TF = "/tf"
#: foxglove.PosesInFrame: the human future, once per scene.
TOPIC_HUMAN = "/trajectory/human"
#: foxglove.PosesInFrame: one message per candidate, once per scene (best candidate last).
TOPIC_CANDIDATE_POSES = "/trajectory/candidates"

#: Frames: ``map`` = the scene's global coordinates [m]; ``ego`` = rear axle, x forward, y left.
FRAME_MAP = "map"
FRAME_EGO = "ego"

#: Scene k of a file starts SCENE_SPACING_NS after scene k - 1 (4 s of frames, then a 1 s gap).
SCENE_SPACING_NS = 5_000_000_000
#: Frame step of the timeline [ns] (0.1 s, the scoring frames).
FRAME_STEP_NS = 100_000_000
