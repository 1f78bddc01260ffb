"""Read scenes back from an MCAP file in the layout of ``layout.py`` (the exact arrays of TOPIC_SCENE)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa

from dreamerad_data.mcap_io import layout
from dreamerad_data.scene import Scene
from dreamerad_data.schema import SCENE_SCHEMA_VERSION, check_table_schema, table_to_scenes


class McapLayoutError(ValueError):
    """An MCAP file that does not follow the documented layout (message names the file and the topic)."""


def scene_from_row_bytes(data: bytes, source: str) -> list[Scene]:
    """An Arrow IPC stream of scene-table rows -> Scenes (schema checked)."""
    try:
        table = pa.ipc.open_stream(pa.BufferReader(data)).read_all()
    except pa.ArrowInvalid as exc:
        raise McapLayoutError(f"{source}: not an Arrow IPC stream ({exc})") from None
    check_table_schema(table, source)
    return table_to_scenes(table, source)


def iter_mcap_scenes(path: str | Path) -> Iterator[Scene]:
    """Yield every scene of TOPIC_SCENE in log order; McapLayoutError when the file has none or a bad one."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise McapLayoutError(f"--file {path}: no such file")
    found = 0
    with open(path, "rb") as stream:
        try:
            reader = make_reader(stream)
            for _, channel, message in reader.iter_messages(topics=[layout.TOPIC_SCENE], log_time_order=True):
                where = f"{path}: {layout.TOPIC_SCENE} message {found}"
                if channel.message_encoding != layout.SCENE_MESSAGE_ENCODING:
                    raise McapLayoutError(f"{where}: message encoding {channel.message_encoding!r}, expected "
                                          f"{layout.SCENE_MESSAGE_ENCODING!r}")
                version = channel.metadata.get("scene_schema_version", str(SCENE_SCHEMA_VERSION))
                if version != str(SCENE_SCHEMA_VERSION):
                    raise McapLayoutError(f"{where}: scene schema version {version}, this toolkit reads "
                                          f"{SCENE_SCHEMA_VERSION}")
                for scene in scene_from_row_bytes(message.data, where):
                    found += 1
                    yield scene
        except McapError as exc:
            raise McapLayoutError(f"{path}: not a readable MCAP file ({exc})") from None
    if found == 0:
        raise McapLayoutError(f"{path}: no scene messages on {layout.TOPIC_SCENE} (see docs/mcap.md)")
