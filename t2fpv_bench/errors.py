"""Errors the command line turns into one clear line and a non-zero exit."""

from __future__ import annotations


class BenchError(Exception):
    """A user-facing error: the message says what is wrong, where, and what was expected."""

    exit_code = 2


class RawDataError(BenchError):
    """A raw ETH/UCY split file is missing or malformed."""


class DatasetError(BenchError):
    """A frozen dataset directory is missing, incomplete or corrupted."""


class PluginError(BenchError):
    """A plugin cannot be found, imported, or does not follow the plugin API."""


class SubmissionError(BenchError):
    """A predictions file does not match the dataset it is scored against."""


class OutputError(BenchError):
    """An output location cannot be created or written, or already holds something."""


def os_error_line(exc: OSError) -> str:
    """One line for an OS error: the path(s) and the reason."""
    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    reason = exc.strerror or type(exc).__name__
    return f"{where}: {reason}" if where else f"{reason}: {exc}"
