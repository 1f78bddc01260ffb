"""Parquet shards with a manifest: owned output directories, rolling writer, verifying reader, resume.

Layout of a shard directory (manifest format 2); at rest it holds only Parquet files, so pandas, pyarrow
datasets, polars and DuckDB open it as it is::

    _manifest.parquet        zero rows in the data schema; key-value metadata ``dreamerad_manifest`` holds the
                             manifest JSON: kind, schema version, config, seed, versions, shards (file, rows,
                             sha256), pending shard, total rows, complete
    part-00000.parquet       a shard gets its final name only after the manifest lists it as pending (name, rows,
                             sha256); it is listed as a shard once renamed
<out>.lock                   beside the directory while a writer runs (``dreamerad_data.output_lock``)

Directories of manifest format 1 (``manifest.json`` among the shards) are still read.

A writer owns its output: it takes the lock before anything else, refuses an ``--out`` that equals, contains or
lies inside one of its inputs, and deletes only what it can prove it wrote — the files its manifest lists, the
pending shard when its hash matches, and its own temporary files. Anything else in the directory (a foreign file, a
sub-directory, a manifest of another kind) is refused before anything is touched.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Generic, TypeVar

import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.output_lock import OutputLock, OutputLocked
from dreamerad_data.storage import is_url, local_path, url_fs
from eval.pdm.versions import library_versions, toolkit_version

MANIFEST_NAME = "_manifest.parquet"
#: The manifest of format-1 directories (read, and replaced by the format-2 manifest when such a directory is
#: resumed or overwritten).
LEGACY_MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT_VERSION = 2
#: Key of the manifest JSON in the key-value metadata of ``_manifest.parquet``.
MANIFEST_METADATA_KEY = b"dreamerad_manifest"
#: Compression of every shard and manifest file.
SHARD_COMPRESSION = "zstd"
#: Suffix of a file being written (``part-00000.parquet.tmp``): its writer's own until renamed.
TMP_SUFFIX = ".tmp"
#: Shard file names a writer gives (``part-00000.parquet`` ...).
SHARD_NAME = re.compile(r"part-\d{5}\.parquet")


def shard_name(index: int) -> str:
    """File name of shard ``index``: ``part-00000.parquet``."""
    return f"part-{index:05d}.parquet"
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
    """What a shard directory holds and what made it; ``pending`` the shard being renamed into place (if any)."""

    kind: str
    schema_version: int
    config: dict[str, Any]
    shards: tuple[ShardEntry, ...] = field(default_factory=tuple)
    toolkit_version: str = field(default_factory=toolkit_version)
    library_versions: dict[str, str] = field(default_factory=library_versions)
    complete: bool = False
    pending: tuple[ShardEntry, ...] = field(default_factory=tuple)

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
            "shards": [_entry_json(s) for s in self.shards],
            "pending": [_entry_json(s) for s in self.pending],
        }

    @staticmethod
    def from_json(data: dict[str, Any], source: str) -> "Manifest":
        """Parse a manifest dict; ShardError naming ``source`` when a field is missing or wrong."""
        try:
            manifest = Manifest(
                kind=str(data["kind"]),
                schema_version=int(data["schema_version"]),
                config=dict(data["config"]),
                shards=tuple(_entry(s) for s in data["shards"]),
                toolkit_version=str(data["toolkit_version"]),
                library_versions=dict(data["library_versions"]),
                complete=bool(data.get("complete", False)),
                pending=tuple(_entry(s) for s in data.get("pending", ())),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ShardError(f"{source}: malformed manifest ({type(exc).__name__}: {exc})") from None
        if int(data.get("total_rows", manifest.total_rows)) != manifest.total_rows:
            raise ShardError(f"{source}: total_rows {data['total_rows']} != sum of shard rows {manifest.total_rows}")
        return manifest


def _entry_json(entry: ShardEntry) -> dict[str, Any]:
    return {"file": entry.file, "rows": entry.rows, "sha256": entry.sha256}


def _entry(data: dict[str, Any]) -> ShardEntry:
    return ShardEntry(str(data["file"]), int(data["rows"]), str(data["sha256"]))


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_replace(tmp: Path, path: Path) -> None:
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def manifest_bytes(manifest: Manifest, schema: pa.Schema) -> bytes:
    """``_manifest.parquet`` of ``manifest``: zero rows of ``schema``, the manifest JSON in its metadata."""
    metadata = dict(schema.metadata or {})
    metadata[MANIFEST_METADATA_KEY] = json.dumps(manifest.to_json()).encode("utf-8")
    sink = pa.BufferOutputStream()
    pq.write_table(schema.with_metadata(metadata).empty_table(), sink, compression=SHARD_COMPRESSION)
    return sink.getvalue().to_pybytes()


def write_manifest(directory: Path, manifest: Manifest, schema: pa.Schema) -> None:
    """Replace ``directory/_manifest.parquet`` atomically (temporary name, fsync, rename); a format-1
    ``manifest.json`` the directory still holds is removed once the new manifest is in place."""
    path = directory / MANIFEST_NAME
    tmp = path.with_name(path.name + TMP_SUFFIX)
    tmp.write_bytes(manifest_bytes(manifest, schema))
    _fsync_replace(tmp, path)
    (directory / LEGACY_MANIFEST_NAME).unlink(missing_ok=True)


def manifest_json_from_parquet(source: Any, where: str) -> dict[str, Any]:
    """The manifest JSON of a ``_manifest.parquet`` (a path or a file object); ShardError naming ``where``."""
    try:
        metadata = pq.read_schema(source).metadata or {}
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise ShardError(f"{where}: unreadable manifest ({exc})") from None
    if MANIFEST_METADATA_KEY not in metadata:
        raise ShardError(f"{where}: no dreamerad manifest in its metadata (not a shard directory manifest)")
    try:
        data = json.loads(metadata[MANIFEST_METADATA_KEY].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ShardError(f"{where}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict):
        raise ShardError(f"{where}: manifest is not a JSON object")
    return data


def read_manifest_json(directory: str | Path) -> dict[str, Any]:
    """The raw manifest dict of a shard directory (format 2, else format 1); ShardError naming the file."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ShardError(f"{directory}: no such directory")
    path = directory / MANIFEST_NAME
    if path.is_file():
        return manifest_json_from_parquet(path, str(path))
    legacy = directory / LEGACY_MANIFEST_NAME
    if not legacy.is_file():
        raise ShardError(f"{path}: manifest not found (not a shard directory?)")
    try:
        data = json.loads(legacy.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ShardError(f"{legacy}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict):
        raise ShardError(f"{legacy}: manifest is not a JSON object")
    return data


def manifest_source(directory: str | Path) -> Path:
    """The manifest file a directory holds (``_manifest.parquet``, or a format-1 ``manifest.json``)."""
    directory = Path(directory)
    legacy = directory / LEGACY_MANIFEST_NAME
    return legacy if legacy.is_file() and not (directory / MANIFEST_NAME).is_file() else directory / MANIFEST_NAME


def read_manifest(directory: str | Path) -> Manifest:
    """Load a shard directory's manifest; ShardError naming the file when absent or unreadable."""
    return Manifest.from_json(read_manifest_json(directory), str(manifest_source(directory)))


# ---------------------------------------------------------------- owning an output


def check_outside_inputs(out: str | Path, inputs: Sequence[str | Path]) -> None:
    """Refuse an output that equals, contains or lies inside one of the command's ``inputs``."""
    target = local_path(out).resolve()
    for given in inputs:
        if is_url(given):  # another file system: it cannot overlap a local output
            continue
        source = local_path(given).resolve()
        if target == source or source.is_relative_to(target) or target.is_relative_to(source):
            relation = "is" if target == source else ("contains" if source.is_relative_to(target) else "lies inside")
            raise ShardError(f"{out}: the output {relation} the input {given}; choose another --out")


def is_temporary(name: str) -> bool:
    """A writer's own temporary file: a shard or manifest being written."""
    return name.endswith(TMP_SUFFIX) and (
        SHARD_NAME.fullmatch(name[: -len(TMP_SUFFIX)]) is not None
        or name[: -len(TMP_SUFFIX)] in (MANIFEST_NAME, LEGACY_MANIFEST_NAME)
    )


@dataclass(frozen=True)
class OwnedFiles:
    """What an existing shard directory holds that its writer wrote: its manifest, the listed shards, the pending
    shards whose hash matches, and temporary files."""

    manifest: Manifest
    manifests: tuple[Path, ...]
    shards: tuple[Path, ...]
    pending: tuple[Path, ...]
    temporary: tuple[Path, ...]


def owned_files(directory: Path, kind: str) -> OwnedFiles | None:
    """The files of ``directory`` its ``kind`` writer wrote, or None when it is absent or empty; ShardError naming
    the first foreign path (a file no manifest of ``kind`` accounts for, a sub-directory) or a manifest of another
    kind. Nothing is touched."""
    if not directory.exists():
        return None
    if not directory.is_dir():
        raise ShardError(f"{directory}: exists and is not a directory; choose another --out")
    entries = sorted(directory.iterdir())
    if not entries:
        return None
    manifests = tuple(p for p in (directory / MANIFEST_NAME, directory / LEGACY_MANIFEST_NAME) if p.is_file())
    if not manifests:
        raise ShardError(f"{entries[0]}: --out holds files no dreamerad manifest lists; choose another directory")
    manifest = read_manifest(directory)
    if manifest.kind != kind:
        raise ShardError(
            f"{manifest_source(directory)}: --out holds {manifest.kind!r} shards, not {kind!r}; choose another directory"
        )
    listed = {s.file for s in manifest.shards}
    pending = {s.file: s for s in manifest.pending}
    shards, pendings, temporary = [], [], []
    for path in entries:
        name = path.name
        if path in manifests:
            continue
        if path.is_file() and not path.is_symlink() and name in listed:
            shards.append(path)
        elif path.is_file() and name in pending and sha256_file(path) == pending[name].sha256:
            pendings.append(path)
        elif path.is_file() and is_temporary(name):
            temporary.append(path)
        else:
            what = "a sub-directory" if path.is_dir() else "a file"
            raise ShardError(
                f"{path}: {what} the manifest of this {kind} directory does not list; refusing to touch the "
                "directory (move it away or choose another --out)"
            )
    return OwnedFiles(manifest, manifests, tuple(shards), tuple(pendings), tuple(temporary))


def config_difference(old: Any, new: Any, prefix: str = "") -> str | None:
    """The first key whose value differs between two JSON values, with both values."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in list(old) + [k for k in new if k not in old]:
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in old:
                return f"{name}: absent there, {json.dumps(new[key])} now"
            if key not in new:
                return f"{name}: {json.dumps(old[key])} there, absent now"
            found = config_difference(old[key], new[key], name)
            if found:
                return found
        return None
    if old != new:
        return f"{prefix or 'config'}: {json.dumps(old)} there, {json.dumps(new)} now"
    return None


def prepare_output_directory(
    directory: str | Path, *, kind: str, resume: bool, overwrite: bool, inputs: Sequence[str | Path] = ()
) -> Path:
    """Check that ``directory`` may be written (outside the inputs, empty or holding only its ``kind`` writer's
    files, ``resume`` / ``overwrite`` when not empty) and create it. Deletes nothing: ``ShardWriter`` does that
    under the lock."""
    path = Path(directory)
    if resume and overwrite:
        raise ShardError(f"{path}: --resume and --overwrite exclude each other")
    check_outside_inputs(path, inputs)
    try:
        OutputLock(path).check_free()
    except OutputLocked as exc:
        raise ShardError(str(exc)) from None
    if owned_files(path, kind) is not None and not (resume or overwrite):
        raise ShardError(f"{path}: output directory exists and is not empty (use --resume or --overwrite)")
    return path


class ShardWriter(Generic[Row]):
    """Context manager that owns an output directory and writes complete Parquet shards of ``shard_size`` rows.

    Entering takes the output's lock (``OutputLocked`` naming the holder when another writer runs), refuses an
    output among the ``inputs``, checks what the directory holds (``owned_files``: a foreign path or a manifest of
    another kind is refused before anything is touched) and then: empty or absent -> a new directory; ``overwrite``
    -> deletes exactly the files the old manifest lists, its verified pending shard and temporary files;
    ``resume`` -> keeps the listed shards (after checking their hashes and that the configuration is the one that
    made them; a difference is named by key), deletes the pending shard and temporary files, and ``rows_done`` says
    where to continue. Rows stream into ``part-NNNNN.parquet.tmp`` one row group at a time (memory stays at one
    row group); a full shard is closed, fsynced and hashed, listed as pending in the manifest, renamed, and then
    listed as a shard. On a clean exit the manifest is marked complete; on an exception the partial shard is
    discarded. The lock is released either way.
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
        overwrite: bool = False,
        inputs: Sequence[str | Path] = (),
        row_group_size: int = DEFAULT_ROW_GROUP_SIZE,
    ) -> None:
        if shard_size < 1:
            raise ShardError(f"{directory}: shard size must be >= 1, got {shard_size}")
        if resume and overwrite:
            raise ShardError(f"{directory}: --resume and --overwrite exclude each other")
        self.directory = Path(directory)
        self.schema = schema
        self.to_table = to_table
        self.shard_size = shard_size
        self.row_group_size = min(row_group_size, shard_size)
        self.resume = resume
        self.overwrite = overwrite
        self.inputs = tuple(inputs)
        self._buffer: list[Row] = []
        self._shard_rows = 0
        self._parquet: pq.ParquetWriter | None = None
        self._tmp_path: Path | None = None
        self._lock = OutputLock(self.directory)
        schema_version = int((schema.metadata or {}).get(b"schema_version", b"0"))
        self.manifest = Manifest(kind=kind, schema_version=schema_version, config=json.loads(json.dumps(config)))

    def _claim(self) -> None:
        """Under the lock: decide what the directory holds, delete only what this kind of writer wrote."""
        check_outside_inputs(self.directory, self.inputs)
        owned = owned_files(self.directory, self.manifest.kind)
        if owned is not None and not (self.resume or self.overwrite):
            raise ShardError(f"{self.directory}: output directory exists and is not empty (use --resume or --overwrite)")
        if owned is not None and self.resume:
            self._check_resumable(owned.manifest)
            verify_shards(self.directory, owned.manifest, schema=self.schema)
            self.manifest = replace(self.manifest, shards=owned.manifest.shards)
            doomed: tuple[Path, ...] = owned.pending + owned.temporary
        elif owned is not None:
            doomed = owned.shards + owned.pending + owned.temporary + owned.manifests
        else:
            doomed = ()
        for path in doomed:
            path.unlink()
        self.directory.mkdir(parents=True, exist_ok=True)

    def _check_resumable(self, existing: Manifest) -> None:
        source = manifest_source(self.directory)
        if existing.schema_version != self.manifest.schema_version:
            raise ShardError(f"{source}: schema version {existing.schema_version} != {self.manifest.schema_version}")
        difference = config_difference(existing.config, self.manifest.config)
        if difference is not None:
            raise ShardError(
                f"{source}: --resume with a different configuration than the one that made it ({difference})"
            )

    @property
    def rows_done(self) -> int:
        """Rows already in complete shards (the index to resume from)."""
        return self.manifest.total_rows

    def __enter__(self) -> "ShardWriter[Row]":
        try:
            self._lock.acquire()
        except OutputLocked as exc:
            raise ShardError(str(exc)) from None
        try:
            self._claim()
            write_manifest(self.directory, self.manifest, self.schema)
        except BaseException:
            self._lock.release()
            raise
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
            self._tmp_path = self.directory / (shard_name(len(self.manifest.shards)) + TMP_SUFFIX)
            self._parquet = pq.ParquetWriter(self._tmp_path, self.schema, compression=SHARD_COMPRESSION)
        self._parquet.write_table(table)
        self._shard_rows += table.num_rows
        self._buffer = []
        del table
        pa.default_memory_pool().release_unused()  # keep RSS flat while streaming many row groups

    def _finish_shard(self) -> None:
        """Close the open shard, fsync and hash it, and commit it (``commit_file``)."""
        self._write_row_group()
        if self._parquet is None or self._tmp_path is None:
            return
        self._parquet.close()
        self._parquet = None
        tmp, self._tmp_path = self._tmp_path, None
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        rows, self._shard_rows = self._shard_rows, 0
        self.commit_file(rows, sha256_file(tmp))

    @property
    def next_shard(self) -> str:
        """File name the next committed shard gets (its temporary name adds ``.tmp``)."""
        return shard_name(len(self.manifest.shards))

    def commit_file(self, rows: int, sha256: str) -> None:
        """Commit ``next_shard + '.tmp'``, written and fsynced by anyone (this writer, or a worker writing its own
        shard): list it as pending with its rows and hash, rename it, then list it as a shard."""
        final = self.directory / self.next_shard
        tmp = final.with_name(final.name + TMP_SUFFIX)
        entry = ShardEntry(file=final.name, rows=rows, sha256=sha256)
        self.manifest = replace(self.manifest, pending=(entry,))
        write_manifest(self.directory, self.manifest, self.schema)
        os.replace(tmp, final)
        self.manifest = replace(self.manifest, shards=self.manifest.shards + (entry,), pending=())
        write_manifest(self.directory, self.manifest, self.schema)

    def flush(self) -> None:
        """Finish the current shard now, even if it holds fewer than ``shard_size`` rows (no-op when empty)."""
        self._finish_shard()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if exc_type is None:
                self._finish_shard()
                self.manifest = replace(self.manifest, complete=True)
                write_manifest(self.directory, self.manifest, self.schema)
            elif self._parquet is not None and self._tmp_path is not None:
                self._parquet.close()
                self._tmp_path.unlink(missing_ok=True)
        finally:
            self._parquet = None
            self._buffer = []
            self._lock.release()


def schema_difference(actual: pa.Schema, expected: pa.Schema) -> str | None:
    """The first column that is missing, unexpected or of another type (naming both types), or None."""
    for want in expected:
        if want.name not in actual.names:
            return f"column {want.name!r} is missing (expected {want.type})"
        got = actual.field(want.name)
        if not got.type.equals(want.type):
            return f"column {want.name!r} is {got.type}, expected {want.type}"
    extra = [name for name in actual.names if name not in expected.names]
    if extra:
        return f"column {extra[0]!r} is not in the schema"
    if actual.names != expected.names:
        return "columns are in another order than the schema's"
    return None


def _verify_shard(where: str, handle: Any, entry: ShardEntry, check_hash: bool, schema: pa.Schema | None) -> None:
    """One listed shard, open at ``handle``: its sha256 (when ``check_hash``), row count and schema; ShardError
    naming ``where``."""
    if check_hash:
        digest = hashlib.sha256()
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
        if digest.hexdigest() != entry.sha256:
            raise ShardError(f"{where}: sha256 differs from the manifest (file changed or corrupt)")
        handle.seek(0)
    try:
        parquet = pq.ParquetFile(handle)
        rows, actual = parquet.metadata.num_rows, parquet.schema_arrow
    except Exception as exc:  # pyarrow raises several types for corrupt files
        raise ShardError(f"{where}: not a readable Parquet file ({exc})") from None
    if rows != entry.rows:
        raise ShardError(f"{where}: {rows} rows, the manifest says {entry.rows}")
    difference = None if schema is None else schema_difference(actual, schema)
    if difference is not None:
        raise ShardError(f"{where}: {difference}")


def verify_shards(
    directory: str | Path, manifest: Manifest, *, check_hash: bool = True, schema: pa.Schema | None = None
) -> None:
    """Every listed shard exists, hashes as recorded, has the recorded row count and (when ``schema`` is given) that
    schema's columns and types; no unlisted shard files."""
    directory = Path(directory)
    listed = {s.file for s in manifest.shards}
    for entry in manifest.shards:
        path = directory / entry.file
        if not path.is_file():
            raise ShardError(f"{path}: listed in the manifest but missing")
        with open(path, "rb") as handle:
            _verify_shard(str(path), handle, entry, check_hash, schema)
    extra = sorted(p.name for p in directory.glob("part-*.parquet") if p.name not in listed)
    if extra and manifest.complete:
        raise ShardError(f"{directory / extra[0]}: shard file not listed in the manifest")


#: The schema a directory's shards must have, from its manifest and the manifest's file name (for errors).
ExpectedSchema = Callable[[Manifest, str], pa.Schema]


def _expected_schema(manifest: Manifest, source: str, kind: str, schema: pa.Schema | ExpectedSchema) -> pa.Schema:
    """The schema the shards must have; ShardError for another kind, an unreadable version or an incomplete run."""
    if manifest.kind != kind:
        raise ShardError(f"{source}: holds {manifest.kind!r} shards, expected {kind!r}")
    if isinstance(schema, pa.Schema):
        want = int((schema.metadata or {}).get(b"schema_version", b"0"))
        if manifest.schema_version != want:
            raise ShardError(f"{source}: schema version {manifest.schema_version}, this toolkit reads version {want}")
        expected = schema
    else:
        try:
            expected = schema(manifest, source)
        except ValueError as exc:
            raise ShardError(str(exc)) from None
    if not manifest.complete:
        raise ShardError(f"{source}: incomplete (an interrupted job; re-run it with --resume)")
    return expected


def open_shards(
    directory: str | Path, *, kind: str, schema: pa.Schema | ExpectedSchema, check_hash: bool = True
) -> Manifest:
    """Read and verify a shard directory of ``kind`` (a path, or an fsspec URL): complete, every shard as listed
    and in the expected schema (``schema``, of the version in its metadata, or what ``schema(manifest, source)``
    derives, raising for a version it cannot read); returns its manifest."""
    if is_url(directory):
        return _open_url_shards(str(directory), kind=kind, schema=schema, check_hash=check_hash)
    directory = local_path(directory)
    manifest = read_manifest(directory)
    expected = _expected_schema(manifest, str(manifest_source(directory)), kind, schema)
    verify_shards(directory, manifest, check_hash=check_hash, schema=expected)
    return manifest


def _open_url_shards(url: str, *, kind: str, schema: pa.Schema | ExpectedSchema, check_hash: bool) -> Manifest:
    """``open_shards`` of a directory at an fsspec URL (manifest format 2)."""
    fs, root = url_fs(url)
    source = f"{url.rstrip('/')}/{MANIFEST_NAME}"
    if not fs.exists(f"{root}/{MANIFEST_NAME}"):
        raise ShardError(f"{source}: manifest not found (not a shard directory?)")
    manifest = Manifest.from_json(manifest_json_from_parquet(pa.BufferReader(fs.cat_file(f"{root}/{MANIFEST_NAME}")),
                                                             source), source)
    expected = _expected_schema(manifest, source, kind, schema)
    for entry in manifest.shards:
        where = f"{url.rstrip('/')}/{entry.file}"
        if not fs.exists(f"{root}/{entry.file}"):
            raise ShardError(f"{where}: listed in the manifest but missing")
        with fs.open(f"{root}/{entry.file}", "rb") as handle:
            _verify_shard(where, handle, entry, check_hash, expected)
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
