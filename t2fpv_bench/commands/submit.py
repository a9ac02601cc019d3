"""`t2fpv-bench submit`: add a leaderboard entry to submissions/, or verify one.

  t2fpv-bench submit PRED.npz --dataset DIR --name NAME [--meta KEY=VALUE ...]
      scores the predictions file against the dataset's test split (the harness takes the
      minimum over K = 20 itself) and writes a small entry with the file's sha256 into
      submissions/ (the predictions file itself stays out of git);
  t2fpv-bench submit RUN_DIR
      copies a complete run's record (result.json, validated against the record schema);
  t2fpv-bench submit --verify ENTRY --predictions PRED.npz --dataset DIR
      re-scores a predictions file and checks it against its entry (its sha256 and every
      number); exit status 2 when they differ.

Entries are written atomically and never replaced without --force.
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_output_arguments
from t2fpv_bench.tables import Table


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``submit``."""
    p = sub.add_parser("submit", help="add a leaderboard entry (predictions file or run), or "
                       "verify one", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", nargs="?", metavar="PRED.npz|RUN_DIR",
                   help="predictions file to score, or a run directory to copy")
    p.add_argument("--dataset", metavar="DIR", help="built dataset directory (predictions)")
    p.add_argument("--name", help="the entry's name (predictions files)")
    p.add_argument("--meta", action="append", metavar="KEY=VALUE",
                   help="free-form facts about the entry (repeatable): paper, code, ...")
    p.add_argument("--profile", default=None, metavar="NAME",
                   help="profile the entry is ranked under (predictions files; default full, "
                   "the paper's protocol)")
    p.add_argument("--out", default="submissions", metavar="DIR",
                   help="entries directory (submissions)")
    p.add_argument("--force", action="store_true", help="replace an entry of the same name")
    p.add_argument("--verify", metavar="ENTRY", help="entry file to verify")
    p.add_argument("--predictions", metavar="PRED.npz", help="predictions file (--verify)")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``submit``."""
    from pathlib import Path

    from t2fpv_bench.reports.submissions import (
        DEFAULT_EXTERNAL_PROFILE,
        EntryError,
        parse_meta,
        record_entry,
        score_submission,
        verify_entry,
        write_entry,
    )

    if args.verify:
        if not args.predictions or not args.dataset:
            raise EntryError("submit --verify ENTRY needs --predictions PRED.npz and "
                             "--dataset DIR")
        result = verify_entry(args.verify, args.predictions, _open(args.dataset))
        table = Table(["fold", "entry minADE", "re-scored minADE", "entry minFDE",
                       "re-scored minFDE"], title=f"verified {result['entry']}: "
                      f"sha256 {result['sha256'][:12]}..., every number matches", digits=4)
        for fold, v in result["folds"].items():
            table.add(fold, v["recorded"]["min_ade"], v["rescored"]["min_ade"],
                      v["recorded"]["min_fde"], v["rescored"]["min_fde"])
        _print(args, result, table)
        return 0
    if not args.source:
        raise EntryError("submit needs a predictions file or a run directory (or --verify)")
    source = Path(args.source)
    if source.is_dir() or source.name == "result.json":
        for flag in ("name", "meta", "profile", "dataset"):
            if getattr(args, flag):
                raise EntryError(f"--{flag} is for predictions files; a run entry takes its "
                                 "identity from its record")
        entry, name = record_entry(source)
    else:
        if not args.name or not args.dataset:
            raise EntryError("submit PRED.npz needs --name NAME and --dataset DIR")
        entry = score_submission(source, _open(args.dataset), args.name, parse_meta(args.meta),
                                 args.profile or DEFAULT_EXTERNAL_PROFILE)
        name = args.name
    path = write_entry(entry, args.out, name, force=args.force)
    table = Table(["fold", "agents", "minADE", "minFDE"], title=f"entry {path}", digits=4)
    for fold, s in entry["folds"].items():
        test = s.get("test", s)
        table.add(fold, test["num_agents"], test["min_ade"], test["min_fde"])
    _print(args, {"entry": str(path), "name": name, "record": entry}, table)
    return 0


def _open(path: str):
    from t2fpv_bench.dataset import Dataset

    return Dataset.open(path)


def _print(args: argparse.Namespace, obj: dict, table: Table) -> None:
    if args.json:
        print(json.dumps(obj, sort_keys=True, allow_nan=False))
    else:
        print(table.render(args.format))
