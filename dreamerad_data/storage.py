"""Where a directory lives: a local path (or a ``file://`` URL), or an fsspec URL (``s3://``, ``gs://``,
``local://`` ...) that every worker reaches. Readers open a directory's members through ``open_member``."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def is_url(location: str | Path) -> bool:
    """True for an fsspec URL other than ``file://`` (which is a local path)."""
    text = str(location)
    return "://" in text and not text.startswith("file://")


def local_path(location: str | Path) -> Path:
    """The local path of a path or a ``file://`` URL."""
    text = str(location)
    return Path(text[len("file://"):] if text.startswith("file://") else text)


def url_fs(url: str) -> tuple[Any, str]:
    """(fsspec file system, root path without a trailing slash) of a URL; MissingPackageError naming what to
    install when the URL's file system is missing (``s3://`` without s3fs)."""
    import fsspec

    from dreamerad_data.extras import require_filesystem

    require_filesystem(url, url)
    fs, root = fsspec.core.url_to_fs(url)
    return fs, root.rstrip("/")


def open_member(location: str | Path, name: str) -> Any:
    """Member ``name`` of a directory opened for binary reading (a context manager; pyarrow reads from it)."""
    if not is_url(location):
        return open(local_path(location) / name, "rb")
    fs, root = url_fs(str(location))
    return fs.open(f"{root}/{name}", "rb")
