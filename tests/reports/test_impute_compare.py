"""`impute-compare`'s statistics on impute directories written by hand (no dataset, no plugin):
the change from run A to run B in missing-point history error, paired over the same rows,
against A, per position, with intervals that resample the chosen clusters.

Each test names the bug it is there to catch; each was checked to fail with that bug planted."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from t2fpv_bench import cli
from t2fpv_bench.jsonio import content_sha256
from t2fpv_bench.metrics import POSITIONS, summarize_history
from t2fpv_bench.reports.impute_compare import (
    PARTS,
    CompareError,
    compare_imputations,
    comparison_tables,
)
from t2fpv_bench.runs.identity import claim_run_dir
from t2fpv_bench.runs.impute_dir import ERRORS_LAYOUT, ImputeDirError, write_fold

DATASET = "d" * 64


def rows(n_blocks: int = 40, per_block: int = 25, seed: int = 0) -> dict[str, np.ndarray]:
    """The id, position and cluster arrays of ``n_blocks`` blocks of ``per_block`` rows; every
    row has missing points before its first, between, and after its last observed point
    (in rotating patterns); the rows of a block are 5 pedestrians x 5 scenes of their own."""
    n = n_blocks * per_block
    patterns = np.array([[1, 0, 2, 0, 0, 3, 3, 3],
                         [1, 1, 0, 2, 2, 0, 0, 3],
                         [0, 0, 2, 0, 0, 0, 3, 3],
                         [1, 0, 0, 0, 2, 0, 0, 0]], dtype=np.int8)
    block = np.repeat(np.arange(n_blocks), per_block)
    within = np.tile(np.arange(per_block), n_blocks)
    return {"raw_file": np.array([f"eth/test/file{b % 3}.txt" for b in block]),
            "window_start": np.arange(n, dtype=np.int64) * 10,
            "ego_id": within % 5 + 1, "agent_id": np.arange(n, dtype=np.int64) + 100,
            "position": patterns[np.arange(n) % len(patterns)],
            "block": block, "pedestrian": block * 5 + within % 5,
            "scene": block * 5 + within // 5}


def with_errors(ids: dict[str, np.ndarray], final: np.ndarray,
                imputed: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """``ids`` with the per-point errors [D, 8] of the final history and of the imputed one
    (before a corrector; default: the same)."""
    return {**ids, "imputed": final if imputed is None else imputed, "final": final}


def make_dir(path: Path, folds: dict[str, dict[str, np.ndarray]], corrector: str | None = None,
             dataset: str = DATASET) -> Path:
    """An impute directory holding ``folds`` (fold -> errors arrays), as `impute --out`
    writes one."""
    identity = {"kind": "impute",
                "plugins": {"imputer": {"name": "linear"},
                            "corrector": None if corrector is None else {"name": corrector}},
                "plugin_options": {"imputer": {}, "corrector": {}},
                "profile": {"name": "paper"}, "seed": 1, "threads": 1,
                "dataset": {"content_hash": dataset, "source": "sim"}}
    fingerprint = content_sha256(identity)
    claim_run_dir(path, identity, fingerprint)
    for fold, arrays in folds.items():
        result = {"fold": fold, "num_det_rows": int(arrays["final"].shape[0]),
                  "imputed": summarize_history(arrays["imputed"], arrays["position"]),
                  "final": summarize_history(arrays["final"], arrays["position"])}
        write_fold(path, fold, result, arrays, fingerprint)
    return path


def block_level(ids: dict[str, np.ndarray], lo: float, hi: float, seed: int) -> np.ndarray:
    """Per-point errors [D, 8] that vary mostly between blocks (uniform in [lo, hi] per block),
    a little within."""
    rng = np.random.default_rng(seed)
    per_block = rng.uniform(lo, hi, int(ids["block"].max()) + 1)[ids["block"]]
    return per_block[:, None] + rng.uniform(0.0, 0.05, ids["position"].shape)


def compare(tmp_path: Path, a: dict[str, Any], b: dict[str, Any], **kw: Any) -> dict[str, Any]:
    return compare_imputations(make_dir(tmp_path / "A", a),
                               make_dir(tmp_path / "B", b, corrector="egofix"), **kw)


def test_the_two_runs_are_resampled_together(tmp_path: Path) -> None:
    # bug: unpaired resampling (each run's clusters drawn independently).  B is A minus 0.1 m
    # at every point, while A varies a lot between blocks: the paired change is -0.1 in
    # every draw, so its interval has no width; unpaired draws would give it the spread of
    # the block means (~0.3 m here)
    ids = rows()
    err_a = block_level(ids, 0.5, 2.0, seed=1)
    out = compare(tmp_path, {"eth": with_errors(ids, err_a)},
                  {"eth": with_errors(ids, err_a - 0.1)})
    for part in PARTS:
        change = out["folds"]["eth"]["parts"][part]["change"]
        assert change["mean"] == pytest.approx(-0.1)
        assert change["lo"] == pytest.approx(-0.1, abs=1e-9), part
        assert change["hi"] == pytest.approx(-0.1, abs=1e-9), part


def test_the_relative_change_is_against_run_a(tmp_path: Path) -> None:
    # bug: a relative change against the wrong baseline ((b - a) / b, or a / b - 1; in the
    # point estimate or in the draws), or the average's as the mean of the fold changes.
    # B = 0.8 A at every point of eth: -20 % exactly, in every draw (against B it would be
    # -25 %); B = 0.5 A on hotel, whose errors are three times eth's: the average's relative
    # change is that of the two fold averages, -42.5 %, not the mean of -20 % and -50 %
    ids = rows()
    eth = block_level(ids, 0.5, 1.5, seed=2)
    hotel = block_level(ids, 2.5, 3.5, seed=3)
    out = compare(tmp_path, {"eth": with_errors(ids, eth), "hotel": with_errors(ids, hotel)},
                  {"eth": with_errors(ids, 0.8 * eth), "hotel": with_errors(ids, 0.5 * hotel)})
    rel = out["folds"]["eth"]["parts"]["missing"]["relative"]
    assert rel["mean"] == pytest.approx(-0.2)
    assert rel["lo"] == pytest.approx(-0.2) and rel["hi"] == pytest.approx(-0.2)
    missing = ids["position"] > 0
    a_avg = (eth[missing].mean() + hotel[missing].mean()) / 2
    b_avg = (0.8 * eth[missing].mean() + 0.5 * hotel[missing].mean()) / 2
    avg = out["average"]["parts"]["missing"]
    assert avg["a"] == pytest.approx(a_avg) and avg["b"] == pytest.approx(b_avg)
    assert avg["relative"]["mean"] == pytest.approx(b_avg / a_avg - 1)
    assert avg["relative"]["mean"] == pytest.approx(-0.425, abs=0.01)
    assert avg["relative"]["lo"] < avg["relative"]["mean"] < avg["relative"]["hi"] < -0.35
    assert avg["change"]["mean"] == pytest.approx(b_avg - a_avg)


def test_the_final_histories_are_compared(tmp_path: Path) -> None:
    # bug: the imputer's histories compared instead of the final ones: B (linear + a
    # corrector) imputed exactly A's linear fill, and its corrector took 30 % off it
    ids = rows(n_blocks=8)
    err = block_level(ids, 0.5, 1.0, seed=10)
    out = compare(tmp_path, {"eth": with_errors(ids, err)},
                  {"eth": with_errors(ids, 0.7 * err, imputed=err)})
    assert out["folds"]["eth"]["parts"]["missing"]["relative"]["mean"] == pytest.approx(-0.3)


def test_every_position_is_compared(tmp_path: Path) -> None:
    # bug: a position dropped (the 'between' points, or any other) from the split, or from
    # the missing points.  Each position gets its own error level; its row must hold exactly
    # its points
    ids = rows()
    level = np.array([0.0, 1.0, 0.3, 2.0])[ids["position"]]  # by position
    err_a = level + block_level(ids, 0.0, 0.1, seed=4)
    out = compare(tmp_path, {"eth": with_errors(ids, err_a)},
                  {"eth": with_errors(ids, err_a * 0.9)})
    parts = out["folds"]["eth"]["parts"]
    assert list(parts) == ["missing", "before_first", "between", "after_last"]
    pos = ids["position"]
    for code, name in enumerate(POSITIONS[1:], start=1):
        assert parts[name]["points"] == int((pos == code).sum()) > 0, name
        assert parts[name]["a"] == pytest.approx(err_a[pos == code].mean()), name
        assert parts[name]["b"] == pytest.approx(0.9 * err_a[pos == code].mean()), name
    assert parts["missing"]["points"] == int((pos > 0).sum())
    assert parts["missing"]["a"] == pytest.approx(err_a[pos > 0].mean())
    _, split = comparison_tables(out)
    assert [r[1] for r in split.rows] == ["before_first", "between", "after_last"]


def test_rows_that_differ_are_refused(tmp_path: Path) -> None:
    # bug: mismatched rows silently accepted (another agent, a row fewer, other missing
    # points, another dataset)
    ids = rows(n_blocks=4)
    err = block_level(ids, 0.5, 1.0, seed=5)
    a = make_dir(tmp_path / "A", {"eth": with_errors(ids, err)})

    def refused(other: dict[str, np.ndarray], match: str, **kw: Any) -> None:
        b = make_dir(tmp_path / f"B{len(list(tmp_path.iterdir()))}", {"eth": other}, **kw)
        with pytest.raises(CompareError, match=match):
            compare_imputations(a, b)

    other = {**ids, "agent_id": ids["agent_id"].copy()}
    other["agent_id"][7] += 1
    refused(with_errors(other, err), r"different detection rows \(1 differ; the first, row 7")
    refused(with_errors({k: v[1:] for k, v in ids.items()}, err[1:]),
            r"different detection rows \(100 and 99\)")
    other = {**ids, "position": ids["position"].copy()}
    other["position"][3, 1] = 2
    refused(with_errors(other, err), "different missing points in row 3")
    refused(with_errors(ids, err), "different datasets", dataset="e" * 64)


def test_the_chosen_cluster_unit_is_resampled(tmp_path: Path) -> None:
    # bug: the cluster unit ignored (always blocks, or points resampled one by one).  The
    # change varies between the 40 blocks only: resampling blocks gives an interval ~2 x 1.96
    # block-level standard errors wide; resampling scenes (200, five to a block) or single
    # points gives a much narrower one
    ids = rows()
    err_a = block_level(ids, 1.0, 1.5, seed=6)
    effect = np.random.default_rng(7).normal(-0.1, 0.05, 40)[ids["block"]]
    folds_a = {"eth": with_errors(ids, err_a)}
    folds_b = {"eth": with_errors(ids, err_a + effect[:, None])}
    a, b = make_dir(tmp_path / "A", folds_a), make_dir(tmp_path / "B", folds_b)
    out = {unit: compare_imputations(a, b, unit=unit) for unit in ("block", "scene")}
    block, scene = (out[u]["folds"]["eth"] for u in ("block", "scene"))
    assert (block["clusters"], scene["clusters"]) == (40, 200)
    assert out["block"]["unit"] == "block" and out["scene"]["unit"] == "scene"
    per_block = np.unique(effect)
    se = per_block.std() / np.sqrt(per_block.size)
    width = block["parts"]["missing"]["change"]["hi"] - block["parts"]["missing"]["change"]["lo"]
    assert 3.3 * se < width < 4.6 * se
    narrow = scene["parts"]["missing"]["change"]["hi"] - scene["parts"]["missing"]["change"]["lo"]
    assert narrow < 0.75 * width


def test_the_command_line_states_unit_level_and_folds(tmp_path: Path, capsys) -> None:
    # bug: --interval-unit not handed on by the command; folds finished in one run only
    # compared or silently dropped
    import json

    ids = rows(n_blocks=8)
    err = block_level(ids, 0.5, 1.0, seed=8)
    a = make_dir(tmp_path / "A", {"eth": with_errors(ids, err), "hotel": with_errors(ids, err)})
    b = make_dir(tmp_path / "B", {"eth": with_errors(ids, err * 0.9),
                                  "zara1": with_errors(ids, err)}, corrector="egofix")
    assert cli.main(["impute-compare", str(a), str(b), "--interval-unit", "pedestrian",
                     "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "pedestrian" and out["level"] == 0.95
    assert list(out["folds"]) == ["eth"] and out["average"] is None
    assert out["folds"]["eth"]["clusters"] == 40
    assert out["left_out"] == {"a": ["hotel"], "b": ["zara1"]}
    assert out["b"]["label"] == "linear + egofix"
    assert cli.main(["impute-compare", str(a), str(b), "--format", "md"]) == 0
    text = capsys.readouterr().out
    assert "8 s time blocks" in text and "finished in" in text and "| between |" in text
    assert "\\-10.0 % \\[" in text or "-10.0 % \\[" in text
    assert cli.main(["impute-compare", str(a), str(b), "--folds", "hotel"]) == 2
    assert f"fold hotel: not finished in {b}" in capsys.readouterr().err


def test_files_that_are_not_an_impute_run_are_refused(tmp_path: Path) -> None:
    ids = rows(n_blocks=2)
    err = block_level(ids, 0.5, 1.0, seed=9)
    a = make_dir(tmp_path / "A", {"eth": with_errors(ids, err)})
    with pytest.raises(ImputeDirError, match="not an impute directory"):
        compare_imputations(a, tmp_path)
    b = make_dir(tmp_path / "B", {"eth": with_errors(ids, err)})
    with open(b / "errors" / "eth.npz", "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(ImputeDirError, match="sha256 differs"):
        compare_imputations(a, b)
    assert set(ERRORS_LAYOUT) >= {"block", "pedestrian", "scene", "position", "final"}
