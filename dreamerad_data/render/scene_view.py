"""A scene (with optional scored candidates) -> BEV figure, strip of frames, or GIF, in the initial ego frame."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dreamerad_data.render.candidates import (
    METRIC_TITLES,
    CandidateScores,
    fail_points,
    failing_frames,
    metric_values,
)
from dreamerad_data.render.draw import (
    DEFAULT_VIEW,
    CandidateOverlay,
    Overlay,
    ViewConfig,
    require_matplotlib,
    update_moving,
)
from dreamerad_data.render.figure import scene_figure, scene_figure_parts
from dreamerad_data.render.geometry import ego_frame_scene, ego_poses_over_horizon
from dreamerad_data.scene import Scene
from eval.pdm.inputs import FRAME_INTERVAL_S, FloatArray, IntArray, SceneInputs


def candidate_overlay(scores: CandidateScores, metric: str, horizon_s: float, ego_pose: FloatArray) -> CandidateOverlay:
    """Candidate paths (origin prepended), their ``metric`` at ``horizon_s`` and failing steps, ego frame."""
    poses = scores.poses[:, :, :2]
    paths = np.concatenate([np.zeros((poses.shape[0], 1, 2)), poses], axis=1)
    frames = failing_frames(scores, metric, horizon_s)
    values = metric_values(scores, metric, horizon_s)
    return CandidateOverlay(paths=paths, values=values, fail_xy=fail_points(scores, frames, ego_pose),
                            fail_frame=frames, label=f"{METRIC_TITLES[metric]} @ {horizon_s:g} s ({scores.source})")


def panel_frames(num_panels: int, horizon_s: float) -> IntArray:
    """Scoring frames of ``num_panels`` panels spread evenly over [0, horizon]: [num_panels] int."""
    last = round(horizon_s / FRAME_INTERVAL_S)
    if num_panels <= 1:
        return np.zeros(1, dtype=np.int64)
    return np.round(np.linspace(0, last, num_panels)).astype(np.int64)


def _human_path(inputs: SceneInputs) -> FloatArray:
    return np.concatenate([np.zeros((1, 2)), inputs.human_future[:, :2]], axis=0)


def _notes(scene: Scene, overlay: CandidateOverlay | None) -> tuple[str, ...]:
    inputs = scene.inputs
    lines = [(f"{scene.identity.kind}  {scene.identity.log_name}  agents {inputs.agents.num_agents}  "
              f"speed {float(np.hypot(*inputs.initial_state[3:5])):.1f} m/s")]
    if overlay is not None and overlay.values.size:
        failed = int((overlay.fail_frame >= 0).sum())
        lines.append(f"{overlay.values.size} candidates  best {np.nanmax(overlay.values):.3f}  "
                     f"mean {np.nanmean(overlay.values):.3f}  with a failing step {failed}")
    return tuple(lines)


def scene_figures_data(
    scene: Scene, scores: CandidateScores | None, metric: str, horizon_s: float, frame_indices: IntArray
) -> tuple[list[Any], list[Overlay]]:
    """The ``EgoFrameScene`` and ``Overlay`` of every panel: view fixed at the initial pose, agents and lights at
    each frame, the ego box at the human pose of that frame."""
    inputs = scene.inputs
    origin = inputs.initial_state[:3]
    ego_track = ego_poses_over_horizon(inputs)
    cand = None if scores is None else candidate_overlay(scores, metric, horizon_s, origin)
    notes = _notes(scene, cand)
    frames, overlays = [], []
    for t in frame_indices:
        t = int(t)
        frames.append(ego_frame_scene(inputs, origin, t, ego_track[min(t, ego_track.shape[0] - 1)]))
        title = f"{scene.token}   t = {t * FRAME_INTERVAL_S:.1f} s"
        overlays.append(Overlay(human=_human_path(inputs), candidates=cand, title=title, notes=notes))
    return frames, overlays


def render_figure(
    scene: Scene, scores: CandidateScores | None = None, metric: str = "epdms", horizon_s: float = 4.0,
    num_panels: int = 1, view: ViewConfig = DEFAULT_VIEW,
) -> Any:
    """One scene -> a matplotlib Figure of ``num_panels`` panels over the horizon (1: the planning frame)."""
    frames, overlays = scene_figures_data(scene, scores, metric, horizon_s, panel_frames(num_panels, horizon_s))
    return scene_figure(frames, overlays, view)


def save_gif(
    scene: Scene, out: str | Path, scores: CandidateScores | None = None, metric: str = "epdms",
    horizon_s: float = 4.0, num_frames: int = 21, view: ViewConfig = DEFAULT_VIEW,
) -> Path:
    """Write an animated GIF of ``num_frames`` frames over the horizon (one panel each); returns the path."""
    require_matplotlib()
    from PIL import Image

    times = panel_frames(num_frames, horizon_s)
    frames, overlays = scene_figures_data(scene, scores, metric, horizon_s, times)
    fig, axes, moving = scene_figure_parts(frames[:1], overlays[:1], view)
    fig.canvas.draw()
    fig.set_layout_engine("none")  # keep the first frame's layout: only the moving artists change
    images = []
    for i, (frame, overlay) in enumerate(zip(frames, overlays)):
        if i:
            moving[0] = update_moving(axes[0], moving[0], frame, overlay.title)
            fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3]))
    path = Path(out)
    duration_ms = int(1000 * horizon_s / max(num_frames - 1, 1))
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)
    return path
