"""Ego-centric bird's-eye-view raster ``[C, H, W]`` uint8 of one scene frame: pure numpy, no plotting library.

Image axes: row 0 is the far front (ego +x up), column 0 the far left (ego +y left); pixel (r, c) covers the
ego-frame square centred at ``x = (H / 2 - r - 0.5) * m_per_px + forward_offset_m``,
``y = (W / 2 - c - 0.5) * m_per_px``. Polygons are filled by an even-odd scanline over pixel centres, vectorised
over every edge and row at once; polylines are stamped at points every 0.5 px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dreamerad_data.render.geometry import EgoFrameScene, Polylines, Rings, ego_frame_scene
from eval.pdm.inputs import FloatArray, IntArray, SceneInputs

UInt8Array = npt.NDArray[np.uint8]
BoolImage = npt.NDArray[np.bool_]

#: Channel order of ``rasterize_bev``.
BEV_CHANNELS: tuple[str, ...] = ("drivable_area", "lanes", "route", "red_lights", "agents", "ego")


@dataclass(frozen=True)
class RasterConfig:
    """Raster geometry: ``height_px`` x ``width_px`` pixels of ``m_per_px`` metres; the image centre lies
    ``forward_offset_m`` ahead of the rear axle; lines are ``line_width_px`` wide; on-pixels hold ``on_value``."""

    height_px: int = 256
    width_px: int = 256
    m_per_px: float = 0.25
    forward_offset_m: float = 0.0
    line_width_px: int = 1
    on_value: int = 255

    def validate(self) -> None:
        """Positive sizes and a value that fits uint8."""
        if self.height_px < 1 or self.width_px < 1:
            raise ValueError(f"RasterConfig: size must be >= 1 px, got {self.height_px} x {self.width_px}")
        if not self.m_per_px > 0:
            raise ValueError(f"RasterConfig.m_per_px must be > 0, got {self.m_per_px}")
        if not 1 <= self.on_value <= 255:
            raise ValueError(f"RasterConfig.on_value must lie in [1, 255], got {self.on_value}")
        if self.line_width_px < 1:
            raise ValueError(f"RasterConfig.line_width_px must be >= 1, got {self.line_width_px}")


def to_pixels(xy: FloatArray, config: RasterConfig) -> FloatArray:
    """Ego-frame points ``[..., 2]`` [m] -> continuous pixel coordinates ``[..., 2]`` (column, row)."""
    col = config.width_px / 2.0 - xy[..., 1] / config.m_per_px
    row = config.height_px / 2.0 - (xy[..., 0] - config.forward_offset_m) / config.m_per_px
    return np.stack([col, row], axis=-1)


def fill_rings(
    vertices_px: FloatArray, ring_offsets: IntArray, ring_group: IntArray, height: int, width: int
) -> BoolImage:
    """Fill polygons given as pixel-space rings -> [H, W] bool (union over groups, even-odd within a group).

    ``vertices_px: [V, 2]`` (column, row), ``ring_offsets: [R+1]``, ``ring_group: [R]`` which polygon a ring
    belongs to (holes share their exterior's group). A pixel is inside when its centre is.
    """
    num_rings = ring_offsets.shape[0] - 1
    if num_rings == 0 or vertices_px.shape[0] == 0:
        return np.zeros((height, width), dtype=bool)
    # 1. Edges: each vertex to the next one of its ring (wrapping).
    lengths = np.diff(ring_offsets)
    index = np.arange(vertices_px.shape[0])
    ring_of = np.repeat(np.arange(num_rings), lengths)
    nxt = np.where(index + 1 == ring_offsets[1:][ring_of], ring_offsets[:-1][ring_of], index + 1)
    p0, p1 = vertices_px, vertices_px[nxt]
    group = ring_group[ring_of]
    # 2. Keep edges that cross some pixel-centre row; crossings by the half-open rule min(y) <= yc < max(y).
    y_lo, y_hi = np.minimum(p0[:, 1], p1[:, 1]), np.maximum(p0[:, 1], p1[:, 1])
    r_lo = np.clip(np.ceil(y_lo - 0.5), 0, height).astype(np.int64)
    r_hi = np.clip(np.ceil(y_hi - 0.5), 0, height).astype(np.int64)
    counts = r_hi - r_lo
    edge = np.repeat(np.arange(p0.shape[0]), counts)
    if edge.size == 0:
        return np.zeros((height, width), dtype=bool)
    rows = r_lo[edge] + (np.arange(edge.size) - np.repeat(np.cumsum(counts) - counts, counts))
    yc = rows + 0.5
    t = (yc - p0[edge, 1]) / (p1[edge, 1] - p0[edge, 1])
    xc = p0[edge, 0] + t * (p1[edge, 0] - p0[edge, 0])
    # 3. Toggle parity from the first pixel centre right of each crossing, per touched (group, row) pair only;
    #    uint8 wraps at 256, which keeps parity. Then OR the groups of each row together.
    cols = np.clip(np.ceil(xc - 0.5), 0, width).astype(np.int64)
    keys, slot = np.unique(group[edge] * height + rows, return_inverse=True)
    toggles = np.zeros((keys.size, width + 1), dtype=np.uint8)
    np.add.at(toggles, (slot, cols), 1)
    inside = (np.cumsum(toggles, axis=1, dtype=np.uint8)[:, :width] & 1).astype(bool)
    key_rows = keys % height
    order = np.argsort(key_rows, kind="stable")
    sorted_rows = key_rows[order]
    starts = np.flatnonzero(np.concatenate([[True], sorted_rows[1:] != sorted_rows[:-1]]))
    image = np.zeros((height, width), dtype=bool)
    image[sorted_rows[starts]] = np.logical_or.reduceat(inside[order], starts, axis=0)
    return image


def draw_polylines(lines_px: Polylines, height: int, width: int, width_px: int = 1) -> BoolImage:
    """Stamp polylines given in pixel space (``Polylines`` of (column, row)) -> [H, W] bool, ``width_px`` wide."""
    image = np.zeros((height, width), dtype=bool)
    verts, offsets = lines_px.vertices, lines_px.offsets
    if lines_px.count == 0 or verts.shape[0] < 2:
        return image
    # Segments between consecutive vertices of the same line, sampled every 0.5 px.
    seg = np.ones(verts.shape[0] - 1, dtype=bool)
    seg[offsets[1:-1] - 1] = False
    a, b = verts[:-1][seg], verts[1:][seg]
    steps = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / 0.5).astype(np.int64), 1)
    which = np.repeat(np.arange(a.shape[0]), steps + 1)
    frac = (np.arange(which.size) - np.repeat(np.cumsum(steps + 1) - (steps + 1), steps + 1)) / steps[which]
    points = a[which] + frac[:, None] * (b[which] - a[which])
    half = (width_px - 1) / 2.0
    offsets_px = np.arange(width_px) - half
    dc, dr = np.meshgrid(offsets_px, offsets_px)
    pts = (points[:, None, :] + np.stack([dc.ravel(), dr.ravel()], axis=-1)[None]).reshape(-1, 2)
    cols, rows = np.floor(pts[:, 0]).astype(np.int64), np.floor(pts[:, 1]).astype(np.int64)
    ok = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    image[rows[ok], cols[ok]] = True
    return image


def _fill(rings: Rings, config: RasterConfig) -> BoolImage:
    return fill_rings(to_pixels(rings.vertices, config), rings.ring_offsets, rings.ring_polygon,
                      config.height_px, config.width_px)


def _boxes(corners: FloatArray, config: RasterConfig) -> BoolImage:
    """Fill boxes ``[Q, 4, 2]`` ego frame."""
    q = corners.shape[0]
    return fill_rings(to_pixels(corners.reshape(-1, 2), config), np.arange(0, 4 * q + 1, 4, dtype=np.int64),
                      np.arange(q, dtype=np.int64), config.height_px, config.width_px)


def _lines(lines: Polylines, config: RasterConfig) -> BoolImage:
    return draw_polylines(Polylines(to_pixels(lines.vertices, config), lines.offsets), config.height_px,
                          config.width_px, config.line_width_px)


def rasterize_frame(frame: EgoFrameScene, config: RasterConfig = RasterConfig()) -> UInt8Array:
    """An ``EgoFrameScene`` -> [C, H, W] uint8 in BEV_CHANNELS order (``config.on_value`` on, 0 off)."""
    config.validate()
    lanes = Polylines(
        np.concatenate([frame.lanes.vertices, frame.connectors.vertices]),
        np.concatenate([frame.lanes.offsets, frame.connectors.offsets[1:] + frame.lanes.offsets[-1]]),
    )
    route = Polylines(frame.route, np.array([0, frame.route.shape[0]], dtype=np.int64))
    masks = [
        _fill(frame.drivable, config),
        _lines(lanes, config),
        _lines(route, config),
        _lines(frame.red_lights, config),
        _boxes(frame.agent_corners, config),
        _boxes(frame.ego_corners[None], config),
    ]
    return (np.stack(masks) * np.uint8(config.on_value)).astype(np.uint8)


def rasterize_bev(
    inputs: SceneInputs, ego_pose: FloatArray, frame_index: int = 0, config: RasterConfig = RasterConfig()
) -> UInt8Array:
    """Scene at scoring frame ``frame_index`` seen from global rear-axle ``ego_pose: [3]`` -> [C, H, W] uint8,
    channels BEV_CHANNELS (drivable area, lane and connector baselines, route centerline, red-light connectors,
    agent boxes, ego box)."""
    return rasterize_frame(ego_frame_scene(inputs, np.asarray(ego_pose, dtype=np.float64), frame_index), config)
