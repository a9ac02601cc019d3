"""``submit --verify``: an entry's every stored number recomputed and compared exactly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from t2fpv_bench.jsonio import dumps, read_json
from t2fpv_bench.raw import sha256_file
from t2fpv_bench.reports.identity import plugin_names
from t2fpv_bench.reports.protocol import CUSTOM_PROFILE
from t2fpv_bench.reports.submissions import (
    EntryError,
    read_entry,
    score_submission,
)
from t2fpv_bench.runs.record import RunRecord


def first_difference(stored: Any, computed: Any, where: str = "") -> str | None:
    """``<path>: <stored> stored, <computed> computed`` for the first place where two JSON
    values differ (exact: every number must be equal, ints are not bools), or None."""
    if isinstance(stored, dict) and isinstance(computed, dict):
        for k in list(stored) + [k for k in computed if k not in stored]:
            if k not in stored or k not in computed:
                return f"{where}/{k}".lstrip("/") + (": missing in the entry" if k not in
                                                     stored else ": not recomputed")
            diff = first_difference(stored[k], computed[k], f"{where}/{k}")
            if diff:
                return diff
        return None
    if isinstance(stored, list) and isinstance(computed, list):
        if len(stored) != len(computed):
            return f"{where.lstrip('/')}: {len(stored)} items stored, {len(computed)} computed"
        for i, (a, b) in enumerate(zip(stored, computed, strict=True)):
            diff = first_difference(a, b, f"{where}/{i}")
            if diff:
                return diff
        return None
    if type(stored) is not type(computed) and not (
            {type(stored), type(computed)} <= {int, float}) or stored != computed:
        return f"{where.lstrip('/') or '(value)'}: {stored!r} stored, {computed!r} computed"
    return None


#: What :func:`verify_entry` compares, exactly, for an external entry (its ``predictions``:
#: sha256 and size; the file name may change).
VERIFIED_EXTERNAL = ("dataset", "split", "k", "predictions/sha256", "predictions/bytes",
                     "profile", "profile_definition", "folds", "average", "all_folds",
                     "baseline")


def verify_entry(entry_file: str | Path, predictions: str | Path, dataset: Any) -> dict[str, Any]:
    """Re-score ``predictions`` and compare every number the entry ``entry_file`` stores,
    exactly; return ``{"entry", "sha256", "folds": {fold: {"recorded", "rescored"}},
    "checked"}`` when all match, else raise :class:`EntryError` naming the first field that
    differs.

    An external entry: the file is scored again and :data:`VERIFIED_EXTERNAL` compared (every
    fold's summary with its ego/detection splits and slices, the average, ``all_folds``, the
    profile and its definition against the runner's).  A run record: the predictions file is
    one fold's (found by its sha256); that fold's test summary is compared, the record's
    average and ``all_folds`` are recomputed from its folds, and its profile compared with the
    runner's definition."""
    entry_file = Path(entry_file)
    entry = read_entry(entry_file)
    predictions = Path(predictions)
    if not predictions.is_file():
        raise EntryError(f"{predictions}: predictions file not found")
    digest = sha256_file(predictions)
    if digest not in entry.predictions_sha256.values():
        want = ", ".join(f"{k}: {v[:12]}" for k, v in entry.predictions_sha256.items())
        raise EntryError(f"{predictions}: sha256 {digest[:12]}... is not the file {entry_file} "
                         f"was scored on ({want}...)")
    if dataset.content_hash != entry.dataset_hash:
        raise EntryError(f"{entry_file}: scored on dataset {entry.dataset_hash}, but "
                         f"{dataset.root} is {dataset.content_hash}")
    obj = read_json(entry_file)
    if entry.kind == "run":
        folds, checked = _verify_run(obj, entry_file, predictions, digest, dataset)
    else:
        folds, checked = _verify_external(obj, entry_file, predictions, dataset)
    return {"entry": str(entry_file), "sha256": digest, "checked": checked,
            "folds": {f: {"recorded": {k: want.get(k) for k in ("min_ade", "min_fde")},
                          "rescored": {k: got.get(k) for k in ("min_ade", "min_fde")}}
                      for f, (want, got) in folds.items()}}


def _check(stored: Any, computed: Any, where: str, entry_file: Path) -> None:
    diff = first_difference(json.loads(dumps(stored)), json.loads(dumps(computed)), where)
    if diff:
        raise EntryError(f"{entry_file}: {diff}")


def _get(obj: dict[str, Any], key: str) -> Any:
    for part in key.split("/"):
        obj = obj.get(part) if isinstance(obj, dict) else None
    return obj


def _verify_external(obj: dict[str, Any], entry_file: Path, predictions: Path, dataset: Any
                     ) -> tuple[dict[str, tuple[dict, dict]], list[str]]:
    definition = obj.get("profile_definition") or {}
    again = score_submission(predictions, dataset, obj["name"], obj["meta"], obj["profile"],
                             budget=definition.get("description")
                             if obj["profile"] == CUSTOM_PROFILE else None,
                             baseline=obj.get("baseline"))
    for key in VERIFIED_EXTERNAL:
        _check(_get(obj, key), _get(again, key), key, entry_file)
    return ({f: (obj["folds"][f], again["folds"][f]) for f in again["folds"]},
            list(VERIFIED_EXTERNAL))


def _verify_run(obj: dict[str, Any], entry_file: Path, predictions: Path, digest: str,
                dataset: Any) -> tuple[dict[str, tuple[dict, dict]], list[str]]:
    from t2fpv_bench.evaluation import evaluate
    from t2fpv_bench.training.profiles import PROFILES, profile_view

    record = RunRecord.from_dict(obj, str(entry_file))
    folds = [f for f, r in record.folds.items() if r.predictions_sha256 == digest]
    result = evaluate(predictions, dataset, folds=folds)
    for fold, got in result["folds"].items():
        _check(record.folds[fold].test, got, f"folds/{fold}/test", entry_file)
    again = RunRecord.from_dict(obj, str(entry_file))
    again.set_folds(dict(again.folds), again.status)
    _check(obj["average"], again.average, "average", entry_file)
    name = obj["profile"]["name"]
    if name not in PROFILES:
        raise EntryError(f"{entry_file}: field profile/name: {name!r} is not a profile of this "
                         f"version ({', '.join(PROFILES)})")
    # the settings that bear on this run's plugins (a change to another model's settings in
    # the profile leaves this record valid): training.profiles.profile_view
    names = plugin_names(obj)
    _check(profile_view(obj["profile"], names), profile_view(PROFILES[name].to_dict(), names),
           "profile", entry_file)
    return ({f: (obj["folds"][f]["test"], result["folds"][f]) for f in result["folds"]},
            [*(f"folds/{f}/test" for f in result["folds"]), "average (with all_folds)",
             "profile"])
