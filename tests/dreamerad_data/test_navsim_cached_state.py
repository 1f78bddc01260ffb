"""Cached and derived fields of nuPlan classes are optional pickle state: a present value is checked against its
derivation, an absent one is derived as nuPlan derives it, an unknown field is refused.

The caches NavSim's own metric caching writes (``../shared/fixtures/navsim_logs``) pickle the ego footprint without
its cached ``rear_axle``; the hand-built caches (``../shared/fixtures/navsim``) carry it. Both import, and a cache
re-pickled with every cached value removed imports to the same scenes.
"""

from __future__ import annotations

import lzma
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from conftest import SHARED_DIR
from navsim_repickle import drop_fields, dumps, rewrite_cache
from scene_factory import assert_same

from dreamerad_data.importers import unpickle as up
from dreamerad_data.importers.navsim import CacheError, import_cache, load_metric_cache
from dreamerad_data.scene_shards import read_scenes

REAL = SHARED_DIR / "fixtures" / "navsim_logs" / "metric_cache"  # NavSim's own caching
HAND_BUILT = SHARED_DIR / "fixtures" / "navsim" / "metric_cache"
#: Every cached value a nuPlan class of the fixtures holds, by stand-in class.
CACHED_FIELDS = {"CarFootprint": {"rear_axle", "geometry"}, "OrientedBox": {"geometry"}, "StateVector2D": {"_array"}}


def _folder(path: Path) -> Path:
    if not (path / "metadata").is_dir():
        pytest.skip(f"NavSim fixture caches not found at {path}")
    return path


def _files(folder: Path) -> list[Path]:
    return sorted(_folder(folder).glob("*/*/*/metric_cache.pkl"))


def _load(path: Path) -> Any:
    return up.safe_loads(lzma.decompress(path.read_bytes()))


def _objects(obj: Any, seen: set[int] | None = None) -> Iterator[up.PickledObject]:
    """Every stand-in reachable from ``obj`` (each once)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, up.PickledObject):
        yield obj
        children = list(obj.__dict__.values())
    elif isinstance(obj, (list, tuple)):
        children = list(obj)
    elif isinstance(obj, dict):
        children = list(obj.values())
    else:
        return
    for child in children:
        yield from _objects(child, seen)


def _pose(state: Any) -> tuple[float, float, float]:
    return state.get("x"), state.get("y"), state.get("heading")


def test_every_real_cache_imports_and_its_derived_rear_axle_is_the_one_nuplan_cached_for_that_frame(
    navsim_logs_scenes,
):
    """NavSim's caching pickles ego_state as a fresh EgoState without the cached rear_axle; past_human_trajectory[-1]
    is the same frame, pickled with the rear axle nuPlan computed: the derivation must give it bit for bit."""
    scenes = {s.token: s for s in read_scenes(navsim_logs_scenes)}
    files = _files(REAL)
    assert len(files) == len(scenes) == 81 and len({s.identity.log_name for s in scenes.values()}) == 3
    for path in files:
        cache = _load(path)
        ego = cache.get("ego_state").get("_car_footprint")
        assert "rear_axle" not in ego.__dict__  # what NavSim's caching writes
        same_frame = cache.get("past_human_trajectory").get("trajectory")[-1].get("_car_footprint")
        assert _pose(ego.get("_center")) == _pose(same_frame.get("_center"))
        assert _pose(ego.get("rear_axle")) == _pose(same_frame.__dict__["rear_axle"]), path.parent.name
        initial = scenes[path.parent.name].inputs.initial.states[0, :3]
        assert tuple(initial.tolist()) == _pose(same_frame.__dict__["rear_axle"])


@pytest.mark.parametrize("folder", [REAL, HAND_BUILT], ids=["navsim_caching", "hand_built"])
def test_every_present_cached_value_equals_its_derivation_bit_for_bit(folder):
    counts = {"rear_axle": 0, "geometry": 0, "_array": 0}
    for path in _files(folder)[::3]:
        for obj in _objects(_load(path)):
            for name in CACHED_FIELDS.get(type(obj).__name__, ()):
                if name not in obj.__dict__:
                    continue
                counts[name] += 1
                derived = obj.cached[name].derive(obj)
                stored = obj.__dict__[name]
                if name == "rear_axle":
                    assert _pose(derived) == _pose(stored)
                elif name == "geometry":
                    assert shapely.equals_exact(derived, stored, tolerance=0.0)
                else:
                    assert np.array_equal(derived, stored)
    assert min(counts.values()) > 0, counts


@pytest.mark.parametrize("folder", [REAL, HAND_BUILT], ids=["navsim_caching", "hand_built"])
def test_a_cache_without_any_cached_value_imports_to_the_same_scenes(folder, tmp_path):
    copy = Path(shutil.copytree(_folder(folder), tmp_path / "metric_cache"))
    kept = {path.parent.name for path in _files(copy)[:4]}
    for path in _files(copy):
        if path.parent.name in kept:
            rewrite_cache(path, drop_fields(CACHED_FIELDS))
            assert all(not (CACHED_FIELDS.get(type(o).__name__, set()) & o.__dict__.keys()) for o in _objects(_load(path)))
        else:
            path.unlink()
    for index in (copy / "metadata").glob("*.csv"):
        lines = index.read_text().splitlines()
        index.write_text("\n".join([lines[0], *(line for line in lines[1:] if line.split("/")[-2] in kept)]) + "\n")
    original = {s.token: s for s in import_cache(folder)}
    stripped = import_cache(copy)
    assert {s.token for s in stripped} == kept
    for scene in stripped:
        assert_same(scene.inputs, original[scene.token].inputs)


def _first_file(folder: Path) -> Path:
    return _files(folder)[0]


def _tamper(path: Path, kind: str, name: str, value: Any) -> None:
    """Rewrite ``path`` with ``value`` as the cached ``name`` of the first stand-in of class ``kind`` holding it."""
    done = []

    def edit(obj: up.PickledObject) -> dict[str, Any]:
        state = dict(obj.__dict__)
        if not done and type(obj).__name__ == kind and name in state:
            state[name] = value(obj) if callable(value) else value
            done.append(obj)
        return state

    rewrite_cache(path, edit)
    assert done, (kind, name)


@pytest.mark.parametrize(
    ("kind", "name", "value", "message"),
    [
        ("CarFootprint", "rear_axle", lambda o: up._se2(o.get("_center").get("x") + 0.5, o.get("_center").get("y"),
                                                         o.get("_center").get("heading")), "rear_axle"),
        ("OrientedBox", "geometry", lambda o: shapely.box(0.0, 0.0, 1.0, 1.0), "geometry"),
        ("StateVector2D", "_array", lambda o: np.array([o.get("_x") + 1.0, o.get("_y")]), "_array"),
    ],
    ids=["rear_axle", "geometry", "_array"],
)
def test_a_cached_value_that_disagrees_with_its_object_is_refused(tmp_path, kind, name, value, message):
    path = tmp_path / "metric_cache.pkl"
    shutil.copy(_first_file(HAND_BUILT), path)
    _tamper(path, kind, name, value)
    with pytest.raises(CacheError, match=f"{kind}: cached '{message}' disagrees") as info:
        load_metric_cache(path, "tok")
    assert info.value.token == "tok"


def test_an_unknown_field_is_still_refused_naming_class_and_field(tmp_path):
    path = tmp_path / "metric_cache.pkl"
    shutil.copy(_first_file(REAL), path)
    data = lzma.decompress(path.read_bytes())
    path.write_bytes(lzma.compress(data.replace(b"_occupancy_maps_tl", b"_occupancy_maps_xx"), preset=0))
    with pytest.raises(CacheError, match=r"PDMObservation: refusing unknown field '_occupancy_maps_xx'"):
        load_metric_cache(path)
    obj = up.CarFootprint.__new__(up.CarFootprint)
    with pytest.raises(up.UnsafePickleError, match="refusing unknown field 'shell'"):
        obj.__setstate__({"_center": None, "shell": "rm -rf"})


def test_ego_state_caches_of_other_nuplan_versions_are_checked_and_derived(tmp_path):
    """EgoState.waypoint / agent and DynamicCarState.center_velocity_2d / speed: accepted when they agree, refused
    when they do not, derived with nuPlan's rigid-body formulas when absent."""
    cache = _load(_first_file(REAL))
    ego = cache.get("ego_state")
    dynamics = ego.get("_dynamic_car_state")
    d, omega = dynamics.get("_rear_axle_to_center_dist"), dynamics.get("_angular_velocity")
    vx, vy = dynamics.get("_rear_axle_velocity_2d").get("_x"), dynamics.get("_rear_axle_velocity_2d").get("_y")
    center_velocity = dynamics.get("center_velocity_2d")
    assert (center_velocity.get("_x"), center_velocity.get("_y")) == pytest.approx((vx, vy + d * omega), abs=1e-12)
    assert dynamics.get("speed") == pytest.approx(float(np.hypot(vx, vy)), abs=1e-12)
    agent = ego.get("agent")
    assert agent.get("_tracked_object_type").name == "EGO" and agent.get("_box") is ego.get("_car_footprint")

    def add(extra: dict[str, dict[str, Any]]) -> Any:
        """Re-pickle the cache with the ego state's and its dynamics' cached values replaced by ``extra``."""

        def edit(obj: up.PickledObject) -> dict[str, Any]:
            if obj is not ego and obj is not dynamics:
                return obj.__dict__
            state = {k: v for k, v in obj.__dict__.items() if k in obj.fields}
            return {**state, **extra[type(obj).__name__]}

        return up.safe_loads(dumps(cache, edit))

    good = add({"EgoState": {"waypoint": up._derive_waypoint(ego), "agent": agent},
                "DynamicCarState": {"center_velocity_2d": center_velocity, "speed": dynamics.get("speed")}})
    assert _pose(good.get("ego_state").get("_car_footprint").get("rear_axle")) == _pose(
        ego.get("_car_footprint").get("rear_axle"))
    wrong_speed = {"EgoState": {}, "DynamicCarState": {"speed": dynamics.get("speed") + 1.0}}
    with pytest.raises(up.UnsafePickleError, match="DynamicCarState: cached 'speed' disagrees"):
        add(wrong_speed)
    other = cache.get("past_human_trajectory").get("trajectory")[0]  # 1.5 s earlier: another place
    with pytest.raises(up.UnsafePickleError, match="EgoState: cached 'waypoint' disagrees"):
        add({"EgoState": {"waypoint": up._derive_waypoint(other)}, "DynamicCarState": {}})


def test_tracked_objects_ranges_per_type_are_derived_and_checked():
    cache = _load(_first_file(HAND_BUILT))
    frame = cache.get("observation").get("_detections_tracks")[0].get("tracked_objects")
    ranges = frame.get("_ranges_per_type")
    types = [o.get("_tracked_object_type").value for o in frame.get("tracked_objects")]
    assert len(ranges) == 8 and types == sorted(types)
    for member, (start, end) in ranges.items():
        assert types[start:end] == [member.value] * (end - start)
    assert sum(end - start for start, end in ranges.values()) == len(types)
    bad = dict(ranges)
    first = next(iter(bad))
    bad[first] = (0, 0) if bad[first] != (0, 0) else (0, 1)
    with pytest.raises(up.UnsafePickleError, match="TrackedObjects: cached '_ranges_per_type' disagrees"):
        frame.__setstate__({"tracked_objects": frame.get("tracked_objects"), "_ranges_per_type": bad})
