"""The build plan: which windows of which distinct raw content every fold and split needs.

Every split file is read once; distinct contents are keyed by their parsed values (and the step
time of their scene), windowed once; train and val keep the location-balanced subsample
(:mod:`.balance`), test keeps every window; every split marks the evenly spaced windows its
tracker metrics are scored on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from t2fpv_bench.dataset import balance
from t2fpv_bench.dataset.windows import ego_windows
from t2fpv_bench.raw import FOLDS, SPLITS, RawTrajectories, read_split_file, split_files


@dataclass
class Content:
    """A distinct raw content: its table, its ego windows, which of them the build needs."""

    traj: RawTrajectories
    windows: np.ndarray  # every ego window, canonical order
    needed: np.ndarray  # bool [len(windows)]
    eval_sig: np.ndarray  # int64 [len(windows)]: bit i set = split plan i scores the tracker
    fold_needed: dict[str, np.ndarray]  # per fold using the content: bool [len(windows)]


@dataclass
class SplitPlan:
    fold: str
    split: str
    names: list[str]  # raw file names, natural order
    contents: list[str]  # sha256 per file
    rows: list[np.ndarray]  # per file: selected rows of the content's windows
    eval_windows: int  # how many of its scenes the tracker is scored on (sim)


def _select_windows(fold: str, split: str, names: list[str],
                    files: list[Content]) -> list[np.ndarray]:
    """Return, per file of a split, the rows of its ego windows the split keeps (test: all;
    train/val: the location-balanced subsample of whole windows), and mark them needed (by the
    fold too)."""
    w_loc: list[str] = []
    w_agents, w_file, w_start = [], [], []
    for i, (name, c) in enumerate(zip(names, files, strict=True)):
        starts, n_ego = np.unique(c.windows[:, 1], return_counts=True)
        w_loc += [balance.location_of(name)] * len(starts)
        w_agents.append(n_ego)
        w_file.append(np.full(len(starts), i))
        w_start.append(starts)
    file_of = np.concatenate(w_file)
    start_of = np.concatenate(w_start)
    if split == "test":
        keep = np.arange(len(file_of))
    else:
        keep = balance.balanced_windows(np.array(w_loc), np.concatenate(w_agents))
    rows = []
    for i, c in enumerate(files):
        sel = np.nonzero(np.isin(c.windows[:, 1], start_of[keep[file_of[keep] == i]]))[0]
        c.needed[sel] = True
        c.fold_needed.setdefault(fold, np.zeros(len(c.windows), bool))[sel] = True
        rows.append(sel)
    return rows


def evenly_spaced(lengths: list[int], n: int) -> list[np.ndarray]:
    """``n`` items evenly spaced over the concatenation of parts of ``lengths`` (all when
    fewer; none when ``n`` <= 0), as int64 indices local to each part (one array per part)."""
    total = int(sum(lengths))
    if not total or n <= 0:
        return [np.zeros(0, np.int64) for _ in lengths]
    pick = np.unique(np.linspace(0, total - 1, min(total, n)).round().astype(np.int64))
    bounds = np.cumsum([0, *lengths])
    return [pick[(pick >= lo) & (pick < hi)] - lo
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]


def _mark_evaluated(rows: list[np.ndarray], files: list[Content], eval_windows: int,
                    plan_index: int) -> int:
    """Mark the split's tracker-evaluation subsample: ``eval_windows`` scenes evenly spaced over
    its canonical scene order (all when fewer); return how many."""
    picks = evenly_spaced([len(r) for r in rows], eval_windows)
    for c, r, local in zip(files, rows, picks, strict=True):
        c.eval_sig[r[local]] |= np.int64(1) << plan_index
    return int(sum(len(p) for p in picks))


def plan_splits(raw_dir: Path, eval_windows: int
          ) -> tuple[dict[str, Content], list[SplitPlan], dict[str, str], dict[str, str]]:
    """Read every split file; distinct contents are keyed by the values sha256 (formatting of
    the files does not matter) and the step time of the file's scene.  Returns the contents,
    the split plans and the byte and values sha256 of every file."""
    from t2fpv_bench.perception.identity import values_sha256
    from t2fpv_bench.perception.params import STEP_SECONDS, step_seconds

    contents: dict[str, Content] = {}
    plans: list[SplitPlan] = []
    raw_hashes: dict[str, str] = {}
    raw_values: dict[str, str] = {}
    for fold in FOLDS:
        for split in SPLITS:
            names: list[str] = []
            shas: list[str] = []
            for path in split_files(raw_dir, fold, split):
                name = path.relative_to(raw_dir).as_posix()
                traj = read_split_file(path, name)
                values = values_sha256(traj)
                # the step time is part of a content: the same values under an eth and a
                # non-eth name are tracked with different time steps
                dt = step_seconds(name)
                key = values if dt == STEP_SECONDS else f"{values}@{dt:.6f}s"
                if key not in contents:
                    w = ego_windows(traj)
                    contents[key] = Content(
                        traj, w, np.zeros(len(w), bool), np.zeros(len(w), np.int64), {})
                names.append(name)
                shas.append(key)
                raw_hashes[name] = traj.sha256
                raw_values[name] = values
            rows = _select_windows(fold, split, names, [contents[sha] for sha in shas])
            picked = _mark_evaluated(rows, [contents[sha] for sha in shas], eval_windows,
                                     len(plans))
            plans.append(SplitPlan(fold, split, names, shas, rows, picked))
    return contents, plans, raw_hashes, raw_values
