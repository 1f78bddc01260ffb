"""On 200 synthetic scenes x their filtered vocabularies every discrete metric takes each of its values >= 20 times."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader
from dreamerad_data.labels.schema import ALLOWED_VALUES, METRIC_COLUMNS
from dreamerad_data.scene_shards import read_scenes, scene_writer
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, training_futures

MIN_COUNT = 20


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """A k = 100 vocabulary from 400 training scenes; the first 200 of them labelled with the default filter."""
    root = tmp_path_factory.mktemp("values")
    synth(400, 21, "train", root / "train", shard_size=200, progress=False)
    with scene_writer(root / "scenes", {"subset": "first 200 of train"}, 100) as writer:
        for scene in itertools.islice(read_scenes(root / "train"), 200):
            writer.write(scene)
    vocabulary = build_vocabulary(training_futures(root / "train"), KMeansConfig(k=100, seed=0))
    result = run_labels(root / "scenes", vocabulary, root / "labels", config=LabelConfig(), workers=2)
    samples = list(LabelReader(root / "labels", shuffle=False))
    return result, samples


def test_every_metric_takes_each_allowed_value_at_least_20_times(labelled):
    result, samples = labelled
    assert result.scenes_total == 200
    values = np.concatenate([s["sub_scores"][s["valid"]] for s in samples])  # [candidates, H, 8]
    counts = {
        name: {v: int((values[:, :, j] == v).sum()) for v in ALLOWED_VALUES[name]}
        for j, name in enumerate(METRIC_COLUMNS)
        if name in ALLOWED_VALUES
    }
    too_rare = {name: c for name, c in counts.items() if min(c.values()) < MIN_COUNT}
    assert not too_rare, counts
    for j, name in enumerate(METRIC_COLUMNS):  # nothing outside the allowed values
        if name in ALLOWED_VALUES:
            assert np.isin(values[:, :, j], ALLOWED_VALUES[name]).all(), name
    ep = values[:, :, METRIC_COLUMNS.index("ep")]
    assert ((ep >= 0) & (ep <= 1)).all() and (ep < 1).sum() >= MIN_COUNT and (ep == 1).sum() >= MIN_COUNT


def test_filtered_vocabularies_are_padded_to_k_and_count_survivors(labelled):
    _, samples = labelled
    for s in samples:
        assert s["valid"].shape == (256,)
        assert (s["candidate_index"][~s["valid"]] == -1).all()
