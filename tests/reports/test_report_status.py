"""A report on a run that did not finish says so: a killed run's record still reads
``running``, a failed one ``failed``; the report warns (stderr and page) and shows its finished
folds only."""

from __future__ import annotations

import json
from pathlib import Path

from t2fpv_bench import cli
from tests.reports.support import make_run


def test_a_killed_or_failed_run_is_reported_with_a_warning(tiny_report_ds: Path, tmp_path: Path,
                                                           capsys) -> None:
    killed = make_run(tmp_path / "runs", tiny_report_ds, folds=("eth",))
    failed = make_run(tmp_path / "runs", tiny_report_ds, corrector="cofe", folds=("eth",))
    done = make_run(tmp_path / "runs", tiny_report_ds, predictor="sgnet", folds=("eth",))
    for run, status, error in ((killed, "running", None), (failed, "failed", "boom (fold hotel)")):
        rec = json.loads((run / "result.json").read_text())
        rec.update(status=status, error=error)
        (run / "result.json").write_text(json.dumps(rec))
    out = tmp_path / "report.html"
    assert cli.main(["report", str(killed), str(failed), str(done), "--out", str(out)]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "status" in line
           or "running" in line]
    assert err == [
        f"t2fpv-bench: warning: {killed}: its record still says 'running': the run was killed "
        "or is still going; only its finished folds (eth) are reported",
        f"t2fpv-bench: warning: {failed}: its status is 'failed' (boom (fold hotel)); only its "
        "finished folds (eth) are reported"]
    html = out.read_text()
    assert html.count('<p class="warn">') >= 2 and "the run was killed" in html
    assert str(done) not in "\n".join(err)
