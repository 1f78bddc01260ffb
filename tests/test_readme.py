"""README and CI agree: .ci/run runs README command (2) verbatim."""

from __future__ import annotations

import re

from conftest import REPO_ROOT


def _bash_blocks(text: str) -> list[str]:
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)]


def test_ci_runs_the_readme_test_command_verbatim():
    blocks = _bash_blocks((REPO_ROOT / "README.md").read_text())
    assert len(blocks) >= 2, "README must start with the two set-up commands"
    test_command = blocks[1]
    assert "pytest" in test_command and "torch==2.13.0" in test_command
    ci_lines = [ln.strip() for ln in (REPO_ROOT / ".ci" / "run").read_text().splitlines()]
    assert test_command in ci_lines


def test_pytest_runs_with_importlib_mode_and_durations():
    text = (REPO_ROOT / "pyproject.toml").read_text()
    assert "--import-mode=importlib" in text and "--durations=25" in text
    assert not (REPO_ROOT / "tests" / "eval" / "__init__.py").exists()
