"""``dreamerad render``: a bird's-eye view of one scene in its ego frame, candidates coloured by a label.

``render_scene`` is the plain typed function (returns what it wrote); the click command is a thin wrapper.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click

from dreamerad_data.render.candidates import METRICS, candidate_source, candidates_for_scene
from dreamerad_data.scene_shards import find_scene, open_scene_shards

#: GIF frames when ``--frames`` is not given for a .gif output.
DEFAULT_GIF_FRAMES = 21


@dataclass(frozen=True)
class RenderResult:
    """What ``render_scene`` wrote: the image path, its kind (png | gif), panels or frames, candidates drawn and
    where their colours came from (labels | scored | none)."""

    out: Path
    kind: str
    frames: int
    candidates: int
    source: str


def render_scene(
    scenes: str | Path,
    token: str,
    out: str | Path,
    labels: str | Path | None = None,
    candidates: str = "human",
    metric: str = "epdms",
    horizon_s: float = 4.0,
    frames: int = 1,
) -> RenderResult:
    """Render scene ``token`` of shard directory ``scenes`` to ``out`` (.png: ``frames`` panels; .gif: ``frames``
    animation frames over the horizon)."""
    from dreamerad_data.render.draw import require_matplotlib
    from dreamerad_data.render.scene_view import render_figure, save_gif

    if metric not in METRICS:
        raise ValueError(f"--metric must be one of {', '.join(METRICS)}, got {metric!r}")
    if not 0.0 < horizon_s <= 4.0:
        raise ValueError(f"--horizon must lie in (0, 4] s, got {horizon_s}")
    if frames < 1:
        raise ValueError(f"--frames must be >= 1, got {frames}")
    path = Path(out)
    kind = "gif" if path.suffix.lower() == ".gif" else "png"
    if path.suffix.lower() not in (".png", ".gif"):
        raise ValueError(f"--out must end in .png or .gif, got {path.name!r}")
    require_matplotlib()
    source = candidate_source(candidates, labels)
    manifest = open_scene_shards(scenes)
    if manifest.total_rows == 0:
        raise ValueError(f"--scenes {scenes}: the scene set is empty")
    scene = find_scene(scenes, token)
    scores = candidates_for_scene(scene, source)
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "gif":
        count = frames if frames > 1 else DEFAULT_GIF_FRAMES
        save_gif(scene, path, scores, metric, horizon_s, count)
    else:
        count = frames
        render_figure(scene, scores, metric, horizon_s, count).savefig(path)
    return RenderResult(path, kind, count, int(scores.poses.shape[0]), scores.source)


# ---------------------------------------------------------------- click wrapper


@click.command("render")
@click.option("--scenes", type=click.Path(path_type=Path), required=True, help="Scene shard directory.")
@click.option("--token", required=True, help="Token of the scene to draw.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output image (.png or .gif).")
@click.option("--labels", type=click.Path(path_type=Path), default=None,
              help="Label shard directory colouring the candidates (needs --candidates VOCAB.npy).")
@click.option("--candidates", default="human", show_default=True,
              help="'human' or a vocabulary .npy; scored with eval.pdm unless --labels is given.")
@click.option("--metric", type=click.Choice(METRICS), default="epdms", show_default=True,
              help="Label that colours the candidates.")
@click.option("--horizon", "horizon_s", type=float, default=4.0, show_default=True, help="Label horizon [s].")
@click.option("--frames", type=int, default=1, show_default=True,
              help="Panels of a strip over the horizon (.png) or frames of an animation (.gif).")
def render(scenes: Path, token: str, out: Path, labels: Path | None, candidates: str, metric: str,
           horizon_s: float, frames: int) -> None:
    """Draw one scene as a bird's-eye view in its ego frame (needs the 'viz' extra)."""
    result = render_scene(scenes, token, out, labels, candidates, metric, horizon_s, frames)
    click.echo(f"rendered {token} ({result.candidates} candidates, colours from {result.source}, "
               f"{result.frames} {'frames' if result.kind == 'gif' else 'panels'}) to {result.out}")
