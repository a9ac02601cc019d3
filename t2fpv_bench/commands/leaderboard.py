"""`t2fpv-bench leaderboard`: rank the entries of submissions/ and write results/.

Writes leaderboard.html (self-contained), leaderboard.md, leaderboard.csv, leaderboard.json and
table3.tex (the paper's Table III layout, ours beside the paper's) into --out, all at once (a
temporary directory renamed into place).  Entries are ranked by average minADE only against
entries on the same dataset, profile and folds; the others form groups of their own, and the
page says why.  Every entry is validated against its schema first; one bad entry stops the run,
naming the file and field.  An --out directory that already holds files is replaced only with
--force (so a DIR without entries never replaces a leaderboard by accident either).  The
ranking is also printed, with each group's comparison with the paper where it has one
(complete 5-fold rows of the paper's protocol or a budget profile: Kendall's tau-b against
Table III and the paper's orderings, docs/evaluation.md "The comparison with the paper");
--format csv prints exactly leaderboard.csv, --format json and --json exactly
leaderboard.json's content.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from t2fpv_bench.commands import add_output_arguments
from t2fpv_bench.errors import OutputError


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``leaderboard``."""
    p = sub.add_parser("leaderboard", help="rank submissions/ and write results/ (HTML, "
                       "Markdown, CSV, LaTeX)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("submissions", nargs="?", default="submissions", metavar="DIR",
                   help="entries directory (submissions)")
    p.add_argument("--out", default="results", metavar="DIR", help="output directory (results)")
    p.add_argument("--force", action="store_true",
                   help="replace the pages of an --out directory that already holds files "
                   "(also with empty pages, when DIR holds no entry)")
    add_output_arguments(p, json_help='print the leaderboard as JSON')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``leaderboard``."""
    from t2fpv_bench.reports.leaderboard import (
        comparison,
        leaderboard_data,
        no_comparison,
        ranking_table,
        render_outputs,
        write_leaderboard,
    )
    from t2fpv_bench.reports.orderings import comparison_tables
    from t2fpv_bench.reports.submissions import load_entries

    entries = load_entries(args.submissions)  # a bad entry is named before --out is looked at
    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise OutputError(f"leaderboard directory {out} already holds files (pass --force to "
                          "replace them)")
    groups = write_leaderboard(entries, out, source=args.submissions, force=args.force)
    if args.json or args.format == "json":
        print(json.dumps(leaderboard_data(groups), sort_keys=True, allow_nan=False))
        return 0
    if args.format == "csv":  # the very text of leaderboard.csv
        print(render_outputs(groups, args.submissions)["leaderboard.csv"], end="")
        return 0
    parts = []
    for i, g in enumerate(groups, start=1):
        table = ranking_table(g)
        if g.differs:
            table.notes.append(f"group {i}, not ranked with group 1: " + "; ".join(g.differs))
        if (note := no_comparison(g)) is not None:
            table.notes.append(note)
        parts.append(table.render(args.format))
        comp = comparison(g)
        parts += [t.render(args.format) for t in comparison_tables(comp)] if comp else []
    print("\n\n".join(parts) if parts else "no entries")
    return 0
