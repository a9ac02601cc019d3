"""`t2fpv-bench plugins`: list the installed plugins and check that they conform to the API.

``plugins list`` imports every registered plugin to show its version; a plugin that cannot be
loaded is reported (stderr, or ``errors`` in ``--json``) without hiding the others, unless
``--strict``.  ``plugins doctor`` runs the conformance kit (:mod:`t2fpv_bench.testing`) on each
plugin in a worker process (:mod:`t2fpv_bench.testing.doctor`) and prints one PASS/FAIL line
per plugin; it exits 1 when any plugin fails.  Whatever a plugin raises while it is imported or
checked (``sys.exit`` included, a real Ctrl-C aside), a check over its time limit
(``--timeout``) and a plugin that ends the process (``os._exit``) are that plugin's failure,
never the tool's.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from t2fpv_bench import registry
from t2fpv_bench.api import KINDS
from t2fpv_bench.tables import FORMATS

_COLUMNS = ("kind", "name", "version", "api_version", "distribution", "origin")
_HEADERS = ("KIND", "NAME", "VERSION", "API", "DISTRIBUTION", "ORIGIN")


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``plugins list`` and ``plugins doctor``."""
    parser = sub.add_parser("plugins", help="list installed plugins and check them")
    psub = parser.add_subparsers(dest="plugins_command", metavar="ACTION")
    psub.required = True

    p_list = psub.add_parser("list", help="list every registered plugin with its version")
    p_list.add_argument("--json", action="store_true", help="print one JSON object")
    p_list.add_argument(
        "--strict", action="store_true", help="fail when any plugin cannot be loaded"
    )
    p_list.add_argument("--format", choices=FORMATS, default="text",
                        help="table format: text (default), md, csv, tex, json")
    p_list.set_defaults(func=_list)

    p_doc = psub.add_parser("doctor", help="run the conformance kit on plugins")
    p_doc.add_argument(
        "names", nargs="*", metavar="NAME",
        help="plugin names or package.module:Class paths (default: every registered plugin)",
    )
    p_doc.add_argument("--json", action="store_true", help="print one JSON object")
    p_doc.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                       help="time limit of each check and of importing each plugin (default "
                       "120); a check over it is stopped and fails")
    p_doc.set_defaults(func=_doctor)


def _list(args: argparse.Namespace) -> int:
    plugins, problems = registry.list_plugins(strict=args.strict)
    if args.json:
        out = {"plugins": plugins, "errors": [p.as_dict() for p in problems]}
        print(json.dumps(out, indent=2, sort_keys=False))
        return 0
    from t2fpv_bench.tables import Table

    table = Table(_HEADERS, [[p[c] for c in _COLUMNS] for p in plugins],
                  align=["l"] * len(_HEADERS))
    print(table.render(args.format))
    for problem in problems:
        print(f"t2fpv-bench: warning: {problem.error}", file=sys.stderr)
    return 0


def _doctor(args: argparse.Namespace) -> int:
    from t2fpv_bench.testing.doctor import CHECK_TIMEOUT_S, examine

    timeout = CHECK_TIMEOUT_S if args.timeout is None else args.timeout
    results = examine([(kind, name, spec is not None)
                       for kind, name, spec in _doctor_targets(args.names)], timeout)
    ok = all(r["status"] == "PASS" for r in results)
    if args.json:
        print(json.dumps({"ok": ok, "results": results}, indent=2))
    else:
        width = max([len(r["name"]) for r in results] + [4])
        for r in results:
            head = f"{r['status']}  {r['kind']:<9}  {r['name']:<{width}}"
            if r["status"] == "PASS":
                xfail = len(r.get("expected_failures") or {})
                note = f", {xfail} expected to fail" if xfail else ""
                print(f"{head}  ({r['checks_run']} checks{note})")
            else:
                extra = len(r["failed_checks"]) - 1
                more = f" (+{extra} more failing)" if extra > 0 else ""
                print(f"{head}  {r['failed_check']}: {r['message']}{more}")
    return 0 if ok else 1


def _doctor_targets(names: list[str]) -> list[tuple[str, str, Any]]:
    """(kind, name, spec or None) for each plugin the doctor should examine."""
    if not names:
        targets: list[tuple[str, str, Any]] = []
        for kind in KINDS:
            specs, conflicts = registry.discover(kind)
            for name in sorted(set(specs) | set(conflicts)):
                targets.append((kind, name, specs.get(name)))
        return targets
    out = []
    for name in names:
        out.extend((kind, n, None) for kind, n in registry.find_plugin(name))
    return out
