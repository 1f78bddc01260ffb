"""Test-suite wiring: shared-material paths, helper imports, and 'a skip fails the run in CI'."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent
#: Read-only reference material (golden vectors, NavSim fixtures) beside the repository.
SHARED_DIR = REPO_ROOT.parent / "shared"
GOLDEN_DEV = SHARED_DIR / "golden" / "navsim_pdm_dev.jsonl.gz"
NAVSIM_FIXTURES = SHARED_DIR / "fixtures" / "navsim"
#: NavSim logs, nuPlan maps and what NavSim's real metric caching and scoring wrote from them.
NAVSIM_LOGS_FIXTURES = SHARED_DIR / "fixtures" / "navsim_logs"

if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))


def in_ci() -> bool:
    """True under CI (``CI=true``), where a skipped test is a failure."""
    return os.environ.get("CI", "").lower() == "true"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> object:
    """In CI turn every skip into a failure: golden vectors and fixtures must be there."""
    outcome = yield
    report = outcome.get_result()
    if in_ci() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"test skipped under CI=true (skips are failures in CI): {report.longrepr}"


@pytest.fixture(scope="session")
def golden_dev_path() -> Path:
    """The dev golden file; skipped (a failure in CI) when the shared material is absent."""
    if not GOLDEN_DEV.is_file():
        pytest.skip(f"golden vectors not found at ../shared/golden ({GOLDEN_DEV.name})")
    return GOLDEN_DEV


@pytest.fixture(scope="session")
def navsim_fixture_scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scene shards imported once from the hand-built metric caches of ``../shared/fixtures/navsim`` (skipped, a
    failure in CI, when the shared material is absent)."""
    from dreamerad_data.commands.importers import import_navsim_cache

    cache = SHARED_DIR / "fixtures" / "navsim" / "metric_cache"
    if not cache.is_dir():
        pytest.skip(f"NavSim fixtures not found at ../shared/fixtures/navsim ({cache.name})")
    out = tmp_path_factory.mktemp("navsim_fixture") / "scenes"
    import_navsim_cache(cache, out, progress=False)
    return out


@pytest.fixture(scope="session")
def navsim_logs_scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scene shards imported once from the metric caches NavSim's own caching wrote (skipped, a failure in CI, when
    the shared material is absent)."""
    from dreamerad_data.commands.importers import import_navsim_cache

    cache = NAVSIM_LOGS_FIXTURES / "metric_cache"
    if not (cache / "metadata").is_dir():
        pytest.skip(f"NavSim log fixtures not found at ../shared/fixtures/navsim_logs ({cache.name})")
    out = tmp_path_factory.mktemp("navsim_logs") / "scenes"
    import_navsim_cache(cache, out, progress=False)
    return out
