"""Whose run directory it is: ``run.json`` holds the identity (plugins, configs, profile,
training settings, seed, device, dataset) and the fingerprint of the run working there."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from t2fpv_bench.jsonio import read_json, write_json_atomic
from t2fpv_bench.runs.config import RunError

IDENTITY_NAME = "run.json"
#: What a run writes besides ``run.json`` before its first fold is finished (removed when a run
#: with other settings takes over a directory whose run did no lasting work).
_UNFINISHED = ("result.json", "checkpoints", "histories", "predictions")
#: At most this many differing settings are named in the refusal.
_MAX_NAMED = 4


def claim_run_dir(run_dir: Path, identity: dict[str, Any], fingerprint: str) -> None:
    """Make ``run_dir`` the directory of the run ``identity`` describes (its ``fingerprint``).

    A directory without ``run.json``, or whose ``run.json`` carries this fingerprint, is taken
    as is.  One holding another run is taken over only when that run left nothing worth
    keeping: no finished fold, and either it failed (``result.json`` status ``failed``) or it
    never checkpointed; its unfinished files are then removed.  Otherwise :class:`RunError`
    names the differing settings (``device: 'cuda' there, 'cpu' now``)."""
    path = Path(run_dir) / IDENTITY_NAME
    if path.exists():
        try:
            old = read_json(path)
        except (OSError, ValueError) as exc:
            raise RunError(f"{path}: unreadable ({exc}); remove that directory or pass "
                           "another --out") from None
        if isinstance(old, dict) and old.get("fingerprint") == fingerprint:
            return
        if not _holds_work(Path(run_dir)):
            for name in _UNFINISHED:
                target = Path(run_dir) / name
                if target.is_dir() and not target.is_symlink():
                    shutil.rmtree(target)
                else:
                    target.unlink(missing_ok=True)
        else:
            old = old if isinstance(old, dict) else {}
            diffs = setting_differences({k: v for k, v in old.items() if k != "fingerprint"},
                                        identity)
            named = "; ".join(diffs[:_MAX_NAMED]) or "its fingerprint"
            more = f" (+{len(diffs) - _MAX_NAMED} more)" if len(diffs) > _MAX_NAMED else ""
            raise RunError(f"{run_dir} holds a run with different settings ({named}{more}); "
                           "pass another --out or remove that directory")
    write_json_atomic({"fingerprint": fingerprint, **identity}, path)


def setting_differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """``"<dotted key>: <old> there, <new> now"`` for every leaf where ``old`` and ``new``
    differ (dicts compared key by key, in ``new``'s key order, then keys only ``old`` has)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in [*new, *(k for k in old if k not in new)]:
            where = f"{prefix}.{key}" if prefix else str(key)
            out.extend(setting_differences(old.get(key), new.get(key), where))
        return out
    if old == new:
        return []
    return [f"{prefix or '(top level)'}: {old!r} there, {new!r} now"]


def _holds_work(run_dir: Path) -> bool:
    """True when ``run_dir``'s run left something a rerun of it would use: a finished fold, or
    checkpoints of a run that did not fail (interrupted: it resumes from them)."""
    if any((run_dir / "folds").glob("*.json")):
        return True
    if not any((run_dir / "checkpoints").glob("*")):
        return False
    try:
        status = read_json(run_dir / "result.json").get("status")
    except (OSError, ValueError, AttributeError):
        status = None
    return status != "failed"
