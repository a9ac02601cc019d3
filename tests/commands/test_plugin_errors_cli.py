"""A plugin whose constructor fails, in `run` and `impute`: one line naming the plugin, its
options and its error (not a traceback), exit 2, nothing written."""

from __future__ import annotations

import sys
from typing import ClassVar

import pytest

from t2fpv_bench import cli
from t2fpv_bench.imputers.linear import LinearImputer

HERE = __name__


class BrokenImputer(LinearImputer):
    """An imputer whose constructor raises what its ``failure`` option names."""

    name: ClassVar[str] = "broken"

    def __init__(self, failure: str = "runtime") -> None:
        super().__init__()
        if failure == "runtime":
            raise RuntimeError("cannot open the weights file")
        if failure == "key":
            raise KeyError("missing_table")
        if failure == "exit":
            sys.exit(3)


def _run(tmp_path, ds, *imputer):
    return ["run", *imputer, "--predictor", "cv", "--profile", "smoke", "--dataset", str(ds),
            "--folds", "eth", "--out", str(tmp_path / "r"), "--no-progress"]


def _impute(tmp_path, ds, *imputer):
    return ["impute", *imputer, "--dataset", str(ds), "--folds", "eth", "--profile", "smoke",
            "--no-progress"]


@pytest.mark.parametrize("command", [_run, _impute])
@pytest.mark.parametrize(("failure", "needle"), [
    ("runtime", "RuntimeError: cannot open the weights file"),
    ("key", "KeyError: 'missing_table'"),
    ("exit", "it called sys.exit(3)"),
])
def test_constructor_failure_is_one_line(tiny_ds, tmp_path, capsys, command, failure, needle):
    """Bug: only TypeError/ValueError were caught, anything else was a traceback."""
    argv = command(tmp_path, tiny_ds, "--imputer", f"{HERE}:BrokenImputer", "--imputer-opt",
                   f"failure={failure}")
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("t2fpv-bench: error: imputer 'broken' cannot be built with "
                             f"options {{'failure': '{failure}'}}: ")
    assert err[0].endswith(needle)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [_run, _impute])
def test_an_impossible_allocation_is_one_line(tiny_ds, tmp_path, capsys, command):
    """Bug: ``--imputer-opt hidden_size=100000000`` ended in torch's allocation traceback."""
    rc = cli.main(command(tmp_path, tiny_ds, "--imputer", "naomi", "--imputer-opt",
                          "hidden_size=100000000"))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("t2fpv-bench: error: imputer 'naomi' cannot be built with options "
                             "{'hidden_size': 100000000}: RuntimeError: ")
    assert "allocate" in err[0]
    assert list(tmp_path.iterdir()) == []
