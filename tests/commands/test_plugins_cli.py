"""`t2fpv-bench plugins list|doctor` on the installed plugins and on crafted broken ones."""

from __future__ import annotations

import json

import pytest

from t2fpv_bench.cli import main
from tests.test_registry import GOOD_IMPUTER, fake_dist, unique


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_list_json_shows_builtins_and_example_package(capsys) -> None:
    rc, out, _ = run(capsys, "plugins", "list", "--json")
    assert rc == 0
    doc = json.loads(out)  # exactly one JSON object on stdout
    assert set(doc) == {"plugins", "errors"}
    by_name = {(p["kind"], p["name"]): p for p in doc["plugins"]}
    for p in doc["plugins"]:
        assert set(p) == {"name", "kind", "version", "api_version", "distribution", "origin"}
    assert by_name[("imputer", "linear")]["distribution"] == "t2fpv-bench"
    assert by_name[("imputer", "linear")]["origin"] == "t2fpv_bench.imputers.linear:LinearImputer"
    assert by_name[("imputer", "smooth")]["distribution"] == "t2fpv-bench"
    assert by_name[("predictor", "cv")] == {
        "name": "cv", "kind": "predictor", "version": "0.1.0", "api_version": 1,
        "distribution": "t2fpv-example", "origin": "t2fpv_example.cv:ConstantVelocityPredictor",
    }
    assert by_name[("imputer", "rts")]["distribution"] == "t2fpv-example"
    assert by_name[("imputer", "rts")]["origin"] == "t2fpv_example.rts:KalmanRTSImputer"
    assert isinstance(doc["errors"], list)


def test_list_table(capsys) -> None:
    rc, out, _ = run(capsys, "plugins", "list")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0].split() == ["KIND", "NAME", "VERSION", "API", "DISTRIBUTION", "ORIGIN"]
    assert any(line.split() == ["predictor", "cv", "0.1.0", "1", "t2fpv-example",
                                "t2fpv_example.cv:ConstantVelocityPredictor"] for line in lines)


def test_broken_plugin_warns_but_strict_fails(capsys, tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "clibroken")
    fake_dist(tmp_path / "site", "shaky-dist", {"t2fpv_bench.predictors": {"shaky": f"{mod}:P"}},
              {mod: "raise RuntimeError('boom at import')\n"}, monkeypatch)
    rc, out, err = run(capsys, "plugins", "list")
    assert rc == 0 and "cv" in out and "shaky" not in out
    assert "warning:" in err and "shaky-dist" in err and "RuntimeError: boom at import" in err
    rc, out, _ = run(capsys, "plugins", "list", "--json")
    doc = json.loads(out)
    (err_entry,) = [e for e in doc["errors"] if e["name"] == "shaky"]
    assert err_entry["distribution"] == "shaky-dist" and err_entry["kind"] == "predictor"
    assert "boom at import" in err_entry["error"] and err_entry["origin"] == f"{mod}:P"
    rc, out, err = run(capsys, "plugins", "list", "--strict")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "boom at import" in err


BROKEN_SHAPE = GOOD_IMPUTER.replace("return linear_fill(batch)", "return linear_fill(batch)[:, :4]")


def test_doctor_passes_good_plugins_and_fails_broken(capsys, tmp_path, monkeypatch) -> None:
    good, bad = unique(tmp_path, "docgood"), unique(tmp_path, "docbad")
    fake_dist(tmp_path / "site", "doc-dist",
              {"t2fpv_bench.imputers": {"fine": f"{good}:Plug", "narrow": f"{bad}:Plug"}},
              {good: GOOD_IMPUTER.format(name="fine"), bad: BROKEN_SHAPE.format(name="narrow")},
              monkeypatch)
    rc, out, _ = run(capsys, "plugins", "doctor", "fine", "cv", "rts")
    assert rc == 0
    lines = out.splitlines()
    assert len(lines) == 3 and all(line.startswith("PASS") for line in lines)
    rc, out, _ = run(capsys, "plugins", "doctor", "fine", "narrow")
    assert rc == 1
    fine, narrow = out.splitlines()
    assert fine.startswith("PASS") and "fine" in fine
    assert narrow.startswith("FAIL") and "narrow" in narrow
    assert "output_shape: output shape" in narrow and "expected (" in narrow
    rc, out, _ = run(capsys, "plugins", "doctor", "narrow", "--json")
    assert rc == 1
    doc = json.loads(out)
    assert doc["ok"] is False
    (res,) = doc["results"]
    assert res["status"] == "FAIL" and res["failed_check"] == "output_shape"
    assert res["distribution"] == "doc-dist" and res["name"] == "narrow"
    assert "output_shape" in res["failed_checks"]


def test_doctor_reports_unloadable_plugin_and_unknown_name(capsys, tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "docfuture")
    fake_dist(tmp_path / "site", "future-dist", {"t2fpv_bench.imputers": {"later": f"{mod}:Plug"}},
              {mod: GOOD_IMPUTER.format(name="later") + "\nPlug.api_version = 7\n"}, monkeypatch)
    rc, out, _ = run(capsys, "plugins", "doctor", "later")
    assert rc == 1
    assert out.startswith("FAIL") and "load: " in out and "api_version 7" in out
    rc, out, err = run(capsys, "plugins", "doctor", "smoth")
    assert rc == 2 and out == "" and "did you mean 'smooth'?" in err


def test_doctor_passes_every_builtin(capsys) -> None:
    # the kit on the project's own plugins (untrained torch models with default config)
    rc, out, _ = run(capsys, "plugins", "doctor", "--json", "linear", "smooth", "cofe", "sgnet")
    doc = json.loads(out)
    failures = [(r["name"], r["failed_check"], r["message"]) for r in doc["results"]
                if r["status"] != "PASS"]
    assert rc == 0 and doc["ok"] and not failures, failures
    assert {r["distribution"] for r in doc["results"]} == {"t2fpv-bench"}
    assert {r["kind"] for r in doc["results"]} == {"imputer", "corrector", "predictor"}


def test_doctor_accepts_a_class_path(capsys) -> None:
    rc, out, _ = run(capsys, "plugins", "doctor", "--json", "t2fpv_example.rts:KalmanRTSImputer")
    assert rc == 0
    (res,) = json.loads(out)["results"]
    assert res["name"] == "rts" and res["kind"] == "imputer" and res["status"] == "PASS"


@pytest.mark.parametrize("argv", [["plugins"], ["plugins", "bogus"]])
def test_plugins_needs_an_action(argv, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
