"""A writer owns its output: it deletes only what it wrote, refuses a second writer and an output among its inputs,
and leaves a directory that plain Parquet readers open."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import polars as pl
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from conftest import REPO_ROOT
from shard_files import manifest_json, write_manifest_json

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.latents import FRAMES, LatentFrame, latent_writer, read_latent_clips
from dreamerad_data.output_lock import OutputLock, lock_path
from dreamerad_data.scene_shards import open_scene_shards, read_scenes
from dreamerad_data.shards import MANIFEST_NAME, sha256_file

FORMAT1 = REPO_ROOT / "tests" / "fixtures" / "format1"
K = 8


def _run(capsys, *args: str) -> tuple[int, str]:
    """Run the ``dreamerad`` command in this process: (exit status, stderr)."""
    capsys.readouterr()
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


def _arc_vocabulary() -> np.ndarray:
    """256 constant-speed, constant-curvature arcs [256, 8, 3] (0.5 s poses) around a straight drive."""
    t = np.arange(1, 9) * 0.5
    speed, curvature = np.meshgrid(np.linspace(0.5, 20.0, 8), np.linspace(-0.04, 0.04, 32))
    s = speed.reshape(-1, 1) * t
    kappa = np.where(np.abs(curvature.reshape(-1, 1)) < 1e-9, 1e-9, curvature.reshape(-1, 1))
    heading = kappa * s
    return np.stack([np.sin(heading) / kappa, (1.0 - np.cos(heading)) / kappa, heading], axis=-1)


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("safety")
    synth(4, 3, "train", root / "scenes", shard_size=2, progress=False)
    np.save(root / "vocab.npy", _arc_vocabulary())
    return {"root": root, "scenes": root / "scenes", "vocab": root / "vocab.npy"}


def _labels(world, out: Path, *extra: str) -> tuple[str, ...]:
    return ("labels", "--scenes", str(world["scenes"]), "--vocab", str(world["vocab"]), "--out", str(out),
            "--workers", "0", "--k", str(K), "--shard-size", "2", *extra)


def _tree(path: Path) -> dict[str, str]:
    """Every file under ``path`` -> its sha256 (relative names)."""
    return {str(p.relative_to(path)): sha256_file(p) for p in sorted(path.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------- 1. --overwrite deletes only what it wrote


@pytest.mark.parametrize("foreign", ["important/thesis.txt", "notes.txt", "part-00009.parquet"])
def test_overwrite_refuses_a_directory_holding_what_no_manifest_lists_and_touches_nothing(capsys, world, tmp_path,
                                                                                          foreign):
    out = tmp_path / "w"
    assert _run(capsys, *_labels(world, out))[0] == 0
    (out / foreign).parent.mkdir(parents=True, exist_ok=True)
    (out / foreign).write_text("x")
    before = _tree(out)
    code, err = _run(capsys, *_labels(world, out, "--overwrite"))
    assert code == 2 and err.count("\n") == 1, err
    first = out / foreign.split("/")[0]
    assert f"{first}:" in err and "refusing" in err
    assert _tree(out) == before and not lock_path(out).exists()


def test_overwrite_of_a_directory_without_a_manifest_is_refused(capsys, world, tmp_path):
    out = tmp_path / "runs"
    (out / "important").mkdir(parents=True)
    (out / "important" / "thesis.txt").write_text("x")
    code, err = _run(capsys, "scenes", "synth", "--n", "2", "--seed", "0", "--out", str(out), "--overwrite")
    assert code == 2 and str(out / "important") in err
    assert (out / "important" / "thesis.txt").read_text() == "x" and sorted(os.listdir(out)) == ["important"]


def test_overwrite_refuses_a_manifest_of_another_kind(capsys, world, tmp_path):
    out = tmp_path / "s"
    shutil.copytree(world["scenes"], out)
    before = _tree(out)
    code, err = _run(capsys, *_labels(world, out, "--overwrite"))
    assert code == 2 and "'scenes' shards, not 'labels'" in err and MANIFEST_NAME in err
    assert _tree(out) == before


def test_overwrite_replaces_what_the_same_command_wrote(capsys, world, tmp_path):
    out = tmp_path / "s"
    assert _run(capsys, "scenes", "synth", "--n", "3", "--seed", "1", "--out", str(out), "--shard-size", "1")[0] == 0
    first = [s.token for s in read_scenes(out)]
    assert _run(capsys, "scenes", "synth", "--n", "2", "--seed", "2", "--out", str(out), "--overwrite")[0] == 0
    second = [s.token for s in read_scenes(out)]
    assert len(second) == 2 and second != first[:2]
    assert sorted(os.listdir(out)) == [MANIFEST_NAME, "part-00000.parquet"]


def test_a_shard_left_between_pending_and_listed_is_the_writers_own(capsys, world, tmp_path):
    """A crash after the rename of a shard but before the manifest lists it: --resume and --overwrite take it."""
    out = tmp_path / "l"
    assert _run(capsys, *_labels(world, out))[0] == 0
    complete = _tree(out)
    for flag in ("--resume", "--overwrite"):
        data = manifest_json(out)
        last = data["shards"].pop()
        data.update(pending=[last], complete=False, total_rows=data["total_rows"] - last["rows"])
        write_manifest_json(out, data)
        assert _run(capsys, *_labels(world, out, flag))[0] == 0, flag
        assert {k: v for k, v in _tree(out).items() if k != MANIFEST_NAME} == {
            k: v for k, v in complete.items() if k != MANIFEST_NAME}
        assert open_label_shards(out).total_rows == 4


def test_a_pending_shard_whose_hash_differs_is_foreign(capsys, world, tmp_path):
    out = tmp_path / "l"
    assert _run(capsys, *_labels(world, out))[0] == 0
    data = manifest_json(out)
    last = data["shards"].pop()
    data.update(pending=[dict(last, sha256="0" * 64)], complete=False, total_rows=data["total_rows"] - last["rows"])
    write_manifest_json(out, data)
    code, err = _run(capsys, *_labels(world, out, "--overwrite"))
    assert code == 2 and last["file"] in err and (out / last["file"]).exists()


@pytest.mark.parametrize("where", ["scenes", "inside", "parent", "vocab-parent"])
def test_an_output_that_is_contains_or_lies_inside_an_input_is_refused(capsys, world, tmp_path, where):
    scenes = tmp_path / "data" / "scenes"
    shutil.copytree(world["scenes"], scenes)
    vocab = tmp_path / "v" / "vocab.npy"
    vocab.parent.mkdir()
    shutil.copy(world["vocab"], vocab)
    out = {"scenes": scenes, "inside": scenes / "labels", "parent": tmp_path / "data", "vocab-parent": vocab.parent}[where]
    before = _tree(tmp_path)
    code, err = _run(capsys, "labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out", str(out),
                     "--workers", "0", "--k", str(K), "--overwrite")
    assert code == 2 and "the output" in err and "choose another --out" in err, err
    assert _tree(tmp_path) == before and not (scenes / "labels").exists()


def test_import_refuses_an_output_inside_its_cache(capsys, tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    code, err = _run(capsys, "import", "navsim-cache", "--cache", str(cache), "--out", str(cache / "scenes"))
    assert code == 2 and "lies inside the input" in err and not (cache / "scenes").exists()


# ---------------------------------------------------------------- 2. one writer at a time


_HOLD = (
    "import sys, time\n"
    "from dreamerad_data.output_lock import OutputLock\n"
    "OutputLock(sys.argv[1]).acquire()\n"
    "print('held', flush=True)\n"
    "time.sleep(120)\n"
)


def _holder(out: Path) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True,
                               cwd=REPO_ROOT)
    assert process.stdout is not None and process.stdout.readline().strip() == "held"
    return process


def test_a_second_writer_is_refused_naming_the_holder(capsys, world, tmp_path):
    out = tmp_path / "c"
    assert _run(capsys, *_labels(world, out))[0] == 0
    before = _tree(out)
    holder = _holder(out)
    try:
        for extra in ((), ("--overwrite",), ("--resume",)):
            code, err = _run(capsys, *_labels(world, out, *extra))
            assert code == 2 and f"pid {holder.pid} on " in err and "started " in err, err
        assert _tree(out) == before
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_of_a_killed_writer_is_stale_and_taken_over(capsys, world, tmp_path):
    out = tmp_path / "c"
    assert _run(capsys, *_labels(world, out))[0] == 0
    holder = _holder(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    record = json.loads(lock_path(out).read_text())
    assert record["pid"] == holder.pid  # the only leftover of the killed run
    assert sorted(os.listdir(out)) == [MANIFEST_NAME, "part-00000.parquet", "part-00001.parquet"]
    assert _run(capsys, *_labels(world, out, "--overwrite"))[0] == 0
    assert not lock_path(out).exists()


def test_two_concurrent_label_runs_never_mix_one_directory(world, tmp_path):
    out = tmp_path / "c"
    command = [sys.executable, "-m", "dreamerad", *_labels(world, out, "--overwrite")]
    first = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, cwd=REPO_ROOT)
    deadline = time.monotonic() + 60
    while not (lock_path(out).exists() and lock_path(out).stat().st_size) and time.monotonic() < deadline:
        time.sleep(0.005)  # the record is written once the lock is taken
    first.send_signal(signal.SIGSTOP)  # hold the first writer mid-run, lock taken, while the second one starts
    other = [sys.executable, "-m", "dreamerad", "labels", "--scenes", str(world["scenes"]), "--vocab",
             str(world["vocab"]), "--out", str(out), "--workers", "0", "--k", "4", "--overwrite"]
    try:
        second = subprocess.run(other, capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    finally:
        first.send_signal(signal.SIGCONT)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert second.returncode == 2 and "another writer holds it" in second.stderr
    table = ds.dataset(out).to_table()
    assert table.num_rows == 4 and table.schema.field("candidate_index").type.list_size == K


def test_a_clean_exit_leaves_only_parquet_files_and_no_lock(capsys, world, tmp_path):
    out = tmp_path / "l"
    assert _run(capsys, *_labels(world, out))[0] == 0
    assert all(name.endswith(".parquet") for name in os.listdir(out))
    assert not lock_path(out).exists() and sorted(os.listdir(tmp_path)) == ["l"]
    with OutputLock(out) as lock:  # the lock is free again
        assert lock.stale is None


# ---------------------------------------------------------------- 3. plain readers


def _latents(path: Path) -> Path:
    rows = [LatentFrame(t, 0, f, np.array([f, 0.0, 0.0]), np.full((4, 3), f / 8, dtype=np.float32))
            for t in ("a", "b") for f in FRAMES]
    with latent_writer(path, {"latent_tokens": 4, "latent_channels": 3, "source": "test"}, 10) as writer:
        for row in rows:
            writer.write(row)
    return path


def test_every_directory_kind_opens_in_five_plain_readers_with_exactly_its_rows(capsys, world, tmp_path):
    labels = tmp_path / "labels"
    assert _run(capsys, *_labels(world, labels))[0] == 0
    directories = {"scenes": world["scenes"], "labels": labels, "latents": _latents(tmp_path / "latents")}
    assert len(list(read_latent_clips(directories["latents"]))) == 2  # the toolkit's reader accepts what it wrote
    for kind, directory in directories.items():
        rows = manifest_json(directory)["total_rows"]
        counts = {
            "pandas": len(pd.read_parquet(directory)),
            "pyarrow.dataset": ds.dataset(directory).count_rows(),
            "polars read": pl.read_parquet(directory).height,
            "polars scan": pl.scan_parquet(directory).select(pl.len()).collect().item(),
            "duckdb": duckdb.sql(f"SELECT count(*) FROM read_parquet('{directory}/*')").fetchall()[0][0],
        }
        assert counts == dict.fromkeys(counts, rows), (kind, counts)
    assert rows == 24


def test_label_columns_compute_alike_in_every_reader(capsys, world, tmp_path):
    labels = tmp_path / "labels"
    assert _run(capsys, *_labels(world, labels))[0] == 0
    table = ds.dataset(labels).to_table()
    nc = np.asarray(table["nc"].combine_chunks().flatten().flatten()).reshape(table.num_rows, K, 8)
    frame = pl.read_parquet(labels)
    assert frame.schema["nc"] == pl.Array(pl.Float32, (K, 8))
    np.testing.assert_array_equal(frame["nc"].to_numpy(), nc)
    np.testing.assert_array_equal(np.stack(pd.read_parquet(labels)["nc"].map(np.stack)), nc)
    rows = duckdb.sql(f"SELECT nc FROM read_parquet('{labels}/*')").fetchall()
    np.testing.assert_array_equal(np.array([r[0] for r in rows], dtype=np.float32), nc)
    mean = duckdb.sql(f"SELECT avg(v) FROM (SELECT unnest(flatten(nc)) AS v FROM read_parquet('{labels}/*'))").fetchall()[0][0]
    assert frame.select(pl.col("nc").arr.explode().arr.explode().mean()).item() == pytest.approx(mean, abs=1e-12)
    assert abs(mean - nc.astype(np.float64).mean()) < 1e-12
    assert not any(pa.types.is_float16(f.type) or "halffloat" in str(f.type) for f in table.schema)
    assert json.loads(table.schema.metadata[b"horizons_s"]) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]


def test_unequal_given_candidate_sets_are_padded_to_the_largest(capsys, world, tmp_path):
    tokens = [s.token for s in read_scenes(world["scenes"])]
    sets = {t: np.arange(3 + i, dtype=np.int64) for i, t in enumerate(tokens)}
    np.savez(tmp_path / "sets.npz", **sets)
    out = tmp_path / "l"
    code, err = _run(capsys, "labels", "--scenes", str(world["scenes"]), "--vocab", str(world["vocab"]), "--out",
                     str(out), "--workers", "0", "--candidates", str(tmp_path / "sets.npz"))
    assert code == 0, err
    table = ds.dataset(out).to_table()
    assert table.schema.field("candidate_index").type.list_size == 3 + len(tokens) - 1
    for row in table.select(["token", "candidate_index", "candidate_valid", "num_candidates"]).to_pylist():
        n = len(sets[row["token"]])
        assert row["candidate_index"] == list(range(n)) + [-1] * (3 + len(tokens) - 1 - n)
        assert sum(row["candidate_valid"]) == n == row["num_candidates"]


# ---------------------------------------------------------------- format 1 (manifest.json, label schema 1)


def test_directories_written_before_format_2_are_still_read():
    scenes = list(read_scenes(FORMAT1 / "scenes"))
    assert len(scenes) == 3 and open_scene_shards(FORMAT1 / "scenes").total_rows == 3
    manifest = open_label_shards(FORMAT1 / "labels")
    assert manifest.schema_version == 1
    samples = list(LabelReader(FORMAT1 / "labels", shuffle=False))
    assert [s["token"] for s in samples] == [s.token for s in scenes]
    for sample in samples:
        assert sample["sub_scores"].shape == (K, 8, 8) and sample["score"].shape == (K, 8)
        assert set(np.unique(sample["sub_scores"][..., 0])) <= {0.0, 0.5, 1.0}


def test_resuming_a_format_1_directory_rewrites_its_manifest_only(capsys, tmp_path):
    out = tmp_path / "scenes"
    shutil.copytree(FORMAT1 / "scenes", out)
    shards = {k: v for k, v in _tree(out).items() if k.startswith("part-")}
    code, err = _run(capsys, "scenes", "synth", "--n", "3", "--seed", "5", "--out", str(out), "--shard-size", "2",
                     "--resume")
    assert code == 0, err
    assert sorted(os.listdir(out)) == [MANIFEST_NAME, "part-00000.parquet", "part-00001.parquet"]
    assert {k: v for k, v in _tree(out).items() if k.startswith("part-")} == shards
    assert len(pl.read_parquet(out)) == 3


# ---------------------------------------------------------------- 5. every reader checks the schema


def _rewrite_first_shard(directory: Path, change) -> None:
    """Rewrite shard 0 with ``change(table)`` and record its new hash, so that only the schema check can see it."""
    path = directory / "part-00000.parquet"
    pq.write_table(change(pq.read_table(path)), path)
    data = manifest_json(directory)
    data["shards"][0]["sha256"] = sha256_file(path)
    write_manifest_json(directory, data)


@pytest.mark.parametrize("change, message", [
    (lambda t: t.drop_columns(["log_name"]), "column 'log_name' is missing"),
    (lambda t: t.set_column(t.schema.get_field_index("num_passing"), "num_passing",
                            t["num_passing"].cast(pa.int64())), "column 'num_passing' is int64, expected int32"),
])
def test_a_changed_label_schema_is_named_by_every_reader(capsys, world, tmp_path, change, message):
    out = tmp_path / "l"
    assert _run(capsys, *_labels(world, out))[0] == 0
    _rewrite_first_shard(out, change)
    with pytest.raises(ValueError, match=f"part-00000.parquet: {message}"):
        LabelReader(out)
    with pytest.raises(ValueError, match=message):
        open_label_shards(out, check_hash=False)


@pytest.mark.parametrize("column", ["timestamp_us", "log_name"])
def test_scenes_info_refuses_a_changed_schema_naming_the_column(capsys, world, tmp_path, column):
    out = tmp_path / "s"
    shutil.copytree(world["scenes"], out)
    _rewrite_first_shard(out, lambda t: t.drop_columns([column]) if column == "log_name" else t.set_column(
        t.schema.get_field_index(column), column, t[column].cast(pa.string())))
    code, err = _run(capsys, "scenes", "info", "--scenes", str(out))
    assert code == 2 and "part-00000.parquet" in err and f"column {column!r}" in err, err


def test_resume_with_a_changed_configuration_names_the_key_and_both_values(capsys, world, tmp_path):
    out = tmp_path / "l"
    assert _run(capsys, *_labels(world, out))[0] == 0
    code, err = _run(capsys, *_labels(world, out, "--resume", "--max-dx-m", "7"))
    assert code == 2 and "labels.filter.max_dx_m: 10.0 there, 7.0 now" in err, err
