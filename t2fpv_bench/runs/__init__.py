"""Benchmark runs: configuration, plugins, training stages, folds, typed records.

* :mod:`~t2fpv_bench.runs.config`: :class:`RunConfig` and ``key=value`` plugin options;
* :mod:`~t2fpv_bench.runs.plugins`: loading, building and naming the plugins of a run;
* :mod:`~t2fpv_bench.runs.stages`: the imputer stage (cached) and the predictor stage;
* :mod:`~t2fpv_bench.runs.fold`: one fold, trained and tested;
* :mod:`~t2fpv_bench.runs.record`: :class:`RunRecord` / :class:`FoldRecord` and their schema;
* :mod:`~t2fpv_bench.runs.execute`: :func:`run`, which resumes what an earlier call left;
* :mod:`~t2fpv_bench.runs.imputation`: ``impute``, imputer [+ corrector] without a predictor,
  and :mod:`~t2fpv_bench.runs.impute_dir`, the directory it keeps its per-point errors in.
"""

from typing import Any

from t2fpv_bench.runs.config import RunConfig, RunError, parse_options
from t2fpv_bench.runs.record import (
    FoldRecord,
    RecordError,
    RunRecord,
    format_table,
    read_record,
    record_table,
)

#: Names served lazily, so that reading records (reports, leaderboard) does not import torch
#: and the training code.
_LAZY = {"default_run_dir": "t2fpv_bench.runs.execute", "run": "t2fpv_bench.runs.execute",
         "run_dir_name": "t2fpv_bench.runs.execute", "TrainingFailed": "t2fpv_bench.training.loop"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 't2fpv_bench.runs' has no attribute {name!r}")


__all__ = ["FoldRecord", "RecordError", "RunConfig", "RunError", "RunRecord", "TrainingFailed",
           "default_run_dir", "format_table", "parse_options", "read_record", "record_table",
           "run", "run_dir_name"]
