"""Progress bars only for a terminal: a log file or pipe gets none."""

from __future__ import annotations

import io

from t2fpv_bench.progress import show_progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bars_only_on_a_terminal_and_when_asked() -> None:
    assert show_progress(True, _Tty())
    assert not show_progress(False, _Tty())
    assert not show_progress(True, io.StringIO())  # a log file, a pipe
    assert not show_progress(True, object())  # no isatty at all


def test_the_default_stream_is_stderr(monkeypatch) -> None:
    monkeypatch.setattr("sys.stderr", io.StringIO())
    assert not show_progress(True)
    monkeypatch.setattr("sys.stderr", _Tty())
    assert show_progress(True)
