"""Learning curves from run directories: finished folds from folds/<fold>.json, unfinished ones
from their checkpoint, lr and steps derived for records that predate them; the PNG command."""

from __future__ import annotations

import json
from pathlib import Path

from t2fpv_bench import cli
from t2fpv_bench.jsonio import write_json_atomic
from t2fpv_bench.runs.curves import collect_curves
from t2fpv_bench.training.checkpoint import CHECKPOINT_VERSION, save_atomic

TRAINING = {"epochs": 3, "lr": 0.01, "lr_schedule": [[3, 0.1]], "batch_scenes": 32,
            "selection": "val_min_ade", "k": 20}


def _entry(epoch: int, loss: float, val: float, **extra: float) -> dict:
    return {"epoch": epoch, "train_loss": loss, "train_losses": {}, "batches": 4,
            "val_score": val, "time_s": 1.0, **extra}


def _run_dir(root: Path) -> Path:
    run = root / "linear-none-x-paper-seed1"
    write_json_atomic({"fingerprint": "f", "profile": {"name": "paper"}, "training": TRAINING},
                      run / "run.json")
    # a finished fold written before the epoch log held lr and steps
    write_json_atomic({"fold": "eth", "best_epoch": 2, "test": {"min_ade": 0.9},
                       "training": {"epochs": [_entry(1, 3.0, 1.5), _entry(2, 2.0, 1.1),
                                               _entry(3, 1.5, 1.2)]}},
                      run / "folds" / "eth.json")
    # a fold still training: its curve so far is in the checkpoint
    save_atomic({"version": CHECKPOINT_VERSION, "epoch": 1, "best_epoch": 1, "epoch_log": [
        _entry(1, 4.0, 2.0, lr=0.01, steps=4)]}, run / "checkpoints" / "hotel.pt")
    return run


def test_curves_read_finished_and_unfinished_folds(tmp_path) -> None:
    run = _run_dir(tmp_path)
    eth, hotel = collect_curves([run])
    assert (eth["fold"], eth["finished"], eth["best_epoch"], eth["test_min_ade"]) == \
        ("eth", True, 2, 0.9)
    assert [(p["steps"], p["lr"], p["val_score"]) for p in eth["points"]] == \
        [(4, 0.01, 1.5), (8, 0.01, 1.1), (12, 0.001, 1.2)]  # the step at epoch 3
    assert (hotel["fold"], hotel["finished"], hotel["test_min_ade"]) == ("hotel", False, None)
    assert hotel["points"] == [{"epoch": 1, "steps": 4, "train_loss": 4.0, "val_score": 2.0,
                                "lr": 0.01}]


def test_curves_command_writes_the_same_png_and_refuses_bad_input(tmp_path, capsys) -> None:
    run = _run_dir(tmp_path)
    out = tmp_path / "c.png"
    assert cli.main(["curves", str(run), "--out", str(out), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["figure"] == str(out) and [c["fold"] for c in got["curves"]] == ["eth", "hotel"]
    first = out.read_bytes()
    assert first.startswith(b"\x89PNG\r\n\x1a\n")
    assert cli.main(["curves", str(run), "--out", str(out)]) == 2  # exists, no --force
    assert "already exists" in capsys.readouterr().err
    assert cli.main(["curves", str(run), "--out", str(out), "--force"]) == 0
    assert out.read_bytes() == first  # deterministic
    capsys.readouterr()
    assert cli.main(["curves", str(tmp_path / "nothing"), "--out", str(tmp_path / "n.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no run.json" in err[0]
    assert not (tmp_path / "n.png").exists()


def _finished(root: Path, name: str, steps_per_epoch: int, epochs: int, test: float) -> Path:
    run = root / name
    write_json_atomic({"fingerprint": "f", "profile": {"name": "x"}, "training": TRAINING},
                      run / "run.json")
    log = [_entry(e, 1.0, 1.0, steps=e * steps_per_epoch) for e in range(1, epochs + 1)]
    write_json_atomic({"fold": "univ", "best_epoch": epochs, "test": {"min_ade": test},
                       "training": {"epochs": log}}, run / "folds" / "univ.json")
    return run


def test_curves_reference_applies_the_budget_rule(tmp_path, capsys) -> None:
    # catches: the steps share inverted (reference / candidate), the excess measured from the
    # candidate instead of the reference, a strict bound where the rule says "at most" (25 %
    # of the steps and +3 % exactly pass), the steps of the best epoch used instead of all the
    # steps spent, a bad --reference accepted after the figure was written
    ref = _finished(tmp_path, "paper", 40, 100, 1.0)        # 4,000 steps, test 1.000
    ok = _finished(tmp_path, "edge", 40, 25, 1.03)          # 25 %, +3 %: meets the rule
    long = _finished(tmp_path, "long", 41, 25, 1.0)         # 25.6 % of the steps
    worse = _finished(tmp_path, "worse", 10, 20, 1.031)     # 5 %, +3.1 %
    out = tmp_path / "c.png"
    argv = ["curves", str(ref), str(ok), str(long), str(worse), "--out", str(out),
            "--reference", str(ref), "--json"]
    assert cli.main(argv) == 0
    table = json.loads(capsys.readouterr().out)["table"]
    rows = {r[0]: r[-3:] for r in table["rows"]}
    assert rows == {"paper": ["-", "-", "-"], "edge": ["25.0%", "+3.0%", "yes"],
                    "long": ["25.6%", "+0.0%", "no"], "worse": ["5.0%", "+3.1%", "no"]}
    bad = tmp_path / "d.png"
    assert cli.main(["curves", str(ok), "--out", str(bad), "--reference", "nope"]) == 2
    err = capsys.readouterr().err
    assert "--reference nope: not among the runs" in err and err.count("\n") == 1
    assert not bad.exists()


def test_curves_read_a_result_record_as_committed(tmp_path, capsys) -> None:
    # catches: records refused (the committed paper run could not be the reference on a clean
    # checkout), the record's run name lost, a fold's test minADE taken from another fold
    rec = {"run": "linear-none-x-paper-seed1", "training": TRAINING, "profile": {"name": "paper"},
           "folds": {"univ": {"best_epoch": 2, "test": {"min_ade": 1.0},
                              "training": {"epochs": [_entry(1, 2.0, 1.2, steps=40),
                                                      _entry(2, 1.0, 1.1, steps=80)]}},
                     "zara1": {"best_epoch": 1, "test": {"min_ade": 0.5},
                               "training": {"epochs": [_entry(1, 2.0, 0.9, steps=90)]}}}}
    path = tmp_path / "paper.json"
    write_json_atomic(rec, path)
    cand = _finished(tmp_path, "cand", 20, 1, 1.02)
    univ, zara1 = collect_curves([path])
    assert (univ["run"], univ["fold"], univ["test_min_ade"], zara1["test_min_ade"]) == \
        ("linear-none-x-paper-seed1", "univ", 1.0, 0.5)
    assert cli.main(["curves", str(path), str(cand), "--out", str(tmp_path / "c.png"),
                     "--reference", str(path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["table"]["rows"]
    assert [r[-3:] for r in rows if r[0] == "cand"] == [["25.0%", "+2.0%", "yes"]]
    (tmp_path / "bad.json").write_text("[1, 2]")
    assert cli.main(["curves", str(tmp_path / "bad.json"), "--out",
                     str(tmp_path / "e.png")]) == 2
    assert "not a run's result record" in capsys.readouterr().err


def test_a_loss_below_zero_is_drawn_on_a_symlog_axis(tmp_path) -> None:
    # catches: a log axis that silently drops VRNN's negative losses (the curve would end where
    # the loss crosses zero)
    from t2fpv_bench.runs.curves import loss_scale

    run = _run_dir(tmp_path)
    curves = collect_curves([run])
    assert loss_scale(curves) == "log"
    curves[0]["points"][-1]["train_loss"] = -3.0
    assert loss_scale(curves) == "symlog"
