"""Fixtures of the report tests: runs written directly on the tiny dataset (no training)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.reports.support import make_run


@pytest.fixture(scope="package")
def tiny_report_ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests import support

    return support.build_tiny_dataset(tmp_path_factory.mktemp("tiny-reports"))


@pytest.fixture(scope="package")
def grid(tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """linear+vrnn (seeds 1, 2) and linear+cofe+vrnn (seeds 1, 2) on eth and hotel."""
    root = tmp_path_factory.mktemp("grid")
    for seed in (1, 2):
        make_run(root, tiny_report_ds, seed=seed, folds=("eth", "hotel"))
        make_run(root, tiny_report_ds, corrector="cofe", seed=seed, folds=("eth", "hotel"))
    return root
