"""Counterfactual evaluation machinery (numpy): physical baselines, per-action BEV truth, IoU, action sensitivity.

Shape letters: ``C`` raster channels, ``H`` x ``W`` pixels, ``F`` future frames (8, 0.5 .. 4 s), ``A`` actions
(candidates), ``V`` vocabulary entries. Ego-frame poses are (x forward [m], y left [m], heading [rad]).

1. Baselines a world model must beat: ``hold_last_frame`` (the last history raster, repeated) and ``warp_raster``
   (the last raster re-sampled by the known ego motion: the map moves right, agents are frozen in place).
2. ``counterfactual_truth``: five named candidates (keep lane, change lane left / right, brake, accelerate) built
   from the human future, snapped to their nearest vocabulary entries, and the BEV rasters the scene would show
   under each: the ego from its LQR + bicycle simulated states, the agents log-replayed (they do not react).
3. ``raster_iou`` per channel and ``action_sensitivity``: how much better the prediction under an action matches
   that action's truth than the predictions under the other actions do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import affine_transform

from dreamerad_data.latents.frames import (
    candidate_frame_poses,
    frame_actions,
    frame_poses,
    future_rasters,
    simulate_candidates,
)
from dreamerad_data.latents.schema import FRAME_INTERVAL_S, FRAMES, HISTORY_FRAMES
from dreamerad_data.render.raster import RasterConfig, UInt8Array
from eval.pdm.inputs import FloatArray, IntArray, SceneInputs, StateIndex

BoolImage = npt.NDArray[np.bool_]

#: Future frames per clip (0.5 .. 4 s).
FUTURE_FRAMES: int = len(FRAMES) - HISTORY_FRAMES
#: Candidate names, in the order of ``CounterfactualSet`` rows.
CANDIDATE_NAMES: tuple[str, ...] = ("keep_lane", "change_left", "change_right", "brake", "accelerate")


@dataclass(frozen=True)
class CandidateConfig:
    """How the five named candidates depart from the human future."""

    #: Lateral shift of a lane change [m] (a typical lane width), reached at ``lane_change_s``.
    lane_change_m: float = 3.5
    lane_change_s: float = 4.0
    #: Braking to a stop and accelerating, along the human future's path [m/s^2].
    brake_mps2: float = 3.0
    accelerate_mps2: float = 1.5


# --- 1. Baselines ------------------------------------------------------------------------------------------------


def _warp_map(ego_motion: FloatArray, config: RasterConfig) -> tuple[FloatArray, FloatArray]:
    """Index map of ``warp_raster``: (row, column) of the next frame -> source (row, column) in this frame,
    ``source = matrix @ target + offset``.

    ``rasterize_bev`` puts the centre of pixel (r, c) at ego ``x = fo + (H/2 - 1/2 - r) m``,
    ``y = (W/2 - 1/2 - c) m``, i.e. ``p = q - m u`` with ``u = (r, c)``, ``q = (fo + (H/2 - 1/2) m, (W/2 - 1/2) m)``.
    A next-frame point ``p1`` lies at ``p0 = R p1 + d`` in this frame, so ``u0 = R u1 + (q - R q - d) / m``.
    """
    dx, dy, dtheta = (float(v) for v in ego_motion)
    m = config.m_per_px
    c, s = np.cos(dtheta), np.sin(dtheta)
    rotation = np.array([[c, -s], [s, c]])
    q = np.array([config.forward_offset_m + (config.height_px / 2.0 - 0.5) * m, (config.width_px / 2.0 - 0.5) * m])
    return rotation, (q - rotation @ q - np.array([dx, dy])) / m


def warp_raster(raster: npt.NDArray, ego_motion: FloatArray, config: RasterConfig) -> npt.NDArray:
    """Raster ``[C, H, W]`` (uint8 or float) of one frame and ``ego_motion [3]`` (dx [m], dy [m], dtheta [rad]: the
    next frame's pose in this frame's ego coordinates) -> ``[C, H, W]`` of the same dtype: every channel re-sampled
    into the next ego frame, bilinear, 0 outside this frame's image (uint8 rounded)."""
    raster = np.asarray(raster)
    if raster.ndim != 3 or raster.shape[1:] != (config.height_px, config.width_px):
        raise ValueError(f"raster: expected [C, {config.height_px}, {config.width_px}], got {list(raster.shape)}")
    ego_motion = np.asarray(ego_motion, dtype=np.float64)
    if ego_motion.shape != (3,) or not np.isfinite(ego_motion).all():
        raise ValueError(f"ego_motion: expected 3 finite numbers (dx, dy, dtheta), got {ego_motion}")
    rotation, offset = _warp_map(ego_motion, config)
    matrix = np.eye(3)
    matrix[1:, 1:] = rotation
    out = affine_transform(raster.astype(np.float64), matrix, offset=np.concatenate([[0.0], offset]), order=1,
                           mode="constant", cval=0.0)
    if raster.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(raster.dtype)


def warp_in_view(ego_motion: FloatArray, config: RasterConfig) -> BoolImage:
    """``[H, W]`` bool: next-frame pixels whose ``warp_raster`` source lies inside this frame's image (both
    bilinear neighbours inside, so the warped value is not blended with the zero fill)."""
    rotation, offset = _warp_map(np.asarray(ego_motion, dtype=np.float64), config)
    rows, cols = np.meshgrid(np.arange(config.height_px), np.arange(config.width_px), indexing="ij")
    src_r = rotation[0, 0] * rows + rotation[0, 1] * cols + offset[0]
    src_c = rotation[1, 0] * rows + rotation[1, 1] * cols + offset[1]
    return (src_r >= 0) & (src_r <= config.height_px - 1) & (src_c >= 0) & (src_c <= config.width_px - 1)


def hold_last_frame(raster: npt.NDArray, frames: int = FUTURE_FRAMES) -> npt.NDArray:
    """The hold baseline: the last history raster ``[C, H, W]`` repeated -> ``[frames, C, H, W]``."""
    raster = np.asarray(raster)
    return np.repeat(raster[None], frames, axis=0)


def warp_rollout(raster: npt.NDArray, actions: FloatArray, config: RasterConfig) -> npt.NDArray:
    """The warp baseline over a rollout: the last history raster ``[C, H, W]`` and the actions ``[F, 3]`` of frames
    0..F-1 (``frame_actions`` rows) -> ``[F, C, H, W]``, frame k the raster warped once by the composed motion from
    frame 0 to frame k (no blur accumulates)."""
    actions = np.asarray(actions, dtype=np.float64)
    pose = np.zeros(3)
    out = []
    for action in actions:
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pose = np.array([pose[0] + c * action[0] - s * action[1], pose[1] + s * action[0] + c * action[1],
                         pose[2] + action[2]])
        out.append(warp_raster(raster, pose, config))
    return np.stack(out)


# --- 2. Counterfactual truth ---------------------------------------------------------------------------------------


def _path(human_future: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The human future's path from the origin: arc lengths ``[9]`` and poses ``[9, 3]`` (heading unwrapped)."""
    poses = np.concatenate([np.zeros((1, 3)), human_future], axis=0)
    poses[:, 2] = np.unwrap(poses[:, 2])
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))]), poses


def along_path(human_future: FloatArray, distance_m: FloatArray) -> FloatArray:
    """Ego-frame poses ``[N, 3]`` at arc lengths ``distance_m [N]`` along the human future's path (origin, then its
    8 poses); past its end (or on a path shorter than 1 cm) straight on along the last heading."""
    s, poses = _path(np.asarray(human_future, dtype=np.float64))
    distance_m = np.asarray(distance_m, dtype=np.float64)
    if s[-1] < 1e-2:
        heading = np.full_like(distance_m, poses[-1, 2])
        return np.stack([distance_m * np.cos(heading), distance_m * np.sin(heading), heading], axis=-1)
    keep = np.concatenate([[True], np.diff(s) > 1e-6])
    s, poses = s[keep], poses[keep]
    inside = np.minimum(distance_m, s[-1])
    x, y = np.interp(inside, s, poses[:, 0]), np.interp(inside, s, poses[:, 1])
    heading = np.interp(inside, s, poses[:, 2])
    beyond = np.maximum(distance_m - s[-1], 0.0)
    return np.stack([x + beyond * np.cos(heading), y + beyond * np.sin(heading), heading], axis=-1)


def named_candidates(human_future: FloatArray, speed_mps: float, config: CandidateConfig = CandidateConfig()
                     ) -> FloatArray:
    """The five named ego-frame targets ``[5, 8, 3]`` at 0.5 .. 4 s, ``CANDIDATE_NAMES`` order:

    keep lane: the human future; change left / right: the human future shifted by +/- ``lane_change_m`` along its
    left normal, ramped smoothly (3u^2 - 2u^3, u = t / ``lane_change_s``), heading turned by the ramp's slope;
    brake: from ``speed_mps`` decelerating at ``brake_mps2`` to a stop along the human path; accelerate: from
    ``speed_mps`` at ``accelerate_mps2`` along it.
    """
    future = np.asarray(human_future, dtype=np.float64)
    t = FRAME_INTERVAL_S * np.arange(1, FUTURE_FRAMES + 1)
    v0 = max(float(speed_mps), 0.0)
    # Lane changes: offset(s) along the normal of the human path.
    u = np.clip(t / config.lane_change_s, 0.0, 1.0)
    ramp, slope = 3 * u**2 - 2 * u**3, 6 * (u - u**2) / config.lane_change_s
    normal = np.stack([-np.sin(future[:, 2]), np.cos(future[:, 2])], axis=-1)
    speed = np.maximum(np.linalg.norm(np.diff(np.concatenate([np.zeros((1, 2)), future[:, :2]]), axis=0), axis=1)
                       / FRAME_INTERVAL_S, 0.5)
    changes = []
    for sign in (1.0, -1.0):
        shifted = future.copy()
        shifted[:, :2] += sign * config.lane_change_m * ramp[:, None] * normal
        shifted[:, 2] += np.arctan2(sign * config.lane_change_m * slope, speed)
        changes.append(shifted)
    # Brake and accelerate: distance travelled under constant acceleration (braking stops at v = 0).
    t_stop = v0 / config.brake_mps2
    tb = np.minimum(t, t_stop)
    brake = along_path(future, v0 * tb - 0.5 * config.brake_mps2 * tb**2)
    accelerate = along_path(future, v0 * t + 0.5 * config.accelerate_mps2 * t**2)
    return np.stack([future, *changes, brake, accelerate])


def nearest_vocabulary(targets: FloatArray, vocabulary: FloatArray) -> IntArray:
    """Targets ``[P, 8, 3]`` and vocabulary ``[V, 8, 3]`` -> ``[P]`` index of the entry with the least mean L2 of
    the 8 (x, y) positions (heading not compared)."""
    d = np.linalg.norm(targets[:, None, :, :2] - vocabulary[None, :, :, :2], axis=-1).mean(axis=-1)
    return np.argmin(d, axis=1).astype(np.int64)


@dataclass(frozen=True)
class CounterfactualSet:
    """One scene's ground truth under ``A`` named candidates.

    ``names: [A] str``; ``vocabulary_index: [A] int64`` the entry each candidate snapped to; ``targets: [A, 8, 3]``
    the named ego-frame targets before snapping; ``frame_poses: [A, 12, 3]`` global rear-axle poses of frames -3..8
    (history shared, future from the entry's simulated states); ``actions: [A, 12, 3]`` (``frame_actions``);
    ``rasters: [A, 8, C, H, W] uint8`` BEV truth of frames 1..8 (agents log-replayed).
    """

    names: tuple[str, ...]
    vocabulary_index: IntArray
    targets: FloatArray
    frame_poses: FloatArray
    actions: FloatArray
    rasters: UInt8Array

    def validate(self) -> None:
        """Shapes agree across fields."""
        a = len(self.names)
        expected = {"vocabulary_index": (a,), "targets": (a, FUTURE_FRAMES, 3), "frame_poses": (a, len(FRAMES), 3),
                    "actions": (a, len(FRAMES), 3)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"CounterfactualSet.{name}: expected shape {shape}, got {getattr(self, name).shape}")
        if self.rasters.ndim != 5 or self.rasters.shape[:2] != (a, FUTURE_FRAMES) or self.rasters.dtype != np.uint8:
            raise ValueError(f"CounterfactualSet.rasters: expected uint8 [{a}, {FUTURE_FRAMES}, C, H, W], got "
                             f"{self.rasters.dtype} {list(self.rasters.shape)}")


def counterfactual_truth(inputs: SceneInputs, vocabulary: FloatArray, config: RasterConfig,
                         candidates: CandidateConfig = CandidateConfig()) -> CounterfactualSet:
    """Scene, vocabulary ``[V, 8, 3]`` and raster geometry -> the ``CounterfactualSet`` of ``CANDIDATE_NAMES``."""
    vocabulary = np.asarray(vocabulary, dtype=np.float64)
    if vocabulary.ndim != 3 or vocabulary.shape[1:] != (FUTURE_FRAMES, 3):
        raise ValueError(f"vocabulary: expected [V, {FUTURE_FRAMES}, 3], got {list(vocabulary.shape)}")
    # 1. Named targets from the human future and the initial speed; snap each to the vocabulary.
    targets = named_candidates(inputs.human_future, float(inputs.initial_state[StateIndex.VELOCITY_X]), candidates)
    index = nearest_vocabulary(targets, vocabulary)
    # 2. Simulate the entries as the scorer does; frame poses share the logged history.
    history = frame_poses(inputs)[:HISTORY_FRAMES]
    poses = candidate_frame_poses(history, simulate_candidates(inputs, vocabulary[index]))
    # 3. Render frames 1..8 from each candidate's own poses; agents replay the log.
    rasters = np.stack([future_rasters(inputs, p[HISTORY_FRAMES:], config) for p in poses])
    out = CounterfactualSet(CANDIDATE_NAMES, index, targets, poses, np.stack([frame_actions(p) for p in poses]),
                            rasters)
    out.validate()
    return out


# --- 3. Metrics ------------------------------------------------------------------------------------------------------


def _on(raster: npt.NDArray, threshold: float) -> npt.NDArray[np.bool_]:
    """uint8 rasters are read as value / 255, float ones as given (probabilities)."""
    raster = np.asarray(raster)
    values = raster / 255.0 if raster.dtype == np.uint8 else raster
    return values > threshold


def raster_iou(prediction: npt.NDArray, truth: npt.NDArray, threshold: float = 0.5) -> FloatArray:
    """Per-channel IoU ``[C]`` of rasters ``[..., C, H, W]`` (uint8 as value / 255, float as probabilities; on
    where > ``threshold``) pooled over the leading axes; NaN where both are empty (as ``dreamerad imagine``)."""
    pred, true = _on(prediction, threshold), _on(truth, threshold)
    if pred.shape != true.shape or pred.ndim < 3:
        raise ValueError(f"raster_iou: prediction {list(pred.shape)} and truth {list(true.shape)} must be equal "
                         "[..., C, H, W]")
    axes = tuple(i for i in range(pred.ndim) if i != pred.ndim - 3)
    inter = np.logical_and(pred, true).sum(axis=axes).astype(np.float64)
    union = np.logical_or(pred, true).sum(axis=axes).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, np.nan)


def iou_matrix(predictions: npt.NDArray, truths: npt.NDArray, channels: tuple[int, ...] | None = None,
               threshold: float = 0.5) -> FloatArray:
    """Predictions and truths ``[A, ..., C, H, W]`` -> ``[A, A]``: entry (p, t) the mean IoU (over ``channels``,
    default all; NaN channels skipped) of the prediction under action p against the truth under action t."""
    predictions, truths = np.asarray(predictions), np.asarray(truths)
    a = predictions.shape[0]
    pick = slice(None) if channels is None else list(channels)
    out = np.empty((a, a))
    for p in range(a):
        for t in range(a):
            iou = raster_iou(predictions[p], truths[t], threshold)[pick]
            out[p, t] = np.nanmean(iou) if np.isfinite(iou).any() else np.nan
    return out


def action_sensitivity(iou_matrix: FloatArray) -> float:
    """``iou_matrix [A, A]`` (row: prediction under action p, column: truth under action t) -> the mean over ordered
    pairs a != a' of IoU(pred a, truth a) - IoU(pred a', truth a). 0 for a predictor that ignores the action;
    > 0 when each action's prediction matches its own truth best."""
    m = np.asarray(iou_matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 2:
        raise ValueError(f"iou_matrix: expected [A, A] with A >= 2, got {list(m.shape)}")
    gain = np.diagonal(m)[None, :] - m
    return float(gain[~np.eye(m.shape[0], dtype=bool)].mean())


__all__ = [
    "CANDIDATE_NAMES", "CandidateConfig", "CounterfactualSet", "action_sensitivity", "along_path",
    "counterfactual_truth", "hold_last_frame", "iou_matrix", "named_candidates", "nearest_vocabulary",
    "raster_iou", "warp_in_view", "warp_raster", "warp_rollout",
]
