"""``dreamerad export gtrs``: GTRS's per-token score pickle from ``--all-candidates`` labels (keys, dtypes, shapes,
values equal to the labels read back with LabelReader), and the refusals."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig, all_candidates_config
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader

#: The keys of GTRS's ``gen_vocab_score.py`` pickle, in its order.
GTRS_KEYS = ["no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
             "traffic_light_compliance", "ego_progress", "time_to_collision_within_bound", "lane_keeping",
             "history_comfort", "pdm_score"]


def _vocabulary() -> np.ndarray:
    """12 straight and curved arcs ``[12, 8, 3]`` at 0.5 s."""
    t = np.arange(1, 9) * 0.5
    rows = []
    for speed in (2.0, 7.0, 12.0):
        for kappa in (-0.02, 0.0, 0.02, 0.05):
            s = speed * t
            h = kappa * s
            x = s if kappa == 0 else np.sin(h) / kappa
            y = np.zeros_like(s) if kappa == 0 else (1 - np.cos(h)) / kappa
            rows.append(np.stack([x, y, h], axis=-1))
    return np.stack(rows)


VOCAB = _vocabulary()


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    root = tmp_path_factory.mktemp("gtrs")
    synth(3, 4, "train", root / "scenes", shard_size=3, progress=False)
    whole = run_labels(root / "scenes", VOCAB, root / "whole", workers=0, row_group_scenes=2,
                       config=LabelConfig(filter=all_candidates_config(len(VOCAB)), human_filter=True))
    filtered = run_labels(root / "scenes", VOCAB, root / "filtered", workers=0,
                          config=LabelConfig(filter=FilterConfig(k=len(VOCAB))))
    return root, whole.out, filtered.out


def _export(labels: str, out: Path, *extra: str) -> dict:
    main(["export", "gtrs", "--labels", str(labels), "--out", str(out), *extra])
    with open(out, "rb") as handle:
        return pickle.load(handle)


@pytest.mark.parametrize("horizon", [4.0, 2.0])
def test_pickle_keys_dtypes_shapes_and_values_are_the_labels(labelled, tmp_path, capsys, horizon):
    _root, whole, _filtered = labelled
    data = _export(whole, tmp_path / "scores.pkl", "--horizon", str(horizon))
    assert "human filter on (post_151)" in capsys.readouterr().out
    rows = list(LabelReader(whole, shuffle=False))
    assert list(data) == [r["token"] for r in rows] and len(data) == 3
    h = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0].index(horizon)
    for row in rows:
        entry = data[row["token"]]
        assert list(entry) == GTRS_KEYS
        for i, key in enumerate(GTRS_KEYS):
            values = entry[key]
            assert isinstance(values, np.ndarray) and values.dtype == np.float16 and values.shape == (len(VOCAB),)
            ours = row["score"][:, h] if key == "pdm_score" else row["sub_scores"][:, h, i]
            np.testing.assert_array_equal(values, ours.astype(np.float16), err_msg=key)
        # the discrete metrics are exact in float16, EP and the score within its rounding
        np.testing.assert_array_equal(entry["no_at_fault_collisions"].astype(np.float32), row["sub_scores"][:, h, 0])
        np.testing.assert_allclose(entry["pdm_score"], row["score"][:, h], atol=1e-3)
    assert np.ptp(np.concatenate([data[t]["pdm_score"] for t in data])) > 0  # not all one value


def test_export_refuses_filtered_labels_a_missing_horizon_and_an_existing_file(labelled, tmp_path, capsys):
    _root, whole, filtered = labelled
    cases = [
        (["--labels", str(filtered), "--out", str(tmp_path / "a.pkl")], "--all-candidates"),
        (["--labels", str(whole), "--out", str(tmp_path / "b.pkl"), "--horizon", "3.3"], "--horizon 3.3"),
        (["--labels", str(whole), "--out", str(tmp_path / "c.json")], "--out must end in .pkl"),
        (["--labels", str(whole), "--out", str(Path(whole) / "inside.pkl")], "lies inside"),
    ]
    for args, needle in cases:
        with pytest.raises(SystemExit) as exit_info:
            main(["export", "gtrs", *args])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, err
    out = tmp_path / "d.pkl"
    out.write_bytes(b"keep")
    with pytest.raises(SystemExit):
        main(["export", "gtrs", "--labels", str(whole), "--out", str(out)])
    assert out.read_bytes() == b"keep" and "--overwrite" in capsys.readouterr().err
    main(["export", "gtrs", "--labels", str(whole), "--out", str(out), "--overwrite"])
    assert len(pickle.loads(out.read_bytes())) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.pkl"]
