"""The paper's published numbers that reports and the leaderboard show beside ours.

Table III (minADE / minFDE in metres, 5-fold average), Table V (the CoFE ablation of SGNet +
linear, 5-fold average) and Table II (detection and tracking quality on the test folds) as
listed in docs/reference.md ("The paper's Table III ...", "CoFE", "Detection and tracking
quality ..."); Table IV lives with the dataset card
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

#: Table V, the CoFE ablation of SGNet + linear: ``"none"`` (no CoFE) or CoFE's
#: ``"<stage>/<replace>"`` options -> ``(min_ade, min_fde)``, 5-fold averages.  ``none`` and
#: ``joint/missing`` (CoFE's defaults) are Table III's two SGNet + linear cells.
PAPER_TABLE_V: dict[str, tuple[float, float]] = {
    "none": (1.00, 1.28),
    "separate/all": (1.11, 1.43),
    "separate/missing": (0.98, 1.27),
    "joint/all": (0.94, 1.22),
    "joint/missing": (0.82, 1.04),
}
#: Table V's rows in the paper's words.
TABLE_V_ROWS = {"none": "no CoFE", "separate/all": "trained separately, every point",
                "separate/missing": "trained separately, only missing points",
                "joint/all": "E2E, every point", "joint/missing": "E2E, only missing points"}
#: The (predictor, imputer) of Table V.
TABLE_V_METHOD = ("sgnet", "linear")
#: CoFE's defaults of the two options Table V varies (``t2fpv_bench.correctors.cofe.CoFE``'s
#: constructor; a test holds them equal without this module importing torch).
COFE_VARIANT_DEFAULTS = {"stage": "joint", "replace": "missing"}

#: Table II, per test fold: AP_2D, AP_BEV (%), AMOTA, AMOTP (m); one copy, in the card.
PAPER_TABLE_II = _CARD_TABLE_II

#: Display names of the paper's methods.
DISPLAY = {"vrnn": "VRNN", "avrnn": "A-VRNN", "sgnet": "SGNet", "linear": "linear",
           "smooth": "smooth", "naomi": "NAOMI", "cofe": "CoFE"}


def corrector_name(corrector: str | None) -> str:
    """A method's corrector as a table shows it (``none`` without one)."""
    return "none" if corrector is None else DISPLAY.get(corrector, corrector)

#: The built-ins behind the paper's cells: only these distributions count as a match.
BUILTIN_DISTRIBUTION = "t2fpv-bench"


def _builtin(plugin: Any) -> str | None:
    """A recorded plugin's name when it is one of the built-ins, else None."""
    if not isinstance(plugin, dict) or plugin.get("distribution") != BUILTIN_DISTRIBUTION:
        return None
    return str(plugin.get("name"))


def paper_cell(plugins: dict[str, Any]) -> tuple[str, str, bool] | None:
    """The Table III cell ``(predictor, imputer, cofe)`` that a run's ``plugins`` (the record's
    field) reproduces, or None: built-in predictor and imputer of the paper, no corrector or
    the built-in CoFE."""
    pred, imp, corr = (_builtin(plugins.get(k)) for k in ("predictor", "imputer", "corrector"))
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


def cell_name(cell: tuple[str, str, bool]) -> str:
    """A Table III cell as a method name: ``linear + CoFE + SGNet``."""
    pred, imp, cofe = cell
    return f"{DISPLAY[imp]}{' + CoFE' if cofe else ''} + {DISPLAY[pred]}"


def table5_variant(record: dict[str, Any]) -> str | None:
    """The Table V row (a key of :data:`PAPER_TABLE_V`) a run record reproduces, or None: the
    built-in SGNet and linear imputer with no plugin option, and either no corrector (``none``)
    or the built-in CoFE with no option but ``stage`` and ``replace`` (defaults
    :data:`COFE_VARIANT_DEFAULTS`; ``mode`` or any other option is another method)."""
    plugins, opts = record["plugins"], record.get("plugin_options") or {}
    if any(opts.get(k) for k in ("imputer", "predictor")):
        return None
    if (_builtin(plugins.get("predictor")), _builtin(plugins.get("imputer"))) != TABLE_V_METHOD:
        return None
    corrector = dict(opts.get("corrector") or {})
    if plugins.get("corrector") is None:
        return None if corrector else "none"
    if _builtin(plugins["corrector"]) != "cofe" or set(corrector) - set(COFE_VARIANT_DEFAULTS):
        return None
    chosen = {**COFE_VARIANT_DEFAULTS, **corrector}
    key = f"{chosen['stage']}/{chosen['replace']}"
    return key if key in PAPER_TABLE_V else None
