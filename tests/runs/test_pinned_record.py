"""Pinned numbers of one smoke run (smooth + CoFE + SGNet on the tiny dataset), so that a
refactoring that changes a result, even slightly, fails here."""

from __future__ import annotations

from pathlib import Path

import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.runs import RunConfig, run

#: Recorded with the code of commit c3e724a (before the `runs` package existed).  The tiny
#: dataset's arrays are unchanged since; its content hash moved (6f029363... -> 3c4c13f8...)
#: when dataset format 2 made the hash cover every manifest field, and again (-> 6d4b2e56...)
#: with builder 3 (its version and the new ``kalman_noise`` perception parameter), and again
#: (-> 2dab5f15...) with builder 4 (its version and the new depth-noise defaults in the recorded
#: parameters); the pinned numbers below were unchanged by both.
#: The tolerance is 1e-6 relative: the models run in float32, and a change of the numerical
#: libraries moves the 9th digit (numpy 2.4.6 / scipy 1.17.1 give eth minADE 7.011703993713248
#: against the recorded ...964905998, 4e-9 relative, with the tiny dataset's hash unchanged),
#: while a changed computation moves it by far more.
TINY_HASH = "2dab5f156c7aeeeba413638a7659643bdfd236fe42b2e389bc422a6dc0fa7979"
PINNED = {  # fold: (min_ade, min_fde, final history error over all points)
    "eth": (7.011703964905998, 13.062487745982779, 0.7824737187188189),
    "hotel": (8.87179729570455, 16.25055567258623, 1.0576447945639422),
}


def test_smoke_record_numbers_are_pinned(tiny_ds: Path, tmp_path: Path) -> None:
    assert Dataset.open(tiny_ds).content_hash == TINY_HASH
    record = run(RunConfig(imputer="smooth", predictor="sgnet", corrector="cofe",
                           profile="smoke", folds=("eth", "hotel"), dataset=tiny_ds,
                           out=tmp_path / "run", progress=False, seed=1))
    for fold, (ade, fde, hist) in PINNED.items():
        r = record["folds"][fold]
        assert r["test"]["min_ade"] == pytest.approx(ade, rel=1e-6, abs=1e-9)
        assert r["test"]["min_fde"] == pytest.approx(fde, rel=1e-6, abs=1e-9)
        assert r["history_error"]["final"]["all"] == pytest.approx(hist, rel=1e-6, abs=1e-9)
