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
