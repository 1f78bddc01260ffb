"""NavSim metric-cache and submission import: golden equality, allow-list safety, named errors, CLI end to end."""

from __future__ import annotations

import csv
import lzma
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import NAVSIM_FIXTURES, NAVSIM_LOGS_FIXTURES, REPO_ROOT
from navsim_repickle import drop_fields, rewrite_cache
from scene_factory import assert_same

from dreamerad_data.commands.importers import import_group, import_navsim_cache
from dreamerad_data.importers import unpickle as up
from dreamerad_data.importers.navsim import (
    CacheError,
    import_cache,
    iter_cache,
    load_metric_cache,
    read_cache_index,
)
from dreamerad_data.importers.submission import (
    POSE_COLUMNS,
    Submission,
    SubmissionError,
    load_submission,
    read_submission_csv,
    write_submission_table,
)
from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import read_scenes
from eval.pdm.golden import iter_records, record_to_inputs
from eval.pdm.inputs import TrafficLightStatus, VehicleParameters

#: Red-light scene of the fixtures (dev_0001) and its one red on-route connector.
RED_TOKEN, RED_CONNECTOR = "2c3dcf05250d4dc8", "52533"


@pytest.fixture(scope="session")
def navsim_fixtures() -> Path:
    """The NavSim fixture folder; skipped (a failure in CI) when the shared material is absent."""
    if not (NAVSIM_FIXTURES / "metric_cache" / "metadata").is_dir():
        pytest.skip(f"NavSim fixtures not found at ../shared/fixtures/navsim ({NAVSIM_FIXTURES.name})")
    return NAVSIM_FIXTURES


@pytest.fixture(scope="session")
def cache_dir(navsim_fixtures: Path) -> Path:
    return navsim_fixtures / "metric_cache"


@pytest.fixture(scope="session")
def imported(cache_dir: Path) -> list[Scene]:
    return import_cache(cache_dir)


@pytest.fixture(scope="session")
def scene_rows(navsim_fixtures: Path) -> dict[str, dict[str, str]]:
    with open(navsim_fixtures / "scenes.csv", newline="") as handle:
        return {row["token"]: row for row in csv.DictReader(handle)}


@pytest.fixture(scope="session")
def golden_by_token(golden_dev_path: Path, scene_rows: dict[str, dict[str, str]]) -> dict[str, dict]:
    by_scene = {r["scene_id"]: r for r in iter_records(golden_dev_path)}
    return {token: by_scene[row["scene_id"]] for token, row in scene_rows.items()}


@pytest.fixture()
def cache_copy(cache_dir: Path, tmp_path: Path) -> Path:
    """A writable copy of the fixture cache."""
    return Path(shutil.copytree(cache_dir, tmp_path / "metric_cache"))


def _entry_path(cache: Path, token: str) -> Path:
    (path,) = cache.glob(f"*/*/{token}/metric_cache.pkl")
    return path


def _rewrite_pickle(path: Path, old: bytes, new: bytes) -> None:
    """Replace bytes of equal length inside the decompressed pickle and write it back as xz."""
    assert len(old) == len(new)
    data = lzma.decompress(path.read_bytes())
    assert old in data
    path.write_bytes(lzma.compress(data.replace(old, new), preset=0))


# ---------------------------------------------------------------- index and golden equality


def test_index_resolves_absolute_paths_relative_to_the_cache(cache_dir, scene_rows):
    index = read_cache_index(cache_dir)
    assert [e.token for e in index.entries] == list(scene_rows)
    assert index.unlisted == ()
    for entry in index.entries:
        assert (
            entry.path
            == cache_dir / scene_rows[entry.token]["log_name"] / "unknown" / entry.token / "metric_cache.pkl"
        )
        assert entry.path.is_file() and entry.scenario_type == "unknown"


def test_all_twelve_caches_import_and_validate(imported, scene_rows):
    assert [s.token for s in imported] == list(scene_rows)
    for scene in imported:
        scene.validate()
        row = scene_rows[scene.token]
        assert scene.identity.log_name == row["log_name"]
        assert scene.identity.timestamp_us == int(row["time_us"])
        assert (scene.identity.split, scene.identity.kind, scene.identity.previous_token) == (
            "test",
            "navsim",
            None,
        )
        assert scene.provenance.source == "navsim_cache" and scene.provenance.seed is None
        assert row["map_name"] in scene.provenance.description
        assert scene.inputs.reference_kind == "navsim_metric_cache"
        assert scene.inputs.agents.num_agents == int(row["n_agents"])
        assert scene.inputs.map.tokens.shape[0] == int(row["n_map_polygons"])


def test_import_matches_golden_records_field_by_field(imported, golden_by_token):
    for scene in imported:
        ours, gold = scene.inputs, record_to_inputs(golden_by_token[scene.token])
        tok = scene.token
        assert_same(ours.initial, gold.initial, f"{tok}.initial")
        assert_same(ours.past, gold.past, f"{tok}.past")
        assert_same(ours.human_future, gold.human_future, f"{tok}.human_future")
        # map: NavSim's order, layers and vertices exactly
        assert_same(ours.map, gold.map, f"{tok}.map")
        assert_same(ours.route.centerline, gold.route.centerline, f"{tok}.centerline")
        assert_same(ours.route.lane_ids, gold.route.lane_ids, f"{tok}.route.lane_ids")
        assert ours.route.roadblock_ids.shape == (0,)
        assert ours.vehicle == VehicleParameters() == gold.vehicle
        # reference: NavSim's own transform of the same poses (global pose rounding only)
        np.testing.assert_array_equal(ours.reference.time_us, gold.reference.time_us)
        np.testing.assert_allclose(ours.reference.states, gold.reference.states, rtol=0, atol=1e-9)
        # agents: same tracks (NavSim's first-appearance order), same frames and values
        assert sorted(ours.agents.tokens.tolist()) == sorted(gold.agents.tokens.tolist())
        order = [gold.agents.tokens.tolist().index(t) for t in ours.agents.tokens.tolist()]
        assert_same(ours.agents.types, gold.agents.types[order], f"{tok}.agents.types")
        assert_same(ours.agents.time_us, gold.agents.time_us, f"{tok}.agents.time_us")
        assert_same(ours.agents.valid, gold.agents.valid[order], f"{tok}.agents.valid")
        assert_same(ours.agents.states, gold.agents.states[order], f"{tok}.agents.states")
        # past detections: the three frames before t0, the objects present at t0
        np.testing.assert_array_equal(
            ours.past_agents.time_us - ours.time_us, [-1_500_000, -1_000_000, -500_000]
        )
        assert set(ours.past_agents.tokens.tolist()) == set(
            ours.agents.tokens[ours.agents.valid[:, 0]].tolist()
        )


def test_red_lights_are_the_golden_red_on_route_connectors(imported, golden_by_token):
    with_red = 0
    for scene in imported:
        ours, gold = scene.inputs, record_to_inputs(golden_by_token[scene.token])
        route = set(gold.route.lane_ids.tolist())
        np.testing.assert_array_equal(ours.traffic_lights.time_us, ours.agents.time_us)
        for frame in range(gold.traffic_lights.time_us.shape[0]):
            gold_red = {
                str(c)
                for c, s in zip(gold.traffic_lights.lane_connector_ids, gold.traffic_lights.status[:, frame])
                if s == TrafficLightStatus.RED and str(c) in route
            }
            our_red = {
                str(c)
                for c, s in zip(ours.traffic_lights.lane_connector_ids, ours.traffic_lights.status[:, frame])
                if s == TrafficLightStatus.RED
            }
            assert our_red == gold_red, (scene.token, frame)
        not_red = ours.traffic_lights.status != TrafficLightStatus.RED
        assert (ours.traffic_lights.status[not_red] == TrafficLightStatus.UNKNOWN).all()
        with_red += ours.traffic_lights.lane_connector_ids.shape[0] > 0
    assert with_red == 5


def test_shard_round_trip_keeps_every_field(imported, cache_dir, tmp_path):
    result = import_navsim_cache(cache_dir, tmp_path / "scenes", shard_size=5, progress=False)
    assert (result.scenes_written, result.shards, result.bad) == (12, 3, ())
    back = list(read_scenes(tmp_path / "scenes"))
    assert [s.token for s in back] == [s.token for s in imported]
    for a, b in zip(back, imported):
        assert_same(a.inputs, b.inputs, a.token)
        assert a.identity == b.identity


# ---------------------------------------------------------------- allow-list safety


class _Hostile:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_hostile_pickle_is_refused_naming_the_global_and_never_runs(tmp_path, cache_copy):
    marker = tmp_path / "marker"
    payload = pickle.dumps({"x": [_Hostile(marker)]}, protocol=5)
    qualified = f"{os.system.__module__}.{os.system.__name__}"
    with pytest.raises(up.UnsafePickleError, match=qualified.replace(".", r"\.")):
        up.safe_loads(payload)
    path = _entry_path(cache_copy, RED_TOKEN)
    path.write_bytes(lzma.compress(payload, preset=0))
    with pytest.raises(CacheError, match=qualified.replace(".", r"\.")) as info:
        import_cache(cache_copy)
    assert info.value.token == RED_TOKEN and str(path) in str(info.value)
    assert not marker.exists()


@pytest.mark.parametrize(
    ("module", "name"),
    [
        ("builtins", "eval"),
        ("os", "system"),
        ("subprocess", "Popen"),
        ("numpy", "load"),
        ("copyreg", "_reconstructor"),
    ],
)
def test_any_global_outside_the_allow_list_is_refused(module, name):
    payload = b"\x80\x04" + b"c" + module.encode() + b"\n" + name.encode() + b"\n" + b")R."
    with pytest.raises(up.UnsafePickleError, match=f"{module}.{name}"):
        up.safe_loads(payload)


def test_standin_state_refuses_dunder_attributes():
    obj = up.StateSE2.__new__(up.StateSE2)
    with pytest.raises(up.UnsafePickleError, match="__class__"):
        obj.__setstate__((None, {"__class__": dict}))
    obj.__setstate__((None, {"x": 1.0, "y": 2.0, "heading": 0.5}))
    assert (obj.get("x"), obj.get("heading")) == (1.0, 0.5)


def test_numpy_arrays_of_both_module_spellings_load(cache_dir):
    for protocol in (4, 5):
        array = np.arange(24, dtype=np.float32).reshape(8, 3)
        payload = pickle.dumps({"a": array, "s": np.float64(2.5)}, protocol=protocol)
        assert b"numpy._core" in payload  # numpy >= 2 spelling; the fixtures use numpy.core
        loaded = up.safe_loads(payload)
        assert loaded["a"].dtype == np.float32 and np.array_equal(loaded["a"], array) and loaded["s"] == 2.5
    cache = load_metric_cache(next(cache_dir.glob("*/*/*/metric_cache.pkl")))
    assert isinstance(cache, up.MetricCache)
    assert cache.get("scene_type") == up.EnumMember("SceneFrameType", "ORIGINAL", 0)


def test_enum_value_outside_the_enum_is_refused():
    with pytest.raises(up.UnsafePickleError, match="SemanticMapLayer"):
        up.SemanticMapLayer(42)
    assert up.SemanticMapLayer(11).name == "LANE_CONNECTOR"
    assert up.TrackedObjectType(5).name == "CZONE_SIGN"


# ---------------------------------------------------------------- named errors and --skip-bad


def _break_cache(cache: Path, scene_rows: dict[str, dict[str, str]]) -> dict[str, str]:
    """Truncate one xz file, delete one listed file, add one unlisted file; returns token -> expected reason."""
    tokens = list(scene_rows)
    truncated, missing = tokens[1], tokens[2]
    path = _entry_path(cache, truncated)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    _entry_path(cache, missing).unlink()
    extra = cache / scene_rows[tokens[0]]["log_name"] / "unknown" / "00000000deadbeef"
    shutil.copytree(_entry_path(cache, tokens[0]).parent, extra)
    return {
        truncated: "truncated or corrupt xz",
        missing: "missing on disk",
        "00000000deadbeef": "not listed",
    }


def test_truncated_xz_names_token_and_file(cache_copy, scene_rows):
    token = list(scene_rows)[3]
    path = _entry_path(cache_copy, token)
    path.write_bytes(path.read_bytes()[:-40])
    with pytest.raises(CacheError, match="truncated or corrupt xz stream") as info:
        import_cache(cache_copy)
    assert info.value.token == token and info.value.path == path and token in str(info.value)


def test_missing_listed_token_names_token_and_file(cache_copy, scene_rows):
    token = list(scene_rows)[5]
    path = _entry_path(cache_copy, token)
    path.unlink()
    with pytest.raises(CacheError, match="missing on disk") as info:
        import_cache(cache_copy)
    assert info.value.token == token and str(path) in str(info.value)


def test_unlisted_file_names_token_and_file(cache_copy, scene_rows):
    first = next(iter(scene_rows))
    extra = cache_copy / scene_rows[first]["log_name"] / "unknown" / "00000000deadbeef"
    shutil.copytree(_entry_path(cache_copy, first).parent, extra)
    with pytest.raises(CacheError, match="not listed in the cache index") as info:
        import_cache(cache_copy)
    assert info.value.token == "00000000deadbeef" and str(extra / "metric_cache.pkl") in str(info.value)


def test_red_light_without_map_connector_names_token_and_file(cache_copy):
    path = _entry_path(cache_copy, RED_TOKEN)
    _rewrite_pickle(path, f"red_light_{RED_CONNECTOR}".encode(), b"red_light_99999")
    with pytest.raises(CacheError, match="red_light_99999") as info:
        import_cache(cache_copy)
    assert info.value.token == RED_TOKEN and str(path) in str(info.value)


def test_caches_without_occupancy_maps_tl_take_red_lights_from_the_occupancy_maps(cache_copy, imported):
    path = _entry_path(cache_copy, RED_TOKEN)
    rewrite_cache(path, drop_fields({"PDMObservation": {"_occupancy_maps_tl"}}))  # an older NavSim's layout
    (scene,) = [s for s in import_cache(cache_copy) if s.token == RED_TOKEN]
    (original,) = [s for s in imported if s.token == RED_TOKEN]
    assert scene.inputs.traffic_lights.lane_connector_ids.tolist() == [RED_CONNECTOR]
    assert_same(scene.inputs.traffic_lights, original.inputs.traffic_lights)


def test_truncated_pickle_inside_valid_xz_is_named(cache_copy, scene_rows):
    token = list(scene_rows)[4]
    path = _entry_path(cache_copy, token)
    data = lzma.decompress(path.read_bytes())
    path.write_bytes(lzma.compress(data[: len(data) // 3], preset=0))
    with pytest.raises(CacheError, match="corrupt pickle") as info:
        import_cache(cache_copy)
    assert info.value.token == token


def test_pickle_written_for_another_token_is_refused(cache_copy, scene_rows):
    tokens = list(scene_rows)
    a, b = _entry_path(cache_copy, tokens[0]), _entry_path(cache_copy, tokens[1])
    a.write_bytes(b.read_bytes())
    with pytest.raises(CacheError, match=f"written for token '{tokens[1]}'") as info:
        import_cache(cache_copy)
    assert info.value.token == tokens[0]


def test_skip_bad_reports_every_problem(cache_copy, scene_rows, tmp_path):
    expected = _break_cache(cache_copy, scene_rows)
    items = list(iter_cache(cache_copy, skip_bad=True))
    bad = {i.token: i.reason for i in items if not isinstance(i, Scene)}
    assert set(bad) == set(expected)
    for token, reason in expected.items():
        assert reason in bad[token]
    assert sum(isinstance(i, Scene) for i in items) == 10
    with pytest.raises(CacheError):
        import_navsim_cache(cache_copy, tmp_path / "strict", progress=False)
    result = import_navsim_cache(cache_copy, tmp_path / "out", shard_size=4, skip_bad=True, progress=False)
    assert result.scenes_written == 10 and {b.token for b in result.bad} == set(expected)
    assert len(list(read_scenes(tmp_path / "out"))) == 10


# ---------------------------------------------------------------- EC links (previous_token) as NavSim pairs frames


def test_import_links_each_frame_to_the_frame_before_it_in_its_log(navsim_logs_scenes):
    """NavSim's one-stage CSVs give EC exactly to the frames the importer links: 78 of 81, each to the frame of the
    same log 0.5 s earlier; the first frame of each log has no previous frame."""
    scenes = {s.token: s for s in read_scenes(navsim_logs_scenes)}
    csv_path = NAVSIM_LOGS_FIXTURES / "pdm_score_one_stage" / "human_agent__human_penalty_filter_false.csv"
    with open(csv_path, newline="") as handle:
        with_ec = {r["token"] for r in csv.DictReader(handle) if r["two_frame_extended_comfort"] != ""}
    linked = {t: s.identity.previous_token for t, s in scenes.items() if s.identity.previous_token}
    assert set(linked) == with_ec - {"average_all_frames"} and len(linked) == 78
    for token, previous in linked.items():
        assert scenes[previous].identity.log_name == scenes[token].identity.log_name
        assert scenes[token].identity.timestamp_us - scenes[previous].identity.timestamp_us == 500_000
    firsts = {min((s for s in scenes.values() if s.identity.log_name == log), key=lambda s: s.identity.timestamp_us).token
              for log in {s.identity.log_name for s in scenes.values()}}  # fmt: skip
    assert firsts == set(scenes) - set(linked)


def test_a_bad_cache_leaves_the_next_frame_without_a_previous_frame(tmp_path):
    """With --skip-bad, the frame after a bad cache has no previous frame (NavSim has no score for the bad one)."""
    source = NAVSIM_LOGS_FIXTURES / "metric_cache"
    if not (source / "metadata").is_dir():
        pytest.skip("NavSim log fixtures not found")
    index = read_cache_index(source)
    log = index.entries[0].log_name
    entries = [e for e in index.entries if e.log_name == log]
    cache = tmp_path / "metric_cache"
    shutil.copytree(source / log, cache / log)
    (cache / "metadata").mkdir()
    lines = (source / "metadata" / index.index_files[0].name).read_text().splitlines()
    (cache / "metadata" / "index.csv").write_text("\n".join([lines[0], *(line for line in lines[1:] if f"/{log}/" in line)]))
    broken = entries[len(entries) // 2]  # the index lists a log's frames in time order: one in the middle
    path = cache / log / broken.scenario_type / broken.token / "metric_cache.pkl"
    path.write_bytes(path.read_bytes()[:100])
    result = import_navsim_cache(cache, tmp_path / "out", skip_bad=True, progress=False)
    assert [b.token for b in result.bad] == [broken.token] and result.scenes_written == len(entries) - 1
    scenes = sorted(read_scenes(tmp_path / "out"), key=lambda s: s.identity.timestamp_us)
    unlinked = [s.token for s in scenes if s.identity.previous_token is None]
    after = next(s for s in scenes if s.identity.timestamp_us > _timestamp(source, broken))
    assert unlinked == [scenes[0].token, after.token] and after is not scenes[0]
    assert all(s.identity.previous_token != broken.token for s in scenes)


def _timestamp(cache: Path, entry) -> int:
    return load_metric_cache(cache / entry.log_name / entry.scenario_type / entry.token / "metric_cache.pkl").get(
        "timepoint"
    ).get("time_us")


# ---------------------------------------------------------------- CLI


def test_cli_group_through_click(cache_copy, scene_rows, tmp_path):
    expected = _break_cache(cache_copy, scene_rows)
    runner = CliRunner()
    out = tmp_path / "cli"
    result = runner.invoke(
        import_group, ["navsim-cache", "--cache", str(cache_copy), "--out", str(out), "--skip-bad"]
    )
    assert result.exit_code == 0, result.output
    assert f"imported 10 scenes (3 bad) to {out}" in result.output
    for token in expected:
        assert token in result.output
    again = runner.invoke(
        import_group, ["navsim-cache", "--cache", str(cache_copy), "--out", str(out), "--skip-bad"]
    )
    assert again.exit_code != 0  # existing output without --overwrite


def test_cli_subprocess_end_to_end(cache_dir, tmp_path):
    out = tmp_path / "scenes"
    command = [
        sys.executable,
        "-m",
        "dreamerad",
        "import",
        "navsim-cache",
        "--cache",
        str(cache_dir),
        "--out",
        str(out),
    ]
    done = subprocess.run(
        [*command, "--split", "val", "--shard-size", "5"],
        check=False,
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"imported 12 scenes (0 bad) to {out}"
    scenes = list(read_scenes(out))
    assert len(scenes) == 12 and {s.identity.split for s in scenes} == {"val"}
    refused = subprocess.run(command, check=False, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "not empty" in refused.stderr


# ---------------------------------------------------------------- submissions


@pytest.fixture(scope="session")
def submissions(navsim_fixtures: Path) -> dict[str, Submission]:
    folder = navsim_fixtures / "submission"
    return {
        name: load_submission(folder / name / "submission.pkl")
        for name in ("constant_velocity_agent", "human_agent")
    }


def test_submission_pickles_load(submissions, scene_rows, imported, navsim_fixtures):
    human_future = {s.token: s.inputs.human_future for s in imported}
    for sub in submissions.values():
        assert sub.layout == "navsim_v2" and sub.second_stage == {}
        assert sub.team_name == "fixture_team" and sub.country == "Germany" and sub.authors == "Ada Example"
        assert list(sub.first_stage) == list(scene_rows)
        for poses in sub.first_stage.values():
            assert poses.shape == (8, 3) and poses.dtype == np.float64
    raw = _raw_submission_poses(navsim_fixtures / "submission" / "constant_velocity_agent" / "submission.pkl")
    for token, poses in submissions["constant_velocity_agent"].first_stage.items():
        assert raw[token].dtype == np.float32
        np.testing.assert_array_equal(poses, raw[token].astype(np.float64))
        assert (poses[:, 1:] == 0).all() and np.allclose(np.diff(poses[:, 0]), poses[0, 0], atol=1e-5)
    for token, poses in submissions["human_agent"].first_stage.items():
        np.testing.assert_array_equal(poses, human_future[token])


def _raw_submission_poses(path: Path) -> dict[str, np.ndarray]:
    with open(path, "rb") as handle:
        data = up.safe_load(handle)
    return {t: traj.get("poses") for t, traj in data["first_stage_predictions"][0].items()}


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_table_submission_round_trip(submissions, tmp_path, suffix):
    rng = np.random.default_rng(3)
    source = submissions["constant_velocity_agent"]
    second = {"s2_" + t: rng.normal(size=(8, 3)) * 1e3 for t in list(source.first_stage)[:3]}
    sub = Submission(dict(source.first_stage), second, dict(source.meta), "navsim_v2")
    back = load_submission(write_submission_table(sub, tmp_path / f"sub{suffix}"))
    assert list(back.first_stage) == list(sub.first_stage) and list(back.second_stage) == list(second)
    for mine, theirs in ((sub.first_stage, back.first_stage), (sub.second_stage, back.second_stage)):
        for token in mine:
            assert theirs[token].dtype == np.float64
            np.testing.assert_array_equal(theirs[token], mine[token])
    if suffix == ".parquet":
        assert back.meta == sub.meta and back.team_name == "fixture_team"


def test_csv_layout_and_stage_default(tmp_path):
    path = tmp_path / "plain.csv"
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["token", *POSE_COLUMNS])
        writer.writerow(["abc", *[str(0.1 * k) for k in range(24)]])
    sub = read_submission_csv(path)
    assert list(sub.first_stage) == ["abc"] and sub.second_stage == {}
    np.testing.assert_array_equal(sub.first_stage["abc"], (0.1 * np.arange(24)).reshape(8, 3))
    assert POSE_COLUMNS[:4] == ("x_1", "y_1", "heading_1", "x_2")


@pytest.mark.parametrize(
    ("poses", "problem"),
    [
        (np.zeros((7, 3)), "shape"),
        (np.full((8, 3), np.nan), "non-finite"),
        (np.zeros((8, 3), dtype=np.int64), "float"),
    ],
)
def test_bad_poses_name_the_token(tmp_path, poses, problem):
    path = tmp_path / "bad.pkl"
    path.write_bytes(pickle.dumps({"team_name": "t", "first_stage_predictions": [{"tok123": poses}]}))
    with pytest.raises(SubmissionError, match=problem) as info:
        load_submission(path)
    assert "tok123" in str(info.value) and str(path) in str(info.value)


def test_v1_layout_and_hostile_submission(tmp_path):
    path = tmp_path / "v1.pkl"
    path.write_bytes(pickle.dumps({"team_name": "t", "predictions": [{"a": np.ones((8, 3))}]}, protocol=4))
    sub = load_submission(path)
    assert sub.layout == "navsim_v1" and list(sub.first_stage) == ["a"] and sub.team_name == "t"
    marker = tmp_path / "marker"
    path.write_bytes(pickle.dumps({"predictions": [{"a": _Hostile(marker)}]}))
    with pytest.raises(SubmissionError, match="system"):
        load_submission(path)
    assert not marker.exists()
