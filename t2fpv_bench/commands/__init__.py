"""One module per ``t2fpv-bench`` sub-command; each exposes ``register(subparsers)``.

Commands only parse arguments and print; the work is done by the library they call."""

from __future__ import annotations

import argparse


def add_folds_argument(p: argparse.ArgumentParser, default_help: str) -> None:
    """The one fold selector of every command: ``--folds FOLD [FOLD ...]`` (``--fold FOLD``,
    repeatable, is the same option); ``args.folds`` is None when none was given."""
    from t2fpv_bench.raw import FOLDS

    p.add_argument("--folds", "--fold", dest="folds", nargs="+", action="extend",
                   choices=FOLDS, metavar="FOLD", default=None,
                   help=f"folds ({' '.join(FOLDS)}); default: {default_help}")


def add_raw_argument(p: argparse.ArgumentParser) -> None:
    """``--raw DIR``: the raw ETH/UCY directory (default: ``$T2FPV_BENCH_RAW``, else the fetched
    copy)."""
    p.add_argument("--raw", metavar="DIR", default=None,
                   help="raw ETH/UCY directory (default: $T2FPV_BENCH_RAW, else the fetched copy)")


def add_build_arguments(p: argparse.ArgumentParser, workers_help: str) -> None:
    """The dataset build options shared by ``build`` and ``ablate``: ``--seed``, ``--workers``
    and ``--tracking-windows``."""
    p.add_argument("--seed", type=int, default=0, help="perception seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help=f"{workers_help} (default 1)")
    p.add_argument("--tracking-windows", type=int, default=None, metavar="N",
                   help="sim: windows per fold/split on which the tracker is scored "
                        "(default 200)")


def add_output_arguments(p: argparse.ArgumentParser,
                         json_help: str = "print one JSON object") -> None:
    """The output options of every command that prints tables: ``--json`` (the whole result,
    for scripts) and ``--format`` (the tables as text, Markdown, CSV, LaTeX or JSON)."""
    from t2fpv_bench.tables import FORMATS

    p.add_argument("--json", action="store_true", help=json_help)
    p.add_argument("--format", choices=FORMATS, default="text",
                   help="table format: text (default), md, csv, tex or json")


def add_plugin_option_arguments(p: argparse.ArgumentParser, kinds: tuple[str, ...]) -> None:
    """``--<kind>-opt KEY=VALUE`` (repeatable) for each plugin kind; read them back with
    :func:`plugin_options`."""
    for kind in kinds:
        p.add_argument(f"--{kind}-opt", action="append", default=None, metavar="KEY=VALUE",
                       help=f"{kind} constructor option (repeatable; values read as JSON when "
                       "they parse, else as text); recorded in the result")


def plugin_options(args: argparse.Namespace, kinds: tuple[str, ...]) -> dict[str, dict]:
    """kind -> the constructor options given with ``--<kind>-opt``."""
    from t2fpv_bench.runs import parse_options

    return {kind: parse_options(getattr(args, f"{kind}_opt"), f"--{kind}-opt") for kind in kinds}
