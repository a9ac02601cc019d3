"""Run records and predictions files made directly on the tiny dataset (no training), with
errors the tests control: prediction sample 0 is the GT future plus a per-agent offset of
``err`` metres (other samples further off), so per-agent minADE is known; and leaderboard
entry views of the paper's cells with hand-set numbers (no file at all).  Holds no tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.metrics import history_error, min_ade_fde, missing_fraction, summarize
from t2fpv_bench.predictions import write_predictions
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.reports.paper import PAPER_TABLE_III
from t2fpv_bench.reports.submissions import Entry
from t2fpv_bench.runs.record import FoldRecord, RunRecord, write_record
from t2fpv_bench.training.profiles import PROFILES

BUILTIN = {"linear": "t2fpv_bench.imputers.linear:LinearImputer",
           "smooth": "t2fpv_bench.imputers.smooth:SmoothImputer",
           "vrnn": "t2fpv_bench.predictors.vrnn:VRNNPredictor",
           "sgnet": "t2fpv_bench.predictors.sgnet:SGNetPredictor",
           "cofe": "t2fpv_bench.correctors.cofe:CoFE"}


def plugin(name: str, kind: str, distribution: str = "t2fpv-bench") -> dict[str, Any]:
    return {"name": name, "kind": kind, "version": "1", "api_version": 1,
            "distribution": distribution, "origin": BUILTIN.get(name, f"x:{name}")}


def make_predictions(split: Any, err: np.ndarray, seed: int) -> np.ndarray:
    """[A, 20, 12, 2]: sample 0 is the GT future shifted by ``err`` [A] metres along x; the
    others 1 to 3 m further off (so the minimum over K is sample 0)."""
    gt = np.asarray(split.arrays["gt_fut"], np.float64)
    rng = np.random.default_rng(seed)
    pred = np.repeat(gt[:, None], 20, axis=1)
    pred[:, :, :, 0] += err[:, None, None]
    extra = rng.uniform(1.0, 3.0, size=(gt.shape[0], 19, 1, 1))
    pred[:, 1:, :, 1] += extra[..., 0]
    return pred.astype(np.float32)


def make_run(root: Path, ds_path: Path, imputer: str = "linear", predictor: str = "vrnn",
             corrector: str | None = None, seed: int = 1, folds: tuple[str, ...] = ("eth",),
             base: float = 1.0, profile: str = "quick", predictor_name: str | None = None,
             predictor_distribution: str = "t2fpv-bench", lr: float = 1e-5,
             corrector_options: dict[str, Any] | None = None) -> Path:
    """Write a complete run directory; per-agent error ``base`` (+0.2 on detections, -0.3
    with a corrector, + a seeded jitter of up to 0.05) on every agent.  The record carries the
    runner's definition of ``profile``, the training setting ``lr`` (another lr: another
    directory name) and the ``corrector_options`` (in the directory name too)."""
    ds = Dataset.open(ds_path)
    name = f"{imputer}-{corrector or 'none'}-{predictor_name or predictor}-{profile}-seed{seed}"
    if lr != 1e-5:
        name += f"-lr{lr:g}"
    for k, v in sorted((corrector_options or {}).items()):
        name += f"-{k}-{v}"
    run_dir = root / name
    results: dict[str, FoldRecord] = {}
    for fold in folds:
        split = ds.split(fold, "test")
        a = split.arrays
        rng = np.random.default_rng([seed, len(fold), int(corrector is not None)])
        err = base + 0.2 * (~a["is_ego"]) - (0.3 if corrector else 0.0) + rng.uniform(
            0, 0.05, split.num_agents)
        pred = make_predictions(split, err, seed)
        rel = Path("predictions") / f"{fold}.npz"
        write_predictions(run_dir / rel, split.agent_keys(), pred,
                          metadata={"fold": fold, "dataset_hash": ds.content_hash})
        ade, fde = min_ade_fde(pred, a["gt_fut"])
        test = summarize(ade, fde, a["is_ego"], missing_fraction(a["valid"]))
        hist = np.nan_to_num(a["obs"]) * 0 + a["gt_hist"] + 0.1
        h = history_error(hist, a["gt_hist"], a["valid"])
        results[fold] = FoldRecord(
            fold=fold, test=test, history_error={"imputed": h, "final": h},
            num_agents=split.num_agents, num_scenes=split.num_scenes, best_epoch=1,
            training={"trained": True}, imputer_stage=None, train_time_s=1.5,
            test_time_s=0.5, predictions=rel.as_posix(),
            predictions_sha256=sha256_file(run_dir / rel))
    record = RunRecord(
        run=name, status="running",
        plugins={"imputer": plugin(imputer, "imputer"),
                 "corrector": plugin(corrector, "corrector") if corrector else None,
                 "predictor": plugin(predictor_name or predictor, "predictor",
                                     predictor_distribution)},
        plugin_config={"imputer": {}, "corrector": {} if corrector else None, "predictor": {}},
        profile=PROFILES[profile].to_dict() if profile in PROFILES else {"name": profile,
                                                                          "epochs": 2},
        training={"epochs": 2, "lr": lr, "k": 20},
        seed=seed, dataset={"content_hash": ds.content_hash, "source": ds.source,
                            "builder_version": ds.builder_version},
        code={"package_version": "0.1.0", "git_commit": "abc123", "git_dirty": False},
        environment={"python": "3.11", "torch": "2", "numpy": "2", "device": "cpu",
                     "threads": 1}, folds_requested=list(folds),
        plugin_options={"imputer": {}, "corrector": dict(corrector_options or {}),
                        "predictor": {}})
    record.set_folds(results, "complete")
    write_record(record, run_dir / "result.json")
    return run_dir


def cell_entry(pred: str, imp: str, cofe: bool, ade: float | dict[str, float],
               fde: float | None = None, seed: int = 1, profile: str = "paper",
               folds: tuple[str, ...] = FOLDS, options: dict | None = None,
               lr: str = "") -> Entry:
    """The leaderboard's view of a run entry of one cell (``predictor``, ``imputer``, with or
    without the built-in CoFE and its ``options``) with hand-set numbers: minADE ``ade`` on
    every fold (or per fold), minFDE ``fde`` (default twice the minADE); ``lr`` another
    training setting (another method)."""
    per = ade if isinstance(ade, dict) else dict.fromkeys(folds, ade)
    tag = f"{profile}-{pred}-{imp}-{cofe}-{sorted((options or {}).items())}-{lr}"
    return Entry(
        name=f"{imp}{' + cofe' if cofe else ''} + {pred}", kind="run",
        path=Path(f"{tag}-{seed}.json"), method=f"run:{tag}", seed=seed, profile=profile,
        dataset_hash="a" * 64, dataset_source="sim",
        folds={f: {"min_ade": per[f], "min_fde": 2 * per[f] if fde is None else fde}
               for f in folds},
        plugins={"imputer": plugin(imp, "imputer"),
                 "corrector": plugin("cofe", "corrector") if cofe else None,
                 "predictor": plugin(pred, "predictor")},
        plugin_options={"imputer": {}, "corrector": dict(options or {}), "predictor": {}},
        predictions_sha256={"all": f"{tag}-{seed}"}, builder_version=4,
        settings={"training.lr": lr} if lr else {})


def paper_like_entries(shift: float = 0.1, skip: tuple[str, ...] = (),
                       **kw: Any) -> list[Entry]:
    """One :func:`cell_entry` per Table III cell (but the predictors in ``skip``), at the
    paper's numbers plus ``shift``."""
    return [cell_entry(p, i, c, v[0] + shift, v[1] + shift, **kw)
            for (p, i, c), v in PAPER_TABLE_III.items() if p not in skip]
