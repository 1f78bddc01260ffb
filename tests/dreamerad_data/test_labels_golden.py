"""The label gate: ``run_labels`` on the golden dev scenes, with each scene's own proposals as its candidate set,
reproduces every ``results.horizons`` value of the golden file (pairwise with the reference, 8 horizons)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from dreamerad_data.scene_shards import scene_writer
from eval.pdm.golden import iter_records, proposal_poses, record_to_inputs
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.metrics.scorer import ALL_HORIZONS_S


def golden_scene(record: dict[str, Any]) -> Scene:
    """A golden record wrapped as a Scene (identity from the record, provenance 'golden')."""
    inputs = record_to_inputs(record)
    split = str(record.get("split") or "dev")
    identity = SceneIdentity(
        token=inputs.token, log_name="golden", timestamp_us=inputs.time_us,
        split=split if split in ("train", "val", "test", "dev") else "dev", kind=str(record.get("category") or "golden"),
    )
    return Scene(identity=identity, inputs=inputs, provenance=Provenance("golden", "eval.pdm.golden"))


def write_golden_scenes(path: Path, out: Path, shard_size: int = 64) -> list[dict[str, Any]]:
    """Write every record of a golden file as scene shards under ``out``; returns the records."""
    records = list(iter_records(path))
    with scene_writer(out, {"source": "golden", "file": path.name}, shard_size) as writer:
        for record in records:
            scene = golden_scene(record)
            scene.validate()
            writer.write(scene)
    return records


def golden_vocabulary(records: list[dict[str, Any]]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """All records' proposals stacked as one vocabulary ``[V, 8, 3]`` and each scene's own rows of it."""
    poses = [proposal_poses(r) for r in records]
    starts = np.concatenate([[0], np.cumsum([p.shape[0] for p in poses])])
    candidates = {str(r["scene_id"]): np.arange(starts[i], starts[i + 1]) for i, r in enumerate(records)}
    return np.concatenate(poses), candidates


# ---------------------------------------------------------------- the gate

#: Scores within 1e-6, the discrete metrics exactly. EP within 5e-6: the golden horizons were scored on NavSim's
#: stored states, ours on our own simulation (equal to 5e-6 m); at short horizons the progress denominators are a
#: few metres, so EP moves by up to ~2e-6. At most 1 % of EP values may differ by more than 1e-6.
SCORE_TOL = 1e-6
EP_TOL = 5e-6
EP_STRICT_TOL = 1e-6


@pytest.fixture(scope="module")
def golden_labels(golden_dev_path, tmp_path_factory):
    root = tmp_path_factory.mktemp("golden_labels")
    records = write_golden_scenes(golden_dev_path, root / "scenes")
    vocabulary, candidates = golden_vocabulary(records)
    result = run_labels(root / "scenes", vocabulary, root / "labels", candidates=candidates, workers=0,
                        config=LabelConfig(), shard_size=64)
    labels = {s["token"]: s for s in LabelReader(root / "labels", shuffle=False)}
    return records, labels, result


def test_labels_reproduce_every_golden_horizon_value(golden_labels):
    records, labels, result = golden_labels
    assert result.scenes_total == len(records)
    mismatches, compared, ep_loose, ep_total = [], 0, 0, 0
    for record in records:
        sample = labels[str(record["scene_id"])]
        n = len(record["proposals"])  # sets of unequal size are padded to the largest: slots n.. are padding
        assert sample["valid"][:n].all() and not sample["valid"][n:].any()
        assert (sample["candidate_index"][n:] == -1).all()
        for i, proposal in enumerate(record["proposals"]):
            for j, h in enumerate(ALL_HORIZONS_S):
                golden = proposal["results"]["horizons"][f"{h:.1f}"]
                ours = dict(zip(SUB_SCORES, sample["sub_scores"][i, j]))
                ours["pdm_score"] = sample["score"][i, j]
                for name, value in ours.items():
                    compared += 1
                    tol = {"ego_progress": EP_TOL, "pdm_score": SCORE_TOL}.get(name, 0.0)
                    diff = abs(float(value) - float(golden[name]))
                    if name == "ego_progress":
                        ep_total += 1
                        ep_loose += diff > EP_STRICT_TOL
                    if diff > tol:
                        mismatches.append((record["scene_id"], proposal["name"], h, name, float(value), golden[name]))
    assert compared == sum(len(r["proposals"]) for r in records) * len(ALL_HORIZONS_S) * 9
    assert not mismatches, mismatches[:10]
    assert ep_loose <= 0.01 * ep_total, (ep_loose, ep_total)


def test_golden_labels_record_mode_horizons_and_filter(golden_labels):
    _, _, result = golden_labels
    config = open_label_shards(result.out).config
    assert config["labels"]["mode"] == "pairwise"
    assert config["labels"]["human_filter"] is False
    assert config["labels"]["horizons_s"] == list(ALL_HORIZONS_S)
    assert config["candidates"].startswith("given:")
