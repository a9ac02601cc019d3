"""Runs that scored only a subset of their test scenes (``scored_subset``, the smoke profile)
are refused at submit and never read as leaderboard entries."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from t2fpv_bench.reports.submissions import EntryError, read_entry, record_entry
from t2fpv_bench.runs.record import read_record, write_record

from .support import make_run


def test_a_subset_scored_run_is_refused_at_submit_and_as_an_entry(tiny_report_ds: Path,
                                                                   tmp_path: Path) -> None:
    run_dir = make_run(tmp_path, tiny_report_ds, folds=("eth", "hotel"))
    rec, _ = record_entry(run_dir)  # the whole test split scored: accepted
    assert all(f["scored_subset"] is None for f in rec["folds"].values())
    read_entry(run_dir / "result.json")

    record = read_record(run_dir / "result.json")
    record.folds["hotel"].scored_subset = {"scenes": 2, "agents": 5, "of_scenes": 9,
                                           "of_agents": 30, "seed": 1}
    write_record(record, run_dir / "result.json")
    with pytest.raises(EntryError, match="folds hotel scored only a subset"):
        record_entry(run_dir)
    entry = tmp_path / "submissions" / "run.json"
    entry.parent.mkdir()
    shutil.copy(run_dir / "result.json", entry)
    with pytest.raises(EntryError, match="never ranked"):
        read_entry(entry)
