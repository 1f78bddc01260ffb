"""Shared trainer plumbing: one optimiser step, checkpoints that carry their model and training configs."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, TypeVar

import torch

Model = TypeVar("Model", bound=torch.nn.Module)


def optimiser_step(optimiser: torch.optim.Optimizer, loss: torch.Tensor) -> float:
    """Zero grads, backprop ``loss``, step; returns the loss value."""
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return float(loss.item())


def save_checkpoint(path: str | Path, model: torch.nn.Module, model_config: dict[str, Any],
                    train_config: dict[str, Any], extra: dict[str, Any] | None = None) -> Path:
    """Write weights beside both configs and any ``extra`` entries (e.g. EMA weights; parent folders created);
    returns the path. The file appears whole or not at all (written beside it, then renamed), so a killed run
    never leaves a truncated checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"model": model.state_dict(), "model_config": model_config, "train_config": train_config}
    partial = path.with_name(path.name + ".partial")
    torch.save({**state, **(extra or {})}, partial)
    os.replace(partial, path)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict (weights only, CPU): ``model``, ``model_config``, ``train_config``."""
    return torch.load(path, map_location="cpu", weights_only=True)


def load_model(
    path: str | Path, build: Callable[[dict[str, Any]], Model], weights: str = "model"
) -> tuple[Model, dict[str, Any]]:
    """Checkpoint -> (``build(model_config)`` with the ``weights`` entry loaded, in eval mode; its train config)."""
    state = load_checkpoint(path)
    if weights not in state:
        raise ValueError(f"{path}: the checkpoint has no {weights!r} weights")
    model = build(state["model_config"])
    model.load_state_dict(state[weights])
    return model.eval(), state["train_config"]
