"""The harness baselines: untrained plugins scored by the harness on a dataset, one leaderboard
entry each, so that every group of the leaderboard shows what needs no training.

:func:`baseline_entries` runs :data:`BASELINES` (today linear + cv: linear interpolation of the
history, then constant velocity; cv comes with the example plugin package,
``plugins/t2fpv-example``) with :data:`BASELINE_SEED` on every fold of the dataset's test split
and scores the predictions like any external entry
(:func:`~t2fpv_bench.reports.submissions.score_submission`), under the profile ``untrained``.
The leaderboard adds such an entry to every group of its dataset, over the group's folds
(:func:`~t2fpv_bench.reports.leaderboard.build_groups`); the baseline of a ``bev`` dataset of
the same family (:func:`dataset_family`) as a ``sim`` baseline is shown, not ranked, beside the
``sim`` dataset's groups.  Predictions are written to a temporary directory and dropped: they
are deterministic, so ``submit --verify`` of a baseline re-creates them
(:func:`baseline_predictions`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from t2fpv_bench.jsonio import content_sha256
from t2fpv_bench.reports.protocol import UNTRAINED_PROFILE
from t2fpv_bench.reports.submissions import score_submission

#: The baselines, as (imputer, predictor) plugin names.
BASELINES: tuple[tuple[str, str], ...] = (("linear", "cv"),)
#: The seed of the baselines' predictions.
BASELINE_SEED = 0


def baseline_name(imputer: str, predictor: str, dataset_hash: str) -> str:
    """The entry name of a baseline on the dataset of ``dataset_hash``:
    ``linear + cv (harness baseline, 52fb357297b3)`` (one entry file per dataset)."""
    return f"{imputer} + {predictor} (harness baseline, {dataset_hash[:12]})"


def dataset_family(dataset: Any) -> str:
    """sha256 of what datasets of one build share whatever their source (``sim``, ``bev``, an
    ablation rung): the parsed raw data, the perception seed and the builder version.  A
    ``bev`` baseline of the family of a ``sim`` dataset is shown beside that dataset's groups
    (top-down, perfect histories: what the perception errors cost)."""
    m = dataset.manifest
    return content_sha256({"raw_values": m.get("raw_values"), "seed": m.get("seed"),
                           "builder_version": dataset.builder_version})


def baseline_predictions(dataset: Any, imputer: str, predictor: str, out: str | Path) -> Path:
    """Write the baseline's predictions (every fold, test split, :data:`BASELINE_SEED`) to
    ``out``; the same dataset gives the same bytes."""
    from t2fpv_bench.evaluation import predict

    predict(dataset, imputer, predictor, seed=BASELINE_SEED, out=out, force=True)
    return Path(out)


def baseline_entries(dataset: Any) -> list[tuple[dict[str, Any], str]]:
    """Every baseline of :data:`BASELINES` scored on ``dataset``: ``(entry, name)`` pairs for
    :func:`~t2fpv_bench.reports.submissions.write_entry`."""
    out = []
    with tempfile.TemporaryDirectory(prefix="t2fpv-baseline-") as tmp:
        for imputer, predictor in BASELINES:
            name = baseline_name(imputer, predictor, dataset.content_hash)
            pred = baseline_predictions(dataset, imputer, predictor,
                                        Path(tmp) / f"{imputer}-{predictor}.npz")
            entry = score_submission(pred, dataset, name, {}, UNTRAINED_PROFILE,
                                     baseline={"imputer": imputer, "predictor": predictor,
                                               "seed": BASELINE_SEED,
                                               "family": dataset_family(dataset)})
            out.append((entry, name))
    return out
