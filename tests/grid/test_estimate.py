"""The grid's estimated time: every unfinished fold of every cell, each cell timed as `run`
times it, seeds timed once; the line the grid prints after its plan."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from t2fpv_bench.runs import RunConfig, estimate
from t2fpv_bench.training.profiles import get_profile

TINY = "tests.support:TinyPredictor"


def _config(seed: int, corrector: str | None = None) -> RunConfig:
    return RunConfig(imputer="linear", predictor=TINY, corrector=corrector, profile="smoke",
                     folds=("eth", "hotel"), seed=seed, dataset=Path("unused"), progress=False)


def test_grid_estimate_sums_the_unfinished_folds_and_times_each_method_once(
        monkeypatch) -> None:
    calls = []

    def fake(plugins, ds, profile, folds, settings, device, threads, progress):
        calls.append((plugins.classes["corrector"], tuple(folds), profile.name, settings.epochs,
                      progress))
        per_fold = {"eth": 10.0, "hotel": 100.0} if plugins.classes["corrector"] is None \
            else {"eth": 1000.0, "hotel": 10000.0}
        return {"per_fold_s": per_fold}

    monkeypatch.setattr(estimate, "announce_estimate", fake)
    est = estimate.estimate_grid([(_config(1), ["eth"]),  # hotel finished
                                  (_config(2), ["eth", "hotel"]),  # the same method, seed 2
                                  (_config(3), []),  # finished
                                  (_config(1, "cofe"), ["hotel"])], ds=None)
    # Catches: a cell's share given to another cell, a finished cell given time.
    assert est == {"estimated_s": 10 + 110 + 10000, "runs_timed": 2,
                   "per_run_s": [10.0, 110.0, 0.0, 10000.0]}
    smoke = get_profile("smoke")
    assert [c[1:] for c in calls] == [(("eth", "hotel"), "smoke", smoke.epochs, False)] * 2
    assert calls[0][0] is None and calls[1][0] is not None


@pytest.mark.slow  # runs a two-cell smoke grid
def test_the_grid_prints_its_estimate_after_the_plan(tiny_ds, tmp_path, monkeypatch) -> None:
    from t2fpv_bench.grid import GridSpec, run_grid_spec

    seen = []

    def fake(configs, ds):
        seen.append([(c.seed, folds) for c, folds in configs])
        return {"estimated_s": 7200.0, "runs_timed": 1}

    monkeypatch.setattr(estimate, "estimate_grid", fake)
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).resolve().parents[2]))
    spec = GridSpec(imputers=["linear"], predictors=[TINY], cofe="off", profile="smoke",
                    seeds=[1, 2], folds=["eth"], dataset=tiny_ds, out=tmp_path / "g")
    stream = io.StringIO()
    run_grid_spec(spec, jobs=2, progress=True, stream=stream)
    lines = stream.getvalue().splitlines()
    assert seen == [[(1, ["eth"]), (2, ["eth"])]]
    i = next(i for i, ln in enumerate(lines) if ln.startswith("grid: 2 cells"))
    assert lines[i + 1] == ("grid: estimated time about 2h00m of work on this machine, about "
                            "1h00m with 2 jobs")
    # a second call finds every fold finished: nothing to estimate
    stream = io.StringIO()
    run_grid_spec(spec, jobs=2, progress=True, stream=stream)
    assert len(seen) == 1 and "estimated time" not in stream.getvalue()


def test_a_long_paper_grid_suggests_the_quick_profile(monkeypatch) -> None:
    from types import SimpleNamespace

    from t2fpv_bench import grid

    monkeypatch.setattr(estimate, "estimate_grid",
                        lambda configs, ds: {"estimated_s": 4 * 3600.0, "runs_timed": 1})
    plan = SimpleNamespace(cells=[], fold_tasks=[], spec=SimpleNamespace(profile="paper"))
    stream = io.StringIO()
    grid._print_estimate(plan, None, None, stream)
    assert stream.getvalue().splitlines() == [
        "grid: estimated time about 4h00m of work on this machine",
        "  the paper profile is the full reference budget; --profile quick gives comparable "
        "numbers in a fraction of the time"]
