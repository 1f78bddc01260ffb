"""eval.pdm.score end to end on golden scenes: modes, horizons, filter, EC, records, bad input."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import eval.pdm
from eval.pdm import PreviousPlans, score
from eval.pdm.config import ScorerConfig
from eval.pdm.golden import iter_records, proposal_poses, record_to_inputs
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import EgoStates, InputError
from eval.pdm.metrics.scorer import ALL_HORIZONS_S
from eval.pdm.pipeline import config_hash
from eval.pdm.simulate import SimulatorConfig

GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"


@pytest.fixture(scope="module")
def records():
    if not GOLDEN.exists():
        pytest.skip(f"golden file missing: {GOLDEN.name}")
    out = []
    for rec in iter_records(GOLDEN):
        out.append(rec)
        if len(out) == 12:
            break
    return out


def _filtered_record(records):
    """A record where the human filter changes some proposal's sub-score."""
    for rec in records:
        if any(p["results"]["pipeline"]["traffic_light_compliance"] != p["results"]["pipeline_human_filter"]["traffic_light_compliance"]
               or p["results"]["pipeline"]["drivable_area_compliance"] != p["results"]["pipeline_human_filter"]["drivable_area_compliance"]
               or p["results"]["pipeline"]["time_to_collision_within_bound"] != p["results"]["pipeline_human_filter"]["time_to_collision_within_bound"]
               for p in rec["proposals"]):
            return rec
    pytest.fail("no record in the first 12 where the filter changes a metric")


def test_pairwise_pipeline_equals_navsim_on_a_scene(records):
    rec = records[0]
    result = score(record_to_inputs(rec), proposal_poses(rec), human_filter=False)
    for i, p in enumerate(rec["proposals"]):
        g = p["results"]["pipeline"]
        for j, name in enumerate(SUB_SCORES):
            assert result.sub_scores[i, 0, j] == pytest.approx(g[name], abs=1e-6), (p["name"], name)
        assert result.score[i, 0] == pytest.approx(g["pdm_score"], abs=1e-6)
    assert result.record.mode == "pairwise" and result.record.human_filter is False
    assert np.isnan(result.two_frame_extended_comfort).all() and result.human is None
    assert not result.filter_changed.any()


def test_filter_keeps_navsim_stale_score_raw_and_recomputes_the_user_score(records):
    rec = _filtered_record(records)
    result = score(record_to_inputs(rec), proposal_poses(rec), human_filter=True)
    stale = 0
    for i, p in enumerate(rec["proposals"]):
        g = p["results"]["pipeline_human_filter"]
        assert result.navsim_pdm_score_raw[i, 0] == pytest.approx(g["pdm_score"], abs=1e-6)
        assert result.multiplicative_metrics_prod[i, 0] == g["multiplicative_metrics_prod"]
        # without a previous frame: product x (5 EP + 5 TTC + 2 LK + 2 HC) / 14 from the filtered values
        w = np.asarray(g["weighted_metrics"])
        expected = g["multiplicative_metrics_prod"] * (5 * w[0] + 5 * w[1] + 2 * w[2] + 2 * w[3]) / 14
        assert result.score[i, 0] == pytest.approx(expected, abs=1e-6)
        stale += abs(result.score[i, 0] - result.navsim_pdm_score_raw[i, 0]) > 1e-9
    assert result.filter_changed.any() and stale > 0
    assert result.human is not None and result.human.ego_progress[0, 0] == 1.0


def test_pre_151_reproduces_the_stale_product(records):
    rec = _filtered_record(records)
    inputs, poses = record_to_inputs(rec), proposal_poses(rec)
    post = score(inputs, poses, filter_variant="post_151")
    pre = score(inputs, poses, filter_variant="pre_151")
    np.testing.assert_array_equal(pre.sub_scores, post.sub_scores)
    np.testing.assert_array_equal(pre.multiplicative_metrics_prod, pre.unfiltered.multiplicative_metrics_prod)
    assert (pre.score <= post.score + 1e-12).all() and (pre.score < post.score - 1e-9).any()
    assert pre.record.filter_variant == "pre_151"


def test_batch_mode_normalises_progress_over_all_proposals(records):
    rec = records[1]
    inputs, poses = record_to_inputs(rec), proposal_poses(rec)
    batch = score(inputs, poses, mode="batch", human_filter=False)
    golden = {n: r for n, r in zip(rec["scorer_only_batch"]["order"], rec["scorer_only_batch"]["results"])}
    for i, p in enumerate(rec["proposals"]):
        assert batch.metric("ego_progress")[i, 0] == pytest.approx(golden[p["name"]]["ego_progress"], abs=1e-6)
    assert batch.reference.ego_progress[0, 0] == pytest.approx(golden["reference"]["ego_progress"], abs=1e-6)


def test_proposal_equal_to_the_reference_gets_full_progress(records):
    for rec in records[:6]:
        inputs = record_to_inputs(rec)
        poses = np.asarray(rec["reference"]["poses"], dtype=np.float64)[None]
        result = score(inputs, poses, human_filter=False)
        assert result.metric("ego_progress")[0, 0] == 1.0


def test_all_horizons_in_one_call_equal_single_horizon_calls(records):
    rec = records[2]
    inputs, poses = record_to_inputs(rec), proposal_poses(rec)[:6]
    many = score(inputs, poses, horizons_s=ALL_HORIZONS_S)
    assert many.sub_scores.shape == (6, 8, 8) and many.record.horizons_s == ALL_HORIZONS_S
    for j in (0, 3, 7):
        one = score(inputs, poses, horizons_s=(ALL_HORIZONS_S[j],))
        np.testing.assert_array_equal(many.sub_scores[:, j], one.sub_scores[:, 0])
        np.testing.assert_array_equal(many.score[:, j], one.score[:, 0])


def test_extended_comfort_with_the_previous_plans(records):
    rec = next(r for r in records if r["two_frame_pairs"])
    inputs = record_to_inputs(rec)
    names = [p["name"] for p in rec["proposals"]]
    pair = rec["two_frame_pairs"][0]
    prev = pair["previous_initial_state"]
    previous = PreviousPlans(
        EgoStates(np.array([prev["time_us"]]), np.array([prev["state"]])), np.asarray(pair["previous_poses"])[None]
    )
    poses = proposal_poses(rec)[[names.index(pair["current_proposal"])]]
    result = score(inputs, poses, previous=previous)
    assert result.two_frame_extended_comfort[0] == pair["two_frame_extended_comfort"]
    w = result.weighted_metrics[0, 0]
    expected = result.multiplicative_metrics_prod[0, 0] * (5 * w[0] + 5 * w[1] + 2 * w[2] + 2 * w[3] + 2 * w[4]) / 16
    assert w[4] == pair["two_frame_extended_comfort"]
    assert result.score[0, 0] == pytest.approx(expected, abs=1e-15)
    assert result.record.with_extended_comfort


def test_record_names_what_was_computed(records):
    rec = records[0]
    result = score(record_to_inputs(rec), proposal_poses(rec)[:2], mode="batch", horizons_s=(1.0, 4.0))
    r = result.record
    assert (r.mode, r.horizons_s, r.human_filter, r.filter_variant) == ("batch", (1.0, 4.0), True, "post_151")
    assert set(r.library_versions) >= {"numpy", "shapely", "scipy"} and r.toolkit_version
    assert r.config_hash == config_hash(ScorerConfig(), SimulatorConfig())
    assert config_hash(dataclasses.replace(ScorerConfig(), lane_keeping_deviation_limit_m=0.6), SimulatorConfig()) != r.config_hash


def test_bad_input_names_token_and_field(records):
    rec = records[0]
    inputs, poses = record_to_inputs(rec), proposal_poses(rec)[:2]
    token = inputs.token
    nan = poses.copy()
    nan[1, 3, 0] = np.nan
    cases = [
        (dict(poses=nan), "poses"),
        (dict(poses=poses[:, :, :2]), "poses"),
        (dict(poses=poses[:0]), "poses"),
        (dict(poses=poses, mode="sequential"), "mode"),
        (dict(poses=poses, horizons_s=()), "horizons_s"),
    ]
    for kwargs, field_name in cases:
        with pytest.raises(InputError, match=rf"scene {token}: {field_name}"):
            score(inputs, **kwargs)
    bad_layers = inputs.map.layers.copy()
    bad_layers[0] = "ROADWAY"
    with pytest.raises(InputError, match=rf"scene {token}: map.layers: unknown"):
        score(dataclasses.replace(inputs, map=dataclasses.replace(inputs.map, layers=bad_layers)), poses)
    empty = inputs.map.subset(np.zeros(0, dtype=np.int64))
    with pytest.raises(InputError, match=rf"scene {token}: map.layers: the map has no drivable polygon"):
        score(dataclasses.replace(inputs, map=empty), poses)
    past = dataclasses.replace(inputs.past, time_us=inputs.past.time_us[::-1].copy())
    with pytest.raises(InputError, match=rf"scene {token}: past.time_us: timestamps must be strictly increasing"):
        score(dataclasses.replace(inputs, past=past), poses)
    assert eval.pdm.score is score


def test_golden_command_reports_full_agreement_on_the_dev_file():
    if not GOLDEN.exists():
        pytest.skip(f"golden file missing: {GOLDEN.name}")
    done = subprocess.run(
        [sys.executable, "-m", "dreamerad", "golden", str(GOLDEN), "--workers", "2"],
        capture_output=True, text=True, timeout=600,
    )
    last = done.stdout.strip().splitlines()[-1]
    agreed, total = last.removeprefix("agreement: ").removesuffix(" proposals").split("/")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert agreed == total == "3775"


GOLDEN_10HZ = GOLDEN.with_name("navsim_pdm_dev_10hz.jsonl.gz")


def test_golden_command_reports_full_agreement_on_the_40_pose_file():
    """0.1 s proposals (40 poses): pipeline with and without the filter, scorer alone, subsampled_8. The human filter
    simulates the logged human future at its own 0.5 s, not at the proposals' interval (NavSim's
    ``human_trajectory`` keeps its sampling): scoring it at 0.1 s broke lane keeping in 101 of the 491."""
    if not GOLDEN_10HZ.exists():
        pytest.skip(f"golden file missing: {GOLDEN_10HZ.name}")
    done = subprocess.run(
        [sys.executable, "-m", "dreamerad", "golden", str(GOLDEN_10HZ)], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "agreement: 491/491 proposals"
    assert "subsampled_8" in done.stdout and "pipeline_human_filter" in done.stdout


def test_the_human_filter_scores_the_human_future_at_0_5_s_whatever_the_proposal_interval(records):
    rec = records[0]
    inputs = record_to_inputs(rec)
    poses8 = proposal_poses(rec)[:3]
    t = 0.1 * np.arange(1, 41)
    dense = np.stack([np.stack([np.interp(t, 0.5 * np.arange(0, 9), np.concatenate([[0.0], p[:, k]]))
                                for k in range(3)], axis=-1) for p in poses8])  # fmt: skip
    at_8 = score(inputs, poses8, human_filter=True)
    at_40 = score(inputs, dense, interval_s=0.1, human_filter=True)
    assert at_8.human.progress_raw_m[0, 0] > 5.0  # the human drives on over the 4 s
    assert np.array_equal(at_8.human.progress_raw_m, at_40.human.progress_raw_m)
    assert np.array_equal(at_8.human.lane_keeping, at_40.human.lane_keeping)
    np.testing.assert_array_equal(at_8.filter_changed.any(axis=-1), at_40.filter_changed.any(axis=-1))


@pytest.mark.parametrize("count", [7, 40])
def test_golden_proposals_of_an_unexpected_shape_are_an_error_naming_record_and_proposal(records, count):
    """8 poses at 0.5 s or 40 at 0.1 s: anything else is refused, never reshaped into other proposals."""
    rec = dict(records[0])
    proposals = [dict(p) for p in rec["proposals"]]
    proposals[1]["poses"] = [[float(i), 0.0, 0.0] for i in range(count)]  # 40 poses declared at 0.5 s: wrong too
    rec["proposals"] = proposals
    with pytest.raises(ValueError, match=rf"{rec['scene_id']}: proposal 1: poses of shape \({count}, 3\), expected \(8, 3\)"):
        proposal_poses(rec)


def test_golden_command_fails_and_names_a_tampered_value(records, tmp_path):
    import gzip
    import json

    rec = json.loads(json.dumps(records[0]))
    p = rec["proposals"][0]
    p["results"]["scorer_only_pair"]["lane_keeping"] = 1.0 - p["results"]["scorer_only_pair"]["lane_keeping"]
    path = tmp_path / "tampered.jsonl.gz"
    with gzip.open(path, "wt") as handle:
        handle.write(json.dumps(rec) + "\n")
    done = subprocess.run([sys.executable, "-m", "dreamerad", "golden", str(path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert f"{rec['scene_id']} / {p['name']} / scorer_only_pair / lane_keeping" in done.stdout
    n = len(rec["proposals"])
    assert done.stdout.strip().splitlines()[-1] == f"agreement: {n - 1}/{n} proposals"


def test_ddc_explanations_name_the_off_route_polygon_holding_the_ego(records):
    import shapely

    from eval.pdm.geometry import BBCoordsIndex, ego_coords

    named = 0
    for rec in records:
        inputs = record_to_inputs(rec)
        result = score(inputs, proposal_poses(rec), human_filter=False)
        explanation = result.unfiltered.explanations["driving_direction_compliance"]
        polygons = dict(zip(inputs.map.tokens.tolist(), inputs.map.polygons.to_shapely()))
        layers = dict(zip(inputs.map.tokens.tolist(), inputs.map.layers.tolist()))
        centers = ego_coords(result.simulated_states, inputs.vehicle)[:, :, BBCoordsIndex.CENTER]
        for i in np.flatnonzero(explanation.time_idx[:, 0] >= 0):
            token = explanation.cause[i, 0]
            if not token:
                continue
            named += 1
            x, y = centers[i, explanation.time_idx[i, 0]]
            assert shapely.contains_xy(polygons[token], x, y)
            assert token not in inputs.route.lane_ids.tolist() and layers[token] != "INTERSECTION"
    assert named > 0
