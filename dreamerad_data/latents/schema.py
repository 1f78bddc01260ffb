"""The latent table: one row per (scene token, trajectory, frame) holding that frame's ``[L, C]`` latent tokens.

Frames are 2 Hz indices relative to the planning frame: -3..0 are the history (-1.5 s .. 0 s), 1..8 the future
(0.5 s .. 4.0 s). ``latent`` is a fixed-size list of ``L * C`` float16 values, row-major ``[L, C]``; L and C are
recorded in the manifest config (``latent_tokens``, ``latent_channels``), so one Arrow schema fits every encoder.
``action`` is the ego motion from this frame to the next one (dx [m], dy [m], dtheta [rad]) in this frame's ego
coordinates; it is zero at frame 8.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pyarrow as pa

LATENT_SCHEMA_VERSION = 1
LATENT_SHARD_KIND = "latents"
#: Frame indices every (token, trajectory) must hold: 4 history frames incl. t = 0, then 8 future frames.
FRAMES: tuple[int, ...] = tuple(range(-3, 9))
#: Number of history frames (incl. the planning frame 0).
HISTORY_FRAMES = 4
#: Seconds between frames (NavSim's 2 Hz).
FRAME_INTERVAL_S = 0.5
#: Length of the ``action`` vector: dx [m], dy [m], dtheta [rad].
ACTION_DIM = 3


def latent_schema(latent_size: int | None = None) -> pa.Schema:
    """Schema with ``latent`` as fixed_size_list<float16, latent_size> (``None``: the variable-length base form)."""
    latent_type = pa.list_(pa.float16()) if latent_size is None else pa.list_(pa.float16(), latent_size)
    return pa.schema(
        [
            pa.field("token", pa.string(), nullable=False),
            pa.field("trajectory_id", pa.int32(), nullable=False),
            pa.field("frame", pa.int8(), nullable=False),
            pa.field("action", pa.list_(pa.float32(), ACTION_DIM), nullable=False),
            pa.field("latent", latent_type, nullable=False),
        ],
        metadata={"schema_version": str(LATENT_SCHEMA_VERSION), "table": "latents"},
    )


#: The schema's identity (columns, version) for readers; writers use ``latent_schema(L * C)``.
LATENT_SCHEMA: pa.Schema = latent_schema()


@dataclass(frozen=True)
class LatentFrame:
    """One frame's latent: ``latent [L, C]`` (any float dtype, stored as float16), ``action [3]`` to the next frame;
    ``trajectory_id`` 0 is the logged human drive, others index alternative action sequences."""

    token: str
    trajectory_id: int
    frame: int
    action: npt.NDArray[np.floating]
    latent: npt.NDArray[np.floating]


def latents_to_table(rows: Sequence[LatentFrame], latent_size: int) -> pa.Table:
    """LatentFrames -> Arrow table in ``latent_schema(latent_size)``; ValueError naming the row of a wrong shape."""
    for row in rows:
        if row.latent.size != latent_size:
            raise ValueError(f"latent of {row.token!r} frame {row.frame}: {row.latent.size} values, expected {latent_size}")
        if row.frame not in FRAMES:
            raise ValueError(f"latent of {row.token!r}: frame {row.frame} outside {FRAMES[0]}..{FRAMES[-1]}")
    schema = latent_schema(latent_size)
    flat = np.concatenate([np.ravel(r.latent).astype(np.float16) for r in rows]) if rows else np.zeros(0, np.float16)
    actions = np.concatenate([np.ravel(r.action).astype(np.float32) for r in rows]) if rows else np.zeros(0, np.float32)
    arrays = [
        pa.array([r.token for r in rows], pa.string()),
        pa.array([r.trajectory_id for r in rows], pa.int32()),
        pa.array([r.frame for r in rows], pa.int8()),
        pa.FixedSizeListArray.from_arrays(pa.array(actions, pa.float32()), ACTION_DIM),
        pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float16()), latent_size),
    ]
    return pa.Table.from_arrays(arrays, schema=schema)
