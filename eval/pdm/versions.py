"""Versions recorded in every manifest and result: the toolkit's and its numeric libraries'."""

from __future__ import annotations

import functools
from importlib import metadata

#: Libraries whose versions can change numbers; recorded beside every output.
RECORDED_LIBRARIES: tuple[str, ...] = ("numpy", "shapely", "pyarrow", "scipy", "pandas")


@functools.lru_cache(maxsize=1)
def toolkit_version() -> str:
    """Installed version of this toolkit (``0+unknown`` when run from a source tree without installing)."""
    try:
        return metadata.version("dreamerad")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def library_versions() -> dict[str, str]:
    """{library: version} for RECORDED_LIBRARIES (``missing`` when not installed); a fresh dict each call."""
    return dict(_library_versions())


@functools.lru_cache(maxsize=1)
def _library_versions() -> tuple[tuple[str, str], ...]:
    out: dict[str, str] = {}
    for name in RECORDED_LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return tuple(out.items())
