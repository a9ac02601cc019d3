"""`t2fpv-bench ablate` on a tiny raw tree: table, --json, resume, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from t2fpv_bench.cli import main


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.support import write_tiny_raw

    return write_tiny_raw(tmp_path_factory.mktemp("raw"), peds=6, frames=30)


def test_ablate_prints_the_table_then_resumes_as_json(raw, tmp_path, capsys):
    out = tmp_path / "abl"
    args = ["ablate", "--raw", str(raw), "--out", str(out), "--folds", "hotel",
            "--tracking-windows", "0"]
    assert main(args) == 0
    cap = capsys.readouterr()
    assert "ablation ladder: linear + cv" in cap.out and "occlusion" in cap.out
    assert "ablate: [5/5] sim: built" in cap.err
    assert main([*args, "--json"]) == 0
    cap = capsys.readouterr()
    result = json.loads(cap.out)
    assert [r["dataset"]["reused"] for r in result["rungs"]] == [True] * 5
    assert result["folds"] == ["hotel"] and "reused" in cap.err
    assert json.loads((out / "ablation.json").read_text())["folds"] == ["hotel"]
    assert main(["stats", str(out / "detector"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["source"] == "detector"


def test_bad_folds_is_a_usage_error(raw, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["ablate", "--raw", str(raw), "--out", str(tmp_path / "x"), "--folds", "mars"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --folds" in err and "invalid choice: 'mars'" in err
    assert not (tmp_path / "x").exists()


def test_missing_cv_is_one_clear_line(raw, tmp_path, capsys, monkeypatch):
    from t2fpv_bench import registry

    real = registry.available
    monkeypatch.setattr(registry, "available",
                        lambda kind: [n for n in real(kind) if n != "cv"])
    assert main(["ablate", "--raw", str(raw), "--out", str(tmp_path / "x")]) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "predictor 'cv' is not installed" in err and "plugins/t2fpv-example" in err
    assert not (tmp_path / "x").exists()


def test_build_offers_the_rungs(capsys):
    with pytest.raises(SystemExit):
        main(["build", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "{bev,fov,occlusion,detector,sim}" in text and "occlusion by other bodies" in text
