"""The quick subset (``-m "not slow"``) stays what README says it is."""

from __future__ import annotations

import pytest

from tests.conftest import REPO, SLOW_MODULES


def test_every_slow_module_exists() -> None:
    # a slow module moved or renamed would silently fall into the quick subset
    missing = sorted(m for m in SLOW_MODULES if not (REPO / m).is_file())
    assert not missing, f"SLOW_MODULES names no file {missing}"


def test_the_slow_marker_is_registered(pytestconfig: pytest.Config) -> None:
    assert any(m.startswith("slow:") for m in pytestconfig.getini("markers"))
