"""The paper's published numbers that reports and the leaderboard show beside ours.

Table III (minADE / minFDE in metres, 5-fold average) and Table II (detection and tracking
quality on the test folds) as listed in docs/reference.md ("The paper's Table III ...",
"Detection and tracking quality ..."); Table IV lives with the dataset card
(:data:`t2fpv_bench.card.split_card.PAPER_TABLE_IV`).
"""

from __future__ import annotations

from typing import Any

from t2fpv_bench.card.split_card import PAPER_TABLE_II as _CARD_TABLE_II

#: Table III: ``(predictor, imputer, cofe) -> (min_ade, min_fde)``, 5-fold averages.
PAPER_TABLE_III: dict[tuple[str, str, bool], tuple[float, float]] = {
    ("vrnn", "linear", False): (1.51, 2.08), ("vrnn", "linear", True): (1.31, 1.84),
    ("vrnn", "smooth", False): (1.76, 2.65), ("vrnn", "smooth", True): (1.35, 1.89),
    ("vrnn", "naomi", False): (1.39, 1.97), ("vrnn", "naomi", True): (1.25, 1.73),
    ("avrnn", "linear", False): (1.49, 2.03), ("avrnn", "linear", True): (1.30, 1.79),
    ("avrnn", "smooth", False): (1.63, 2.41), ("avrnn", "smooth", True): (1.38, 1.98),
    ("avrnn", "naomi", False): (1.37, 1.87), ("avrnn", "naomi", True): (1.25, 1.71),
    ("sgnet", "linear", False): (1.00, 1.28), ("sgnet", "linear", True): (0.82, 1.04),
    ("sgnet", "smooth", False): (0.92, 1.18), ("sgnet", "smooth", True): (0.84, 1.08),
    ("sgnet", "naomi", False): (0.82, 1.04), ("sgnet", "naomi", True): (0.78, 1.01),
}

#: Table II, per test fold: AP_2D, AP_BEV (%), AMOTA, AMOTP (m); one copy, in the card.
PAPER_TABLE_II = _CARD_TABLE_II

#: Display names of the paper's methods.
DISPLAY = {"vrnn": "VRNN", "avrnn": "A-VRNN", "sgnet": "SGNet", "linear": "linear",
           "smooth": "smooth", "naomi": "NAOMI", "cofe": "CoFE"}

#: The built-ins behind the paper's cells: only these distributions count as a match.
BUILTIN_DISTRIBUTION = "t2fpv-bench"


def paper_cell(plugins: dict[str, Any]) -> tuple[str, str, bool] | None:
    """The Table III cell ``(predictor, imputer, cofe)`` that a run's ``plugins`` (the record's
    field) reproduces, or None: built-in predictor and imputer of the paper, no corrector or
    the built-in CoFE."""
    def builtin(p: Any) -> str | None:
        if not isinstance(p, dict) or p.get("distribution") != BUILTIN_DISTRIBUTION:
            return None
        return str(p.get("name"))

    pred, imp, corr = (builtin(plugins.get(k)) for k in ("predictor", "imputer", "corrector"))
    if plugins.get("corrector") is not None and corr != "cofe":
        return None
    key = (pred or "", imp or "", plugins.get("corrector") is not None)
    return key if key in PAPER_TABLE_III else None


def faithful_cell(record: dict[str, Any]) -> tuple[str, str, bool] | None:
    """The Table III cell a run record reproduces: :func:`paper_cell` of its plugins when no
    plugin option is set (a plugin with options is another method than the paper's)."""
    opts = record.get("plugin_options") or {}
    if any(opts.get(k) for k in opts):
        return None
    return paper_cell(record["plugins"])
