"""Learning curves of runs: per epoch the train loss, the validation score and the learning
rate, against optimiser steps, read from run directories and drawn into one PNG.

A finished fold's curve comes from ``folds/<fold>.json`` (its ``training.epochs``); a fold still
training (or stopped) has its curve so far in ``checkpoints/<fold>.pt``.  Records written before
the epoch log held ``lr`` and ``steps`` get them from the recorded training settings.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import read_json
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.tables import Table
from t2fpv_bench.training.loop import StageSettings


class CurvesError(BenchError):
    """A directory holds no run, or no fold of it has trained an epoch."""


def _settings(training: dict[str, Any]) -> StageSettings:
    keep = {k: training[k] for k in StageSettings.__dataclass_fields__ if k in training}
    keep["lr_schedule"] = tuple(tuple(s) for s in keep.get("lr_schedule", ()))
    return StageSettings(**keep)


def _points(log: list[dict[str, Any]], training: dict[str, Any]) -> list[dict[str, Any]]:
    settings = _settings(training)
    steps, out = 0, []
    for entry in log:
        steps = int(entry.get("steps", steps + int(entry["batches"])))
        lr = entry.get("lr", settings.lr * settings.lr_factor(int(entry["epoch"])))
        out.append({"epoch": int(entry["epoch"]), "steps": steps,
                    "train_loss": float(entry["train_loss"]),
                    "val_score": float(entry["val_score"]), "lr": float(lr)})
    return out


def read_curves(run_dir: str | Path) -> list[dict[str, Any]]:
    """The learning curve of every fold of ``run_dir`` that trained at least one epoch:
    ``{run, fold, profile, finished, best_epoch, test_min_ade, selection, points}``, where
    ``points`` lists ``{epoch, steps, train_loss, val_score, lr}``."""
    run_dir = Path(run_dir)
    ident = run_dir / "run.json"
    if not ident.is_file():
        raise CurvesError(f"{run_dir}: no run.json; expected a run directory")
    meta = read_json(ident)
    training = meta.get("training", {})
    curves = []
    for fold in FOLDS:
        done, ck = run_dir / "folds" / f"{fold}.json", run_dir / "checkpoints" / f"{fold}.pt"
        if done.is_file():
            rec = read_json(done)
            log, finished = rec.get("training", {}).get("epochs", []), True
            best, test = rec.get("best_epoch"), rec.get("test", {}).get("min_ade")
        elif ck.is_file():
            from t2fpv_bench.training.checkpoint import load_checkpoint

            state = load_checkpoint(ck)
            log, finished, best, test = list(state["epoch_log"]), False, state["best_epoch"], None
        else:
            continue
        if log:
            curves.append({"run": run_dir.name, "fold": fold,
                           "profile": meta.get("profile", {}).get("name"),
                           "finished": finished, "best_epoch": best, "test_min_ade": test,
                           "selection": training.get("selection", "val_min_ade"),
                           "points": _points(log, training)})
    return curves


def collect_curves(run_dirs: Sequence[str | Path]) -> list[dict[str, Any]]:
    """:func:`read_curves` of every directory, in order; refuses an empty result."""
    curves = [c for d in run_dirs for c in read_curves(d)]
    if not curves:
        raise CurvesError(f"no trained epoch in {', '.join(map(str, run_dirs))}")
    return curves


def curves_table(curves: list[dict[str, Any]]) -> Table:
    """One row per curve: its last epoch, steps, best epoch and score, and test minADE."""
    rows = []
    for c in curves:
        last = c["points"][-1]
        best = min(c["points"], key=lambda p: p["val_score"])
        rows.append([c["run"], c["fold"], last["epoch"], last["steps"],
                     c["best_epoch"], best["val_score"], c["test_min_ade"]])
    return Table(["run", "fold", "epochs", "steps", "best epoch", "best val", "test minADE"],
                 rows, title="learning curves")


def curves_png(curves: list[dict[str, Any]], title: str = "learning curves") -> bytes:
    """The curves as one PNG: train loss, validation score and learning rate (rows) against
    optimiser steps, one line per (run, fold); deterministic bytes for the same curves."""
    # the reports' matplotlib set-up (Agg, fonts, no timestamps), so the bytes are the same
    from t2fpv_bench.reports.figures import _plt, plain, to_png

    fig, axes = _plt().subplots(3, 1, sharex=True, figsize=(7.0, 7.5))
    for c in curves:
        xs = [p["steps"] for p in c["points"]]
        label = plain(f"{c['run']} {c['fold']}" + ("" if c["finished"] else " (unfinished)"))
        for ax, key in zip(axes, ("train_loss", "val_score", "lr"), strict=True):
            ax.plot(xs, [p[key] for p in c["points"]], lw=1.2, label=label)
    axes[0].set_ylabel("train loss")
    axes[0].set_yscale("log")
    axes[1].set_ylabel("validation score\n(minADE or loss, m)")
    axes[2].set_ylabel("learning rate")
    axes[2].set_xlabel("optimiser steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, frameon=False)
    fig.suptitle(plain(title), fontsize=9)
    return to_png(fig)
