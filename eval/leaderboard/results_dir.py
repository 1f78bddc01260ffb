"""A results directory owned by its writer: ``results_manifest.json`` lists every file ``dreamerad evaluate`` wrote.

Layout::

    scores.csv, explanations.csv, problems.csv, summary.md, summary.json
    results_manifest.json    kind "results", format version, toolkit and library versions, the evaluation's
                             options and inputs, and every file written (name, role, sha256, size_bytes)
<out>.lock                   beside the directory while evaluate runs (``dreamerad_data.output_lock``)

The same ownership rule as shard directories (``dreamerad_data.shards``): a directory that is not empty is written
only with ``overwrite``, and then only what can be proven to be evaluate's own is replaced or deleted — the files
its results manifest lists and evaluate's temporary files (``<name>.tmp``). Anything else (a foreign file, a
sub-directory, a shard directory's manifest, a manifest of another kind, or no results manifest at all) is refused
before anything is touched. Each file is written under its temporary name and fsynced, listed in the manifest,
then renamed: wherever a run stops, every file present is listed or a listed file's temporary.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamerad_data.shards import LEGACY_MANIFEST_NAME, MANIFEST_NAME, sha256_file
from eval.pdm.versions import library_versions, toolkit_version

RESULTS_MANIFEST = "results_manifest.json"
RESULTS_KIND = "results"
RESULTS_FORMAT_VERSION = 1
TMP_SUFFIX = ".tmp"
#: role -> (file name, function writing the file at the path it is given).
Writers = Mapping[str, tuple[str, Callable[[Path], object]]]


class ResultsDirError(ValueError):
    """An output directory evaluate may not write, or whose results manifest is unreadable (message names the path)."""


@dataclass(frozen=True)
class ResultFile:
    """One written file: name (inside the directory), role (``scores``, ``summary_json``, ...), sha256, size [bytes]."""

    name: str
    role: str
    sha256: str
    size_bytes: int


@dataclass(frozen=True)
class ResultsManifest:
    """What a results directory holds and what made it."""

    files: tuple[ResultFile, ...]
    options: dict[str, Any]
    inputs: dict[str, Any]
    toolkit_version: str = field(default_factory=toolkit_version)
    library_versions: dict[str, str] = field(default_factory=library_versions)
    kind: str = RESULTS_KIND

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (stable key order)."""
        return {
            "kind": self.kind,
            "format_version": RESULTS_FORMAT_VERSION,
            "toolkit_version": self.toolkit_version,
            "library_versions": self.library_versions,
            "options": self.options,
            "inputs": self.inputs,
            "files": [{"name": f.name, "role": f.role, "sha256": f.sha256, "size_bytes": f.size_bytes} for f in self.files],
        }

    @staticmethod
    def from_json(data: Any, source: Path) -> ResultsManifest:
        """Parse a manifest dict; ResultsDirError naming ``source`` when it is of another kind or malformed."""
        if not isinstance(data, dict):
            raise ResultsDirError(f"{source}: not a results manifest (not a JSON object); refusing to touch --out")
        if data.get("kind") != RESULTS_KIND:
            raise ResultsDirError(f"{source}: a manifest of kind {data.get('kind')!r}, not {RESULTS_KIND!r}; "
                                  "refusing to touch --out (choose another directory)")
        try:
            files = tuple(ResultFile(str(f["name"]), str(f["role"]), str(f["sha256"]), int(f["size_bytes"]))
                          for f in data["files"])
            manifest = ResultsManifest(files, dict(data["options"]), dict(data["inputs"]), str(data["toolkit_version"]),
                                       dict(data["library_versions"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultsDirError(f"{source}: malformed results manifest ({type(exc).__name__}: {exc})") from None
        for entry in files:
            if not _plain_name(entry.name):
                raise ResultsDirError(f"{source}: lists {entry.name!r}, not a file name inside the directory")
        return manifest


def _plain_name(name: str) -> bool:
    return name not in ("", ".", "..", RESULTS_MANIFEST) and "/" not in name and "\\" not in name


def read_results_manifest(directory: str | Path) -> ResultsManifest:
    """The results manifest of ``directory``; ResultsDirError naming the file when absent or unreadable."""
    path = Path(directory) / RESULTS_MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ResultsDirError(f"{path}: unreadable results manifest ({exc})") from None
    return ResultsManifest.from_json(data, path)


@dataclass(frozen=True)
class OwnedResults:
    """What an existing results directory holds that evaluate wrote: its manifest, the listed files, temporaries."""

    manifest: Path
    listed: tuple[Path, ...]
    temporary: tuple[Path, ...]


def owned_results(directory: Path, names: Collection[str] = ()) -> OwnedResults | None:
    """The files of ``directory`` evaluate wrote, or None when it is absent or empty; ResultsDirError naming the
    first foreign path (a file the results manifest does not list, a sub-directory, a shard directory's manifest,
    any entry when there is no results manifest). ``names`` are the files about to be written, whose temporaries
    are evaluate's too. Nothing is touched."""
    if not directory.exists():
        return None
    if not directory.is_dir():
        raise ResultsDirError(f"{directory}: exists and is not a directory; choose another --out")
    entries = sorted(directory.iterdir())
    if not entries:
        return None
    manifest_path = directory / RESULTS_MANIFEST
    for shard_manifest in (directory / MANIFEST_NAME, directory / LEGACY_MANIFEST_NAME):
        if shard_manifest.exists():
            raise ResultsDirError(f"{shard_manifest}: --out is a shard directory, not evaluate's results; refusing to "
                                  "touch it (choose another --out)")
    if not manifest_path.is_file() or manifest_path.is_symlink():
        raise ResultsDirError(f"{entries[0]}: --out holds files but no {RESULTS_MANIFEST} (not written by evaluate); "
                              "refusing to touch it (move it away or choose another --out)")
    manifest = read_results_manifest(directory)
    listed = {f.name for f in manifest.files}
    temporaries = {name + TMP_SUFFIX for name in (*listed, *names, RESULTS_MANIFEST)}
    own, temporary = [], []
    for path in entries:
        plain = path.is_file() and not path.is_symlink()
        if path == manifest_path:
            continue
        if plain and path.name in listed:
            own.append(path)
        elif plain and path.name in temporaries:
            temporary.append(path)
        else:
            what = "a symbolic link" if path.is_symlink() else "a sub-directory" if path.is_dir() else "a file"
            raise ResultsDirError(f"{path}: {what}, not one of the files the results manifest of --out lists; "
                                  "refusing to touch the directory (move it away or choose another --out)")
    return OwnedResults(manifest_path, tuple(own), tuple(temporary))


def claim_results(directory: str | Path, names: Collection[str], overwrite: bool) -> OwnedResults | None:
    """Check that ``directory`` may receive files ``names``: absent, empty, or (``overwrite``) holding only
    evaluate's own files. Touches nothing; the caller holds the output's lock."""
    path = Path(directory)
    owned = owned_results(path, names)
    if owned is not None and not overwrite:
        raise ResultsDirError(f"{path}: output directory exists and is not empty (use --overwrite to replace the "
                              "results of an earlier evaluate)")
    return owned


def _fsync_replace(tmp: Path, path: Path) -> None:
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def _fsync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_manifest(directory: Path, manifest: ResultsManifest) -> None:
    tmp = directory / (RESULTS_MANIFEST + TMP_SUFFIX)
    tmp.write_text(json.dumps(manifest.to_json(), indent=2) + "\n", encoding="utf-8")
    _fsync_replace(tmp, directory / RESULTS_MANIFEST)


def write_results(
    directory: str | Path, writers: Writers, options: Mapping[str, Any], inputs: Mapping[str, Any],
    previous: OwnedResults | None,
) -> dict[str, Path]:
    """Write each file of ``writers`` under its temporary name and fsync it; list them in the manifest (with what
    ``previous`` (``claim_results``) held that this run does not write); rename them; delete those left-overs and
    write the final manifest. Whenever the process stops, every file in the directory is listed or is a listed
    file's temporary. role -> path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    temps: list[Path] = []
    try:
        for name, write in writers.values():
            temps.append(directory / (name + TMP_SUFFIX))
            write(temps[-1])
            with open(temps[-1], "rb+") as handle:
                os.fsync(handle.fileno())
        files = tuple(ResultFile(name, role, sha256_file(tmp), tmp.stat().st_size)
                      for (role, (name, _)), tmp in zip(writers.items(), temps))
        written = {f.name for f in files}
        old = read_results_manifest(directory).files if previous is not None else ()
        leftovers = tuple(f for f in old if f.name not in written)
        options_json, inputs_json = json.loads(json.dumps(dict(options))), json.loads(json.dumps(dict(inputs)))
        _write_manifest(directory, ResultsManifest(files + leftovers, options_json, inputs_json))
        for tmp, entry in zip(temps, files):
            os.replace(tmp, directory / entry.name)
        for path in previous.temporary if previous else ():
            path.unlink(missing_ok=True)
        for entry in leftovers:
            (directory / entry.name).unlink(missing_ok=True)
        if leftovers:
            _write_manifest(directory, ResultsManifest(files, options_json, inputs_json))
    finally:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
    _fsync_directory(directory)
    return {f.role: directory / f.name for f in files}
