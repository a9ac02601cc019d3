"""The card of the TEST splits alone, without writing a dataset (for calibration and ablation).

:func:`test_split_cards` perceives and assembles every window of the test files of the given
folds exactly as :func:`~t2fpv_bench.dataset.build.build_dataset` does (the same windows, the
same perception keys, so the same rows), and returns per fold the Table IV statistics
(:func:`~t2fpv_bench.card.split_card.split_card`) and the error diagnostics
(:func:`~t2fpv_bench.card.diagnostics.split_diagnostics`).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.card.diagnostics import split_diagnostics
from t2fpv_bench.card.kalman_fit import describe_noise
from t2fpv_bench.card.split_card import split_card
from t2fpv_bench.card.table2 import (
    COUNT_FIELDS,
    TRACK_SCORE_GRID,
    amota_amotp,
    summarize_detections,
)
from t2fpv_bench.card.tracking_eval import (
    EVAL_WINDOWS,
    amota_group_counts,
    group_counts,
    group_detection_records,
    summarize_counts,
)
from t2fpv_bench.dataset.assemble import Scenes, assemble_bev, assemble_sim, concat_scenes
from t2fpv_bench.dataset.format import LADDER
from t2fpv_bench.dataset.ladder import PERCEIVED_RUNGS, assemble_rung
from t2fpv_bench.dataset.windows import ego_windows
from t2fpv_bench.raw import FOLDS, RawTrajectories, read_split_file, split_files

#: Windows per work unit.
_UNIT = 1024


def _unit(job: tuple[RawTrajectories, np.ndarray, Any, int, str, Any]) -> Scenes:
    traj, windows, params, seed, source, noise = job
    if source == "bev":
        from t2fpv_bench.perception import scene_headings

        return assemble_bev(traj, windows, scene_headings(traj, params))
    from t2fpv_bench.perception import perceive_windows

    if source in PERCEIVED_RUNGS:
        from t2fpv_bench.perception import observe_windows, scene_headings

        dets = observe_windows(traj, windows, params, seed)
        return assemble_rung(source, traj, windows, dets, scene_headings(traj, params))
    return assemble_sim(traj, windows, perceive_windows(traj, windows, params, seed, noise))


def test_split_arrays(raw_dir: str | os.PathLike[str], fold: str, params: Any, seed: int = 0,
                      workers: int = 1, source: str = "sim", noise: Any = None
                      ) -> tuple[dict[str, np.ndarray], list[RawTrajectories], np.ndarray]:
    """Return the arrays of one fold's test split (the dataset format's names, without
    ``raw_files``' dtype checks), the raw tables of its files and the rows' ``own_points``
    (:class:`~t2fpv_bench.dataset.assemble.Scenes`); ``noise`` is the fold's
    Kalman noise (:func:`~t2fpv_bench.card.kalman_fit.read_fold_noise`; None: the fixed
    noise of ``params``)."""
    raw_dir = Path(raw_dir)
    trajs, jobs, file_of = [], [], []
    for i, path in enumerate(split_files(raw_dir, fold, "test")):
        traj = read_split_file(path, path.relative_to(raw_dir).as_posix())
        trajs.append(traj)
        w = ego_windows(traj)
        for lo in range(0, len(w), _UNIT):
            jobs.append((traj, w[lo:lo + _UNIT], params, int(seed), source, noise))
            file_of.append(i)
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            parts = list(pool.map(_unit, jobs))
    else:
        parts = [_unit(j) for j in jobs]
    sc = concat_scenes(parts)
    lengths = np.concatenate([np.diff(p.scene_start) for p in parts])
    file_index = np.repeat(np.concatenate([np.full(len(j[1]), f) for j, f in
                                           zip(jobs, file_of, strict=True)]), lengths)
    w_start = np.concatenate([j[0].frames[j[1][:, 1]] for j in jobs])
    w_ego = np.concatenate([j[0].ped_ids[j[1][:, 0]] for j in jobs])
    arrays = {"scene_start": sc.scene_start, "obs": sc.obs, "valid": sc.valid,
              "heading": sc.heading, "gt_hist": sc.gt_hist, "gt_fut": sc.gt_fut,
              "is_ego": sc.is_ego, "file_index": file_index.astype(np.int32),
              "raw_files": np.array([t.name for t in trajs], dtype=str),
              "window_start": np.repeat(w_start, lengths).astype(np.int64),
              "ego_id": np.repeat(w_ego, lengths).astype(np.int64),
              "agent_id": sc.agent_id}
    return arrays, trajs, sc.own_points


def table2_stats(trajs: list[RawTrajectories], params: Any, seed: int = 0,
                 eval_windows: int = EVAL_WINDOWS, noise: Any = None) -> dict[str, Any]:
    """AP_2D, AP_BEV, AMOTA, AMOTP, MOTA, MOTP of a test split on the evenly spaced window
    subsample the builder scores (``eval_windows`` of its scenes in canonical order), tracked
    with the Kalman ``noise``."""
    from t2fpv_bench.dataset.plan import evenly_spaced
    from t2fpv_bench.perception import perceive_windows

    wins = [ego_windows(t) for t in trajs]
    picks = evenly_spaced([len(w) for w in wins], eval_windows)
    counts = np.zeros(len(COUNT_FIELDS))
    amota = np.zeros((len(TRACK_SCORE_GRID), len(COUNT_FIELDS)))
    records = []
    for t, w, local in zip(trajs, wins, picks, strict=True):
        if not len(local):
            continue
        sel = w[local]
        groups = [np.arange(lo, min(lo + 32, len(sel))) for lo in range(0, len(sel), 32)]
        perc = perceive_windows(t, sel, params, seed, noise)
        counts += group_counts(t, sel, perc, groups).sum(axis=0)
        amota += amota_group_counts(t, sel, perc, groups).sum(axis=0)
        records += group_detection_records(t, sel, groups, params, seed)
    out = summarize_counts(counts[None])
    out.update(summarize_detections(records))
    out["amota"], out["amotp"] = amota_amotp(amota)
    return out


def test_split_cards(raw_dir: str | os.PathLike[str], params: Any, seed: int = 0,
                     workers: int = 1, folds: tuple[str, ...] = FOLDS,
                     source: str = "sim", table2: bool = True) -> dict[str, dict[str, Any]]:
    """Return per fold the test split's card and diagnostics (see the module docstring), and
    with ``table2`` (``sim``) the Table II metrics of :func:`table2_stats`."""
    from t2fpv_bench.card.kalman_fit import read_fold_noise

    out = {}
    for fold in folds:
        noise, record = (read_fold_noise(raw_dir, fold, params, seed, workers)
                         if source == "sim" else (None, None))
        arrays, trajs, own = test_split_arrays(raw_dir, fold, params, seed, workers, source,
                                               noise)
        card = split_card(arrays)
        card.update(split_diagnostics(arrays, trajs, own if source == "sim" else None))
        if table2 and source == "sim":
            card.update(table2_stats(trajs, params, seed, noise=noise))
        if record is not None:
            card["kalman_noise"] = record
        out[fold] = card
    return out


def _fmt(v: Any, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else \
        f"{v:.{digits}f}"


def _hi(v: Any) -> str:
    return "" if v is None else f"{v:g}"


def format_cards(cards: dict[str, dict[str, Any]]) -> str:
    """Return the cards as text lines, the paper's Tables II and IV in brackets."""
    from t2fpv_bench.card.split_card import PAPER_TABLE_II, PAPER_TABLE_IV

    lines = []
    for fold, c in cards.items():
        p, q = PAPER_TABLE_IV[fold], PAPER_TABLE_II[fold]
        lines.append(
            f"{fold:6s} dets {c['num_dets']} ({int(p['num_dets'])}) dets/ego "
            f"{_fmt(c['dets_per_ego'])} ({p['num_dets'] / p['num_ego']:.2f}) det_ade "
            f"{_fmt(c['det_hist_ade'])} ({p['det_hist_ade']}) fpv {_fmt(c['fpv_error_rate'])} "
            f"({p['fpv_error_rate']}) AP_2D {_fmt(c.get('ap_2d'), 1)} ({q['ap_2d']}) AP_BEV "
            f"{_fmt(c.get('ap_bev'), 1)} ({q['ap_bev']}) AMOTA {_fmt(c.get('amota'))} "
            f"({q['amota']}) AMOTP {_fmt(c.get('amotp'))} ({q['amotp']}) recall_2d "
            f"{_fmt(c.get('recall_2d'))} wrong_id {_fmt(c['wrong_identity_share'])} "
            f"(error share {_fmt(c['wrong_identity_error_share'])}) wrong_source "
            f"{_fmt(c.get('wrong_source_share'))} (error share "
            f"{_fmt(c.get('wrong_source_error_share'))}) loc_obs "
            f"{_fmt(c['loc_error_observed'])} loc_miss {_fmt(c['loc_error_missing'])}")
        if c.get("kalman_noise"):
            k = c["kalman_noise"]
            lines.append(f"       Kalman noise (train split): {describe_noise(k)} "
                         f"({k['detections']} detections)")
        lines.append("       radial/lateral by distance: " + "  ".join(
            f"[{b['lo']:g}-{_hi(b['hi'])} m n={b['points']} "
            f"r={_fmt(b['radial_signed'])} ({_fmt(b['radial_rel'], 3)}) "
            f"lat={_fmt(b['lateral_abs'])}]" for b in c["error_by_distance"]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m t2fpv_bench.card.testcard [--params JSON] [--folds a,b] [--seed N]
    [--source RUNG] [--out FILE]``: print (and save as JSON) the test-split cards."""
    import argparse
    import dataclasses
    import json
    import os as _os

    from t2fpv_bench.jsonio import jsonable
    from t2fpv_bench.perception.params import PerceptionParams
    from t2fpv_bench.raw import resolve_raw_dir

    ap = argparse.ArgumentParser(prog="python -m t2fpv_bench.card.testcard")
    ap.add_argument("--params", default="{}", help="JSON object of PerceptionParams overrides")
    ap.add_argument("--folds", default=",".join(FOLDS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--source", default="sim", choices=LADDER)
    ap.add_argument("--workers", type=int, default=min(2, _os.cpu_count() or 1))
    ap.add_argument("--out", default=None, help="JSON file to write the cards to")
    args = ap.parse_args(argv)
    params = dataclasses.replace(PerceptionParams(), **json.loads(args.params))
    cards = test_split_cards(resolve_raw_dir(None), params, args.seed, args.workers,
                             tuple(args.folds.split(",")), args.source)
    print(format_cards(cards))
    if args.out:
        Path(args.out).write_text(json.dumps(jsonable(cards), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
