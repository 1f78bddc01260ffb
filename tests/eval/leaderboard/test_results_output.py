"""``dreamerad evaluate --out``: the results manifest, --overwrite of its own files only, inputs and the lock; extra
submission tokens ignored (counted and listed) unless --strict."""

from __future__ import annotations

import csv
import json
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.output_lock import OutputLock, lock_path
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.shards import sha256_file
from eval.pdm.versions import toolkit_version

RESULTS_MANIFEST = "results_manifest.json"
RESULT_FILES = {"scores.csv", "explanations.csv", "problems.csv", "summary.md", "summary.json", RESULTS_MANIFEST}


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """Six test-split scenes, the human agent's submission pickle and its poses (token -> [8, 3])."""
    root = tmp_path_factory.mktemp("results")
    scenes_dir = root / "scenes"
    synth(6, 11, "test", scenes_dir, progress=False)
    scenes = list(read_scenes(scenes_dir))
    first = {s.token: np.array(s.inputs.human_future, dtype=np.float64) for s in scenes}
    submission = _pickle(root / "human.pkl", first)
    return scenes_dir, submission, first


def _pickle(path: Path, first: dict) -> Path:
    path.write_bytes(pickle.dumps({"team_name": "t", "first_stage_predictions": [first],
                                   "second_stage_predictions": [{}]}, protocol=4))
    return path


def _evaluate(scenes: Path, submission: Path, out: Path, *flags: str) -> None:
    main(["evaluate", "--scenes", str(scenes), "--submission", str(submission), "--out", str(out), "--no-progress",
          *flags])


def _refused(scenes: Path, submission: Path, out: Path, capsys, *flags: str) -> str:
    """Run evaluate expecting exit status 2; its one-line error."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        _evaluate(scenes, submission, out, *flags)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def _snapshot(directory: Path) -> dict[str, bytes | None]:
    """Relative path -> bytes (None for a directory) of everything under ``directory``."""
    return {str(p.relative_to(directory)): None if p.is_dir() else p.read_bytes() for p in sorted(directory.rglob("*"))}


def test_evaluate_into_an_existing_results_dir_without_overwrite_exits_2_naming_it_and_touches_nothing(
    synthetic, tmp_path, capsys
):
    scenes, submission, _ = synthetic
    out = tmp_path / "eval"
    _evaluate(scenes, submission, out)
    before = _snapshot(out)
    err = _refused(scenes, submission, out, capsys, "--no-human-filter")
    assert str(out) in err and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert _snapshot(out) == before


def test_overwrite_replaces_its_own_earlier_output_and_the_manifest_lists_every_file_with_its_hash(
    synthetic, tmp_path, capsys
):
    scenes, submission, _ = synthetic
    out = tmp_path / "eval"
    _evaluate(scenes, submission, out)
    first = json.loads((out / "summary.json").read_text())
    _evaluate(scenes, submission, out, "--overwrite", "--no-human-filter")
    assert {p.name for p in out.iterdir()} == RESULT_FILES
    assert first["record"]["human_filter"] is True
    assert json.loads((out / "summary.json").read_text())["record"]["human_filter"] is False
    manifest = json.loads((out / RESULTS_MANIFEST).read_text())
    assert manifest["kind"] == "results" and manifest["toolkit_version"] == toolkit_version()
    assert manifest["options"]["human_filter"] is False and manifest["options"]["metric"] == "epdms"
    assert manifest["inputs"]["scenes"] == str(scenes) and manifest["inputs"]["submission"] == str(submission)
    assert {f["name"] for f in manifest["files"]} == RESULT_FILES - {RESULTS_MANIFEST}
    for entry in manifest["files"]:
        assert entry["sha256"] == sha256_file(out / entry["name"])
        assert entry["size_bytes"] == (out / entry["name"]).stat().st_size
    assert not lock_path(out).exists()


@pytest.mark.parametrize("foreign", ["thesis.txt", "figures"])
def test_overwrite_with_a_foreign_file_or_sub_directory_exits_2_naming_it_and_deletes_nothing(
    synthetic, tmp_path, capsys, foreign
):
    scenes, submission, _ = synthetic
    out = tmp_path / "eval"
    _evaluate(scenes, submission, out)
    if foreign == "figures":
        (out / foreign).mkdir()
        (out / foreign / "plot.png").write_bytes(b"png")
    else:
        (out / foreign).write_text("four years of work")
    before = _snapshot(out)
    err = _refused(scenes, submission, out, capsys, "--overwrite")
    assert str(out / foreign) in err and len(err.strip().splitlines()) == 1
    assert _snapshot(out) == before


def test_overwrite_of_a_directory_without_a_results_manifest_or_of_a_shard_directory_is_refused(
    synthetic, tmp_path, capsys
):
    scenes, submission, _ = synthetic
    plain = tmp_path / "plain"
    _evaluate(scenes, submission, plain)
    (plain / RESULTS_MANIFEST).unlink()
    before = _snapshot(plain)
    err = _refused(scenes, submission, plain, capsys, "--overwrite")
    assert str(plain / "explanations.csv") in err and RESULTS_MANIFEST in err
    assert _snapshot(plain) == before
    shards = tmp_path / "other_scenes"
    shutil.copytree(scenes, shards)
    before = _snapshot(shards)
    err = _refused(scenes, submission, shards, capsys, "--overwrite")
    assert str(shards / "_manifest.parquet") in err
    assert _snapshot(shards) == before


@pytest.mark.parametrize("where", ["inside", "equal", "containing"])
def test_out_inside_equal_to_or_containing_the_scenes_directory_is_refused(synthetic, tmp_path, capsys, where):
    source, submission, _ = synthetic
    scenes = tmp_path / "data" / "scenes"
    shutil.copytree(source, scenes)
    before = _snapshot(tmp_path / "data")
    out = {"inside": scenes / "eval", "equal": scenes, "containing": tmp_path / "data"}[where]
    err = _refused(scenes, submission, out, capsys)
    assert str(out) in err and "input" in err
    assert _snapshot(tmp_path / "data") == before


def test_out_containing_the_submission_is_refused(synthetic, tmp_path, capsys):
    scenes, source, _ = synthetic
    out = tmp_path / "mine"
    out.mkdir()
    submission = Path(shutil.copy(source, out / "sub.pkl"))
    err = _refused(scenes, submission, out, capsys, "--overwrite")
    assert str(out) in err and "contains the input" in err
    assert [p.name for p in out.iterdir()] == ["sub.pkl"]


def test_a_second_evaluate_while_the_lock_is_held_exits_2_naming_the_holder(synthetic, tmp_path, capsys):
    scenes, submission, _ = synthetic
    out = tmp_path / "eval"
    with OutputLock(out):
        err = _refused(scenes, submission, out, capsys)
    assert f"pid {os.getpid()}" in err and str(out) in err
    assert not out.exists()
    _evaluate(scenes, submission, out)  # released: the next writer gets it
    assert (out / RESULTS_MANIFEST).is_file()


def _with_extra_tokens(synthetic, path: Path) -> tuple[Path, list[str]]:
    extra = ["zz_not_a_scene", "aa_not_a_scene"]
    poses = {**synthetic[2], **{t: np.zeros((8, 3)) for t in extra}}
    return _pickle(path, poses), sorted(extra)


def test_extra_tokens_are_ignored_counted_and_listed_by_default_and_refused_with_strict(synthetic, tmp_path, capsys):
    scenes, _, poses = synthetic
    submission, extra = _with_extra_tokens(synthetic, tmp_path / "extra.pkl")
    out = tmp_path / "eval"
    _evaluate(scenes, submission, out)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("evaluate: 6/6 tokens scored, 0 failed, 2 extra token(s) ignored")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["extra_ignored"] == 2 and summary["counts"]["scored"] == len(poses)
    assert "- extra_ignored: 2" in (out / "summary.md").read_text()
    with open(out / "problems.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["kind"], r["token"], r["stage"]) for r in rows] == [("extra_token", t, "1") for t in extra]
    err = _refused(scenes, submission, tmp_path / "strict", capsys, "--strict")
    assert "--strict" in err and "2 token(s) not in the scene set" in err and f"the first {extra[0]}" in err
    assert not (tmp_path / "strict").exists()


def test_check_accepts_extra_tokens_unless_strict(synthetic, tmp_path, capsys):
    scenes, _, _ = synthetic
    submission, extra = _with_extra_tokens(synthetic, tmp_path / "extra.pkl")
    args = ["evaluate", "--check", "--scenes", str(scenes), "--submission", str(submission)]
    main(args)
    printed = capsys.readouterr().out
    assert all(f"extra_token {t}" in printed for t in extra) and "ok, 2 extra token(s) ignored" in printed
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--strict"])
    assert exit_info.value.code == 1


def test_a_run_stopped_between_its_manifest_and_its_renames_is_still_evaluates_own(synthetic, tmp_path):
    """As if killed after the manifest listed the new files but before all were renamed into place: some files are
    still ``<name>.tmp``. The directory is evaluate's own, and --overwrite restores it."""
    scenes, submission, _ = synthetic
    out = tmp_path / "eval"
    _evaluate(scenes, submission, out)
    complete = _snapshot(out)
    for name in ("scores.csv", "summary.md"):
        (out / name).rename(out / f"{name}.tmp")
    _evaluate(scenes, submission, out, "--overwrite")
    assert _snapshot(out) == complete and not any(p.name.endswith(".tmp") for p in out.iterdir())
