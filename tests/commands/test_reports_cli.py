"""`t2fpv-bench submit`, `leaderboard` and `report` from the command line: files written,
tables printed in every --format, errors as one line with a non-zero exit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.predictions import write_predictions
from tests.reports.support import make_predictions, make_run


@pytest.fixture(scope="module")
def setup(tiny_ds: Path, tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("cli")
    ds = Dataset.open(tiny_ds)
    sd = ds.split("eth", "test")
    pred = tmp / "pred.npz"
    write_predictions(pred, sd.agent_keys(), make_predictions(sd, np.full(sd.num_agents, 0.25),
                                                              seed=1))
    runs = [make_run(tmp / "runs", tiny_ds, seed=1, folds=("eth",)),
            make_run(tmp / "runs", tiny_ds, corrector="cofe", seed=1, folds=("eth",))]
    return tmp, pred, runs


def test_submit_verify_and_leaderboard(setup, tiny_ds: Path, capsys) -> None:
    tmp, pred, runs = setup
    subs = tmp / "subs"
    rc = cli.main(["submit", str(pred), "--dataset", str(tiny_ds), "--name", "cv <b>x</b>",
                   "--meta", "paper=none", "--profile", "quick", "--out", str(subs),
                   "--format", "csv"])
    out = capsys.readouterr().out
    assert rc == 0 and out.splitlines()[0] == "fold,agents,minADE,minFDE"
    fold, agents, ade, fde = out.splitlines()[1].split(",")
    assert fold == "eth" and float(ade) == pytest.approx(0.25, abs=1e-6)
    entry = subs / "cv-b-x-b.json"
    assert json.loads(entry.read_text())["name"] == "cv <b>x</b>"
    assert cli.main(["submit", str(pred), "--dataset", str(tiny_ds), "--name", "cv <b>x</b>",
                     "--out", str(subs)]) == 2
    assert "already exists" in capsys.readouterr().err
    for run in runs:
        assert cli.main(["submit", str(run), "--out", str(subs), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["record"]["status"] == "complete"
    assert cli.main(["submit", "--verify", str(entry), "--predictions", str(pred),
                     "--dataset", str(tiny_ds), "--format", "md"]) == 0
    assert "| eth |" in capsys.readouterr().out
    rc = cli.main(["leaderboard", str(subs), "--out", str(tmp / "results"), "--format", "md"])
    out = capsys.readouterr().out
    assert rc == 0 and "| 1 | cv \\<b\\>x\\</b\\> | external |" in out  # escaped, no raw HTML
    assert (tmp / "results" / "leaderboard.html").is_file()
    assert cli.main(["leaderboard", str(subs), "--out", str(tmp / "results"), "--json",
                     "--force"]) == 0
    group = json.loads(capsys.readouterr().out)["groups"][0]
    assert len(group["rows"]) == 3 and group["paper_rows"] == []  # one fold: no paper row
    (subs / "broken.json").write_text('{"entry_format": "t2fpv-bench-submission"}')
    assert cli.main(["leaderboard", str(subs), "--out", str(tmp / "results"), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("t2fpv-bench: error: ") and "broken.json: field (top level)" in err


def test_report_command(setup, tiny_ds: Path, capsys) -> None:
    tmp, _, runs = setup
    out = tmp / "report.html"
    rc = cli.main(["report", *map(str, runs), "--dataset", str(tiny_ds), "--scene", "eth:2",
                   "--out", str(out), "--format", "tex"])
    text = capsys.readouterr().out
    assert rc == 0 and "\\begin{tabular}" in text and "linear + cofe + vrnn" in text
    assert out.is_file() and "test scene eth:2" in out.read_text()
    assert cli.main(["report", str(runs[0]), "--out", str(out), "--json", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["summary"]["rows"][0][0] == "linear + vrnn"
    assert cli.main(["report", str(tmp / "nope"), "--out", str(out), "--force"]) == 2
    assert "not found" in capsys.readouterr().err
