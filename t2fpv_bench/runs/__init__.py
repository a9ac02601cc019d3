"""Benchmark runs: configuration, plugins, training stages, folds, typed records.

* :mod:`~t2fpv_bench.runs.config`: :class:`RunConfig` and ``key=value`` plugin options;
* :mod:`~t2fpv_bench.runs.plugins`: loading, building and naming the plugins of a run;
* :mod:`~t2fpv_bench.runs.stages`: the imputer stage (cached) and the predictor stage;
* :mod:`~t2fpv_bench.runs.fold`: one fold, trained and tested;
* :mod:`~t2fpv_bench.runs.record`: :class:`RunRecord` / :class:`FoldRecord` and their schema;
* :mod:`~t2fpv_bench.runs.run`: :func:`run`, which resumes what an earlier call left.
"""

from t2fpv_bench.runs.config import RunConfig, RunError, parse_options
from t2fpv_bench.runs.record import (
    FoldRecord,
    RecordError,
    RunRecord,
    format_table,
    read_record,
    record_table,
)
from t2fpv_bench.runs.run import default_run_dir, run, run_dir_name
from t2fpv_bench.training.loop import TrainingFailed

__all__ = ["FoldRecord", "RecordError", "RunConfig", "RunError", "RunRecord", "TrainingFailed",
           "default_run_dir", "format_table", "parse_options", "read_record", "record_table",
           "run", "run_dir_name"]
