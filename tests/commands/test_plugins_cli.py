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


EXITING_PREDICTOR = """
from t2fpv_bench.api import Predictor


class Plug(Predictor):
    name = "{name}"
    version = "1"
    api_version = 1

    def predict(self, batch, history, k=20, seed=0):
        raise SystemExit(4)
"""


class Custom(BaseException):
    """Not an Exception: what a careless plugin might raise."""


def test_plugin_exiting_or_raising_base_exception_at_import_is_isolated(
        capsys, tmp_path, monkeypatch) -> None:
    exiter, base, good = (unique(tmp_path, s) for s in ("exiter", "baseexc", "fineimp"))
    fake_dist(tmp_path / "site", "rude-dist",
              {"t2fpv_bench.predictors": {"exiter": f"{exiter}:P", "baser": f"{base}:P"},
               "t2fpv_bench.imputers": {"fineimp": f"{good}:Plug"}},
              {exiter: "import sys\nsys.exit(3)\n",
               base: "from tests.commands.test_plugins_cli import Custom\nraise Custom('odd')\n",
               good: GOOD_IMPUTER.format(name="fineimp")}, monkeypatch)
    rc, out, err = run(capsys, "plugins", "list")
    assert rc == 0
    assert any(line.split()[:2] == ["imputer", "fineimp"] for line in out.splitlines())
    assert any(line.split()[:2] == ["predictor", "cv"] for line in out.splitlines())
    warnings = err.splitlines()
    (exit_line,) = [w for w in warnings if "'exiter'" in w]
    assert exit_line.startswith("t2fpv-bench: warning: predictor plugin 'exiter'")
    assert "rude-dist cannot be imported: it called sys.exit(3)" in exit_line
    (base_line,) = [w for w in warnings if "'baser'" in w]
    assert "cannot be imported: Custom: odd" in base_line
    rc, out, _ = run(capsys, "plugins", "list", "--json")
    assert rc == 0
    doc = json.loads(out)
    errors = {e["name"]: e for e in doc["errors"]}
    assert "it called sys.exit(3)" in errors["exiter"]["error"]
    assert errors["baser"]["distribution"] == "rude-dist"
    assert ("imputer", "fineimp") in {(p["kind"], p["name"]) for p in doc["plugins"]}
    rc, out, err = run(capsys, "plugins", "doctor", "exiter", "fineimp")
    assert rc == 1 and err == ""
    bad, fine = out.splitlines()
    assert bad.startswith("FAIL") and "load: " in bad and "it called sys.exit(3)" in bad
    assert fine.startswith("PASS") and "fineimp" in fine
    rc, out, err = run(capsys, "plugins", "list", "--strict")
    assert rc == 2 and out == "" and err.count("\n") == 1 and "sys.exit(3)" in err


def test_plugin_exiting_inside_a_check_fails_only_itself(capsys, tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "checkexit")
    fake_dist(tmp_path / "site", "exit-dist",
              {"t2fpv_bench.predictors": {"quitter": f"{mod}:Plug"}},
              {mod: EXITING_PREDICTOR.format(name="quitter")}, monkeypatch)
    rc, out, _ = run(capsys, "plugins", "doctor", "quitter", "cv", "--json")
    assert rc == 1
    results = {r["name"]: r for r in json.loads(out)["results"]}
    assert results["cv"]["status"] == "PASS"
    assert results["quitter"]["status"] == "FAIL"
    assert "sys.exit(4)" in results["quitter"]["message"]


def test_real_ctrl_c_at_import_still_interrupts(capsys, tmp_path, monkeypatch) -> None:
    mod = unique(tmp_path, "ctrlc")
    fake_dist(tmp_path / "site", "ctrlc-dist", {"t2fpv_bench.imputers": {"ctrlc": f"{mod}:Plug"}},
              {mod: "raise KeyboardInterrupt\n"}, monkeypatch)
    rc, out, err = run(capsys, "plugins", "list")
    assert rc == 130 and out == "" and err == "t2fpv-bench: interrupted\n"


RUDE_PREDICTOR = """
import os
import sys
import time

from t2fpv_bench.api import Predictor


class Plug(Predictor):
    name = "{name}"
    version = "1"
    api_version = 1

    def predict(self, batch, history, k=20, seed=0):
        print("chatter from the plugin")  # must not reach the doctor's --json
        if "{name}" == "hanger":
            time.sleep(300)  # long past any --timeout the tests give
        os._exit(5)
"""


def test_doctor_stops_a_hanging_check_and_examines_the_rest(capsys, tmp_path,
                                                            monkeypatch) -> None:
    """Bug: a plugin whose predict() hangs hung ``plugins doctor`` forever."""
    mod = unique(tmp_path, "hanger")
    fake_dist(tmp_path / "site", "hang-dist", {"t2fpv_bench.predictors": {"hanger": f"{mod}:Plug"}},
              {mod: RUDE_PREDICTOR.format(name="hanger")}, monkeypatch)
    rc, out, _ = run(capsys, "plugins", "doctor", "hanger", "cv", "--timeout", "1")
    assert rc == 1
    hanger, cv = out.splitlines()
    assert hanger.startswith("FAIL  predictor  hanger")
    assert hanger.endswith(": the check did not finish within 1 s (stopped; --timeout sets "
                           "the limit)")
    assert cv.startswith("PASS  predictor  cv")


def test_doctor_survives_plugins_that_end_the_process(capsys, tmp_path, monkeypatch) -> None:
    """Bug: a plugin calling os._exit at import or in a check ended the doctor with no output
    (and a plugin's print went into the --json document)."""
    at_import, in_check = unique(tmp_path, "diesimport"), unique(tmp_path, "diescheck")
    fake_dist(tmp_path / "site", "die-dist",
              {"t2fpv_bench.predictors": {"vanisher": f"{at_import}:Plug",
                                          "dier": f"{in_check}:Plug"}},
              {at_import: "import os\nos._exit(7)\n",
               in_check: RUDE_PREDICTOR.format(name="dier")}, monkeypatch)
    rc, out, _ = run(capsys, "plugins", "doctor", "vanisher", "dier", "cv", "--json")
    assert rc == 1
    doc = json.loads(out)  # nothing but the document on stdout
    results = {r["name"]: r for r in doc["results"]}
    assert list(results) == ["vanisher", "dier", "cv"]
    assert results["vanisher"]["failed_check"] == "load"
    assert results["vanisher"]["message"] == ("the plugin ended the process (exit code 7) "
                                              "while it was imported")
    assert results["dier"]["status"] == "FAIL"
    assert results["dier"]["distribution"] == "die-dist"
    assert results["dier"]["message"] == ("the plugin ended the process (exit code 5) during "
                                          "this check")
    assert results["cv"]["status"] == "PASS"


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_doctor_timeout_must_be_positive_and_finite(capsys, value) -> None:
    rc, out, err = run(capsys, "plugins", "doctor", "cv", "--timeout", value)
    assert rc == 2 and out == ""
    assert err == f"t2fpv-bench: error: --timeout {float(value)}: expected a number of " \
                  "seconds above 0\n"
