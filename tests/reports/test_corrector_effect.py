"""The report's corrector effect pairs every two methods that differ only in the corrector:
each corrector against none, and two correctors against each other, in a fixed direction."""

from __future__ import annotations

from pathlib import Path

import pytest

from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.corrector_effect import cofe_effect, cofe_pairs
from t2fpv_bench.reports.methods import Method, Run


def _method(corrector: str | None, ade: float, predictor: str = "vrnn",
            profile: str = "fast") -> Method:
    folds = {f: {"test": {"min_ade": ade + i * 0.01, "min_fde": 2 * ade}}
             for i, f in enumerate(FOLDS)}
    key = f"linear-{corrector or 'none'}-{predictor}-{profile}"
    run = Run(Path(key), {"seed": 1, "folds": folds})
    return Method(key, predictor, "linear", corrector, profile, [run])


def test_every_corrector_is_paired_with_none_and_with_each_other() -> None:
    none, cofe, egofix = _method(None, 1.3), _method("cofe", 1.2), _method("egofix", 1.0)
    other = _method("egofix", 0.9, predictor="sgnet")  # another predictor: never paired
    pairs = cofe_pairs([egofix, other, cofe, none])
    # Catches: pairing only against none (the egofix - cofe row lost), a flipped direction
    # (none minus egofix), or a pair across predictors.
    assert [(a.corrector, b.corrector) for a, b in pairs] == [
        (None, "egofix"), (None, "cofe"), ("cofe", "egofix")]
    table, data = cofe_effect(pairs, None)
    rows = {(r[3], r[4]): r for r in table.rows}
    # Catches: rows that do not say which corrector is compared with which (two rows that read
    # the same), or a difference taken against the wrong method.
    assert set(rows) == {("egofix", "none"), ("CoFE", "none"), ("egofix", "CoFE")}
    assert rows[("egofix", "CoFE")][-1] == f"{1.0 - 1.2:+.3f}"
    assert rows[("CoFE", "none")][-1] == f"{1.2 - 1.3:+.3f}"
    assert data == []  # no paired per-agent errors without a dataset


@pytest.mark.parametrize("profile", ["fast", "paper"])
def test_methods_of_other_profiles_are_not_paired(profile: str) -> None:
    pairs = cofe_pairs([_method(None, 1.3, profile="quick"), _method("cofe", 1.2,
                                                                       profile=profile)])
    assert pairs == []
