"""Which vocabulary candidates of each scene get latent clips: the valid candidates of the scene's label row.

Trajectory ids of a latent shard: 0 is the human drive, ``1 + v`` the vocabulary entry ``v`` (CANDIDATE_ID_OFFSET).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.vocab import vocabulary_hash
from eval.pdm.inputs import FloatArray, IntArray

#: trajectory_id of the logged human drive.
HUMAN_TRAJECTORY_ID = 0
#: trajectory_id = CANDIDATE_ID_OFFSET + vocabulary index.
CANDIDATE_ID_OFFSET = 1


def vocabulary_entry(vocabulary: FloatArray) -> dict[str, Any]:
    """The manifest's ``{"hash", "size"}`` of a ``[V, 8, 3]`` vocabulary (the label manifest's entry)."""
    return {"hash": vocabulary_hash(vocabulary), "size": int(vocabulary.shape[0]), "poses": int(vocabulary.shape[1])}


def label_candidates(labels_dir: str | Path, vocabulary: FloatArray, max_candidates: int | None = None) -> dict[str, IntArray]:
    """Scene token -> vocabulary indices ``[K]`` of its valid label candidates in slot order (first
    ``max_candidates`` of them); ValueError naming --labels and --vocab when the label vocabulary is another one."""
    if max_candidates is not None and max_candidates < 0:
        raise ValueError(f"--max-candidates must be >= 0, got {max_candidates}")
    recorded = open_label_shards(labels_dir).config.get("vocabulary") or {}
    expected = vocabulary_entry(vocabulary)
    if recorded.get("hash") != expected["hash"]:
        raise ValueError(
            f"--labels {labels_dir} were made with vocabulary hash {recorded.get('hash')!r} (size {recorded.get('size')}), "
            f"--vocab has hash {expected['hash']!r} (size {expected['size']})"
        )
    out: dict[str, IntArray] = {}
    for sample in LabelReader(labels_dir, shuffle=False):
        indices = np.asarray(sample["candidate_index"], dtype=np.int64)[np.asarray(sample["valid"], dtype=bool)]
        out[sample["token"]] = indices if max_candidates is None else indices[:max_candidates]
    return out


def candidate_trajectory_ids(indices: IntArray) -> IntArray:
    """Vocabulary indices ``[K]`` -> latent-shard trajectory ids ``[K]`` (1 + index)."""
    return np.asarray(indices, dtype=np.int64) + CANDIDATE_ID_OFFSET
