"""Leaderboard entries: the small files of ``submissions/``, written, verified and read back.

An entry is one JSON file, either

* a **run record** (a run's ``result.json``, copied as it is, validated against the run record
  schema, :mod:`t2fpv_bench.runs.record`), or
* an **external entry** (``schema/submission.schema.json``): a predictions file scored by the
  harness (:func:`t2fpv_bench.evaluation.evaluate`: it takes the minimum over K itself), with
  the file's sha256 and size, the dataset's hash, the submitter's name and ``meta``, and the
  harness that scored it (package version, git commit, dirty flag).  The
  predictions file itself stays out of the repository; :func:`verify_entry` re-scores it.

:func:`load_entries` reads every ``*.json`` of a directory into :class:`Entry` views (one per
file, the seed and the method identity separated so entries of one method over several seeds
can be pooled); a file that fails its schema is refused with the file and field named.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
import unicodedata
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import OutputError, SubmissionError
from t2fpv_bench.jsonio import dumps, read_json, write_json_atomic
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.reports.identity import (
    method_key,
    method_label,
    method_settings,
    plugin_names,
    run_compute,
)
from t2fpv_bench.reports.protocol import (
    CUSTOM_PROFILE,
    PAPER_PROFILE,
    UNTRAINED_DEFINITION,
    UNTRAINED_PROFILE,
    entry_profile,
)
from t2fpv_bench.runs.record import RecordError, read_record
from t2fpv_bench.training.profiles import profile_view

ENTRY_FORMAT = "t2fpv-bench-submission"
ENTRY_VERSION = 1
#: The profile an external entry is ranked under unless ``--profile`` says otherwise: the
#: paper's protocol, the runner's ``paper`` profile.
DEFAULT_EXTERNAL_PROFILE = PAPER_PROFILE
#: Largest entry file read (entries are small; a run record with its training log is ~100 KB).
MAX_ENTRY_BYTES = 4 * 1024**2
#: Longest entry name (the schema's ``name`` bound, checked before any scoring).
MAX_NAME_CHARS = 200
#: Unicode categories a name may not hold: controls, format characters (bidi overrides,
#: zero-width joiners), line/paragraph separators, surrogates, private use, unassigned.
_HIDDEN_CATEGORIES = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs", "Co", "Cn"})


class EntryError(SubmissionError):
    """A leaderboard entry is malformed, or does not match what it claims."""


@lru_cache(maxsize=1)
def submission_schema() -> dict[str, Any]:
    """The JSON Schema of an external entry."""
    text = resources.files("t2fpv_bench.reports").joinpath("schema/submission.schema.json")
    return json.loads(text.read_text(encoding="utf-8"))


def validate_submission(obj: Any, where: str) -> None:
    """Raise :class:`EntryError` naming the first offending field of an external entry (the
    schema, then the ``submitted`` date and the name's characters)."""
    from t2fpv_bench.jsonio import schema_problem

    problem = schema_problem(obj, submission_schema())
    if problem:
        raise EntryError(f"{where}: {problem} (the submission schema: "
                         "t2fpv_bench/reports/schema/submission.schema.json)")
    try:
        _dt.datetime.fromisoformat(obj["submitted"].replace("Z", "+00:00"))
    except ValueError:
        raise EntryError(f"{where}: field submitted: {obj['submitted']!r} is not a date-time "
                         "(expected ISO 8601 with a time zone, e.g. "
                         "2026-01-31T12:00:00+00:00)") from None
    check_name(obj["name"], f"{where}: field name")


def check_name(name: str, where: str = "entry name") -> str:
    """Return ``name`` if it can name an entry: not blank, at most :data:`MAX_NAME_CHARS`
    characters, no control, bidi/format or unassigned character; else :class:`EntryError`."""
    if not name.strip():
        raise EntryError(f"{where}: {name!r} is blank; expected a visible name")
    if len(name) > MAX_NAME_CHARS:
        raise EntryError(f"{where}: {len(name)} characters, more than the {MAX_NAME_CHARS} "
                         "an entry name may have")
    for i, c in enumerate(name):
        if unicodedata.category(c) in _HIDDEN_CATEGORIES:
            raise EntryError(f"{where}: {name!r} holds U+{ord(c):04X} "
                             f"({unicodedata.name(c, 'unassigned')}) at position {i}; "
                             "expected visible characters (no control, bidi or format "
                             "characters)")
    return name


@dataclass
class Entry:
    """One entry file, as the leaderboard sees it.

    ``kind`` is ``run`` (a run record), ``external`` (a scored predictions file) or
    ``baseline`` (a harness baseline, :mod:`t2fpv_bench.reports.baselines`).  ``method``
    identifies what was evaluated apart from the seed (for a run: plugins, their configuration
    and options, training settings, profile and dataset; otherwise: its name), so the entries
    of one method over several seeds pool into one leaderboard row; ``settings`` holds the
    training settings and plugin configuration behind it, flattened (``training.lr``,
    ``config.predictor.noise``), for labels that say how two methods of one name differ.
    ``folds`` maps a fold to its test summary (``min_ade``, ``min_fde``, medians, ...).
    ``builder_version`` is the dataset builder's (None where not recorded); ``submitted``,
    ``profile_definition``, ``git_commit`` and ``git_dirty`` are None where the file has none;
    ``family`` is a baseline's dataset family (:func:`~t2fpv_bench.reports.baselines.
    dataset_family`). ``compute`` is a run record's cost over its folds (:func:`run_compute`),
    None for other entries.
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
    builder_version: int | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    submitted: str | None = None
    profile_definition: dict[str, Any] | None = None
    git_commit: str | None = None
    git_dirty: bool | None = None
    family: str | None = None
    compute: dict[str, Any] | None = None

    @property
    def fold_set(self) -> tuple[str, ...]:
        """The folds scored, in fold order."""
        return tuple(f for f in FOLDS if f in self.folds)

    @property
    def profile_key(self) -> str:
        """The profile as entries are grouped by it: the name, and for ``custom`` its budget
        (two custom budgets are not ranked together)."""
        if self.profile == CUSTOM_PROFILE and self.profile_definition:
            return f"{CUSTOM_PROFILE}: {self.profile_definition.get('description', '')}"
        return self.profile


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
    budget: str | None = None,
    baseline: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Score a predictions file against ``dataset`` (an open ``Dataset``, test split, every
    fold present in the file) and return the external entry (validated).  The name and the
    profile (a runner profile, or ``custom`` with ``budget`` described) are checked before the
    scoring; ``baseline`` (``{"imputer", "predictor", "seed"}``) marks a harness baseline
    (profile ``untrained``)."""
    from t2fpv_bench.evaluation import evaluate
    from t2fpv_bench.training.provenance import code_version

    check_name(name)
    if baseline is not None:
        profile, profile_definition = UNTRAINED_PROFILE, dict(UNTRAINED_DEFINITION)
    else:
        profile_definition = entry_profile(profile, budget)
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
        "profile_definition": profile_definition,
        "dataset": {"content_hash": dataset.content_hash, "source": dataset.source,
                    "builder_version": dataset.builder_version},
        "split": "test",
        "k": int(result["k"]),
        "predictions": {"file": predictions.name, "sha256": sha256_file(predictions),
                        "bytes": predictions.stat().st_size},
        "folds": folds,
        "average": average,
        "all_folds": bool(result["all_folds"]),
        "scored_by": code_version(),
        "submitted": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
    }
    if baseline is not None:
        entry["baseline"] = dict(baseline)
    validate_submission(json.loads(dumps(entry)), f"entry {name!r}")
    return entry


def _summary(s: dict[str, Any]) -> dict[str, Any]:
    """The entry's copy of a summary: everything :func:`~t2fpv_bench.metrics.summarize` gave."""
    return json.loads(dumps(s))


def entry_path(out_dir: str | Path, name: str) -> Path:
    """Where the entry named ``name`` goes in ``out_dir``."""
    return Path(out_dir) / f"{slug(name)}.json"


def entry_name(obj: dict[str, Any]) -> str:
    """The name an entry file was written under (an external entry's ``name``, a run's
    ``run``)."""
    return str(obj["name"] if obj.get("entry_format") == ENTRY_FORMAT else obj.get("run"))


def write_entry(entry: dict[str, Any], out_dir: str | Path, name: str,
                force: bool = False) -> Path:
    """Write ``entry`` atomically as ``out_dir/<slug(name)>.json``.

    Refused (:class:`EntryError`), ``force`` or not: a file of that name holding an entry of
    another name (both names are given), and an entry of ``out_dir`` scored on the same
    predictions file (sha256) under another name.  An existing entry of the same name is
    replaced only with ``force`` (:class:`~t2fpv_bench.errors.OutputError`)."""
    path = entry_path(out_dir, name)
    if path.exists():
        try:
            other = entry_name(read_json(path))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise EntryError(f"{path} exists and is not a readable entry ({exc}); entry "
                             f"{name!r} would replace it: move it away first") from None
        if other != name:
            raise EntryError(f"entry names {name!r} and {other!r} both map to the file "
                             f"{path}; choose a name that differs in its letters or digits")
        if not force:
            raise OutputError(f"entry {path} already exists (pass --force to replace it)")
    new = entry_from_obj(json.loads(dumps(entry)), path)
    for other_entry in _readable_entries(Path(out_dir)):
        if other_entry.path == path:
            continue
        shared = set(new.predictions_sha256.values()) & set(
            other_entry.predictions_sha256.values())
        if shared:
            raise EntryError(f"{other_entry.path}: entry {other_entry.name!r} was scored on the "
                             f"same predictions file (sha256 {min(shared)[:12]}...) as "
                             f"{name!r}; one predictions file is one entry")
    write_json_atomic(entry, path)
    return path


def _readable_entries(directory: Path) -> list[Entry]:
    """The entries of ``directory`` that read and validate (the others are the leaderboard's
    to refuse)."""
    out = []
    for p in sorted(directory.glob("*.json")) if directory.is_dir() else []:
        try:
            out.append(read_entry(p))
        except SubmissionError:
            continue
    return out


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
        return entry_from_obj(obj, path)
    if isinstance(obj, dict) and "schema_version" in obj:
        try:
            record = read_record(path)
        except RecordError as exc:
            raise EntryError(str(exc)) from None
        _refuse_subset(record.to_dict(), path)
        return entry_from_obj(record.to_dict(), path)
    raise EntryError(f"{path}: neither a run record (schema_version) nor an external entry "
                     f"(entry_format {ENTRY_FORMAT!r})")


def load_entries(directory: str | Path) -> list[Entry]:
    """Every ``*.json`` entry of ``directory`` (sorted by file name), validated."""
    directory = Path(directory)
    if not directory.is_dir():
        raise EntryError(f"{directory}: submissions directory not found")
    return [read_entry(p) for p in sorted(directory.glob("*.json"))]


def entry_from_obj(obj: dict[str, Any], path: Path) -> Entry:
    """The :class:`Entry` view of a validated entry object (external entry or run record)."""
    if obj.get("entry_format") != ENTRY_FORMAT:
        return _from_record(obj, path)
    base = obj.get("baseline")
    return Entry(
        name=obj["name"], kind="baseline" if base else "external", path=path,
        method=(f"baseline:{base['imputer']}+{base['predictor']}" if base
                else f"external:{obj['name']}"),
        seed=None, profile=obj["profile"], dataset_hash=obj["dataset"]["content_hash"],
        dataset_source=obj["dataset"]["source"], folds=dict(obj["folds"]), meta=obj["meta"],
        package_version=obj["scored_by"]["package_version"],
        predictions_sha256={"all": obj["predictions"]["sha256"]},
        builder_version=_builder(obj["dataset"]), submitted=obj["submitted"],
        profile_definition=(None if obj.get("profile_definition") is None
                            else profile_view(obj["profile_definition"])),
        family=base.get("family") if base else None,
        git_commit=obj["scored_by"].get("git_commit"),
        git_dirty=obj["scored_by"].get("git_dirty"),
    )


def _builder(dataset: dict[str, Any]) -> int | None:
    """The builder version a record's ``dataset`` names (builder 1 recorded the package
    version, a string, instead; None: not recorded)."""
    value = dataset.get("builder_version")
    if value is None:
        return None
    return value if isinstance(value, int) and not isinstance(value, bool) else 1


def _from_record(rec: dict[str, Any], path: Path) -> Entry:
    code = rec.get("code") or {}
    return Entry(
        name=method_label(rec), kind="run", path=path, method=method_key(rec),
        seed=int(rec["seed"]), profile=str(rec["profile"]["name"]),
        dataset_hash=rec["dataset"]["content_hash"], dataset_source=rec["dataset"]["source"],
        folds={f: r["test"] for f, r in rec["folds"].items()}, plugins=rec["plugins"],
        plugin_options=rec.get("plugin_options", {}),
        package_version=str(code.get("package_version", "")),
        predictions_sha256={f: r["predictions_sha256"] for f, r in rec["folds"].items()},
        builder_version=_builder(rec["dataset"]), settings=method_settings(rec),
        profile_definition=profile_view(rec["profile"], plugin_names(rec)),
        git_commit=code.get("git_commit"),
        git_dirty=code.get("git_dirty"),
        compute=run_compute(rec),
    )
