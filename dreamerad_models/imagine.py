"""``dreamerad imagine``: roll the world model out for one scene and trajectory, decode, compare with the truth.

Steps: the scene's twelve frame poses (human, or a vocabulary candidate's simulated states as in latent shards),
ground-truth rasters of every frame, the autoencoder's latents of the history frames -3..0, ``rollout`` of the 8
future latents from the actions of frames -3..7 in ``steps`` Euler steps each, decoded rasters (logit > 0), and per
channel IoU and latent MSE against the ground truth. The figure (matplotlib, extra ``viz``) shows the ground truth
above the imagined frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import numpy.typing as npt
import torch

from dreamerad_data.latents import HISTORY_FRAMES
from dreamerad_data.latents.frames import (
    candidate_frame_poses,
    frame_actions,
    frame_poses,
    frame_rasters,
    simulate_candidates,
)
from dreamerad_data.render.draw import require_matplotlib
from dreamerad_data.render.raster import BEV_CHANNELS
from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import find_scene
from dreamerad_data.vocab import load_vocabulary
from dreamerad_models.autoencoder import Autoencoder
from dreamerad_models.shortcut import step_counts
from dreamerad_models.train_autoencoder import load_autoencoder, raster_config
from dreamerad_models.train_world_model import load_world_model
from dreamerad_models.world_model import WorldModel
from eval.pdm.inputs import FloatArray

BoolArray = npt.NDArray[np.bool_]

#: RGB [0, 1] of each BEV channel when painted, in BEV_CHANNELS order (later channels paint over earlier ones).
CHANNEL_RGB: tuple[tuple[float, float, float], ...] = (
    (0.80, 0.80, 0.78),  # drivable_area
    (0.45, 0.45, 0.45),  # lanes
    (0.23, 0.48, 0.84),  # route
    (0.88, 0.19, 0.12),  # red_lights
    (0.95, 0.56, 0.17),  # agents
    (0.12, 0.62, 0.24),  # ego
)


@dataclass(frozen=True)
class ImagineResult:
    """One imagined rollout: ``iou [6]`` per channel (BEV_CHANNELS order; NaN where truth and prediction are both
    empty), ``latent_mse`` over the 8 frames, the figure path, and the arrays: ``truth`` and ``imagined`` ``[8, 6,
    H, W]`` bool."""

    token: str
    trajectory: str
    steps: int
    iou: FloatArray
    latent_mse: float
    out: Path
    truth: BoolArray
    imagined: BoolArray

    def summary(self) -> str:
        """One line: where, what, mean IoU and each channel's, latent MSE."""
        per_channel = ", ".join(f"{n} {v:.2f}" for n, v in zip(BEV_CHANNELS, self.iou))
        return (f"{self.out}: {self.token} {self.trajectory}, {self.steps}-step imagination of 8 frames: mean IoU "
                f"{np.nanmean(self.iou):.3f} ({per_channel}), latent MSE {self.latent_mse:.4f}")


def channel_iou(predicted: BoolArray, truth: BoolArray) -> FloatArray:
    """Per-channel IoU ``[C]`` of boolean rasters ``[..., C, H, W]`` pooled over the leading axes (NaN where both
    are empty)."""
    axes = tuple(i for i in range(predicted.ndim) if i != predicted.ndim - 3)
    inter = np.logical_and(predicted, truth).sum(axis=axes).astype(np.float64)
    union = np.logical_or(predicted, truth).sum(axis=axes).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, np.nan)


def raster_rgb(raster: BoolArray) -> FloatArray:
    """Boolean raster ``[6, H, W]`` -> RGB image ``[H, W, 3]`` in [0, 1] (white background, CHANNEL_RGB)."""
    image = np.ones(raster.shape[1:] + (3,), dtype=np.float64)
    for channel, rgb in zip(raster, CHANNEL_RGB):
        image[channel] = rgb
    return image


def parse_trajectory(spec: str, vocabulary: str | Path | None) -> int | None:
    """``human`` -> None, ``vocab:IDX`` -> IDX (needs ``--vocab``); ValueError naming --trajectory otherwise."""
    if spec == "human":
        return None
    prefix = "vocab:"
    if not spec.startswith(prefix) or not spec[len(prefix):].isdigit():
        raise ValueError(f"--trajectory must be 'human' or 'vocab:IDX', got {spec!r}")
    if vocabulary is None:
        raise ValueError(f"--trajectory {spec} needs --vocab")
    return int(spec[len(prefix):])


def trajectory_poses(scene: Scene, index: int | None, vocabulary: FloatArray | None) -> FloatArray:
    """Global poses ``[12, 3]`` of frames -3..8: the human drive, or vocabulary entry ``index`` simulated."""
    poses = frame_poses(scene.inputs)
    if index is None or vocabulary is None:
        return poses
    if not 0 <= index < vocabulary.shape[0]:
        raise ValueError(f"--trajectory vocab:{index}: the vocabulary has {vocabulary.shape[0]} entries")
    simulated = simulate_candidates(scene.inputs, vocabulary[index][None])
    return candidate_frame_poses(poses[:HISTORY_FRAMES], simulated)[0]


@torch.no_grad()
def encode_frames(autoencoder: Autoencoder, rasters: npt.NDArray[np.uint8]) -> torch.Tensor:
    """Rasters ``[B, F, 6, H, W]`` uint8 -> latents ``[B, F, L, C]`` (every frame encoded in one batch)."""
    b, f = rasters.shape[:2]
    latents = autoencoder.encode(torch.from_numpy(rasters.reshape(b * f, *rasters.shape[2:])))
    return latents.view(b, f, *latents.shape[1:])


def imagine_rasters(
    autoencoder: Autoencoder, model: WorldModel, rasters: npt.NDArray[np.uint8], actions: FloatArray, steps: int,
    generator: torch.Generator | None = None, step_input: float | None = None,
) -> tuple[BoolArray, torch.Tensor, torch.Tensor]:
    """Rasters ``[B, 12, 6, H, W]`` uint8 and actions ``[B, 12, 3]`` -> (imagined rasters ``[B, 8, 6, H, W]`` bool,
    imagined latents ``[B, 8, L, C]``, encoded true future latents ``[B, 8, L, C]``); ``step_input`` as in
    ``WorldModel.rollout``."""
    b = rasters.shape[0]
    latents = encode_frames(autoencoder, rasters)
    history = latents[:, :HISTORY_FRAMES]
    acts = torch.from_numpy(np.asarray(actions, dtype=np.float32)[:, :-1])
    future = model.rollout(history, acts, steps=steps, generator=generator, step_input=step_input)
    logits = autoencoder.decode(future.reshape(-1, *future.shape[2:]))
    imagined = (logits > 0).numpy().reshape(b, -1, *logits.shape[1:])
    return imagined, future, latents[:, HISTORY_FRAMES:]


def save_strip(truth: BoolArray, imagined: BoolArray, out: Path, title: str, rows: dict[str, BoolArray] | None = None,
               imagined_label: str = "imagined") -> Path:
    """PNG of ``truth`` above ``imagined`` (each ``[8, 6, H, W]`` bool), plus any further named rows."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    named = {"ground truth": truth, imagined_label: imagined, **(rows or {})}
    frames = truth.shape[0]
    fig = Figure(figsize=(1.3 * frames + 1.0, 1.45 * len(named) + 0.4), dpi=80, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(named), frames, squeeze=False)
    for r, (name, images) in enumerate(named.items()):
        for k in range(frames):
            ax = axes[r, k]
            ax.imshow(raster_rgb(images[k]), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"{0.5 * (k + 1):.1f} s", fontsize=8)
            if k == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(title, fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def imagine(
    scenes: str | Path,
    autoencoder: str | Path,
    world_model: str | Path,
    token: str,
    trajectory: str = "human",
    vocabulary: str | Path | None = None,
    steps: int = 1,
    out: str | Path = "rollout.png",
    seed: int = 0,
) -> ImagineResult:
    """Imagine the 8 future frames of scene ``token`` along ``trajectory`` in ``steps`` steps per frame; save the
    ground-truth / imagined strip at ``out`` (.png); return IoU per channel and latent MSE."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out must end in .png, got {out.name!r}")
    index = parse_trajectory(trajectory, vocabulary)
    # 1. Models; the world model must read the autoencoder's latents.
    ae, ae_train = load_autoencoder(autoencoder)
    model, _ = load_world_model(world_model)
    ae_shape = (ae.config.latent_tokens, ae.config.latent_channels)
    wm_shape = (model.config.latent_tokens, model.config.latent_channels)
    if ae_shape != wm_shape:
        raise ValueError(f"--world-model {world_model} reads latents [L, C] = {list(wm_shape)}, --autoencoder "
                         f"{autoencoder} writes {list(ae_shape)}")
    if steps not in step_counts(model.config.max_steps):
        raise ValueError(f"--steps must be one of {step_counts(model.config.max_steps)}, got {steps}")
    # 2. The scene, the trajectory's frame poses, ground-truth rasters and actions.
    try:
        scene = find_scene(scenes, token)
    except ValueError as exc:
        raise ValueError(f"--token {token}: {exc}") from None
    vocab = None if index is None or vocabulary is None else load_vocabulary(vocabulary)
    poses = trajectory_poses(scene, index, vocab)
    raster = raster_config(ae.config.image_px, float(ae_train["m_per_px"]))
    rasters = frame_rasters(scene.inputs, poses, raster)
    actions = frame_actions(poses)
    # 3. Encode the history, roll out, decode; compare.
    generator = torch.Generator().manual_seed(seed)
    imagined, future, true_future = imagine_rasters(ae, model, rasters[None], actions[None], steps, generator)
    truth = rasters[None, HISTORY_FRAMES:] > 0
    iou = channel_iou(imagined[0], truth[0])
    mse = float((future - true_future).pow(2).mean())
    # 4. Figure.
    save_strip(truth[0], imagined[0], out, f"{token}  {trajectory}  {steps}-step  mean IoU {np.nanmean(iou):.2f}")
    return ImagineResult(token, trajectory, steps, iou, mse, out, truth[0], imagined[0])


_PATH = click.Path(path_type=Path)


@click.command("imagine")
@click.option("--scenes", type=_PATH, required=True, help="Scene shard directory.")
@click.option("--autoencoder", type=_PATH, required=True, help="Autoencoder checkpoint (.pt).")
@click.option("--world-model", type=_PATH, required=True, help="World-model checkpoint (.pt).")
@click.option("--token", required=True, help="Token of the scene.")
@click.option("--trajectory", default="human", show_default=True, help="'human' or 'vocab:IDX' (needs --vocab).")
@click.option("--vocab", "vocabulary", type=_PATH, default=None, help="Vocabulary .npy for vocab:IDX.")
@click.option("--steps", type=int, default=1, show_default=True, help="Euler steps per frame (1, 2, 4, ..., K_max).")
@click.option("--out", type=_PATH, default=Path("rollout.png"), show_default=True, help="Output image (.png).")
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed of the rollout.")
def imagine_command(scenes: Path, autoencoder: Path, world_model: Path, token: str, trajectory: str,
                    vocabulary: Path | None, steps: int, out: Path, seed: int) -> None:
    """Decode the world model's imagined 8 frames beside the ground-truth rasters."""
    result = imagine(scenes, autoencoder, world_model, token, trajectory, vocabulary, steps, out, seed)
    click.echo(result.summary())
