"""``import navsim-logs``: scenes built from NavSim's logs and nuPlan's maps equal the scenes imported from the metric
caches NavSim's own caching wrote from the same files, array by array, and score the same.

The fixture ``../shared/fixtures/navsim_logs`` holds 3 logs, the maps and NavSim's 81 caches (``navsim_logs_scenes``
imports them). A hand-built map (a road of nine roadblocks) checks what the fixture town is too small to show: a
route gap the correction fills beyond the drivable box, and a red light on the route outside it. Bad logs and maps
go through the CLI.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import shutil
import sqlite3
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import shapely
from conftest import NAVSIM_LOGS_FIXTURES
from pose_errors import max_pose_error

from dreamerad.cli import main
from dreamerad_data.commands.importers import import_navsim_logs
from dreamerad_data.importers.navsim_builder import MapIndexes, build_log
from dreamerad_data.importers.navsim_logs import CAMERA_NAMES, LogError
from dreamerad_data.prepare import prepare_all
from dreamerad_data.scene_shards import read_scenes, scene_writer
from dreamerad_data.schema import SCENE_SCHEMA, scenes_to_table
from dreamerad_data.shards import ShardError, read_manifest, sha256_file, write_manifest
from eval.leaderboard.commands import run_evaluate
from eval.leaderboard.evaluate import EvaluateOptions
from eval.pdm import score
from eval.pdm.closed import plan
from eval.pdm.inputs import DRIVABLE_MAP_LAYERS, Route, StateIndex, TrafficLightStatus, str_array

LOGS = NAVSIM_LOGS_FIXTURES / "navsim_logs" / "test"
MAPS = NAVSIM_LOGS_FIXTURES / "maps"
SUBMISSION = NAVSIM_LOGS_FIXTURES / "submission" / "human_agent.pkl"
#: Agreement required of built floats with the cached ones [m, rad] (measured: 0, headings 4.4e-16).
TOLERANCE = 1e-9


def _files(directory: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def built_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not LOGS.is_dir() or not (MAPS / "nuplan-maps-v1.0.json").is_file():
        pytest.skip(f"NavSim log fixtures not found at ../shared/fixtures/navsim_logs ({LOGS.name})")
    out = tmp_path_factory.mktemp("built") / "scenes"
    result = import_navsim_logs(LOGS, MAPS, out, "test", shard_size=30, progress=False)
    assert result.scenes_written == 81 and not result.bad and result.shards == 3
    return out


@pytest.fixture(scope="module")
def built(built_dir: Path) -> dict[str, Any]:
    return {s.token: s for s in read_scenes(built_dir)}


@pytest.fixture(scope="module")
def cached(navsim_logs_scenes: Path) -> dict[str, Any]:
    return {s.token: s for s in read_scenes(navsim_logs_scenes)}


# ---------------------------------------------------------------- equal to NavSim, field by field


def test_every_cached_token_is_built_logs_in_file_name_order_frames_in_log_order(built_dir, built, cached):
    assert set(built) == set(cached) and len(built) == 81
    rows = [(s.identity.log_name, s.identity.timestamp_us) for s in read_scenes(built_dir)]
    assert rows == sorted(rows)
    config = read_manifest(built_dir).config
    assert config["log_files"] == sorted(p.name for p in LOGS.glob("*.pkl"))
    assert config["map_versions"]["us-nv-las-vegas-strip"] == "9.15.1915"
    assert {"workers", "backend"}.isdisjoint(config)


def test_identity_vehicle_ego_and_agents_equal_the_caches_bit_for_bit(built, cached):
    for token, scene in built.items():
        mine, theirs = scene.inputs, cached[token].inputs
        assert scene.identity == cached[token].identity, token  # previous_token (EC pairs) included
        assert mine.vehicle == theirs.vehicle
        for name in ("initial", "past"):
            assert np.array_equal(getattr(mine, name).time_us, getattr(theirs, name).time_us)
            assert np.array_equal(getattr(mine, name).states, getattr(theirs, name).states), (token, name)
        assert np.array_equal(mine.human_future, theirs.human_future), token
        for name in ("agents", "past_agents"):
            a, b = getattr(mine, name), getattr(theirs, name)
            assert a.tokens.tolist() == b.tokens.tolist() and a.types.tolist() == b.types.tolist(), token
            assert np.array_equal(a.time_us, b.time_us) and np.array_equal(a.valid, b.valid), token
            assert np.array_equal(a.states, b.states), (token, name)
    assert sum(s.identity.previous_token is not None for s in built.values()) == 78


def test_reference_is_navsims_pdm_closed_trajectory(built, cached):
    """51 states at 0.1 s: times and x, y bit for bit, headings within one ulp (the planner's vectorised numpy
    trigonometry against NavSim's numpy 1.23), every other column 0 in both."""
    worst, exact = 0.0, 0
    for token, scene in built.items():
        mine, theirs = scene.inputs.reference, cached[token].inputs.reference
        assert scene.inputs.reference_kind == "pdm_closed" and mine.states.shape == (51, 11)
        assert np.array_equal(mine.time_us, theirs.time_us), token
        assert np.array_equal(mine.states[:, : StateIndex.HEADING], theirs.states[:, : StateIndex.HEADING]), token
        assert np.array_equal(mine.states[:, StateIndex.HEADING + 1 :], theirs.states[:, StateIndex.HEADING + 1 :])
        worst = max(worst, max_pose_error(mine.states, theirs.states, StateIndex.HEADING))
        exact += np.array_equal(mine.states, theirs.states)
    assert worst <= TOLERANCE and exact >= 30, (worst, exact)


def test_building_a_built_scene_again_gives_the_same_scene(built):
    """PDM-Closed on a built scene (its lane graph and the roadblock-connector rows kept beside the drivable map)
    reproduces its reference, map and route."""
    scenes = list(built.values())
    for scene, again in zip(scenes, prepare_all(scenes, batch_size=len(scenes)), strict=True):
        mine, theirs = scene.inputs, again.inputs
        assert np.array_equal(mine.reference.states, theirs.reference.states), scene.token
        assert mine.map.tokens.tolist() == theirs.map.tokens.tolist(), scene.token
        assert np.array_equal(mine.map.polygons.vertices, theirs.map.polygons.vertices)
        for name in ("roadblock_ids", "lane_ids", "centerline", "red_light_lane_ids"):
            assert np.array_equal(getattr(mine.route, name), getattr(theirs.route, name)), (scene.token, name)


def test_drivable_map_is_the_caches_and_the_rest_are_the_lane_graphs_roadblock_connectors(built, cached):
    for token, scene in built.items():
        mine, theirs = scene.inputs.map, cached[token].inputs.map
        drivable = mine.drivable_subset()
        assert drivable.tokens.tolist() == theirs.tokens.tolist(), token
        assert drivable.layers.tolist() == theirs.layers.tolist(), token
        for name in ("vertices", "ring_offsets", "polygon_offsets"):
            assert np.array_equal(getattr(drivable.polygons, name), getattr(theirs.polygons, name)), (token, name)
        rest = ~np.isin(mine.layers, DRIVABLE_MAP_LAYERS)
        assert np.flatnonzero(rest).tolist() == list(range(drivable.tokens.shape[0], mine.tokens.shape[0]))
        lanes = scene.inputs.lanes
        connectors = lanes.roadblock_table_ids[lanes.roadblock_kinds == "ROADBLOCK_CONNECTOR"]
        assert set(mine.layers[rest].tolist()) == {"ROADBLOCK_CONNECTOR"}
        assert mine.tokens[rest].tolist() == connectors.tolist(), token


def test_route_lanes_centerline_and_corrected_roadblocks_equal_the_caches(built, cached):
    """``route_lane_ids`` and the Dijkstra centreline bit for bit; the cache stores no roadblocks, but its lanes are
    the interior lanes of ours in order; the red-light lanes are the raw (logged) route's."""
    for token, scene in built.items():
        route, theirs = scene.inputs.route, cached[token].inputs.route
        assert route.lane_ids.tolist() == theirs.lane_ids.tolist(), token
        assert np.array_equal(route.centerline, theirs.centerline), token
        lanes = scene.inputs.lanes
        owner = dict(zip(lanes.lane_ids.tolist(), lanes.roadblock_ids.tolist()))
        assert list(dict.fromkeys(owner[i] for i in theirs.lane_ids.tolist())) == route.roadblock_ids.tolist()
        lanes_of = {b: [i for i, o in owner.items() if o == b] for b in set(owner.values())}
        raw = list(dict.fromkeys(_log_route(scene)))
        assert route.red_light_lane_ids.tolist() == list(dict.fromkeys(i for b in raw for i in lanes_of[b]))


_LOG_ROUTES: dict[str, list[str]] = {}


def _log_route(scene: Any) -> list[str]:
    """The raw route of the scene's current frame, as logged."""
    if not _LOG_ROUTES:
        for path in sorted(LOGS.glob("*.pkl")):
            for frame in pickle.loads(path.read_bytes()):  # the fixture's own logs
                _LOG_ROUTES[frame["token"]] = list(frame["roadblock_ids"])
    return _LOG_ROUTES[scene.token]


def _lit(inputs: Any) -> list[tuple[str, list[bool]]]:
    """The scorer's red-light obstacles: connectors of ``route.red_light_lanes`` RED in some frame, with their RED
    frames, in table order (``eval.pdm.prepared._scene_obstacles``)."""
    lights, on_route = inputs.traffic_lights, set(inputs.route.red_light_lanes.tolist())
    red = lights.status == int(TrafficLightStatus.RED)
    return [(c, red[k].tolist()) for k, c in enumerate(lights.lane_connector_ids.tolist())
            if c in on_route and red[k].any()]  # fmt: skip


def test_traffic_lights_after_the_scorers_route_filter_equal_the_caches(built, cached):
    """By design the built table holds every connector the log reports (RED / GREEN), the cache only the RED ones
    of the raw route (RED / UNKNOWN); the scorer's route filter makes them the same obstacles, in the same order."""
    lit = 0
    for token, scene in built.items():
        mine, theirs = scene.inputs, cached[token].inputs
        assert np.array_equal(mine.traffic_lights.time_us, theirs.traffic_lights.time_us)
        assert _lit(mine) == _lit(theirs), token
        lit += len(_lit(mine))
        assert set(np.unique(mine.traffic_lights.status).tolist()) <= {int(TrafficLightStatus.RED),
                                                                       int(TrafficLightStatus.GREEN)}  # fmt: skip
    assert lit > 0


@pytest.mark.parametrize("human_filter", [False, True])
def test_evaluate_scores_the_built_scenes_as_the_cached_ones_cell_by_cell(
    built_dir, built, navsim_logs_scenes, tmp_path, human_filter
):
    """Every token's row of the scores CSV is the same text; the ``average_all_frames`` row is too once the rows are
    in the caches' order (NavSim cached the logs in directory order, the builder in file-name order, and the mean
    is summed in row order)."""
    options = EvaluateOptions(human_filter=human_filter, progress=False)

    def scores(scenes: Path, name: str) -> pd.DataFrame:
        result = run_evaluate(scenes, SUBMISSION, tmp_path / name, options=options)
        return pd.read_csv(result.files["scores"], index_col=0, dtype=str, keep_default_na=False).set_index("token")

    theirs = scores(navsim_logs_scenes, "cache")
    mine = scores(built_dir, "logs")
    order = list(theirs.index)
    tokens = order[:-1]
    assert order[-1] == "average_all_frames" and sorted(mine.index) == sorted(order)
    assert mine.loc[tokens].equals(theirs.loc[tokens])
    average = mine.loc["average_all_frames"].drop("score").equals(theirs.loc["average_all_frames"].drop("score"))
    assert average
    assert float(mine.loc["average_all_frames", "score"]) == pytest.approx(
        float(theirs.loc["average_all_frames", "score"]), abs=1e-15
    )
    reordered = tmp_path / "reordered_scenes"
    with scene_writer(reordered, {"test": "cache order"}, 500) as writer:
        for token in tokens:
            writer.write(built[token])
    assert scores(reordered, "reordered").equals(theirs)


# ---------------------------------------------------------------- workers, resume


def test_two_workers_write_the_same_bytes_as_one_process(built_dir, tmp_path):
    out = tmp_path / "pool"
    result = import_navsim_logs(LOGS, MAPS, out, "test", shard_size=30, progress=False, workers=2)
    assert result.scenes_written == 81 and _files(out) == _files(built_dir)


def test_ray_writes_the_same_bytes_as_one_process(built_dir, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, object_store_memory=int(2e8), include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "ray"
        result = import_navsim_logs(LOGS, MAPS, out, "test", shard_size=30, progress=False, workers=2, backend="ray")
    finally:
        ray.shutdown()
    assert result.scenes_written == 81 and _files(out) == _files(built_dir)


def _copy_logs(into: Path) -> Path:
    logs = into / "navsim_logs" / LOGS.name  # the same folder names: the manifests match the fixture's
    shutil.copytree(LOGS, logs)
    return logs


def _rewrite(path: Path, change: Any) -> None:
    frames = pickle.loads(path.read_bytes())  # the fixture's own logs
    path.write_bytes(pickle.dumps(change(frames), protocol=4))


def test_an_import_stopped_by_a_bad_log_resumes_to_the_uninterrupted_bytes(built_dir, tmp_path):
    logs = _copy_logs(tmp_path)
    third = sorted(logs.glob("*.pkl"))[2]
    original = third.read_bytes()
    third.write_bytes(original[: len(original) // 2])
    out = tmp_path / "out"
    with pytest.raises(LogError, match=f"^log {third.stem}: pickle: truncated or corrupt pickle"):
        import_navsim_logs(logs, MAPS, out, "test", shard_size=30, progress=False)
    stopped = read_manifest(out)
    assert not stopped.complete and stopped.total_rows == 30
    assert sorted(p.name for p in out.iterdir()) == ["_manifest.parquet", "part-00000.parquet"]
    assert not (tmp_path / "out.lock").exists()
    third.write_bytes(original)
    resumed = import_navsim_logs(logs, MAPS, out, "test", shard_size=30, progress=False, resume=True)
    assert resumed.resumed_rows == 30 and resumed.scenes_written == 51
    assert _files(out) == _files(built_dir)


def test_resume_with_skip_bad_reports_the_bad_logs_before_the_resume_point_again(tmp_path):
    logs = _copy_logs(tmp_path)
    first = sorted(logs.glob("*.pkl"))[0]
    first.write_bytes(first.read_bytes()[:100])
    out, reference = tmp_path / "out", tmp_path / "reference"
    full = import_navsim_logs(logs, MAPS, reference, "test", shard_size=10, skip_bad=True, progress=False)
    assert full.scenes_written == 54 and [b.log_name for b in full.bad] == [first.stem]
    import_navsim_logs(logs, MAPS, out, "test", shard_size=10, skip_bad=True, progress=False)
    manifest = read_manifest(out)  # as if stopped while writing the last shard
    (out / manifest.shards[-1].file).unlink()
    write_manifest(out, dataclasses.replace(manifest, shards=manifest.shards[:-1], complete=False), SCENE_SCHEMA)
    resumed = import_navsim_logs(logs, MAPS, out, "test", shard_size=10, skip_bad=True, progress=False, resume=True)
    assert resumed.bad == full.bad and resumed.resumed_rows == 50 and resumed.scenes_written == 4
    assert _files(out) == _files(reference)
    with pytest.raises(ShardError, match="skip_bad: true there, false now"):
        import_navsim_logs(logs, MAPS, out, "test", shard_size=10, progress=False, resume=True)


# ---------------------------------------------------------------- bad input through the CLI


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str], str]:
    """``dreamerad ARGS`` in this process -> exit status, the error / bad lines of stderr, stdout."""
    try:
        main([*args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = [line for line in captured.err.splitlines() if line.startswith(("error: ", "bad: "))]  # not the bar
    return code, lines, captured.out


def _maps_copy(into: Path) -> Path:
    return Path(shutil.copytree(MAPS, into / "maps"))


def _unknown_roadblock(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    _rewrite(path, lambda frames: [{**f, "roadblock_ids": ["99999", *f["roadblock_ids"]]} if k == 10 else f
                                   for k, f in enumerate(frames)])  # fmt: skip
    token = pickle.loads(path.read_bytes())[10]["token"]
    return f"log {path.stem}, token {token}: roadblock_ids: roadblock '99999' is not in map us-nv-las-vegas-strip"


def _missing_map(logs: Path, maps: Path) -> str:
    (maps / "us-pa-pittsburgh-hazelwood" / "9.17.1937" / "map.gpkg").unlink()
    path = sorted(logs.glob("*.pkl"))[2]
    token = pickle.loads(path.read_bytes())[3]["token"]
    return (f"log {path.stem}, token {token}: map_location: nuPlan maps root {maps}, location "
            "'us-pa-pittsburgh-hazelwood': missing map file us-pa-pittsburgh-hazelwood/9.17.1937/map.gpkg")


def _missing_location(logs: Path, maps: Path) -> str:
    index = json.loads((maps / "nuplan-maps-v1.0.json").read_text())
    del index["us-pa-pittsburgh-hazelwood"]
    (maps / "nuplan-maps-v1.0.json").write_text(json.dumps(index))
    path = sorted(logs.glob("*.pkl"))[2]
    token = pickle.loads(path.read_bytes())[3]["token"]
    return (f"log {path.stem}, token {token}: map_location: nuPlan maps root {maps}, location "
            "'us-pa-pittsburgh-hazelwood': no version for it in nuplan-maps-v1.0.json")


def _short_location(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    _rewrite(path, lambda frames: [{**f, "map_location": "las_vegas"} for f in frames])
    token = pickle.loads(path.read_bytes())[0]["token"]
    return f"log {path.stem}, token {token}: map_location: 'las_vegas' is not a nuPlan map location"


def _missing_frame(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    _rewrite(path, lambda frames: frames[:20] + frames[21:])
    token = pickle.loads(path.read_bytes())[20]["token"]
    return f"log {path.stem}, token {token}: timestamp: 1000000 us after the previous frame"


def _duplicated_frame(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    _rewrite(path, lambda frames: frames[:20] + [frames[19]] + frames[20:])
    token = pickle.loads(path.read_bytes())[19]["token"]
    return f"log {path.stem}, token {token}: token: duplicated frame (frames 19 and 20)"


def _renamed_log(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    token = pickle.loads(path.read_bytes())[0]["token"]
    path.rename(path.with_name("2021.01.01.00.00.00_veh-99_00000_00001.pkl"))  # sorts first
    return (f"log 2021.01.01.00.00.00_veh-99_00000_00001, token {token}: log_name: the frames name log "
            f"{path.stem!r}, the file is 2021.01.01.00.00.00_veh-99_00000_00001.pkl")


def _truncated(logs: Path, maps: Path) -> str:
    path = sorted(logs.glob("*.pkl"))[1]
    path.write_bytes(path.read_bytes()[:-50])
    return f"log {path.stem}: pickle: truncated or corrupt pickle"


#: case -> (breaks a copy of the logs / maps and returns the expected message, scenes built with --skip-bad)
BAD_INPUT = {
    "unknown roadblock": (_unknown_roadblock, 80),
    "missing map file": (_missing_map, 54),
    "location not in the map index": (_missing_location, 54),
    "short map location": (_short_location, 54),
    "missing frame": (_missing_frame, 54),
    "duplicated frame": (_duplicated_frame, 54),
    "truncated pickle": (_truncated, 54),
    "log named after another": (_renamed_log, 54),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_is_one_line_naming_log_token_and_field_and_skip_bad_goes_on(
    built_dir, tmp_path, capsys, case
):
    breaks, built_with_skip = BAD_INPUT[case]
    logs, maps = _copy_logs(tmp_path), _maps_copy(tmp_path)
    message = breaks(logs, maps)
    out = tmp_path / "out"
    args = ("import", "navsim-logs", "--logs", str(logs), "--maps", str(maps), "--split", "test",
            "--shard-size", "10")  # fmt: skip
    code, err, _ = _cli(capsys, *args, "--out", str(out))
    assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {message}"), err
    assert not read_manifest(out).complete and not (tmp_path / "out.lock").exists()
    assert all(p.suffix == ".parquet" for p in out.iterdir())  # complete shards only, nothing half-written
    with pytest.raises(ShardError, match="incomplete"):
        list(read_scenes(out))
    code, err, stdout = _cli(capsys, *args, "--out", str(tmp_path / "skip"), "--skip-bad")
    assert code == 0 and len(err) == 1 and err[0].startswith(f"bad: {message}"), err
    assert f"imported {built_with_skip} scenes (1 bad)" in stdout
    scenes = list(read_scenes(tmp_path / "skip"))
    assert len(scenes) == built_with_skip and len({s.token for s in scenes}) == built_with_skip
    if case == "unknown roadblock":  # the scene after the bad one lost its EC pair, as NavSim's would
        unpaired = [s for s in scenes if s.identity.previous_token is None]
        assert len(unpaired) == 4


def test_a_logs_folder_without_logs_and_a_maps_root_without_index_are_refused_naming_the_flag(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, err, _ = _cli(capsys, "import", "navsim-logs", "--logs", str(tmp_path / "empty"), "--maps", str(MAPS),
                        "--split", "test", "--out", str(tmp_path / "a"))  # fmt: skip
    assert code == 2 and err == [f"error: --logs {tmp_path / 'empty'}: no NavSim logs (*.pkl) in it"]
    code, err, _ = _cli(capsys, "import", "navsim-logs", "--logs", str(LOGS), "--maps", str(tmp_path / "empty"),
                        "--split", "test", "--out", str(tmp_path / "b"))  # fmt: skip
    assert code == 2 and err == [f"error: --maps {tmp_path / 'empty'}: no nuplan-maps-v1.0.json in it (not a nuPlan "
                                 "map root)"]  # fmt: skip
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# ---------------------------------------------------------------- a hand-built road: what the town cannot show

#: Roadblock k spans x = 100 k ... 100 k + 90 (fid 1000 + k, its lane 2000 + k); the roadblock connector after
#: it x = 100 k + 90 ... 100 (k + 1) (fid 3000 + k, its lane connector 4000 + k). EPSG:32611 (no re-projection).
ROAD_BLOCKS = 9
LOG_NAME = "2021.01.01.00.00.00_veh-01_00001_00002"


def _gpkg_blob(geometry: shapely.Geometry) -> bytes:
    """GeoPackage geometry: magic, version, flags (little endian, no envelope), srs id, WKB."""
    return b"GP" + bytes([0, 1]) + struct.pack("<i", 32611) + shapely.to_wkb(geometry, byte_order=1)


def _road_tables() -> dict[str, tuple[tuple[str, ...], list[tuple[Any, ...]]]]:
    def line(x0: float, x1: float) -> shapely.LineString:
        return shapely.LineString([(x, 0.0) for x in np.linspace(x0, x1, int(x1 - x0) // 5 + 1)])

    blocks, lanes, connectors, conn_lanes, conn_polys, baselines = [], [], [], [], [], []
    for k in range(ROAD_BLOCKS):
        x0 = 100.0 * k
        blocks.append((1000 + k, shapely.box(x0, -2, x0 + 90, 2)))
        lanes.append((2000 + k, shapely.box(x0, -2, x0 + 90, 2), 1000 + k, 0, 15.0, None, None))
        baselines.append((5000 + k, line(x0, x0 + 90), 2000 + k, None))
        if k + 1 < ROAD_BLOCKS:
            connectors.append((3000 + k, shapely.box(x0 + 90, -2, x0 + 100, 2), 1000 + k, 1001 + k, None))
            conn_lanes.append((4000 + k, line(x0 + 90, x0 + 100), 2000 + k, 2001 + k, 3000 + k, None, -1, 15.0,
                               "7000" if k == 3 else ""))  # fmt: skip
            conn_polys.append((6000 + k, shapely.box(x0 + 90, -2, x0 + 100, 2), 4000 + k, None, None))
            baselines.append((5100 + k, line(x0 + 90, x0 + 100), None, 4000 + k))
    lane_columns = ("lane_group_fid", "lane_index", "speed_limit_mps", "left_boundary_fid", "right_boundary_fid")
    connector_columns = ("exit_lane_fid", "entry_lane_fid", "lane_group_connector_fid", "intersection_fid",
                         "turn_type_fid", "speed_limit_mps", "traffic_light_stop_line_fids")  # fmt: skip
    empty: tuple[tuple[str, ...], list[tuple[Any, ...]]] = ((), [])
    return {
        "lane_groups_polygons": ((), blocks),
        "lanes_polygons": (lane_columns, lanes),
        "lane_group_connectors": (("from_lane_group_fid", "to_lane_group_fid", "intersection_fid"), connectors),
        "lane_connectors": (connector_columns, conn_lanes),
        "gen_lane_connectors_scaled_width_polygons": (
            ("lane_connector_fid", "left_boundary_fid", "right_boundary_fid"), conn_polys
        ),
        "baseline_paths": (("lane_fid", "lane_connector_fid"), baselines),
        "stop_polygons": (("stop_polygon_type_fid",), [(7000, shapely.box(388, -2, 390, 2), 2)]),
        **{t: empty for t in ("intersections", "carpark_areas", "boundaries", "crosswalks", "walkways",
                               "generic_drivable_areas", "road_segments")},  # fmt: skip
    }


def _road_maps(root: Path) -> Path:
    """A nuPlan map root whose Las Vegas map is the hand-built road."""
    (root / "us-nv-las-vegas-strip" / "1.0").mkdir(parents=True)
    (root / "nuplan-maps-v1.0.json").write_text(json.dumps({"us-nv-las-vegas-strip": {"version": "1.0"}}))
    con = sqlite3.connect(root / "us-nv-las-vegas-strip" / "1.0" / "map.gpkg")
    con.execute("CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY, organization TEXT,"
                " organization_coordsys_id INTEGER, definition TEXT, description TEXT)")  # fmt: skip
    con.execute("INSERT INTO gpkg_spatial_ref_sys VALUES ('WGS 84 / UTM zone 11N', 32611, 'EPSG', 32611, '', '')")
    con.execute("CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT)")
    con.execute("CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, geometry_type_name TEXT,"
                " srs_id INTEGER, z INTEGER, m INTEGER)")  # fmt: skip
    con.execute("CREATE TABLE meta (fid INTEGER PRIMARY KEY, key TEXT, value TEXT)")
    con.execute("INSERT INTO meta VALUES (1, 'projectedCoordSystem', 'EPSG:32611')")
    con.execute("INSERT INTO gpkg_contents VALUES ('meta', 'attributes')")
    for table, (columns, rows) in _road_tables().items():
        kinds = ["TEXT" if c.endswith("_fids") else "REAL" if c == "speed_limit_mps" else "INTEGER" for c in columns]
        declared = "".join(f', "{c}" {k}' for c, k in zip(columns, kinds))
        con.execute(f'CREATE TABLE "{table}" (fid INTEGER PRIMARY KEY, geom BLOB{declared})')
        con.execute("INSERT INTO gpkg_contents VALUES (?, 'features')", (table,))
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', 'GEOMETRY', 32611, 0, 0)", (table,))
        for fid, geometry, *values in rows:
            con.execute(f'INSERT INTO "{table}" VALUES (?, ?{", ?" * len(values)})',
                        (fid, _gpkg_blob(geometry), *values))  # fmt: skip
    con.commit()
    con.close()
    return root


def _road_frame(index: int, route: list[str]) -> dict[str, Any]:
    """Frame ``index`` of an ego driving east along y = 0 at 10 m/s from x = 20; the connector into roadblock 4
    (x = 390 ... 400, on the route) red throughout."""
    x = 20.0 + 5.0 * index
    return {
        "token": f"{index + 1:016x}", "timestamp": 1_600_000_000_000_000 + 500_000 * index, "log_name": LOG_NAME,
        "scene_token": "5" * 16, "map_location": "us-nv-las-vegas-strip", "roadblock_ids": route,
        "traffic_lights": [(4003, True)], "ego2global_translation": np.array([x, 0.0, 0.0]),
        "ego2global_rotation": np.array([1.0, 0.0, 0.0, 0.0]), "ego_dynamic_state": [10.0, 0.0, 0.0, 0.0],
        "driving_command": np.array([0, 1, 0, 0]),
        "anns": {"gt_boxes": np.zeros((0, 7)), "gt_names": [], "gt_velocity_3d": np.zeros((0, 3)),
                 "instance_tokens": [], "track_tokens": []},
        "cams": {name: {"data_path": ""} for name in CAMERA_NAMES},
        "lidar_path": f"{LOG_NAME}/MergedPointCloud/{index}.pcd",
    }  # fmt: skip


def test_a_route_gap_beyond_the_drivable_box_and_a_red_light_outside_it_plan_as_on_the_whole_map(tmp_path):
    """The logged route skips roadblock connector 3002 (x = 290 ... 300, 250 m ahead); NavSim's correction, on the
    whole map, puts it back. The scene's neighbourhood holds it, so PDM-Closed on the scene returns what it returns
    on the whole map: corrected route, lanes, centreline, reference. The red connector 4003 (x = 390) is on the
    route but outside the box: a TRAFFIC_LIGHT row (an obstacle, not drivable area) lets the scorer find it."""
    maps = MapIndexes(_road_maps(tmp_path / "maps"), "nuplan-maps-v1.0")
    route = ["1000", "3000", "1001", "3001", "1002", "1003", "3003", "1004", "3004", "1005"]
    path = tmp_path / f"{LOG_NAME}.pkl"
    path.write_bytes(pickle.dumps([_road_frame(k, route) for k in range(14)], protocol=4))
    [scene] = build_log(path, maps, "test")
    inputs = scene.inputs
    assert "1002" in inputs.route.roadblock_ids.tolist()
    assert inputs.route.roadblock_ids.tolist()[:7] == ["1000", "3000", "1001", "3001", "1002", "3002", "1003"]
    assert "4002" in inputs.route.lane_ids.tolist()
    assert inputs.route.centerline[-1, 0] == pytest.approx(590.0)  # Dijkstra ran to the route's last lane
    drivable = inputs.map.drivable_subset()
    assert set(drivable.tokens.tolist()) == {"1000", "1001", "2000", "2001", "4000"}
    assert [(t, layer) for t, layer in zip(inputs.map.tokens.tolist(), inputs.map.layers.tolist())
            if layer == "TRAFFIC_LIGHT"] == [("4003", "TRAFFIC_LIGHT")]  # fmt: skip
    assert "4003" in inputs.route.red_light_lane_ids.tolist() and "4002" not in inputs.route.red_light_lane_ids

    index = maps.get("us-nv-las-vegas-strip")
    whole = plan(_with_whole_map(inputs, index, route))
    assert whole.route_roadblock_ids.tolist() == inputs.route.roadblock_ids.tolist()
    assert whole.route_lane_ids.tolist() == inputs.route.lane_ids.tolist()
    assert np.array_equal(whole.centerline, inputs.route.centerline)
    assert np.array_equal(whole.trajectory.states, inputs.reference.states)
    assert whole.drivable_map.tokens.tolist() == drivable.tokens.tolist()
    assert np.isfinite(score(inputs, inputs.human_future[None]).score).all()


def _with_whole_map(inputs: Any, index: Any, route: list[str]) -> Any:
    """``inputs`` before planning, with the whole map's lane graph and polygons and the logged route."""
    return dataclasses.replace(inputs, lanes=index.lanes, map=index.polygons,
                               route=Route(str_array(route), str_array([]), np.zeros((0, 3))))  # fmt: skip



# ---------------------------------------------------------------- NavSim's scene filter: log names, tokens, max_scenes


def _rows(scenes: Any) -> dict[str, dict[str, Any]]:
    """Each scene's shard row (``scenes_to_table``), by token."""
    return {row["token"]: row for row in scenes_to_table(list(scenes)).to_pylist()}


def test_a_token_list_writes_exactly_its_scenes_equal_to_the_unfiltered_ones_linked_among_themselves(
    built_dir, built, tmp_path
):
    order = [s.token for s in read_scenes(built_dir)]
    chosen = [order[k] for k in (3, 4, 30, 31, 60)]  # two adjacent pairs: EC links kept only within the set
    result = import_navsim_logs(LOGS, MAPS, tmp_path / "out", "test", progress=False, tokens=chosen[::-1])
    assert result.scenes_written == 5 and result.tokens_not_found == 0 and not result.bad
    mine = _rows(read_scenes(tmp_path / "out"))
    assert list(mine) == chosen  # log order, not the list's
    full = _rows(built[t] for t in chosen)
    links = {t: mine[t].pop("previous_token") for t in chosen}
    assert links == {t: p if p in chosen else None for t, p in ((t, full[t].pop("previous_token")) for t in chosen)}
    assert links[chosen[1]] == chosen[0] and links[chosen[0]] is None  # chosen[0] had a link unfiltered
    assert built[chosen[0]].identity.previous_token == order[2]
    for token in chosen:
        assert mine[token] == full[token], token
    config = read_manifest(tmp_path / "out").config
    assert config["scene_filter"] == {"tokens": {"count": 5, "sha256": hashlib.sha256(
        "\n".join(sorted(chosen)).encode()).hexdigest()}}  # fmt: skip
    with pytest.raises(ShardError, match=r"scene_filter\.tokens\.count: 5 there, 4 now"):
        import_navsim_logs(LOGS, MAPS, tmp_path / "out", "test", progress=False, tokens=chosen[:4], resume=True)
    with pytest.raises(ShardError, match="scene_filter: .* there, absent now"):
        import_navsim_logs(LOGS, MAPS, tmp_path / "out", "test", progress=False, resume=True)


def test_log_names_and_tokens_from_a_scene_filter_yaml_and_unmatched_ones_are_counted(built_dir, tmp_path, capsys):
    order = [(s.identity.log_name, s.token) for s in read_scenes(built_dir)]
    second = sorted(p.stem for p in LOGS.glob("*.pkl"))[1]
    in_log = [t for log, t in order if log == second]
    other = next(t for log, t in order if log != second)
    names = tmp_path / "navtest.yaml"  # NavSim's layout: both lists in one file
    names.write_text(f"max_scenes: null\nlog_names:\n  - '{second}'\n  - 'no_such_log'\ntokens:\n"
                     f"  - '{in_log[2]}'\n  - '{in_log[5]}'\n  - '{other}'\n  - 'ffffffffffffffff'\n")  # fmt: skip
    out = tmp_path / "out"
    code, lines, stdout = _cli(capsys, "import", "navsim-logs", "--logs", str(LOGS), "--maps", str(MAPS), "--split",
                               "test", "--out", str(out), "--log-names", str(names), "--tokens", str(names))  # fmt: skip
    assert (code, lines) == (0, [])
    assert stdout.strip().endswith("; 1 of 2 requested logs not found; 2 of 4 requested tokens not found")
    assert [s.token for s in read_scenes(out)] == [in_log[2], in_log[5]]
    text = tmp_path / "logs.txt"
    text.write_text(f"# one log\n{second}\n\n")
    code, lines, stdout = _cli(capsys, "import", "navsim-logs", "--logs", str(LOGS), "--maps", str(MAPS), "--split",
                               "test", "--out", str(out), "--overwrite", "--log-names", str(text))  # fmt: skip
    assert code == 0 and {s.identity.log_name for s in read_scenes(out)} == {second}
    assert len(list(read_scenes(out))) == len(in_log)
    names.write_text("tokens: null\n")
    code, lines, _ = _cli(capsys, "import", "navsim-logs", "--logs", str(LOGS), "--maps", str(MAPS), "--split",
                          "test", "--out", str(tmp_path / "none"), "--tokens", str(names))  # fmt: skip
    assert code == 2 and len(lines) == 1 and "--tokens" in lines[0] and "no tokens: list" in lines[0]


def test_max_scenes_counts_the_token_filtered_windows_log_after_log(built_dir, tmp_path):
    order = [(s.identity.log_name, s.token) for s in read_scenes(built_dir)]
    first = order[0][0]
    chosen = [order[1][1], order[2][1]] + [t for log, t in order if log != first][:3]
    result = import_navsim_logs(LOGS, MAPS, tmp_path / "out", "test", progress=False, tokens=chosen, max_scenes=3)
    assert [s.token for s in read_scenes(tmp_path / "out")] == chosen[:3]
    assert result.tokens_not_found == 2 and read_manifest(tmp_path / "out").config["scene_filter"]["max_scenes"] == 3
