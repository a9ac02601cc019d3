"""A build stopped by Ctrl-C stops its workers at once; one killed outright leaves a partial
directory that the next build into the same parent removes (never one still being written)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from t2fpv_bench.dataset import partial as build_mod
from t2fpv_bench.dataset.build import build_dataset
from t2fpv_bench.dataset.partial import clean_stale_partials
from tests import support
from tests.dataset.test_build import make_raw

REPO = Path(__file__).resolve().parents[2]

_SLOW_BUILD = """
import sys
from t2fpv_bench.dataset import build
from tests import support
build._run_unit = support.slow_unit
from t2fpv_bench.cli import main
sys.exit(main(["build", "--raw", sys.argv[1], "--out", sys.argv[2], "--source", "bev",
               "--workers", "2"]))
"""

_HOLD_PARTIAL = """
import sys, time
from pathlib import Path
from t2fpv_bench.dataset import partial
tmp = Path(sys.argv[1])
tmp.mkdir()
lock = partial.lock_partial(tmp)
(tmp / "eth").mkdir()
print("ready", flush=True)
time.sleep(120)
"""


@pytest.fixture(scope="module")
def tiny_raw(tmp_path_factory) -> Path:
    return make_raw(tmp_path_factory.mktemp("raw"))


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", **extra}


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in state


@pytest.mark.parametrize("group", [True, False], ids=["ctrl-c-to-group", "sigint-to-parent"])
def test_ctrl_c_stops_the_pool_at_once(tiny_raw, tmp_path, group) -> None:
    pids = tmp_path / "pids.txt"
    out = tmp_path / "parent" / "ds"
    # every unit sleeps an hour: a pool that waited for its running units would never end,
    # so ending at all (the timeout below only guards against that hang) means at once
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_BUILD, str(tiny_raw), str(out)],
                            cwd=REPO, env=_env(T2FPV_TEST_PIDS=str(pids),
                                               T2FPV_TEST_SLEEP="3600"), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=support.default_sigint)
    try:
        deadline = time.monotonic() + 600  # a guard against a hang, not a time limit
        while time.monotonic() < deadline and proc.poll() is None and (
                not pids.exists() or len(pids.read_text().split()) < 2):
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1]
        workers = [int(p) for p in pids.read_text().split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        if group:  # what a terminal's Ctrl-C does: SIGINT to every process of the group
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and err.splitlines()[-1] == "t2fpv-bench: interrupted"
    assert "Traceback" not in err
    assert not [p for p in workers if _alive(p)]
    assert len(pids.read_text().split()) == 2  # no further unit was started
    assert not out.exists() and not (out.parent.exists() and any(out.parent.iterdir()))


def test_stale_partial_of_a_killed_build_is_removed_and_a_live_one_kept(
        tiny_raw, tmp_path, capsys) -> None:
    parent = tmp_path / "parent"
    parent.mkdir()
    killed = parent / ".old.partial-0123456789ab"
    live = parent / ".other.partial-ba9876543210"
    holders = []
    for path in (killed, live):
        proc = subprocess.Popen([sys.executable, "-c", _HOLD_PARTIAL, str(path)], cwd=REPO,
                                env=_env(), stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        holders.append(proc)
    try:
        holders[0].send_signal(signal.SIGKILL)  # the build writing `killed` dies uncleanly
        holders[0].wait()
        unrelated = parent / "keep.partial-note"  # not hidden: not a build's partial dir
        unrelated.mkdir()
        out = build_dataset(tiny_raw, parent / "ds", source="bev", progress=False)
        err = capsys.readouterr().err
        assert err == (f"t2fpv-bench: removed {killed}, the unfinished output of a build "
                       "that was killed\n")
        assert not killed.exists()
        assert live.is_dir() and (live / "eth").is_dir()  # still being written: untouched
        assert unrelated.is_dir() and out.is_dir() and not (out / build_mod.PARTIAL_LOCK).exists()
        assert sorted(p.name for p in parent.iterdir()) == sorted([live.name, unrelated.name,
                                                                   "ds"])
        assert clean_stale_partials(parent) == []  # the live one stays on every later build
    finally:
        for proc in holders:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert clean_stale_partials(parent) == [live]  # once its build is gone, it is stale too


def test_lockless_partial_is_removed_only_when_old(tmp_path) -> None:
    fresh = tmp_path / ".a.partial-111111111111"
    old = tmp_path / ".b.partial-222222222222"
    fresh.mkdir()
    old.mkdir()
    stamp = time.time() - build_mod.STALE_AFTER_S - 5
    os.utime(old, (stamp, stamp))
    assert clean_stale_partials(tmp_path) == [old]
    assert fresh.is_dir()
