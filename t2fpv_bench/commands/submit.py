"""`t2fpv-bench submit`: add a leaderboard entry to submissions/, or verify one.

  t2fpv-bench submit PRED.npz --dataset DIR --name NAME [--meta KEY=VALUE ...]
                     [--profile paper|fast|quick|smoke|custom --budget TEXT]
      scores the predictions file against the dataset's test split (the harness takes the
      minimum over K = 20 itself) and writes a small entry with the file's sha256 into
      submissions/ (the predictions file itself stays out of git); ranked under the runner's
      profile named (default paper, the paper's protocol), or under custom with its training
      budget described in words;
  t2fpv-bench submit RUN_DIR
      copies a complete run's record (result.json, validated against the record schema);
  t2fpv-bench submit --baseline --dataset DIR
      scores the harness baselines (untrained linear + cv) on the dataset: the leaderboard
      shows them in every group of that dataset;
  t2fpv-bench submit --verify ENTRY --predictions PRED.npz --dataset DIR
      re-scores a predictions file and checks every number its entry stores, exactly (a
      baseline entry needs no --predictions: they are made again); exit status 2 when any
      differs.

Names are checked before any scoring (not blank, at most 200 characters, no control or bidi
characters).  Entries are written atomically and never replaced without --force; --force never
replaces an entry of another name, and one predictions file (sha256) is one entry.
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_output_arguments
from t2fpv_bench.tables import Table
from t2fpv_bench.training.profiles import PROFILES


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
                   help="the runner's profile the predictions were trained under ("
                   f"{', '.join(PROFILES)}; default paper, the paper's protocol), or custom with "
                   "--budget")
    p.add_argument("--budget", default=None, metavar="TEXT",
                   help="--profile custom: the training budget in words")
    p.add_argument("--baseline", action="store_true",
                   help="score the harness baselines (untrained linear + cv) on --dataset")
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

    from t2fpv_bench.reports.protocol import entry_profile
    from t2fpv_bench.reports.submissions import (
        DEFAULT_EXTERNAL_PROFILE,
        EntryError,
        check_name,
        parse_meta,
        record_entry,
        score_submission,
        write_entry,
    )

    if args.verify:
        return _verify(args)
    if args.baseline:
        return _baseline(args)
    if not args.source:
        raise EntryError("submit needs a predictions file or a run directory (or --verify, "
                         "--baseline)")
    source = Path(args.source)
    if source.is_dir() or source.name == "result.json":
        for flag in ("name", "meta", "profile", "budget", "dataset"):
            if getattr(args, flag):
                raise EntryError(f"--{flag} is for predictions files; a run entry takes its "
                                 "identity from its record")
        entry, name = record_entry(source)
    else:
        if not args.name or not args.dataset:
            raise EntryError("submit PRED.npz needs --name NAME and --dataset DIR")
        name = check_name(args.name, "--name")  # before the scoring, which takes minutes
        profile = args.profile or DEFAULT_EXTERNAL_PROFILE
        entry_profile(profile, args.budget)
        meta = parse_meta(args.meta)
        entry = score_submission(source, _open(args.dataset), name, meta, profile, args.budget)
    path = write_entry(entry, args.out, name, force=args.force)
    _print(args, {"entry": str(path), "name": name, "record": entry}, _entry_table(entry, path))
    return 0


def _baseline(args: argparse.Namespace) -> int:
    from t2fpv_bench.reports.baselines import baseline_entries
    from t2fpv_bench.reports.submissions import EntryError, write_entry

    if not args.dataset:
        raise EntryError("submit --baseline needs --dataset DIR")
    for flag in ("source", "name", "meta", "profile", "budget"):
        if getattr(args, flag):
            raise EntryError(f"--{flag} does not go with --baseline (the harness names and "
                             "scores its baselines)")
    written = []
    for entry, name in baseline_entries(_open(args.dataset)):
        path = write_entry(entry, args.out, name, force=args.force)
        written.append({"entry": str(path), "name": name, "record": entry})
        if not args.json:
            print(_entry_table(entry, path).render(args.format))
    if args.json:
        print(json.dumps({"entries": written}, sort_keys=True, allow_nan=False))
    return 0


def _verify(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from t2fpv_bench.jsonio import read_json
    from t2fpv_bench.reports.baselines import baseline_predictions
    from t2fpv_bench.reports.submissions import EntryError
    from t2fpv_bench.reports.verify import verify_entry

    if not args.dataset:
        raise EntryError("submit --verify ENTRY needs --dataset DIR (and --predictions "
                         "PRED.npz unless ENTRY is a harness baseline)")
    dataset = _open(args.dataset)
    with tempfile.TemporaryDirectory(prefix="t2fpv-verify-") as tmp:
        predictions = args.predictions
        if predictions is None:
            try:
                base = read_json(Path(args.verify)).get("baseline")
            except (OSError, ValueError, AttributeError) as exc:
                raise EntryError(f"{args.verify}: cannot read an entry: {exc}") from None
            if not base:
                raise EntryError("submit --verify ENTRY needs --predictions PRED.npz (only a "
                                 "harness baseline's predictions are made again)")
            predictions = baseline_predictions(dataset, base["imputer"], base["predictor"],
                                               Path(tmp) / "baseline.npz")
        result = verify_entry(args.verify, predictions, dataset)
    table = Table(["fold", "entry minADE", "re-scored minADE", "entry minFDE",
                   "re-scored minFDE"], title=f"verified {result['entry']}: "
                  f"sha256 {result['sha256'][:12]}..., every stored number equal", digits=4)
    for fold, v in result["folds"].items():
        table.add(fold, v["recorded"]["min_ade"], v["rescored"]["min_ade"],
                  v["recorded"]["min_fde"], v["rescored"]["min_fde"])
    table.notes.append("compared exactly: " + ", ".join(result["checked"]))
    _print(args, result, table)
    return 0


def _entry_table(entry: dict, path) -> Table:
    table = Table(["fold", "agents", "minADE", "minFDE"], title=f"entry {path}", digits=4)
    for fold, s in entry["folds"].items():
        test = s.get("test", s)
        table.add(fold, test["num_agents"], test["min_ade"], test["min_fde"])
    return table


def _open(path: str):
    from t2fpv_bench.dataset import Dataset

    return Dataset.open(path)


def _print(args: argparse.Namespace, obj: dict, table: Table) -> None:
    if args.json:
        print(json.dumps(obj, sort_keys=True, allow_nan=False))
    else:
        print(table.render(args.format))
