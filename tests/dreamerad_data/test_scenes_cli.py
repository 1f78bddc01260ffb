"""`dreamerad scenes` end to end: synth, info, show, determinism, refusal, one-line errors, kill and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from shard_files import manifest_json

from dreamerad_data.commands.scenes import info, show, synth
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.shards import ShardError


def _cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, "-m", "dreamerad", *args], capture_output=True, text=True, timeout=300
    )
    if check:
        assert done.returncode == 0, done.stderr
    return done


def _shard_bytes(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.glob("part-*.parquet"))}


def test_synth_info_show_through_the_command_line(tmp_path):
    out = tmp_path / "scenes"
    done = _cli("scenes", "synth", "--n", "12", "--seed", "7", "--split", "test", "--out", str(out), "--shard-size", "5")
    assert f"wrote 12 scenes (12 in total, 3 shards) to {out}" in done.stdout.strip().splitlines()[-1]
    lines = _cli("scenes", "info", "--scenes", str(out)).stdout.strip().splitlines()
    assert lines[-1] == "scenes: 12"
    assert "split: test=12" in lines
    token = next(read_scenes(out)).token
    shown = _cli("scenes", "show", "--scenes", str(out), "--token", token).stdout
    assert token in shown and "agents" in shown and "route" in shown


def test_same_seed_gives_byte_identical_shards_and_other_seed_differs(tmp_path):
    a = synth(9, 3, "train", tmp_path / "a", shard_size=4, progress=False)
    b = synth(9, 3, "train", tmp_path / "b", shard_size=4, progress=False)
    c = synth(9, 4, "train", tmp_path / "c", shard_size=4, progress=False)
    assert a.scenes_total == b.scenes_total == 9
    assert _shard_bytes(a.out) == _shard_bytes(b.out)
    assert _shard_bytes(a.out) != _shard_bytes(c.out)
    manifest = manifest_json(a.out)
    assert manifest["config"]["seed"] == 3 and "synth_config" in manifest["config"]


def test_existing_output_is_refused_with_one_line_error(tmp_path):
    out = tmp_path / "scenes"
    synth(2, 0, "train", out, progress=False)
    done = _cli("scenes", "synth", "--n", "2", "--seed", "0", "--out", str(out), check=False)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "Traceback" not in done.stderr
    assert "exists and is not empty" in done.stderr
    assert _cli("scenes", "synth", "--n", "2", "--seed", "0", "--out", str(out), "--overwrite").returncode == 0


def test_corrupt_shard_gives_one_line_error_naming_the_file(tmp_path):
    out = tmp_path / "scenes"
    synth(4, 0, "train", out, shard_size=2, progress=False)
    shard = out / "part-00001.parquet"
    shard.write_bytes(shard.read_bytes()[:100])
    for command in (("scenes", "info", "--scenes", str(out)), ("scenes", "show", "--scenes", str(out), "--token", "x")):
        done = _cli(*command, check=False)
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert done.stderr.strip() == f"error: {shard}: sha256 differs from the manifest (file changed or corrupt)"
    assert info.__name__ == "info" and show.__name__ == "show"


def test_killed_synth_resumes_to_exactly_n_scenes_without_duplicates(tmp_path):
    n, size = 200, 10
    reference = synth(n, 11, "train", tmp_path / "ref", shard_size=size, progress=False)
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dreamerad", "scenes", "synth", "--n", str(n), "--seed", "11", "--out", str(out),
         "--shard-size", str(size)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if len(manifest_json(out)["shards"]) >= 2:
                break
        except ShardError:
            pass
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    manifest = manifest_json(out)
    assert manifest["complete"] is False and 0 < manifest["total_rows"] < n
    refused = _cli("scenes", "info", "--scenes", str(out), check=False)
    assert refused.returncode == 2 and "incomplete" in refused.stderr
    _cli("scenes", "synth", "--n", str(n), "--seed", "11", "--out", str(out), "--shard-size", str(size), "--resume")
    tokens = [s.token for s in read_scenes(out)]
    assert len(tokens) == n == len(set(tokens))
    assert _shard_bytes(out) == _shard_bytes(reference.out)


def test_test_split_rows_pair_each_frame_with_its_previous_frame(tmp_path):
    synth(6, 5, "test", tmp_path / "t", shard_size=4, progress=False)
    rows = list(read_scenes(tmp_path / "t"))
    assert len(rows) == 6
    for previous, current in zip(rows[0::2], rows[1::2]):
        assert current.identity.previous_token == previous.token and previous.identity.previous_token is None
        assert current.identity.log_name == previous.identity.log_name
        assert current.identity.timestamp_us - previous.identity.timestamp_us == 500_000
        # the same world: identical map, agents 0.5 s apart
        assert current.inputs.map.tokens.tolist() == previous.inputs.map.tokens.tolist()
        assert current.inputs.agents.tokens.tolist() == previous.inputs.agents.tokens.tolist()
        # the previous frame's ego is the current past 0.5 s back
        assert abs(previous.inputs.initial_state[:2] - current.inputs.past.states[-2, :2]).max() < 1e-6


def test_two_stage_rows_link_stage_two_to_stage_one(tmp_path):
    result = synth(9, 2, "val", tmp_path / "s", shard_size=4, progress=False, two_stage=2)
    rows = list(read_scenes(result.out))
    assert [r.identity.stage for r in rows] == [1, 2, 2] * 3
    for k in range(3):
        first, *seconds = rows[3 * k : 3 * k + 3]
        assert all(s.identity.parent_token == first.token for s in seconds)
        assert all(s.identity.timestamp_us == first.identity.timestamp_us + 4_000_000 for s in seconds)
        assert len({s.token for s in seconds}) == 2 and first.token not in {s.token for s in seconds}
    lines = _cli("scenes", "info", "--scenes", str(result.out), "--score-human", "3").stdout.strip().splitlines()
    assert lines[-1] == "scenes: 9" and "stage: 1=3, 2=6" in lines
    assert any(line.startswith("human pass rate (3 scored)") for line in lines)


def test_killed_grouped_synth_resumes_inside_a_group(tmp_path):
    n, size = 40, 7  # groups of 4 rows (previous, stage 1, 2 x stage 2); 7 is no multiple of 4
    args = ["--n", str(n), "--seed", "13", "--split", "test", "--shard-size", str(size), "--two-stage", "2"]
    reference = synth(n, 13, "test", tmp_path / "ref", shard_size=size, progress=False, two_stage=2)
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dreamerad", "scenes", "synth", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if len(manifest_json(out)["shards"]) >= 1:
                break
        except ShardError:
            pass
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    manifest = manifest_json(out)
    assert manifest["complete"] is False and 0 < manifest["total_rows"] < n
    _cli("scenes", "synth", *args, "--out", str(out), "--resume")
    tokens = [s.token for s in read_scenes(out)]
    assert len(tokens) == n == len(set(tokens))
    assert _shard_bytes(out) == _shard_bytes(reference.out)
