"""Output locations are checked before any work: one line, exit 2, nothing written; existing
files are never replaced silently; one run per run directory at a time."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.runs.lock import run_lock

SUP = "tests.support"
ROOT = Path(__file__).resolve().parents[2]


def _one_line(capsys, argv: list[str]) -> tuple[int, str]:
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return rc, err[0]


def test_predict_refuses_existing_out_and_directories(tiny_ds, tmp_path, capsys) -> None:
    out = tmp_path / "p.npz"
    out.write_bytes(b"keep me")
    base = ["predict", "--imputer", "linear", "--predictor", "cv", "--dataset", str(tiny_ds),
            "--folds", "eth"]
    rc, line = _one_line(capsys, [*base, "--out", str(out)])
    assert rc == 2 and "already exists (pass --force to replace it)" in line
    assert out.read_bytes() == b"keep me"
    rc, line = _one_line(capsys, [*base, "--out", str(tmp_path)])
    assert rc == 2 and "is a directory; expected a file name" in line
    assert cli.main([*base, "--out", str(out), "--force"]) == 0
    assert out.read_bytes() != b"keep me"


def test_outputs_under_a_file_are_refused_up_front(tiny_ds, tmp_path, capsys) -> None:
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    rc, line = _one_line(capsys, ["predict", "--imputer", "linear", "--predictor", "cv",
                                  "--dataset", str(tiny_ds), "--out", str(blocker / "p.npz")])
    assert rc == 2 and str(blocker) in line
    rc, line = _one_line(capsys, ["run", "--imputer", "linear", "--predictor", "cv",
                                  "--dataset", str(tiny_ds), "--profile", "smoke",
                                  "--out", str(blocker / "run"), "--no-progress"])
    assert rc == 2 and f"cannot create run directory {blocker / 'run'}: {blocker} is a file" \
        in line


def test_os_error_in_a_command_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    from t2fpv_bench.dataset import Dataset

    def unreadable(root):
        raise PermissionError(13, "Permission denied", str(tmp_path / "manifest.json"))

    monkeypatch.setattr(Dataset, "open", staticmethod(unreadable))
    rc, line = _one_line(capsys, ["stats", str(tmp_path)])
    assert rc == 2
    assert line == f"t2fpv-bench: error: {tmp_path / 'manifest.json'}: Permission denied"


def test_a_second_run_on_the_same_directory_is_refused(tmp_path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path;"
         "from t2fpv_bench.runs.lock import run_lock\n"
         "with run_lock(Path(sys.argv[1])):\n print('held', flush=True); time.sleep(30)",
         str(run_dir)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        from t2fpv_bench.runs import RunError

        with pytest.raises(RunError, match=rf"{run_dir} is in use by another t2fpv-bench run "
                           rf"\(pid {holder.pid}\)"):
            with run_lock(run_dir):
                pass
    finally:
        holder.kill()
        holder.wait()
    with run_lock(run_dir):  # released when its holder died
        pass


def test_build_and_render_under_a_file_fail_before_any_work(raw_dir, tmp_path, capsys,
                                                            monkeypatch) -> None:
    blocker = tmp_path / "afile"
    blocker.write_text("x")

    def no_work(*args, **kwargs):
        raise AssertionError("the build started reading the raw data")

    from t2fpv_bench.dataset import build

    monkeypatch.setattr(build, "plan_splits", no_work)  # refused before the perception
    rc, line = _one_line(capsys, ["build", "--raw", str(raw_dir), "--out",
                                  str(blocker / "ds")])
    assert rc == 2 and f"{blocker} is a file" in line
    rc, line = _one_line(capsys, ["render", "--raw", str(raw_dir), "--file",
                                  "students001.txt", "--ego", "100", "--frame", "1200", "--out",
                                  str(blocker / "v.png")])
    assert rc == 2 and str(blocker) in line
    assert blocker.read_text() == "x"


def test_report_and_render_refuse_an_existing_file_without_force(tmp_path, capsys) -> None:
    """The same rule as predict, submit and build: nothing is replaced without --force (and
    the refusal comes before any work: the run and raw directories here do not exist)."""
    page, png = tmp_path / "report.html", tmp_path / "view.png"
    page.write_text("keep me")
    png.write_bytes(b"keep me")
    rc, line = _one_line(capsys, ["report", str(tmp_path / "no-run"), "--out", str(page)])
    assert rc == 2 and line == (f"t2fpv-bench: error: report {page} already exists (pass "
                                "--force to replace it)")
    rc, line = _one_line(capsys, ["render", "--raw", str(tmp_path / "no-raw"), "--file",
                                  "students001.txt", "--ego", "1", "--frame", "0", "--out",
                                  str(png)])
    assert rc == 2 and line == (f"t2fpv-bench: error: --out {png} already exists (pass "
                                "--force to replace it)")
    assert page.read_text() == "keep me" and png.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html", "view.png"]
    # with --force the check passes and the command goes on to its own errors
    rc, line = _one_line(capsys, ["report", str(tmp_path / "no-run"), "--out", str(page),
                                  "--force"])
    assert rc == 2 and "already exists" not in line and "no-run" in line


def test_leaderboard_keeps_a_populated_results_directory_without_force(tmp_path,
                                                                       capsys) -> None:
    subs, results = tmp_path / "submissions", tmp_path / "results"
    subs.mkdir()  # empty: the pages would be blank
    results.mkdir()
    (results / "leaderboard.md").write_text("the real ranking")
    rc, line = _one_line(capsys, ["leaderboard", str(subs), "--out", str(results)])
    assert rc == 2 and line == (f"t2fpv-bench: error: leaderboard directory {results} already "
                                "holds files (pass --force to replace them)")
    assert [p.name for p in results.iterdir()] == ["leaderboard.md"]
    assert (results / "leaderboard.md").read_text() == "the real ranking"
    assert cli.main(["leaderboard", str(subs), "--out", str(results), "--force"]) == 0
    capsys.readouterr()
    assert (results / "leaderboard.html").is_file()
    # a new or empty directory needs no --force
    assert cli.main(["leaderboard", str(subs), "--out", str(tmp_path / "new")]) == 0
