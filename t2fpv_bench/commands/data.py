"""`t2fpv-bench data fetch`: download the raw ETH/UCY split files (pinned, hash-checked)."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``data`` and its sub-command ``fetch``."""
    p = sub.add_parser("data", help="raw data: download the ETH/UCY split files")
    inner = p.add_subparsers(dest="data_command", metavar="ACTION")
    inner.required = True
    f = inner.add_parser("fetch", help="download the 74 split files and check their sha256",
                         description="Download the 74 raw split files from the pinned source "
                                     "and check each against its pinned sha256.")
    f.add_argument("--dest", metavar="DIR", default=None,
                   help="where to put them (default: the cache used when no --raw is given)")
    f.add_argument("--base-url", metavar="URL", default=None,
                   help="download from this base URL instead (also $T2FPV_BENCH_FETCH_URL)")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.set_defaults(func=run_fetch)


def run_fetch(args: argparse.Namespace) -> int:
    """Download (or resume) and report what was done."""
    from t2fpv_bench.fetch import MANIFEST, base_url, fetch

    res = fetch(args.dest, url=args.base_url, progress=True)
    if args.json:
        print(json.dumps({"dest": str(res.dest), "source": base_url(args.base_url),
                          "files": len(MANIFEST), "downloaded": len(res.downloaded),
                          "skipped": len(res.skipped), "bytes": res.bytes_downloaded}))
    else:
        print(f"{len(MANIFEST)} raw files in {res.dest}: {len(res.downloaded)} downloaded "
              f"({res.bytes_downloaded:,} bytes), {len(res.skipped)} already present")
    return 0
