"""Shared fixtures: the raw ETH/UCY copy (``$T2FPV_BENCH_RAW``, else ``../shared/data/eth_ucy``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _raw_dir() -> Path | None:
    env = os.environ.get("T2FPV_BENCH_RAW")
    if env:
        return Path(env)
    guess = REPO.parent / "shared" / "data" / "eth_ucy"
    return guess if guess.is_dir() else None


#: Test modules that build datasets from the raw files, train runs end to end, or drive
#: subprocesses, Ctrl-C or a browser: marked ``slow``, so that ``pytest -m "not slow"`` is the
#: quick subset (CI runs everything).
SLOW_MODULES = frozenset({
    "tests/commands/test_ablate_cli.py", "tests/commands/test_grid_cli.py",
    "tests/commands/test_impute_cli.py", "tests/commands/test_run_cli.py",
    "tests/dataset/test_build.py", "tests/dataset/test_build_full.py",
    "tests/dataset/test_build_interrupt.py", "tests/grid/test_ablation.py",
    "tests/reports/test_browser.py", "tests/runs/test_pinned_record.py",
    "tests/runs/test_resume.py", "tests/runs/test_runner.py",
})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of :data:`SLOW_MODULES` ``slow``."""
    for item in items:
        if Path(item.path).resolve().relative_to(REPO).as_posix() in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test gets its own cache directory, so no test reads or fills the user's cache."""
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def tiny_ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small built dataset with holes punched in its detection histories (runner tests)."""
    from tests import support

    return support.build_tiny_dataset(tmp_path_factory.mktemp("tiny"))


@pytest.fixture(scope="session")
def raw_dir() -> Path:
    """The shared raw ETH/UCY split files (Social GAN layout)."""
    path = _raw_dir()
    if path is None or not path.is_dir():
        pytest.fail(
            "raw ETH/UCY data not found: set T2FPV_BENCH_RAW to the shared copy "
            "(../shared/data/eth_ucy)"
        )
    return path
