"""Learning curves of runs: per epoch the train loss, the validation score and the learning
rate, against optimiser steps, read from run directories and drawn into one PNG.

A finished fold's curve comes from ``folds/<fold>.json`` (its ``training.epochs``), or from a
run's result record (as committed to ``submissions/``); a fold still training (or stopped) has
its curve so far in ``checkpoints/<fold>.pt``.  Records written before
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


def _curve(name: str, fold: str, profile: Any, training: dict[str, Any],
           log: list[dict[str, Any]], finished: bool, best: Any, test: Any) -> dict[str, Any]:
    return {"run": name, "fold": fold, "profile": profile, "finished": finished,
            "best_epoch": best, "test_min_ade": test,
            "selection": training.get("selection", "val_min_ade"),
            "points": _points(log, training)}


def read_curves(run_dir: str | Path) -> list[dict[str, Any]]:
    """The learning curve of every fold of ``run_dir`` that trained at least one epoch:
    ``{run, fold, profile, finished, best_epoch, test_min_ade, selection, points}``, where
    ``points`` lists ``{epoch, steps, train_loss, val_score, lr}``.  ``run_dir`` may also be a
    run's result record (``result.json``, or its copy in ``submissions/``): its finished folds,
    under the record's run name."""
    run_dir = Path(run_dir)
    if run_dir.is_file():
        return _record_curves(run_dir)
    ident = run_dir / "run.json"
    if not ident.is_file():
        raise CurvesError(f"{run_dir}: no run.json; expected a run directory or a result "
                          "record")
    meta = read_json(ident)
    training = meta.get("training", {})
    profile = meta.get("profile", {}).get("name")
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
            curves.append(_curve(run_dir.name, fold, profile, training, log, finished, best,
                                 test))
    return curves


def _record_curves(path: Path) -> list[dict[str, Any]]:
    rec = read_json(path)
    folds = rec.get("folds") if isinstance(rec, dict) else None
    if not isinstance(folds, dict) or not isinstance(rec.get("training"), dict):
        raise CurvesError(f"{path}: not a run's result record (no folds and training); "
                          "expected a run directory or a result record")
    name = str(rec.get("run") or path.stem)
    profile = (rec.get("profile") or {}).get("name")
    curves = []
    for fold in FOLDS:
        f = folds.get(fold)
        log = ((f or {}).get("training") or {}).get("epochs") or []
        if log:
            curves.append(_curve(name, fold, profile, rec["training"], log, True,
                                 f.get("best_epoch"), (f.get("test") or {}).get("min_ade")))
    return curves


def collect_curves(run_dirs: Sequence[str | Path]) -> list[dict[str, Any]]:
    """:func:`read_curves` of every directory, in order; refuses an empty result."""
    curves = [c for d in run_dirs for c in read_curves(d)]
    if not curves:
        raise CurvesError(f"no trained epoch in {', '.join(map(str, run_dirs))}")
    return curves


def curves_table(curves: list[dict[str, Any]], reference: str | None = None) -> Table:
    """One row per curve: its last epoch, steps, best epoch and score, and test minADE.

    With ``reference`` (a run directory's name among the curves), every other curve of a fold
    the reference has also gets its share of the reference's optimiser steps, its test minADE
    relative to the reference's, and whether it meets the budget rule (at most
    :data:`~t2fpv_bench.training.profiles.BUDGET_MAX_STEP_SHARE` of the steps, at most
    :data:`~t2fpv_bench.training.profiles.BUDGET_MAX_EXCESS` above the test minADE); both
    runs must have finished that fold."""
    from t2fpv_bench.training.profiles import BUDGET_MAX_EXCESS, BUDGET_MAX_STEP_SHARE

    refs = {c["fold"]: c for c in curves if c["run"] == reference}
    if reference is not None and not refs:
        raise CurvesError(f"--reference {reference}: not among the runs given "
                          f"({', '.join(sorted({c['run'] for c in curves}))}); expected the "
                          "name of one of the run directories")
    columns = ["run", "fold", "epochs", "steps", "best epoch", "best val", "test minADE"]
    if reference is not None:
        columns += ["steps share", "test vs reference", "meets rule"]
    rows = []
    for c in curves:
        last = c["points"][-1]
        best = min(c["points"], key=lambda p: p["val_score"])
        row = [c["run"], c["fold"], last["epoch"], last["steps"],
               c["best_epoch"], best["val_score"], c["test_min_ade"]]
        if reference is not None:
            ref = refs.get(c["fold"])
            if c["run"] == reference or ref is None:
                row += ["-", "-", "-"]
            else:
                share = last["steps"] / ref["points"][-1]["steps"]
                ratio = (None if c["test_min_ade"] is None or ref["test_min_ade"] is None
                         or not ref["finished"] else c["test_min_ade"] / ref["test_min_ade"] - 1)
                # as products, so that a bound met exactly is met in floating point too
                meets = "-" if ratio is None else (
                    "yes" if (last["steps"] <= BUDGET_MAX_STEP_SHARE * ref["points"][-1]["steps"]
                              and c["test_min_ade"]
                              <= ref["test_min_ade"] * (1 + BUDGET_MAX_EXCESS)) else "no")
                row += [f"{share:.1%}", "-" if ratio is None else f"{ratio:+.1%}", meets]
        rows.append(row)
    title = "learning curves"
    if reference is not None:
        title += (f" (rule against {reference}: at most {BUDGET_MAX_STEP_SHARE:.0%} of its "
                  f"steps, test minADE at most {BUDGET_MAX_EXCESS:.0%} above)")
    return Table(columns, rows, title=title)


def loss_scale(curves: list[dict[str, Any]]) -> str:
    """The train-loss axis of :func:`curves_png`: ``log``, or ``symlog`` when a loss reaches 0
    or below (VRNN's and A-VRNN's negative log-likelihood), which a log axis would drop."""
    return "symlog" if any(p["train_loss"] <= 0 for c in curves for p in c["points"]) else "log"


def curves_png(curves: list[dict[str, Any]], title: str = "learning curves") -> bytes:
    """The curves as one PNG: train loss, validation score and learning rate (rows) against
    optimiser steps, one line per (run, fold); deterministic bytes for the same curves."""
    # the reports' matplotlib set-up (Agg, fonts, no timestamps), so the bytes are the same
    from t2fpv_bench.reports.figures import plain, pyplot, to_png

    fig, axes = pyplot().subplots(3, 1, sharex=True, figsize=(7.0, 7.5))
    for c in curves:
        xs = [p["steps"] for p in c["points"]]
        label = plain(f"{c['run']} {c['fold']}" + ("" if c["finished"] else " (unfinished)"))
        for ax, key in zip(axes, ("train_loss", "val_score", "lr"), strict=True):
            ax.plot(xs, [p[key] for p in c["points"]], lw=1.2, label=label)
    scale = loss_scale(curves)
    axes[0].set_ylabel("train loss" + (" (symlog)" if scale == "symlog" else ""))
    if scale == "symlog":
        axes[0].set_yscale("symlog", linthresh=1.0)
    else:
        axes[0].set_yscale("log")
    axes[1].set_ylabel("validation score\n(minADE or loss, m)")
    axes[2].set_ylabel("learning rate")
    axes[2].set_xlabel("optimiser steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, frameon=False)
    fig.suptitle(plain(title), fontsize=9)
    return to_png(fig)
