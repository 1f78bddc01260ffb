"""Parquet shards with a manifest: rolling writer (temporary name, then rename), verifying reader, resume.

Layout of a shard directory::

    manifest.json            kind, schema version, config, seed, versions, shards (file, rows, sha256), total rows
    part-00000.parquet       complete shards only; a shard enters the manifest once fully written and renamed
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Generic, TypeVar

import pyarrow as pa
import pyarrow.parquet as pq

from eval.pdm.versions import library_versions, toolkit_version

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT_VERSION = 1
_COMPRESSION = "zstd"
_TMP_SUFFIX = ".tmp"
#: Rows per Parquet row group: the writer holds at most this many rows in memory.
DEFAULT_ROW_GROUP_SIZE = 64

Row = TypeVar("Row")


class ShardError(ValueError):
    """A shard directory, manifest or shard file is missing, corrupt or inconsistent (message names the file)."""


@dataclass(frozen=True)
class ShardEntry:
    """One complete shard: file name (relative to the directory), row count, sha256 of the file bytes."""

    file: str
    rows: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    """What a shard directory holds and what made it."""

    kind: str
    schema_version: int
    config: dict[str, Any]
    shards: tuple[ShardEntry, ...] = field(default_factory=tuple)
    toolkit_version: str = field(default_factory=toolkit_version)
    library_versions: dict[str, str] = field(default_factory=library_versions)
    complete: bool = False

    @property
    def total_rows(self) -> int:
        """Rows over all listed shards."""
        return sum(s.rows for s in self.shards)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (stable key order)."""
        return {
            "format_version": MANIFEST_FORMAT_VERSION,
            "kind": self.kind,
            "schema_version": self.schema_version,
            "complete": self.complete,
            "total_rows": self.total_rows,
            "toolkit_version": self.toolkit_version,
            "library_versions": self.library_versions,
            "config": self.config,
            "shards": [{"file": s.file, "rows": s.rows, "sha256": s.sha256} for s in self.shards],
        }

    @staticmethod
    def from_json(data: dict[str, Any], source: str) -> "Manifest":
        """Parse a manifest dict; ShardError naming ``source`` when a field is missing or wrong."""
        try:
            shards = tuple(ShardEntry(str(s["file"]), int(s["rows"]), str(s["sha256"])) for s in data["shards"])
            manifest = Manifest(
                kind=str(data["kind"]),
                schema_version=int(data["schema_version"]),
                config=dict(data["config"]),
                shards=shards,
                toolkit_version=str(data["toolkit_version"]),
                library_versions=dict(data["library_versions"]),
                complete=bool(data.get("complete", False)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ShardError(f"{source}: malformed manifest ({type(exc).__name__}: {exc})") from None
        if int(data.get("total_rows", manifest.total_rows)) != manifest.total_rows:
            raise ShardError(f"{source}: total_rows {data['total_rows']} != sum of shard rows {manifest.total_rows}")
        return manifest


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + _TMP_SUFFIX)
    with open(tmp, "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=2, sort_keys=False)
        handle.write("\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_manifest(directory: str | Path) -> Manifest:
    """Load ``directory/manifest.json``; ShardError naming the file when absent or unreadable."""
    path = Path(directory) / MANIFEST_NAME
    if not Path(directory).is_dir():
        raise ShardError(f"{directory}: no such directory")
    if not path.is_file():
        raise ShardError(f"{path}: manifest not found (not a shard directory?)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ShardError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict):
        raise ShardError(f"{path}: manifest is not a JSON object")
    return Manifest.from_json(data, str(path))


def prepare_output_directory(directory: str | Path, *, resume: bool, overwrite: bool) -> Path:
    """Create ``directory``; refuse an existing non-empty one unless ``resume`` or ``overwrite`` (which empties it)."""
    path = Path(directory)
    if resume and overwrite:
        raise ShardError(f"{path}: --resume and --overwrite exclude each other")
    if path.exists() and any(path.iterdir()):
        if overwrite:
            shutil.rmtree(path)
        elif not resume:
            raise ShardError(f"{path}: output directory exists and is not empty (use --resume or --overwrite)")
    path.mkdir(parents=True, exist_ok=True)
    return path


class ShardWriter(Generic[Row]):
    """Context manager that buffers rows and writes complete Parquet shards of ``shard_size`` rows.

    Rows stream into the open shard ``part-NNNNN.parquet.tmp`` one row group at a time (memory stays at one row
    group); a full shard is closed, fsynced, renamed, hashed and only then listed in the manifest (itself replaced
    atomically). With ``resume=True`` the existing manifest's shards are kept (after
    checking their hashes), stray temporary files are removed, and ``rows_done`` says where to continue.
    On a clean exit the manifest is marked complete; on an exception the buffered partial shard is discarded.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        kind: str,
        schema: pa.Schema,
        to_table: Callable[[Sequence[Row]], pa.Table],
        config: dict[str, Any],
        shard_size: int,
        resume: bool = False,
        row_group_size: int = DEFAULT_ROW_GROUP_SIZE,
    ) -> None:
        if shard_size < 1:
            raise ShardError(f"{directory}: shard size must be >= 1, got {shard_size}")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.schema = schema
        self.to_table = to_table
        self.shard_size = shard_size
        self.row_group_size = min(row_group_size, shard_size)
        self._buffer: list[Row] = []
        self._shard_rows = 0
        self._parquet: pq.ParquetWriter | None = None
        self._tmp_path: Path | None = None
        schema_version = int((schema.metadata or {}).get(b"schema_version", b"0"))
        self.manifest = Manifest(kind=kind, schema_version=schema_version, config=config)
        if resume and (self.directory / MANIFEST_NAME).exists():
            existing = read_manifest(self.directory)
            self._check_resumable(existing, kind, schema_version, config)
            verify_shards(self.directory, existing)
            self.manifest = Manifest(kind=kind, schema_version=schema_version, config=config, shards=existing.shards)
        for stray in self.directory.glob(f"*{_TMP_SUFFIX}"):
            stray.unlink()
        self._remove_unlisted_shards()

    def _check_resumable(self, existing: Manifest, kind: str, schema_version: int, config: dict[str, Any]) -> None:
        source = self.directory / MANIFEST_NAME
        if existing.kind != kind:
            raise ShardError(f"{source}: holds {existing.kind!r} shards, not {kind!r}")
        if existing.schema_version != schema_version:
            raise ShardError(f"{source}: schema version {existing.schema_version} != {schema_version}")
        if existing.config != json.loads(json.dumps(config)):
            raise ShardError(f"{source}: --resume with a different configuration than the one that made it")

    def _remove_unlisted_shards(self) -> None:
        listed = {s.file for s in self.manifest.shards}
        for part in self.directory.glob("part-*.parquet"):
            if part.name not in listed:
                part.unlink()

    @property
    def rows_done(self) -> int:
        """Rows already in complete shards (the index to resume from)."""
        return self.manifest.total_rows

    def __enter__(self) -> "ShardWriter[Row]":
        _write_json_atomic(self.directory / MANIFEST_NAME, self.manifest.to_json())
        return self

    def write(self, row: Row) -> None:
        """Buffer one row; write a row group when the buffer is full, finish the shard at ``shard_size`` rows."""
        self._buffer.append(row)
        if len(self._buffer) >= self.row_group_size:
            self._write_row_group()
        if self._shard_rows >= self.shard_size:
            self._finish_shard()

    def _write_row_group(self) -> None:
        if not self._buffer:
            return
        table = self.to_table(self._buffer).cast(self.schema)
        if self._parquet is None:
            self._tmp_path = self.directory / f"part-{len(self.manifest.shards):05d}.parquet{_TMP_SUFFIX}"
            self._parquet = pq.ParquetWriter(self._tmp_path, self.schema, compression=_COMPRESSION)
        self._parquet.write_table(table)
        self._shard_rows += table.num_rows
        self._buffer = []
        del table
        pa.default_memory_pool().release_unused()  # keep RSS flat while streaming many row groups

    def _finish_shard(self) -> None:
        """Close the open shard, fsync, rename, hash, then list it in the manifest."""
        self._write_row_group()
        if self._parquet is None or self._tmp_path is None:
            return
        self._parquet.close()
        self._parquet = None
        tmp, self._tmp_path = self._tmp_path, None
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        final = tmp.with_name(tmp.name[: -len(_TMP_SUFFIX)])
        os.replace(tmp, final)
        entry = ShardEntry(file=final.name, rows=self._shard_rows, sha256=sha256_file(final))
        self._shard_rows = 0
        self.manifest = _replace_shards(self.manifest, self.manifest.shards + (entry,))
        _write_json_atomic(self.directory / MANIFEST_NAME, self.manifest.to_json())

    def flush(self) -> None:
        """Finish the current shard now, even if it holds fewer than ``shard_size`` rows (no-op when empty)."""
        self._finish_shard()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self._finish_shard()
            self.manifest = Manifest(
                kind=self.manifest.kind,
                schema_version=self.manifest.schema_version,
                config=self.manifest.config,
                shards=self.manifest.shards,
                complete=True,
            )
            _write_json_atomic(self.directory / MANIFEST_NAME, self.manifest.to_json())
        elif self._parquet is not None and self._tmp_path is not None:
            self._parquet.close()
            self._tmp_path.unlink(missing_ok=True)
        self._parquet = None
        self._buffer = []


def _replace_shards(manifest: Manifest, shards: tuple[ShardEntry, ...]) -> Manifest:
    return Manifest(
        kind=manifest.kind,
        schema_version=manifest.schema_version,
        config=manifest.config,
        shards=shards,
        toolkit_version=manifest.toolkit_version,
        library_versions=manifest.library_versions,
        complete=manifest.complete,
    )


def verify_shards(directory: str | Path, manifest: Manifest, *, check_hash: bool = True) -> None:
    """Every listed shard exists, hashes as recorded and has the recorded row count; no unlisted shard files."""
    directory = Path(directory)
    listed = {s.file for s in manifest.shards}
    for entry in manifest.shards:
        path = directory / entry.file
        if not path.is_file():
            raise ShardError(f"{path}: listed in the manifest but missing")
        if check_hash and sha256_file(path) != entry.sha256:
            raise ShardError(f"{path}: sha256 differs from the manifest (file changed or corrupt)")
        try:
            rows = pq.ParquetFile(path).metadata.num_rows
        except Exception as exc:  # pyarrow raises several types for corrupt files
            raise ShardError(f"{path}: not a readable Parquet file ({exc})") from None
        if rows != entry.rows:
            raise ShardError(f"{path}: {rows} rows, the manifest says {entry.rows}")
    extra = sorted(p.name for p in directory.glob("part-*.parquet") if p.name not in listed)
    if extra and manifest.complete:
        raise ShardError(f"{directory / extra[0]}: shard file not listed in the manifest")


def open_shards(directory: str | Path, *, kind: str, schema: pa.Schema, check_hash: bool = True) -> Manifest:
    """Read and verify a shard directory of ``kind`` in ``schema``'s version; returns its manifest."""
    manifest = read_manifest(directory)
    source = Path(directory) / MANIFEST_NAME
    if manifest.kind != kind:
        raise ShardError(f"{source}: holds {manifest.kind!r} shards, expected {kind!r}")
    want = int((schema.metadata or {}).get(b"schema_version", b"0"))
    if manifest.schema_version != want:
        raise ShardError(f"{source}: schema version {manifest.schema_version}, this toolkit reads version {want}")
    if not manifest.complete:
        raise ShardError(f"{source}: incomplete (an interrupted job; re-run it with --resume)")
    verify_shards(directory, manifest, check_hash=check_hash)
    return manifest


def read_shard(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """One shard file as a table; ShardError naming the file when its data cannot be read."""
    try:
        return pq.read_table(path, columns=list(columns) if columns else None)
    except Exception as exc:  # corrupt data pages surface as various pyarrow errors
        raise ShardError(f"{path}: cannot read Parquet data ({exc})") from None


def iter_tables(
    directory: str | Path, manifest: Manifest, columns: Sequence[str] | None = None
) -> Iterator[tuple[Path, pa.Table]]:
    """Yield (shard path, table) for each shard in manifest order."""
    for entry in manifest.shards:
        path = Path(directory) / entry.file
        yield path, read_shard(path, columns)
