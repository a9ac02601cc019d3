"""The conformance kit run on installed plugins in a worker process (``plugins doctor``).

Plugins are imported and checked in a separate process, so no plugin can take the doctor down
with it: a check that runs longer than its time limit is stopped (the worker is killed) and
reported as that plugin's failure, as is a plugin that ends its process (``os._exit``, a crash)
while it is imported or checked; the remaining plugins are then examined in a new worker.
Plugin output goes to stderr, never into the report.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import sys
from dataclasses import dataclass, field
from typing import Any

from t2fpv_bench import registry
from t2fpv_bench.errors import PluginError
from t2fpv_bench.testing.kit import CheckResult, run_checks

#: Default time limit of one check (and of importing one plugin), in seconds.
CHECK_TIMEOUT_S = 120.0
#: Time limit for a worker process to start (import the package), in seconds.
STARTUP_TIMEOUT_S = 300.0

#: One plugin to examine: kind, name (or ``package.module:Class``), and whether to load it
#: through its registered entry point (the name as discovered) rather than by name or path.
Target = tuple[str, str, bool]


def examine(targets: list[Target], timeout_s: float = CHECK_TIMEOUT_S) -> list[dict[str, Any]]:
    """One result per target, in order: ``name``, ``kind``, the plugin's description,
    ``status`` (``PASS``/``FAIL``), ``checks_run``, ``expected_failures``, ``failed_checks``,
    ``failed_check`` and ``message``.  A check (or an import) running longer than
    ``timeout_s`` seconds fails with "did not finish within ..."."""
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise PluginError(f"--timeout {timeout_s}: expected a number of seconds above 0")
    results: list[dict[str, Any] | None] = [None] * len(targets)
    while True:
        todo = [i for i, r in enumerate(results) if r is None]
        if not todo:
            return [r for r in results if r is not None]
        _examine_in_worker(targets, todo, results, float(timeout_s))
        if all(results[i] is None for i in todo):
            raise PluginError("the doctor's worker process ended without examining a plugin")


@dataclass
class _Progress:
    """What the worker has said about the plugin it is examining."""

    kind: str
    name: str
    info: dict[str, Any] | None = None
    checks: list[CheckResult] = field(default_factory=list)
    current: str = "load"  # the check running now ("load": importing the plugin)

    def entry(self, **fields: Any) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "kind": self.kind}
        if self.info is not None:
            if ":" in self.name:  # given by path: show the name it is registered (known) as
                out["name"] = self.info["name"]
            out.update({k: v for k, v in self.info.items() if k not in ("name", "kind")})
        out.update(fields)
        return out

    def finished(self, cut_short: str | None = None) -> dict[str, Any]:
        """The result from the checks reported; ``cut_short``: why the current check never
        finished (then it fails with that message)."""
        failed = [c for c in self.checks if not c.passed and c.expected_failure is None]
        if cut_short is not None:
            failed.append(CheckResult(self.current, False, cut_short))
        if self.current == "load" and cut_short is not None:
            return self.entry(status="FAIL", checks_run=0, failed_checks=["load"],
                              failed_check="load", message=cut_short)
        return self.entry(
            status="FAIL" if failed else "PASS",
            checks_run=len(self.checks) + (cut_short is not None),
            expected_failures={c.name: c.expected_failure for c in self.checks
                               if c.expected_failure is not None},
            failed_checks=[c.name for c in failed],
            failed_check=failed[0].name if failed else None,
            message=failed[0].message if failed else None,
        )


def _examine_in_worker(targets: list[Target], todo: list[int],
                       results: list[dict[str, Any] | None], timeout_s: float) -> None:
    """Examine ``todo`` (indices into ``targets``) in one worker until it finishes, or until
    a plugin stops or ends it (that plugin's result says so; the rest stay None)."""
    ctx = multiprocessing.get_context("spawn")  # no state (torch threads, locks) inherited
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(sender, [targets[i] for i in todo]),
                       name="t2fpv-bench plugins doctor", daemon=True)
    proc.start()
    sender.close()
    index: int | None = None  # the target being examined
    state: _Progress | None = None
    limit = STARTUP_TIMEOUT_S
    try:
        while True:
            if not receiver.poll(limit):
                if state is None or index is None:
                    raise PluginError(f"the doctor's worker process did not start within "
                                      f"{limit:g} s")
                what = "importing the plugin" if state.current == "load" else "the check"
                results[index] = state.finished(
                    f"{what} did not finish within {timeout_s:g} s (stopped; --timeout "
                    "sets the limit)")
                return
            try:
                message = receiver.recv()
            except EOFError:  # the worker is gone: a plugin ended the process
                proc.join(5)
                if state is not None and index is not None:
                    during = "while it was imported" if state.current == "load" else \
                        "during this check"
                    results[index] = state.finished(
                        f"the plugin ended the process (exit code {proc.exitcode}) {during}")
                return
            limit = timeout_s
            tag = message[0]
            if tag == "plugin":
                index = todo[message[1]]
                state = _Progress(*targets[index][:2])
            elif state is None or index is None:  # "ready", "end"
                if tag == "end":
                    return
            elif tag == "load_failed":
                results[index] = state.entry(status="FAIL", checks_run=0,
                                             failed_checks=["load"], failed_check="load",
                                             message=message[1])
                state = None
            elif tag == "info":
                state.info = message[1]
                state.current = "checks"
            elif tag == "check":
                name, result = message[1], message[2]
                if result is None:
                    state.current = name
                else:
                    state.checks.append(result)
            elif tag == "stopped":
                results[index] = state.entry(status="FAIL", checks_run=0,
                                             failed_checks=["checks"], failed_check="checks",
                                             message=f"the plugin stopped the checks: "
                                                     f"{message[1]}")
                state = None
            elif tag == "finished":
                results[index] = state.finished()
                state = None
    finally:
        receiver.close()
        if proc.is_alive():
            proc.kill()
        proc.join()


def _worker(conn: Any, targets: list[Target]) -> None:
    """The worker process: load and check each target, saying what it does on ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the doctor's: it ends the worker
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # plugin output: never into the report
    sys.stdout = sys.stderr
    conn.send(("ready",))
    for i, (kind, name, by_spec) in enumerate(targets):
        conn.send(("plugin", i))
        try:
            specs = registry.discover(kind)[0] if by_spec else {}
            cls = specs[name].load() if name in specs else registry.load_plugin(kind, name)
        except PluginError as exc:
            conn.send(("load_failed", str(exc)))
            continue
        conn.send(("info", registry.describe_plugin(cls)))
        try:
            run_checks(cls, kind, name, on_check=lambda n, r: conn.send(("check", n, r)))
        except BaseException as exc:  # noqa: BLE001 - plugin code (sys.exit included)
            conn.send(("stopped", registry.describe_failure(exc)))
            continue
        conn.send(("finished",))
    conn.send(("end",))
    conn.close()
