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
