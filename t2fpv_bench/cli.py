"""The ``t2fpv-bench`` command line.

Each sub-command lives in its own module under :mod:`t2fpv_bench.commands` and exposes
``register(subparsers)``; this module only wires them together and turns
:class:`~t2fpv_bench.errors.BenchError` into one line on stderr and a non-zero exit, Ctrl-C into
"interrupted" (exit 130), and a stdout closed by its reader (``... | head``) into a quiet exit
141, whatever the command.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from t2fpv_bench import __version__
from t2fpv_bench.errors import BenchError, os_error_line

#: SIGPIPE's number on POSIX (the exit code on a closed stdout is 128 + this).
SIGPIPE = 13

#: Sub-command modules, in the order they appear in ``--help``.
COMMAND_MODULES = (
    "data",
    "build",
    "verify",
    "stats",
    "render",
    "plugins",
    "predict",
    "evaluate",
    "impute",
    "impute_compare",
    "ablate",
    "run",
    "curves",
    "grid",
    "submit",
    "leaderboard",
    "report",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="t2fpv-bench",
        description="Benchmark harness for first-person-view pedestrian trajectory prediction.",
    )
    parser.add_argument("--version", action="version", version=f"t2fpv-bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"t2fpv_bench.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # --help, --version, usage errors: printed, maybe into a closed pipe
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _stdout_closed()
        raise
    try:
        rc = args.func(args)
        sys.stdout.flush()  # a reader that left early is noticed here, not at exit
    except BrokenPipeError:
        return _stdout_closed()
    except BenchError as exc:
        print(f"t2fpv-bench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # after BrokenPipeError, which is one too
        print(f"t2fpv-bench: error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("t2fpv-bench: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


def _stdout_closed() -> int:
    """The reader of stdout went away (``t2fpv-bench stats --json | head``): stop quietly.

    What is still buffered for stdout is dropped (stdout is pointed at ``os.devnull``, so the
    interpreter's final flush cannot fail again); the exit code is that of a process killed by
    SIGPIPE, as ``head`` expects.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout is not a real file (captured): nothing to flush
        pass
    return 128 + SIGPIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
