"""`t2fpv-bench report`: one self-contained HTML report of runs (or a grid's directory).

RUN_DIR is a run directory (holding result.json) or a directory of run directories.  Runs of one
method over several seeds are pooled (mean ± std).  With --dataset (the dataset the runs were
scored on) the report adds what needs per-agent errors, read back from the runs' predictions
files: the miss rate at 2 m, the CoFE effect as a paired difference with a bootstrap 95 %
interval (resampling 8 s time blocks of test windows and the paired seeds; --interval-unit),
trajectory figures of test scenes (--scene FOLD:INDEX, repeatable; default: one chosen scene)
and the dataset card.  The page loads nothing from the network and runs no script.
Every table of the page is printed too (--format text|md|csv|tex|json): the summary, the
Table III layout and its per-fold detail, the CoFE effect, the comparison with the paper (for
the paper's protocol or a budget profile, complete 5-fold runs), means/medians/miss rate, ego
vs detections, the missing-history slices and the history error; --json prints them as one
object with the CoFE intervals' numbers and the comparison's.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from t2fpv_bench.commands import add_output_arguments


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``report``."""
    from t2fpv_bench.reports.agents import CLUSTERS, DEFAULT_CLUSTER

    p = sub.add_parser("report", help="write a self-contained HTML report of runs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories or grid "
                   "directories")
    p.add_argument("--dataset", metavar="DIR", help="the dataset the runs were scored on")
    p.add_argument("--scene", action="append", metavar="FOLD:INDEX",
                   help="test scene to draw (repeatable), e.g. univ:120")
    p.add_argument("--title", help="page title")
    p.add_argument("--interval-unit", choices=CLUSTERS, default=DEFAULT_CLUSTER,
                   help="what the CoFE intervals resample: block (8 s time blocks of test "
                   "windows; default), pedestrian (agent identities) or scene (test scenes)")
    p.add_argument("--out", default="report.html", metavar="FILE",
                   help="output file (report.html)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    add_output_arguments(p, json_help='print the summary, every table and the CoFE intervals '
                         'as JSON')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``report``."""
    from t2fpv_bench.atomic import check_output_file
    from t2fpv_bench.reports.report import write_report

    check_output_file(args.out, "report", force=args.force)
    dataset = None
    if args.dataset:
        from t2fpv_bench.dataset import Dataset

        dataset = Dataset.open(args.dataset)
    ctx = write_report(args.runs, args.out, dataset, args.scene, args.title,
                       args.interval_unit)
    for warning in ctx["warnings"]:
        print(f"t2fpv-bench: warning: {warning}", file=sys.stderr)
    if args.json or args.format == "json":
        print(json.dumps({"out": str(args.out), "summary": ctx["summary"].to_dict(),
                          "cofe_effect": ctx["cofe_data"],
                          "history_effect": ctx["history_effect_data"],
                          "comparison": ctx["comparison_data"],
                          "tables": [t.to_dict() for t in ctx["tables"]]},
                         sort_keys=True, allow_nan=False))
    else:
        print("\n\n".join(_export(t, args.format) for t in ctx["tables"]))
    return 0


def _export(table: Any, fmt: str) -> str:
    """One table of the report in ``fmt``; in CSV its title comes first, as a one-cell row."""
    from t2fpv_bench.tables import Table

    if fmt == "csv" and table.title:
        return Table([table.title]).csv() + "\n" + table.csv()
    return table.render(fmt)

