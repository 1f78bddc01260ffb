"""Figures of one or more panels (a strip over the horizon) with a shared colour bar, legend and notes."""

from __future__ import annotations

from typing import Any

from dreamerad_data.render.draw import (
    COLOURS,
    DEFAULT_VIEW,
    Overlay,
    ViewConfig,
    draw_panel,
    require_matplotlib,
)
from dreamerad_data.render.geometry import EgoFrameScene


def _legend(fig: Any, types: set[str]) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.patheffects import withStroke

    handles = [Patch(facecolor=COLOURS["drivable"], edgecolor=COLOURS["drivable_edge"], label="drivable"),
               Line2D([], [], color=COLOURS["lane"], linewidth=1.0, linestyle=(0, (5, 4)), label="lane centre",
                      path_effects=[withStroke(linewidth=2.6, foreground=COLOURS["drivable_edge"])]),
               Line2D([], [], color=COLOURS["connector"], linewidth=1.0, linestyle=(0, (2, 2)), label="connector"),
               Line2D([], [], color=COLOURS["route"], linewidth=5, alpha=0.3, label="route"),
               Line2D([], [], color=COLOURS["red"], linewidth=2.4, label="red light"),
               Patch(facecolor=COLOURS["ego"], label="ego"),
               Line2D([], [], color=COLOURS["human"], linestyle=(0, (4, 2)), marker="o", markersize=3,
                      markerfacecolor="white", label="human future"),
               Line2D([], [], color="black", marker="x", linestyle="none", label="failing step")]
    handles += [Patch(facecolor=COLOURS.get(t, COLOURS["GENERIC_OBJECT"]), label=t.lower()) for t in sorted(types)]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5), fontsize=7, frameon=False)


def scene_figure(frames: list[EgoFrameScene], overlays: list[Overlay], view: ViewConfig = DEFAULT_VIEW,
                 suptitle: str = "") -> Any:
    """One panel per frame (a strip when several) with a shared colour bar and legend -> matplotlib Figure."""
    return scene_figure_parts(frames, overlays, view, suptitle)[0]


def scene_figure_parts(frames: list[EgoFrameScene], overlays: list[Overlay], view: ViewConfig = DEFAULT_VIEW,
                       suptitle: str = "") -> tuple[Any, list[Any], list[list[Any]]]:
    """``scene_figure`` -> (Figure, its panel axes, each panel's moving artists for ``update_moving``)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(frames)
    width = view.panel_in * view.side_m * 2 / (view.front_m + view.back_m)
    fig = Figure(figsize=(n * width + 1.2, view.panel_in + 1.3), dpi=view.dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)[0]
    mappable, moving = None, []
    for ax, frame, overlay in zip(axes, frames, overlays):
        panel_mappable, panel_moving = draw_panel(ax, frame, overlay, view)
        mappable = panel_mappable or mappable
        moving.append(panel_moving)
    if mappable is not None:
        bar = fig.colorbar(mappable, ax=list(axes), shrink=0.8, aspect=30, pad=0.01)
        bar.set_label(overlays[0].candidates.label if overlays[0].candidates else "", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    types = set().union(*[set(f.agent_types.tolist()) for f in frames])
    _legend(fig, types)
    notes = overlays[0].notes
    title = "\n".join(([suptitle] if suptitle else []) + list(notes))
    if title:
        fig.suptitle(title, fontsize=8, family="monospace")
    return fig, list(axes), moving
