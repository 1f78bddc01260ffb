"""Matplotlib drawing of an ``EgoFrameScene`` for people: map, lights, agents, ego, trajectories, candidates.

Plot axes: horizontal = ego left-right (left on the left, ``u = -y``), vertical = ego forward (``v = x``), metres.
matplotlib is imported inside the functions (extra ``viz``), so importing this module needs nothing extra.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dreamerad_data.extras import require
from dreamerad_data.render.geometry import EgoFrameScene, Polylines, Rings
from eval.pdm.inputs import FloatArray, IntArray

#: Fill / edge colours (hex) of the scene layers and of agents by nuPlan TrackedObjectType.
COLOURS: dict[str, str] = {
    "background": "#f4f4f2", "drivable": "#d9d9d6", "drivable_edge": "#9a9a96", "intersection": "#c9c9c5",
    "crosswalk": "#eeeeee", "lane": "#fdfdfd", "connector": "#a9a9a4", "route": "#3a7bd5", "red": "#e0301e",
    "green": "#2ca02c", "ego": "#1f3b73", "human": "#111111",
    "VEHICLE": "#f28e2b", "PEDESTRIAN": "#b07aa1", "BICYCLE": "#59a14f", "TRAFFIC_CONE": "#edc948",
    "BARRIER": "#9c755f", "CZONE_SIGN": "#edc948", "GENERIC_OBJECT": "#bab0ac", "EGO": "#1f3b73",
}
#: Seconds of constant-velocity motion drawn ahead of each agent.
MOTION_ARROW_S: float = 1.0


def require_matplotlib() -> Any:
    """Import matplotlib, or MissingPackageError naming the ``viz`` extra (figures use the Agg canvas, no pyplot)."""
    require("matplotlib", "drawing")
    import matplotlib

    return matplotlib


@dataclass(frozen=True)
class ViewConfig:
    """What a figure shows: ``front_m`` ahead and ``back_m`` behind the rear axle, ``side_m`` either side [m];
    panel size ``panel_in`` [inch] and ``dpi``."""

    front_m: float = 55.0
    back_m: float = 15.0
    side_m: float = 30.0
    panel_in: float = 7.0
    dpi: int = 110


#: The default view of figures.
DEFAULT_VIEW = ViewConfig()


@dataclass(frozen=True)
class CandidateOverlay:
    """Candidates to draw: ``paths: [P, N, 2]`` ego-frame (x, y) [m] incl. the origin, ``values: [P]`` the label
    (colour), ``fail_xy: [P, 2]`` ego-frame position of each candidate's failing step (NaN where it passed),
    ``fail_frame: [P]`` its 0.1 s frame (-1 none), ``label`` the colour-bar title, ``vmin``/``vmax`` its range."""

    paths: FloatArray
    values: FloatArray
    fail_xy: FloatArray
    fail_frame: IntArray
    label: str
    vmin: float = 0.0
    vmax: float = 1.0
    cmap: str = "RdYlGn"


@dataclass(frozen=True)
class Overlay:
    """Trajectories on top of the scene: ``human: [N, 2]`` ego-frame human future (with origin), candidates."""

    human: FloatArray | None = None
    candidates: CandidateOverlay | None = None
    title: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)


def _uv(xy: FloatArray) -> FloatArray:
    """Ego-frame (x, y) [..., 2] -> plot (u, v) = (-y, x)."""
    return np.stack([-xy[..., 1], xy[..., 0]], axis=-1)


def _signed_area(ring: FloatArray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def rings_path(rings: Rings) -> Any:
    """One compound matplotlib Path of all rings, exteriors counter-clockwise and holes clockwise (non-zero fill =
    union of the polygons, holes kept)."""
    from matplotlib.path import Path

    verts, codes = [], []
    first_of_polygon = np.ones(rings.num_rings, dtype=bool)
    first_of_polygon[1:] = rings.ring_polygon[1:] != rings.ring_polygon[:-1]
    for r in range(rings.num_rings):
        ring = _uv(rings.ring(r))
        if ring.shape[0] < 3:
            continue
        want_ccw = bool(first_of_polygon[r])
        if (_signed_area(ring) > 0) != want_ccw:
            ring = ring[::-1]
        verts.append(np.vstack([ring, ring[:1]]))
        codes.append([Path.MOVETO] + [Path.LINETO] * (ring.shape[0] - 1) + [Path.CLOSEPOLY])
    if not verts:
        return None
    return Path(np.concatenate(verts), np.concatenate(codes).astype(np.uint8))


def _segments(lines: Polylines) -> list[FloatArray]:
    return [_uv(lines.line(i)) for i in range(lines.count) if lines.offsets[i + 1] - lines.offsets[i] >= 2]


def draw_map(ax: Any, frame: EgoFrameScene) -> None:
    """Drivable area, intersections, crosswalks, lanes, connectors and the route on ``ax`` (what never moves)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import PathPatch

    for rings, face, edge, z in ((frame.drivable, COLOURS["drivable"], COLOURS["drivable_edge"], 1),
                                 (frame.intersections, COLOURS["intersection"], "none", 2),
                                 (frame.crosswalks, COLOURS["crosswalk"], "none", 2)):
        path = rings_path(rings)
        if path is not None:
            ax.add_patch(PathPatch(path, facecolor=face, edgecolor=edge, linewidth=0.6, zorder=z))
    ax.add_collection(LineCollection(_segments(frame.lanes), colors=COLOURS["lane"], linewidths=1.0,
                                     linestyles=(0, (5, 4)), zorder=3))
    ax.add_collection(LineCollection(_segments(frame.connectors), colors=COLOURS["connector"], linewidths=0.6,
                                     linestyles=(0, (2, 3)), zorder=3))
    ax.plot(*_uv(frame.route).T, color=COLOURS["route"], linewidth=5, alpha=0.25, solid_capstyle="round",
            zorder=4, label="route")


def draw_moving(ax: Any, frame: EgoFrameScene) -> list[Any]:
    """What changes per frame -> its artists: lit connectors (green, red), agents as oriented boxes coloured by
    type with the front edge darkened and 1 s motion arrows, and the ego box."""
    from matplotlib.collections import LineCollection, PolyCollection

    artists = [
        ax.add_collection(LineCollection(_segments(frame.green_lights), colors=COLOURS["green"], linewidths=1.6,
                                         alpha=0.7, zorder=5)),
        ax.add_collection(LineCollection(_segments(frame.red_lights), colors=COLOURS["red"], linewidths=2.4,
                                         zorder=5)),
    ]

    corners = _uv(frame.agent_corners)
    colours = [COLOURS.get(str(t), COLOURS["GENERIC_OBJECT"]) for t in frame.agent_types]
    if corners.shape[0]:
        artists.append(ax.add_collection(PolyCollection(list(corners), facecolors=colours, edgecolors="#333333",
                                                        linewidths=0.7, alpha=0.9, zorder=6)))
        artists.append(ax.add_collection(LineCollection(list(corners[:, :2]), colors="#222222", linewidths=1.8,
                                                        zorder=7)))
        centre = corners.mean(axis=1)
        motion = _uv(frame.agent_velocity) * MOTION_ARROW_S
        moving = np.linalg.norm(motion, axis=1) > 0.3
        if moving.any():
            artists.append(ax.quiver(centre[moving, 0], centre[moving, 1], motion[moving, 0], motion[moving, 1], angles="xy",
                      scale_units="xy", scale=1.0, color="#444444", width=0.003, headwidth=4,
                                     zorder=7))
    ego = _uv(frame.ego_corners)
    artists.append(ax.add_collection(PolyCollection([ego], facecolors=COLOURS["ego"], edgecolors="black",
                                                    linewidths=0.8, zorder=9)))
    artists.extend(ax.plot(*ego[:2].T, color="white", linewidth=1.8, zorder=10))
    return artists


def draw_candidates(ax: Any, candidates: CandidateOverlay) -> Any:
    """Candidate paths coloured by their value (best on top) and an 'x' at each failing step -> the mappable."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    norm = Normalize(candidates.vmin, candidates.vmax)
    cmap = colormaps[candidates.cmap]
    order = np.argsort(np.nan_to_num(candidates.values, nan=-np.inf), kind="stable")
    paths = _uv(candidates.paths[order])
    lines = LineCollection(list(paths), cmap=cmap, norm=norm, linewidths=1.4, alpha=0.85, zorder=11)
    lines.set_array(candidates.values[order])
    ax.add_collection(lines)
    ends = paths[:, -1]
    ax.scatter(ends[:, 0], ends[:, 1], c=candidates.values[order], cmap=cmap, norm=norm, s=10, zorder=12,
               edgecolors="none")
    failed = np.isfinite(candidates.fail_xy).all(axis=1)
    if failed.any():
        fail = _uv(candidates.fail_xy[failed])
        ax.scatter(fail[:, 0], fail[:, 1], marker="x", s=36, c=candidates.values[failed], cmap=cmap, norm=norm,
                   linewidths=2.2, zorder=13)
        ax.scatter(fail[:, 0], fail[:, 1], marker="x", s=36, color="black", linewidths=0.6, zorder=14,
                   label="failing step")
    return lines


def update_moving(ax: Any, old: list[Any], frame: EgoFrameScene, title: str) -> list[Any]:
    """Replace a panel's moving artists ``old`` by those of ``frame`` and retitle it -> the new artists."""
    for artist in old:
        artist.remove()
    ax.set_title(title, fontsize=9)
    return draw_moving(ax, frame)


def draw_panel(ax: Any, frame: EgoFrameScene, overlay: Overlay, view: ViewConfig) -> tuple[Any, list[Any]]:
    """Everything of one panel on ``ax`` -> (the candidates' mappable or None, the moving artists)."""
    ax.set_facecolor(COLOURS["background"])
    draw_map(ax, frame)
    moving = draw_moving(ax, frame)
    mappable = None
    if overlay.candidates is not None and overlay.candidates.paths.shape[0]:
        mappable = draw_candidates(ax, overlay.candidates)
    if overlay.human is not None:
        human = _uv(overlay.human).T
        ax.plot(*human, color="white", linewidth=3.0, alpha=0.8, zorder=15)
        ax.plot(*human, color=COLOURS["human"], linewidth=1.3, linestyle=(0, (4, 2)), marker="o", markersize=3,
                markerfacecolor="white", zorder=16, label="human future")
    ax.set_xlim(-view.side_m, view.side_m)
    ax.set_ylim(-view.back_m, view.front_m)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.set_xlabel("left  <-  lateral [m]  ->  right", fontsize=8)
    ax.set_ylabel("forward [m]", fontsize=8)
    if overlay.title:
        ax.set_title(overlay.title, fontsize=9)
    return mappable, moving
