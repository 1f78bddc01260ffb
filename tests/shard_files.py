"""Test helper: read and edit the manifest JSON of a shard directory (it lives in ``_manifest.parquet``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.shards import MANIFEST_METADATA_KEY, MANIFEST_NAME, read_manifest_json


def manifest_json(directory: str | Path) -> dict[str, Any]:
    """The manifest dict of a shard directory."""
    return read_manifest_json(directory)


def write_manifest_json(directory: str | Path, data: dict[str, Any]) -> None:
    """Replace the manifest of ``directory`` by ``data`` verbatim (a test tampering with it), keeping its schema."""
    path = Path(directory) / MANIFEST_NAME
    schema = pq.read_schema(path)
    metadata = dict(schema.metadata or {})
    metadata[MANIFEST_METADATA_KEY] = json.dumps(data).encode("utf-8")
    sink = pa.BufferOutputStream()
    pq.write_table(schema.with_metadata(metadata).empty_table(), sink)
    path.write_bytes(sink.getvalue().to_pybytes())


def json_of_manifest_bytes(raw: bytes) -> dict[str, Any]:
    """The manifest dict of ``_manifest.parquet`` bytes (e.g. read from an fsspec URL)."""
    return json.loads(pq.read_schema(pa.BufferReader(raw)).metadata[MANIFEST_METADATA_KEY])


def manifest_bytes_with_json(raw: bytes, data: dict[str, Any]) -> bytes:
    """``_manifest.parquet`` bytes ``raw`` with the manifest JSON replaced by ``data``."""
    schema = pq.read_schema(pa.BufferReader(raw))
    metadata = dict(schema.metadata or {})
    metadata[MANIFEST_METADATA_KEY] = json.dumps(data).encode("utf-8")
    sink = pa.BufferOutputStream()
    pq.write_table(schema.with_metadata(metadata).empty_table(), sink)
    return sink.getvalue().to_pybytes()
