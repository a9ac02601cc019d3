"""`t2fpv-bench verify`: check every file of a built dataset against its manifest."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``verify``."""
    p = sub.add_parser("verify", help="check a dataset's files against its manifest hashes")
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Exit 0 when every hash matches, 1 (naming the files) otherwise."""
    from t2fpv_bench.dataset import read_manifest, verify_dataset

    problems = verify_dataset(args.dir)
    manifest = read_manifest(Path(args.dir))
    if args.json:
        print(json.dumps({"path": str(args.dir), "ok": not problems,
                          "content_hash": manifest["content_hash"],
                          "files": len(manifest["files"]), "problems": problems}))
    elif not problems:
        print(f"ok: {len(manifest['files'])} files match, content hash "
              f"{manifest['content_hash']}")
    for line in problems:
        print(f"t2fpv-bench: error: {line}", file=sys.stderr)
    return 1 if problems else 0
