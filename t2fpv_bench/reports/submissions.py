"""Leaderboard entries: the small files of ``submissions/``, written, verified and read back.

An entry is one JSON file, either

* a **run record** (a run's ``result.json``, copied as it is, validated against the run record
  schema, :mod:`t2fpv_bench.runs.record`), or
* an **external entry** (``schema/submission.schema.json``): a predictions file scored by the
  harness (:func:`t2fpv_bench.evaluation.evaluate`: it takes the minimum over K itself), with
  the file's sha256 and size, the dataset's hash, the submitter's name and ``meta``.  The
  predictions file itself stays out of the repository; :func:`verify_entry` re-scores it.

:func:`load_entries` reads every ``*.json`` of a directory into :class:`Entry` views (one per
file, the seed and the method identity separated so entries of one method over several seeds
can be pooled); a file that fails its schema is refused with the file and field named.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from t2fpv_bench import __version__
from t2fpv_bench.errors import OutputError, SubmissionError
from t2fpv_bench.jsonio import dumps, read_json, write_json_atomic
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.runs.record import RecordError, read_record

ENTRY_FORMAT = "t2fpv-bench-submission"
ENTRY_VERSION = 1
#: The profile an external entry is ranked under unless ``--profile`` says otherwise: the
#: paper's protocol (full training), the one the harness's ``full`` runs follow.
DEFAULT_EXTERNAL_PROFILE = "full"
#: Largest entry file read (entries are small; a run record with its training log is ~100 KB).
MAX_ENTRY_BYTES = 4 * 1024**2
#: Relative tolerance of :func:`verify_entry` (scoring is deterministic; this absorbs only
#: last-digit float differences between numpy builds).
VERIFY_RTOL = 1e-9


class EntryError(SubmissionError):
    """A leaderboard entry is malformed, or does not match what it claims."""


@lru_cache(maxsize=1)
def submission_schema() -> dict[str, Any]:
    """The JSON Schema of an external entry."""
    text = resources.files("t2fpv_bench.reports").joinpath("schema/submission.schema.json")
    return json.loads(text.read_text(encoding="utf-8"))


def validate_submission(obj: Any, where: str) -> None:
    """Raise :class:`EntryError` naming the first offending field of an external entry."""
    from t2fpv_bench.jsonio import schema_problem

    problem = schema_problem(obj, submission_schema())
    if problem:
        raise EntryError(f"{where}: {problem} (the submission schema: "
                         "t2fpv_bench/reports/schema/submission.schema.json)")


@dataclass
class Entry:
    """One entry file, as the leaderboard sees it.

    ``method`` identifies what was evaluated apart from the seed (for a run: plugins, their
    configuration and options, profile and dataset; for an external entry: its name), so the
    entries of one method over several seeds pool into one leaderboard row.  ``folds`` maps a
    fold to its test summary (``min_ade``, ``min_fde``, medians, ...).
    """

    name: str
    kind: str
    path: Path
    method: str
    seed: int | None
    profile: str
    dataset_hash: str
    dataset_source: str
    folds: dict[str, dict[str, Any]]
    plugins: dict[str, Any] | None = None
    plugin_options: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, str] = field(default_factory=dict)
    package_version: str = ""
    predictions_sha256: dict[str, str] = field(default_factory=dict)

    @property
    def fold_set(self) -> tuple[str, ...]:
        """The folds scored, in fold order."""
        return tuple(f for f in FOLDS if f in self.folds)


def slug(name: str) -> str:
    """A file-name-safe form of ``name`` (letters, digits, ``.``, ``_``, ``-``; at most 80
    characters; never empty and never starting with a dot)."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")[:80].strip("-.")
    return s or "entry"


def parse_meta(items: list[str] | None) -> dict[str, str]:
    """``--meta k=v`` pairs as a dict (a key given twice is an error)."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", key):
            raise EntryError(f"--meta {item!r}: expected KEY=VALUE with KEY of letters, digits, "
                             "'_', '.', '-' (at most 64)")
        if key in out:
            raise EntryError(f"--meta {key!r} is given twice")
        out[key] = value
    return out


def score_submission(
    predictions: str | Path,
    dataset: Any,
    name: str,
    meta: dict[str, str] | None = None,
    profile: str = DEFAULT_EXTERNAL_PROFILE,
) -> dict[str, Any]:
    """Score a predictions file against ``dataset`` (an open ``Dataset``, test split, every
    fold present in the file) and return the external entry (validated)."""
    from t2fpv_bench.evaluation import evaluate

    predictions = Path(predictions)
    result = evaluate(predictions, dataset)
    folds = {f: _summary(s) for f, s in result["folds"].items()}
    average = _summary(result["average"]) if result["average"] is not None else (
        next(iter(folds.values())) if len(folds) == 1 else None)
    entry = {
        "entry_format": ENTRY_FORMAT,
        "entry_version": ENTRY_VERSION,
        "name": name,
        "meta": dict(meta or {}),
        "profile": profile,
        "dataset": {"content_hash": dataset.content_hash, "source": dataset.source},
        "split": "test",
        "k": int(result["k"]),
        "predictions": {"file": predictions.name, "sha256": sha256_file(predictions),
                        "bytes": predictions.stat().st_size},
        "folds": folds,
        "average": average,
        "all_folds": bool(result["all_folds"]),
        "scored_by": {"package_version": __version__},
        "submitted": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
    }
    validate_submission(json.loads(dumps(entry)), f"entry {name!r}")
    return entry


def _summary(s: dict[str, Any]) -> dict[str, Any]:
    """The entry's copy of a summary: everything :func:`~t2fpv_bench.metrics.summarize` gave."""
    return json.loads(dumps(s))


def entry_path(out_dir: str | Path, name: str) -> Path:
    """Where the entry named ``name`` goes in ``out_dir``."""
    return Path(out_dir) / f"{slug(name)}.json"


def write_entry(entry: dict[str, Any], out_dir: str | Path, name: str,
                force: bool = False) -> Path:
    """Write ``entry`` atomically as ``out_dir/<slug(name)>.json``; an existing file is kept
    unless ``force`` (:class:`~t2fpv_bench.errors.OutputError`)."""
    path = entry_path(out_dir, name)
    if path.exists() and not force:
        raise OutputError(f"entry {path} already exists (pass --force to replace it)")
    write_json_atomic(entry, path)
    return path


def record_entry(run: str | Path) -> tuple[dict[str, Any], str]:
    """A finished run (its directory or ``result.json``) as an entry: the record, validated,
    and its name.  Runs that are not ``complete`` are refused."""
    path = Path(run)
    if path.is_dir():
        path = path / "result.json"
    record = read_record(path)
    if record.status != "complete" or not record.folds:
        raise EntryError(f"{path}: run status is {record.status!r} with {len(record.folds)} "
                         "finished folds; only complete runs can be entries")
    _refuse_subset(record.to_dict(), path)
    return record.to_dict(), record.run


def _refuse_subset(rec: dict[str, Any], path: Path) -> None:
    """Refuse a record whose test split was only partly scored (``scored_subset``, smoke)."""
    part = [f for f, r in rec["folds"].items() if r.get("scored_subset")]
    if part:
        raise EntryError(f"{path}: folds {', '.join(part)} scored only a subset of their test "
                         "scenes (profile smoke); such runs are never ranked")


def read_entry(path: str | Path) -> Entry:
    """Read and validate one entry file (run record or external entry)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_ENTRY_BYTES:
            raise EntryError(f"{path}: {path.stat().st_size} bytes, larger than the "
                             f"{MAX_ENTRY_BYTES}-byte bound of an entry")
        obj = read_json(path)
    except (OSError, ValueError) as exc:
        raise EntryError(f"{path}: cannot read an entry: {exc}") from None
    if isinstance(obj, dict) and obj.get("entry_format") == ENTRY_FORMAT:
        validate_submission(obj, str(path))
        return _external(obj, path)
    if isinstance(obj, dict) and "schema_version" in obj:
        try:
            record = read_record(path)
        except RecordError as exc:
            raise EntryError(str(exc)) from None
        _refuse_subset(record.to_dict(), path)
        return _from_record(record.to_dict(), path)
    raise EntryError(f"{path}: neither a run record (schema_version) nor an external entry "
                     f"(entry_format {ENTRY_FORMAT!r})")


def load_entries(directory: str | Path) -> list[Entry]:
    """Every ``*.json`` entry of ``directory`` (sorted by file name), validated."""
    directory = Path(directory)
    if not directory.is_dir():
        raise EntryError(f"{directory}: submissions directory not found")
    return [read_entry(p) for p in sorted(directory.glob("*.json"))]


def _external(obj: dict[str, Any], path: Path) -> Entry:
    return Entry(
        name=obj["name"], kind="external", path=path, method=f"external:{obj['name']}",
        seed=None, profile=obj["profile"], dataset_hash=obj["dataset"]["content_hash"],
        dataset_source=obj["dataset"]["source"], folds=dict(obj["folds"]), meta=obj["meta"],
        package_version=obj["scored_by"]["package_version"],
        predictions_sha256={"all": obj["predictions"]["sha256"]},
    )


def method_key(rec: dict[str, Any]) -> str:
    """What a run evaluated apart from its seed: plugins (name, version, distribution), their
    configuration and options, the profile and the dataset, as a short hash."""
    plugins = {k: None if v is None else {n: v.get(n) for n in ("name", "version",
                                                                "distribution")}
               for k, v in rec["plugins"].items()}
    ident = {"plugins": plugins, "config": rec["plugin_config"],
             "options": rec.get("plugin_options", {}), "profile": rec["profile"],
             "dataset": rec["dataset"]["content_hash"]}
    return "run:" + hashlib.sha256(dumps(ident, indent=None, sort_keys=True).encode()
                                   ).hexdigest()[:16]


def _from_record(rec: dict[str, Any], path: Path) -> Entry:
    return Entry(
        name=method_label(rec), kind="run", path=path, method=method_key(rec),
        seed=int(rec["seed"]), profile=str(rec["profile"]["name"]),
        dataset_hash=rec["dataset"]["content_hash"], dataset_source=rec["dataset"]["source"],
        folds={f: r["test"] for f, r in rec["folds"].items()}, plugins=rec["plugins"],
        plugin_options=rec.get("plugin_options", {}),
        package_version=str(rec["code"].get("package_version", "")),
        predictions_sha256={f: r["predictions_sha256"] for f, r in rec["folds"].items()},
    )


def plugin_label(plugin: dict[str, Any] | None, options: dict[str, Any] | None) -> str:
    """``name`` of a recorded plugin, with its non-default options as ``name[k=v,...]``."""
    if plugin is None:
        return "none"
    opts = ",".join(f"{k}={v}" for k, v in sorted((options or {}).items()))
    return f"{plugin['name']}[{opts}]" if opts else str(plugin["name"])


def method_label(rec: dict[str, Any]) -> str:
    """``imputer + corrector + predictor`` of a run record (``+`` joins; no corrector is left
    out)."""
    opts = rec.get("plugin_options", {})
    parts = [plugin_label(rec["plugins"]["imputer"], opts.get("imputer"))]
    if rec["plugins"]["corrector"] is not None:
        parts.append(plugin_label(rec["plugins"]["corrector"], opts.get("corrector")))
    parts.append(plugin_label(rec["plugins"]["predictor"], opts.get("predictor")))
    return " + ".join(parts)


def verify_entry(entry_file: str | Path, predictions: str | Path, dataset: Any) -> dict[str, Any]:
    """Re-score ``predictions`` and compare with the entry ``entry_file``; return
    ``{"entry", "folds": {fold: {"recorded", "rescored"}}, "sha256"}`` when everything
    matches, else raise :class:`EntryError` saying what differs.

    For a run record, the predictions file is one fold's (found by its sha256)."""
    from t2fpv_bench.evaluation import evaluate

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
    folds = [f for f, s in entry.predictions_sha256.items() if s == digest and f != "all"]
    result = evaluate(predictions, dataset, folds=folds or None)
    out: dict[str, Any] = {"entry": str(entry_file), "sha256": digest, "folds": {}}
    for fold, got in result["folds"].items():
        want = entry.folds.get(fold)
        if want is None:
            raise EntryError(f"{entry_file}: has no fold {fold!r}, the file holds it")
        for key in ("min_ade", "min_fde", "median_ade", "median_fde", "num_agents"):
            a, b = want.get(key), got.get(key)
            if a is None and b is None:
                continue
            if a is None or b is None or not math.isclose(float(a), float(b),
                                                           rel_tol=VERIFY_RTOL):
                raise EntryError(f"{entry_file}: {fold} {key} is {a} in the entry but "
                                 f"{b} re-scored")
        out["folds"][fold] = {"recorded": {k: want.get(k) for k in ("min_ade", "min_fde")},
                              "rescored": {k: got.get(k) for k in ("min_ade", "min_fde")}}
    return out

