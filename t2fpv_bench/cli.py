"""The ``t2fpv-bench`` command line.

Each sub-command lives in its own module under :mod:`t2fpv_bench.commands` and exposes
``register(subparsers)``; this module only wires them together and turns
:class:`~t2fpv_bench.errors.BenchError` into one line on stderr and a non-zero exit.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from t2fpv_bench import __version__
from t2fpv_bench.errors import BenchError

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
    "run",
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
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except BenchError as exc:
        print(f"t2fpv-bench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("t2fpv-bench: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
