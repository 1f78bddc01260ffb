"""Edges of the ``dreamerad`` command: ``--version``, and a missing optional package -> one line, exit 2, nothing
written (each run in a subprocess with the package's import blocked: ``sys.modules[name] = None``)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

from dreamerad_data.commands.scenes import synth
from dreamerad_data.extras import OPTIONAL_PACKAGES, install_hint
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import save_vocabulary
from eval.pdm.versions import toolkit_version


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=120)


def _main_without(package: str, args: list[str]) -> str:
    """Python code: block ``package``, then run the CLI with ``args``."""
    return f"import sys; sys.modules[{package!r}] = None; from dreamerad.cli import main; main({args!r})"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> tuple[Path, Path]:
    """Three scenes and a vocabulary of their human futures."""
    root = tmp_path_factory.mktemp("cli_edges")
    synth(3, 2, "train", root / "scenes", shard_size=3, progress=False)
    vocabulary = np.stack([s.inputs.human_future for s in read_scenes(root / "scenes")])
    return root / "scenes", save_vocabulary(root / "vocab.npy", vocabulary)


def test_version_prints_the_pyproject_version_and_exits_0(tmp_path):
    declared = re.search(r'^version = "([^"]+)"', (REPO_ROOT / "pyproject.toml").read_text(), flags=re.M)
    done = subprocess.run([sys.executable, "-m", "dreamerad", "--version"], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"dreamerad {toolkit_version()}\n"
    assert declared is not None and toolkit_version() == declared.group(1)


def test_every_optional_package_names_its_extra_or_itself():
    assert install_hint("torch") == "pip install 'dreamerad[models]'"
    assert install_hint("ray") == "pip install 'dreamerad[ray]'"
    assert install_hint("matplotlib") == "pip install 'dreamerad[viz]'"
    assert install_hint("s3fs") == "pip install 'dreamerad[cloud]'" == install_hint("gcsfs")
    assert install_hint("adlfs") == "pip install adlfs"
    extras = set(re.findall(r"^(\w+) = \[", (REPO_ROOT / "pyproject.toml").read_text(), flags=re.M))
    assert {e for e in OPTIONAL_PACKAGES.values() if e} <= extras


def test_ray_backend_without_ray_is_one_line_before_any_output(inputs, tmp_path):
    scenes, vocab = inputs
    out = tmp_path / "labels"
    args = ["labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out", str(out), "--backend", "ray",
            "--workers", "1"]
    done = _run(_main_without("ray", args), tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr == "error: --backend ray needs the optional package 'ray': pip install 'dreamerad[ray]'\n"
    assert not out.exists()


@pytest.mark.parametrize("command", ["train", "latents"])
def test_torch_commands_without_torch_are_one_line_before_any_output(inputs, tmp_path, command):
    scenes, _ = inputs
    out = tmp_path / "out"
    if command == "train":
        args = ["train", "autoencoder", "--scenes", str(scenes), "--out", str(out / "ae.pt")]
    else:
        args = ["latents", "--scenes", str(scenes), "--autoencoder", str(tmp_path / "ae.pt"), "--out", str(out)]
    done = _run(_main_without("torch", args), tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr == (f"error: dreamerad {command} needs the optional package 'torch': "
                           "pip install 'dreamerad[models]'\n")
    assert not out.exists()


@pytest.mark.parametrize(("url", "package"), [("s3://bucket/labels", "s3fs"), ("gs://bucket/labels", "gcsfs")])
def test_object_store_url_without_its_filesystem_is_one_line_naming_the_package(inputs, tmp_path, url, package):
    scenes, vocab = inputs
    args = ["labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out", url, "--workers", "0"]
    done = _run(_main_without(package, args), tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"error: --out {url} needs the optional package '{package}': pip install 'dreamerad[cloud]'\n"
    assert list(tmp_path.iterdir()) == []  # nothing written, not even as a local path


def test_traceback_flag_shows_the_import_error(inputs, tmp_path):
    scenes, vocab = inputs
    args = ["--traceback", "labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out", str(tmp_path / "o"),
            "--backend", "ray"]
    done = _run(_main_without("ray", args), tmp_path)
    assert done.returncode == 1 and "MissingPackageError" in done.stderr and "Traceback" in done.stderr


def test_render_without_matplotlib_is_one_line_before_any_output(inputs, tmp_path):
    scenes, _ = inputs
    token = next(iter(read_scenes(scenes))).token
    out = tmp_path / "scene.png"
    done = _run(_main_without("matplotlib", ["render", "--scenes", str(scenes), "--token", token, "--out", str(out)]),
                tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr == "error: drawing needs the optional package 'matplotlib': pip install 'dreamerad[viz]'\n"
    assert not out.exists()


def test_navsim_logs_import_without_pyproj_is_one_line_before_any_output(tmp_path):
    out = tmp_path / "scenes"
    args = ["import", "navsim-logs", "--logs", str(tmp_path), "--maps", str(tmp_path), "--split", "test", "--out",
            str(out)]
    done = _run(_main_without("pyproj", args), tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr == "error: import navsim-logs needs the optional package 'pyproj': pip install 'dreamerad[maps]'\n"
    assert not out.exists()
