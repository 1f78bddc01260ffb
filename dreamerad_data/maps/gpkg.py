"""Read GeoPackage feature tables with ``sqlite3`` and shapely, and re-project them with pyproj.

A GeoPackage is an SQLite file. A feature table holds one row per feature: an integer primary key (the fid), a
geometry blob and attribute columns. The blob is a GeoPackage binary header followed by standard WKB:

====== ======= =================================================================================
bytes  field   meaning
====== ======= =================================================================================
0-1    magic   ``b"GP"``
2      version 0 (= GeoPackage 1)
3      flags   bit 0 byte order of the header (1 little endian), bits 1-3 envelope kind
               (0 none, 1 xy, 2 xyz, 3 xym, 4 xyzm), bit 4 empty geometry, bit 5 extended type
4-7    srs_id  int32 in the header's byte order
8-     env.    0 / 32 / 48 / 48 / 64 bytes of float64 min/max per axis
====== ======= =================================================================================

Rows are read in primary-key order, the order GDAL (and so nuPlan's ``pyogrio`` read) returns them in.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from dreamerad_data.extras import require

IntArray = npt.NDArray[np.int64]
ObjectArray = npt.NDArray[np.object_]

GPKG_MAGIC = b"GP"
#: Envelope size [bytes] by the envelope-kind bits of the flags byte.
ENVELOPE_BYTES: dict[int, int] = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}
_HEADER_BYTES = 8
_EXTENDED_TYPE_BIT = 0b0010_0000
#: Declared SQLite column types read as integers (NULLs make the column float64 with NaN, as pandas does).
_INTEGER_TYPES = ("INTEGER", "INT", "BOOLEAN", "TINYINT", "SMALLINT", "MEDIUMINT", "BIGINT")
_REAL_TYPES = ("REAL", "DOUBLE", "FLOAT")


class GeoPackageError(ValueError):
    """A GeoPackage that cannot be read; the message names the file, the table and the problem."""


def wkb_start(blob: bytes) -> int:
    """Byte offset of the WKB inside one GeoPackage geometry blob (ValueError on a bad header)."""
    if len(blob) < _HEADER_BYTES or blob[:2] != GPKG_MAGIC:
        raise ValueError(f"not a GeoPackage geometry blob (starts with {bytes(blob[:2])!r}, expected b'GP')")
    flags = blob[3]
    if flags & _EXTENDED_TYPE_BIT:
        raise ValueError("extended GeoPackage geometry types are not supported")
    envelope = (flags >> 1) & 0b111
    if envelope not in ENVELOPE_BYTES:
        raise ValueError(f"invalid envelope indicator {envelope} in the GeoPackage geometry header")
    return _HEADER_BYTES + ENVELOPE_BYTES[envelope]


def blob_srs_id(blob: bytes) -> int:
    """The srs_id of one GeoPackage geometry blob (int32 in the byte order flag bit 0 gives)."""
    order = "<" if blob[3] & 1 else ">"
    return int(struct.unpack_from(f"{order}i", blob, 4)[0])


def geometries_from_blobs(blobs: Sequence[bytes | None]) -> ObjectArray:
    """GeoPackage geometry blobs -> [N] shapely geometries (None stays None), one vectorised WKB parse."""
    wkb = [None if b is None else bytes(b)[wkb_start(b) :] for b in blobs]
    if not wkb:
        return np.zeros(0, dtype=object)
    return shapely.from_wkb(np.array(wkb, dtype=object))


def reproject(geometries: ObjectArray, source_crs: str, target_crs: str) -> ObjectArray:
    """[N] geometries from ``source_crs`` to ``target_crs`` (pyproj, ``always_xy``: x = lon / easting)."""
    require("pyproj", "re-projecting nuPlan maps")
    from pyproj import Transformer

    if len(geometries) == 0 or source_crs == target_crs:
        return geometries
    transformer = Transformer.from_crs(source_crs, target_crs, always_xy=True)

    def _apply(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        x, y = transformer.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    return shapely.transform(geometries, _apply)


@dataclass(frozen=True)
class FeatureTable:
    """One GeoPackage table in primary-key order.

    ``fids: [N] int64``; ``columns``: name -> [N] array (integers int64, or float64 with NaN where a value is
    NULL; reals float64, NaN = NULL; text str, '' = NULL); ``geometries: [N] object`` shapely in the table's
    CRS, None for an attributes table; ``crs`` e.g. ``EPSG:4326`` (None without geometry).
    """

    name: str
    fids: IntArray
    columns: Mapping[str, np.ndarray]
    geometries: ObjectArray | None
    crs: str | None

    def column(self, name: str) -> np.ndarray:
        """Column ``name``; GeoPackageError naming the table when it is absent."""
        if name not in self.columns:
            raise GeoPackageError(f"table {self.name!r} has no column {name!r} (has {sorted(self.columns)})")
        return self.columns[name]


class GeoPackage:
    """A read-only GeoPackage file: its tables, geometry columns and spatial reference systems."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise GeoPackageError(f"{self.path}: no such GeoPackage file")
        try:
            self._con = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
            self._geometry_columns = {
                str(table): (str(column), int(srs))
                for table, column, srs in self._con.execute(
                    "SELECT table_name, column_name, srs_id FROM gpkg_geometry_columns"
                )
            }
            self._srs = {
                int(srs): (str(org), int(org_id))
                for srs, org, org_id in self._con.execute(
                    "SELECT srs_id, organization, organization_coordsys_id FROM gpkg_spatial_ref_sys"
                )
            }
            self._tables = {str(n) for (n,) in self._con.execute("SELECT table_name FROM gpkg_contents")}
        except sqlite3.DatabaseError as exc:
            raise GeoPackageError(f"{self.path}: not a readable GeoPackage ({exc})") from None

    def __enter__(self) -> GeoPackage:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the SQLite connection."""
        self._con.close()

    @property
    def tables(self) -> frozenset[str]:
        """Names of the tables ``gpkg_contents`` lists (features and attributes)."""
        return frozenset(self._tables)

    def crs_of(self, table: str) -> str | None:
        """``AUTHORITY:CODE`` of a feature table's geometry column (None for an attributes table)."""
        if table not in self._geometry_columns:
            return None
        srs_id = self._geometry_columns[table][1]
        if srs_id not in self._srs:
            raise GeoPackageError(
                f"{self.path}: table {table!r} uses srs_id {srs_id}, not in gpkg_spatial_ref_sys"
            )
        organization, code = self._srs[srs_id]
        return f"{organization.upper()}:{code}"

    def read(self, table: str) -> FeatureTable:
        """All rows of ``table`` in primary-key order, geometry parsed (not re-projected)."""
        if table not in self._tables:
            raise GeoPackageError(f"{self.path}: no table {table!r} (has {sorted(self._tables)})")
        info = list(self._con.execute(f'PRAGMA table_info("{table}")'))
        keys = [str(row[1]) for row in info if int(row[5]) == 1]
        if len(keys) != 1:
            raise GeoPackageError(f"{self.path}: table {table!r} has no single integer primary key")
        key = keys[0]
        geometry_column = self._geometry_columns.get(table, (None, 0))[0]
        names = [str(row[1]) for row in info]
        types = {str(row[1]): str(row[2]).upper() for row in info}
        quoted = ", ".join(f'"{n}"' for n in names)
        rows = self._con.execute(f'SELECT {quoted} FROM "{table}" ORDER BY "{key}"').fetchall()
        by_name = {n: [r[i] for r in rows] for i, n in enumerate(names)}
        columns = {
            n: _column(values, types[n]) for n, values in by_name.items() if n not in (key, geometry_column)
        }
        try:
            geometries = None if geometry_column is None else geometries_from_blobs(by_name[geometry_column])
        except (ValueError, shapely.errors.GEOSException) as exc:
            raise GeoPackageError(f"{self.path}: table {table!r}: {exc}") from None
        return FeatureTable(
            name=table,
            fids=np.array(by_name[key], dtype=np.int64),
            columns=columns,
            geometries=geometries,
            crs=self.crs_of(table),
        )


def _column(values: list[Any], declared: str) -> np.ndarray:
    """SQLite values of one column -> a numpy array by the declared type (see ``FeatureTable``)."""
    base = declared.split("(")[0].strip()
    if base in _INTEGER_TYPES and not any(v is None for v in values):
        return np.array([int(v) for v in values], dtype=np.int64)
    if base in _INTEGER_TYPES or base in _REAL_TYPES:
        return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    return np.array(["" if v is None else str(v) for v in values], dtype=np.str_)
