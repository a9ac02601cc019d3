"""The command line's own duties: a stdout closed by its reader ends any command quietly."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _closed_reader(*argv: str) -> tuple[int, str]:
    """Run ``t2fpv-bench argv`` with a stdout pipe whose reader is gone before anything is
    written (as ``| head`` after its first lines); return (exit code, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "t2fpv_bench", *argv], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()
    err = proc.stderr.read()
    proc.stderr.close()
    return proc.wait(timeout=600), err


@pytest.mark.parametrize("argv", [("plugins", "list", "--json"), ("plugins", "list"),
                                  ("--help",), ("stats", "--help")])
def test_closed_stdout_is_a_quiet_exit(argv) -> None:
    rc, err = _closed_reader(*argv)
    assert err == "" and rc == (0 if argv[-1] == "--help" else 141), (rc, err)


def test_stats_json_into_a_closed_pipe(tiny_ds: Path) -> None:
    rc, err = _closed_reader("stats", str(tiny_ds), "--json")
    assert (rc, err) == (141, "")
    rc, err = _closed_reader("stats", str(tiny_ds))
    assert (rc, err) == (141, "")


def test_open_stdout_is_untouched(tiny_ds: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-m", "t2fpv_bench", "stats", str(tiny_ds), "--json"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stderr == "" and done.stdout.startswith("{")


def test_building_the_parser_imports_no_torch() -> None:
    # every command, --help included, builds the whole parser: it must not pay torch's import
    code = ("import sys; from t2fpv_bench.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'matplotlib', 'motmetrics', 'ray') "
            "if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_grid_choices_are_the_grids_own() -> None:
    from t2fpv_bench.commands import grid as command
    from t2fpv_bench.grid.executors import EXECUTORS
    from t2fpv_bench.grid.plan import COFE_SETTINGS

    assert command.COFE_CHOICES == tuple(COFE_SETTINGS)
    assert command.EXECUTOR_CHOICES == tuple(EXECUTORS)


def test_submit_help_names_every_profile(capsys) -> None:
    # Catches: a hand-written list of profiles in the help that misses a profile added later
    # (it once said "paper, quick, smoke" after `fast` existed).
    from t2fpv_bench.cli import build_parser
    from t2fpv_bench.training.profiles import PROFILES

    with pytest.raises(SystemExit):
        build_parser().parse_args(["submit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"({', '.join(PROFILES)};" in text
