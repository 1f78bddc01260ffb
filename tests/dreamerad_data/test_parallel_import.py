"""``--workers`` / ``--backend`` / ``--resume`` of ``import navsim-cache`` and ``scenes prepare``: the same shard bytes
as one process on a real pool and real Ray, a ``kill -9`` run resumed to the same bytes, the same one-line errors."""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import NAVSIM_FIXTURES, NAVSIM_LOGS_FIXTURES, REPO_ROOT

from dreamerad_data.commands.importers import import_navsim_cache
from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.navsim import CacheError, log_groups, read_cache_index
from dreamerad_data.lifetime import descendants, process_table
from dreamerad_data.prepare import prepare_directory
from dreamerad_data.scene_shards import read_scenes, scene_writer
from dreamerad_data.shards import read_manifest, sha256_file
from eval.pdm.inputs import InputError, LaneGraph

ray = pytest.importorskip("ray")


def _files(directory: Path) -> dict[str, str]:
    """Every file of a directory -> sha256 (shards and manifest)."""
    return {p.name: sha256_file(p) for p in sorted(directory.iterdir())}


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "dreamerad", *args]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(_cli(*args), cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, object_store_memory=int(2e8), include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def logs_cache() -> Path:
    cache = NAVSIM_LOGS_FIXTURES / "metric_cache"
    if not (cache / "metadata").is_dir():
        pytest.skip(f"NavSim log fixtures not found at ../shared/fixtures/navsim_logs ({cache.name})")
    return cache


@pytest.fixture(scope="module")
def small_cache() -> Path:
    cache = NAVSIM_FIXTURES / "metric_cache"
    if not (cache / "metadata").is_dir():
        pytest.skip(f"NavSim fixtures not found at ../shared/fixtures/navsim ({cache.name})")
    return cache


@pytest.fixture(scope="module")
def raw_scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """96 synthetic scenes without preparation, in row groups of 8 (12 units of work)."""
    out = tmp_path_factory.mktemp("raw") / "scenes"
    synth(96, 11, "test", out, shard_size=8, progress=False, prepare=False)
    return out


# ---------------------------------------------------------------- the same bytes


def _same_bytes_on_every_backend(run, runs: tuple[tuple[int, str], ...]) -> Path:
    """``run(out, workers, backend)`` for each (workers, backend): every file the same bytes as the first's."""
    outs = {}
    for workers, backend in runs:
        outs[workers, backend] = run(workers, backend)
    first = _files(outs[runs[0]])
    for key, out in outs.items():
        assert _files(out) == first, key
        assert "workers" not in read_manifest(out).config and "backend" not in read_manifest(out).config
    return outs[runs[0]]


#: One process, a spawn pool of 2, and Ray; the pool runs once per command (each start costs seconds).
ALL = ((0, "local"), (2, "local"), (2, "ray"))
INLINE_AND_RAY = ((0, "local"), (2, "ray"))


@pytest.mark.parametrize(("fixture", "shard_size", "backends"), [
    ("logs_cache", 7, ALL), ("small_cache", 5, INLINE_AND_RAY), ("small_cache", 500, INLINE_AND_RAY),
])  # fmt: skip
def test_import_writes_the_same_bytes_for_any_workers_and_backend(
    ray_session, request, tmp_path, fixture, shard_size, backends
):
    cache = request.getfixturevalue(fixture)
    entries = len(read_cache_index(cache).entries)

    def run(workers: int, backend: str) -> Path:
        out = tmp_path / f"{workers}-{backend}"
        result = import_navsim_cache(cache, out, shard_size=shard_size, progress=False, workers=workers,
                                     backend=backend)  # fmt: skip
        assert result.scenes_written == entries
        return out

    out = _same_bytes_on_every_backend(run, backends)
    if fixture == "small_cache":  # --resume of a complete import changes nothing
        before = _files(out)
        again = import_navsim_cache(cache, out, shard_size=shard_size, progress=False, resume=True, backend="ray")
        assert again.scenes_written == 0 and again.resumed_rows == entries and _files(out) == before


@pytest.mark.parametrize(("shard_size", "backends"), [(5, ALL), (500, INLINE_AND_RAY)])
def test_prepare_writes_the_same_bytes_for_any_workers_and_backend(
    ray_session, raw_scenes, tmp_path, shard_size, backends
):
    def run(workers: int, backend: str) -> Path:
        out = tmp_path / f"{workers}-{backend}"
        assert prepare_directory(raw_scenes, out, shard_size=shard_size, workers=workers, backend=backend).scenes == 96
        return out

    out = _same_bytes_on_every_backend(run, backends)
    assert {s.inputs.reference_kind for s in read_scenes(out)} == {"pdm_closed"}


# ---------------------------------------------------------------- kill -9, then --resume


def _wait_for_shards(out: Path, shards: int, process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        try:
            if len(read_manifest(out).shards) >= shards:
                return
        except (OSError, ValueError):  # not written yet, or being replaced
            pass
        time.sleep(0.002)
    raise AssertionError(f"{out}: fewer than {shards} shards after {timeout_s} s")


def _running(pids: set[int]) -> set[int]:
    """The ``pids`` that are still running (not gone, not a zombie waiting to be reaped)."""
    running = set()
    for pid in pids:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if stat[stat.rindex(")") + 2 :].split()[0] != "Z":
            running.add(pid)
    return running


def _kill_with_workers(process: subprocess.Popen) -> None:
    """kill -9 the driver; its pool workers (and multiprocessing's resource tracker) must die with it."""
    children = descendants(process_table(), [process.pid]) - {process.pid}
    assert len(children) >= 2, "no worker processes"
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    deadline = time.monotonic() + 15
    while _running(children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _running(children), "workers outlived the driver"


def _small_copy(cache: Path, into: Path, per_log: int) -> Path:
    """A copy of ``cache`` holding the first ``per_log`` entries of each log (index and files)."""
    index = read_cache_index(cache)
    kept = [entry for group in log_groups(index.entries) for entry in group[:per_log]]
    copy = into / cache.name
    for entry in kept:
        shutil.copytree(entry.path.parent, copy / entry.path.parent.relative_to(cache))
    lines = index.index_files[0].read_text().splitlines()
    tokens = {entry.token for entry in kept}
    (copy / "metadata").mkdir()
    (copy / "metadata" / index.index_files[0].name).write_text(
        "\n".join([lines[0], *(line for line in lines[1:] if Path(line.split(",")[0]).parent.name in tokens)])
    )
    return copy


def test_killed_import_resumes_to_the_one_process_bytes(logs_cache, tmp_path):
    """--skip-bad import of 3 logs x 9 caches on 2 workers, killed while the third log's worker is blocked reading
    a cache (a FIFO): 16 of 17 scenes in complete shards, the resume point in the middle of the second log, a bad
    entry in the first (reported again by the resumed run). Resumed, it is byte for byte the one-process import."""
    cache = _small_copy(logs_cache, tmp_path / "copy", per_log=9)
    groups = log_groups(read_cache_index(cache).entries)
    assert [len(g) for g in groups] == [9, 9, 9]
    bad = groups[0][3].path
    bad.write_bytes(bad.read_bytes()[:-40])
    blocked = groups[2][0].path
    blocked.unlink()
    os.mkfifo(blocked)
    out = tmp_path / "out"
    args = ("import", "navsim-cache", "--cache", str(cache), "--out", str(out), "--shard-size", "4", "--skip-bad",
            "--workers", "2")  # fmt: skip
    process = subprocess.Popen(_cli(*args), cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_shards(out, 4, process)
    _kill_with_workers(process)
    assert not read_manifest(out).complete and read_manifest(out).total_rows == 16
    blocked.unlink()
    shutil.copyfile(logs_cache / blocked.relative_to(cache), blocked)

    resumed = _run(*args, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    reference = import_navsim_cache(cache, tmp_path / "reference", shard_size=4, skip_bad=True, progress=False)
    bad_lines = [line for line in resumed.stderr.splitlines() if line.startswith("bad: ")]  # not the progress bar
    assert bad_lines == [f"bad: {b.token} {b.path}: {b.reason}" for b in reference.bad]
    assert [b.path for b in reference.bad] == [bad]  # reported again by the resumed run
    assert "imported 26 scenes (1 bad)" in resumed.stdout and "16 written before the resume" in resumed.stdout
    assert _files(out) == _files(tmp_path / "reference")


def test_killed_prepare_resumes_to_the_one_process_bytes(raw_scenes, tmp_path):
    out = tmp_path / "out"
    args = ("scenes", "prepare", "--scenes", str(raw_scenes), "--out", str(out), "--shard-size", "4",
            "--no-progress", "--workers", "2")  # fmt: skip
    process = subprocess.Popen(_cli(*args), cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_shards(out, 2, process)
    _kill_with_workers(process)
    killed = read_manifest(out)
    assert not killed.complete and 8 <= killed.total_rows < 96
    resumed = _run(*args, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert f"{killed.total_rows} written before the resume" in resumed.stdout
    prepare_directory(raw_scenes, tmp_path / "reference", shard_size=4)
    assert _files(out) == _files(tmp_path / "reference")


# ---------------------------------------------------------------- errors


def test_a_bad_cache_gives_the_same_one_line_error_on_workers(ray_session, small_cache, tmp_path):
    cache = Path(shutil.copytree(small_cache, tmp_path / "copy" / small_cache.name))
    entry = read_cache_index(cache).entries[3]
    entry.path.write_bytes(entry.path.read_bytes()[:-40])
    args = ("import", "navsim-cache", "--cache", str(cache), "--shard-size", "2")
    inline = _run(*args, "--out", str(tmp_path / "a"), "--workers", "0")
    pooled = _run(*args, "--out", str(tmp_path / "b"), "--workers", "2")
    assert inline.returncode == pooled.returncode == 2
    line = pooled.stderr.splitlines()[-1]  # after the progress bar
    assert line == inline.stderr.splitlines()[-1]
    assert line.startswith(f"error: token {entry.token} ({entry.path}): truncated or corrupt xz stream")
    with pytest.raises(CacheError) as raised:
        import_navsim_cache(cache, tmp_path / "c", progress=False, backend="ray", workers=2)
    assert f"error: {raised.value}" == line and raised.value.token == entry.token
    inline = import_navsim_cache(cache, tmp_path / "s0", shard_size=2, skip_bad=True, progress=False)
    on_ray = import_navsim_cache(cache, tmp_path / "s1", shard_size=2, skip_bad=True, progress=False,
                                 backend="ray", workers=2)  # fmt: skip
    assert on_ray.bad == inline.bad and [b.token for b in on_ray.bad] == [entry.token]
    assert on_ray.scenes_written == 11 and _files(tmp_path / "s1") == _files(tmp_path / "s0")


def test_a_scene_pdm_closed_refuses_gives_the_same_error_on_workers(raw_scenes, tmp_path):
    scenes = list(read_scenes(raw_scenes))[:6]
    scenes[4] = dataclasses.replace(scenes[4], inputs=dataclasses.replace(scenes[4].inputs, lanes=LaneGraph.empty()))
    with scene_writer(tmp_path / "bad", {"test": "no lane graph"}, 3) as writer:
        for scene in scenes:
            writer.write(scene)
    errors = []
    for workers in (0, 2):
        with pytest.raises(InputError) as info:
            prepare_directory(tmp_path / "bad", tmp_path / f"out{workers}", shard_size=2, workers=workers)
        errors.append(str(info.value))
    assert errors[0] == errors[1] and scenes[4].token in errors[0] and "lane graph" in errors[0]
