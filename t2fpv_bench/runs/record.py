"""Typed result records: :class:`FoldRecord`, :class:`RunRecord`, their JSON Schema.

``result.json`` (a run) and ``folds/<fold>.json`` (a finished fold) are written from these
dataclasses and validated against ``schema/run-record.schema.json`` (shipped in the package)
when written and when read back; a record that does not conform is refused with the offending
field named.  Schema 1 records (before plugin options and the device were recorded) still read.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import jsonable, read_json, write_json_atomic
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.tables import Table

#: Version of the result-record layout written now.
SCHEMA_VERSION = 2
#: Versions :func:`read_record` accepts.
READABLE_SCHEMA_VERSIONS = (1, 2)


class RecordError(BenchError):
    """A result record does not conform to the record schema."""


@lru_cache(maxsize=1)
def record_schema() -> dict[str, Any]:
    """The JSON Schema of a run record."""
    text = resources.files("t2fpv_bench.runs").joinpath("schema/run-record.schema.json")
    return json.loads(text.read_text(encoding="utf-8"))


def validate_record(obj: Any, where: str) -> None:
    """Raise :class:`RecordError` naming the first offending field of ``obj`` (a run record
    as a dict), or return when it conforms."""
    from t2fpv_bench.jsonio import schema_problem

    problem = schema_problem(obj, record_schema())
    if problem:
        raise RecordError(f"{where}: {problem} (the run record schema version "
                          f"{SCHEMA_VERSION}: t2fpv_bench/runs/schema)")


@dataclass
class FoldRecord:
    """One finished fold: test metrics, history error, training log, the predictions file."""

    fold: str
    test: dict[str, Any]
    history_error: dict[str, Any]
    num_agents: int
    num_scenes: int
    best_epoch: int | None
    training: dict[str, Any]
    imputer_stage: dict[str, Any] | None
    train_time_s: float
    test_time_s: float
    predictions: str
    predictions_sha256: str
    #: None when the whole test split was scored; else which part was (the ``smoke`` profile's
    #: fixed seeded scene subset): ``scenes``, ``agents``, ``of_scenes``, ``of_agents``,
    #: ``seed``.  Records with a subset are never ranked.
    scored_subset: dict[str, Any] | None = None

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> FoldRecord:
        """The record of a fold dict (unknown keys, e.g. ``fingerprint``, are dropped)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in obj.items() if k in names})

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return jsonable(asdict(self))


@dataclass
class RunRecord:
    """A run: identity (plugins, configuration, profile, seed, dataset), provenance (code,
    environment), per-fold results and their average."""

    run: str
    status: str
    plugins: dict[str, Any]
    plugin_config: dict[str, Any]
    profile: dict[str, Any]
    training: dict[str, Any]
    seed: int
    dataset: dict[str, Any]
    code: dict[str, Any]
    environment: dict[str, Any]
    folds_requested: list[str]
    plugin_options: dict[str, Any] = field(default_factory=dict)
    device: str = "cpu"
    estimate: dict[str, Any] | None = None
    folds: dict[str, FoldRecord] = field(default_factory=dict)
    average: dict[str, Any] | None = None
    error: str | None = None
    schema_version: int = SCHEMA_VERSION

    def set_folds(self, results: dict[str, FoldRecord], status: str) -> None:
        """Store the finished folds (in fold order), their average and the status."""
        from t2fpv_bench.metrics import fold_average

        self.folds = {f: results[f] for f in FOLDS if f in results}
        self.average = None
        if self.folds:
            avg = fold_average({f: r.test for f, r in self.folds.items()})
            hist = fold_average({f: r.history_error for f, r in self.folds.items()})
            self.average = {**avg, "history_error": hist, "folds": list(self.folds),
                            "all_folds": len(self.folds) == len(FOLDS)}
        self.status = status

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict, in the order of the record layout."""
        out = {"schema_version": self.schema_version}
        for f in fields(self):
            if f.name == "schema_version":
                continue
            value = getattr(self, f.name)
            if f.name == "folds":
                value = {k: v.to_dict() for k, v in value.items()}
            out[f.name] = value
        return jsonable(out)

    @classmethod
    def from_dict(cls, obj: dict[str, Any], where: str = "record") -> RunRecord:
        """A validated record (schema 1 is upgraded in memory: no options, device cpu)."""
        validate_record(obj, where)
        data = dict(obj)
        data["folds"] = {k: FoldRecord.from_dict(v) for k, v in obj["folds"].items()}
        if data.get("schema_version") == 1:
            data.setdefault("plugin_options", {})
            data["device"] = data.get("environment", {}).get("device", "cpu")
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def write_record(record: RunRecord, path: Path) -> None:
    """Validate ``record`` and write it atomically."""
    obj = record.to_dict()
    validate_record(obj, str(path))
    write_json_atomic(obj, path)


def read_record(path: str | Path) -> RunRecord:
    """Read and validate a ``result.json``."""
    path = Path(path)
    try:
        obj = read_json(path)
    except (OSError, ValueError) as exc:
        raise RecordError(f"{path}: cannot read a run record: {exc}") from None
    if not isinstance(obj, dict) or obj.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
        version = obj.get("schema_version") if isinstance(obj, dict) else None
        raise RecordError(f"{path}: schema_version is {version!r}, expected one of "
                          f"{', '.join(map(str, READABLE_SCHEMA_VERSIONS))}")
    return RunRecord.from_dict(obj, str(path))


def record_table(record: dict[str, Any] | RunRecord) -> Table:
    """Per-fold minADE/minFDE, agents, best epoch, train and test seconds, and the average."""
    rec = record.to_dict() if isinstance(record, RunRecord) else record
    table = Table(["fold", "minADE", "minFDE", "agents", "epoch", "train_s", "test_s"],
                  digits=4)
    for fold, r in rec["folds"].items():
        t = r["test"]
        table.add(fold, t["min_ade"], t["min_fde"], r["num_agents"],
                  "-" if r.get("best_epoch") is None else str(r["best_epoch"]),
                  f"{float(r['train_time_s']):.1f}", f"{float(r['test_time_s']):.1f}")
    avg = rec.get("average")
    if avg:
        tag = "average" if avg.get("all_folds") else "avg*"
        table.add(tag, avg["min_ade"], avg["min_fde"], None, None, None, None)
        if not avg.get("all_folds"):
            table.notes.append(f"* over {', '.join(avg['folds'])} only (not all 5 folds)")
    return table


def format_table(record: dict[str, Any] | RunRecord) -> str:
    """:func:`record_table` as plain text."""
    return record_table(record).text()
