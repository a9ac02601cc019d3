"""Planning a grid: cells named as `t2fpv-bench run` names them, one imputer stage per
(trainable imputer, fold, seed), finished folds skipped, bad names refused before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from t2fpv_bench.errors import PluginError
from t2fpv_bench.grid.plan import GridError, GridSpec, check_names, fold_finished, plan_grid
from t2fpv_bench.runs import RunConfig, RunError, default_run_dir, run

TINY = "tests.support:TinyPredictor"


def _spec(out: Path, **kw) -> GridSpec:
    base = dict(imputers=["linear", "naomi"], predictors=[TINY], cofe="both", profile="smoke",
                seeds=[1, 2], folds=["eth", "hotel"], out=out)
    return GridSpec(**{**base, **kw})


def test_cells_are_runs_named_by_the_library(tmp_path):
    spec = _spec(tmp_path / "g")
    plan = plan_grid(spec, tmp_path / "ds", {"linear": False, "naomi": True}, "cache")
    assert len(plan.cells) == 2 * 2 * 2
    for cell in plan.cells:
        alone = RunConfig(imputer=cell.imputer, predictor=TINY,
                          corrector="cofe" if cell.cofe else None, profile="smoke",
                          seed=cell.seed)
        assert cell.run_dir == tmp_path / "g" / default_run_dir(alone).name
        assert cell.config.folds == ("eth", "hotel") and not cell.config.progress
    assert {c.name for c in plan.cells} >= {"naomi-cofe-tiny-smoke-seed2",
                                            "linear-none-tiny-smoke-seed1"}
    assert len(plan.fold_tasks) == 8 * 2 and not plan.skipped


def test_one_imputer_stage_per_fold_and_seed_of_a_trainable_imputer(tmp_path):
    plan = plan_grid(_spec(tmp_path / "g"), tmp_path / "ds",
                     {"linear": False, "naomi": True}, "cache")
    stages = {(t.config.imputer, t.fold, t.config.seed) for t in plan.imputer_tasks}
    assert stages == {("naomi", f, s) for f in ("eth", "hotel") for s in (1, 2)}
    assert len(plan.imputer_tasks) == len(stages)
    for task in plan.fold_tasks:
        need = plan.needs.get(task.key)
        if task.config.imputer == "naomi":  # both CoFE settings wait for the same stage
            assert need == ("imputer", f"imputer naomi seed {task.config.seed}", task.fold)
        else:
            assert need is None


def test_finished_fold_is_skipped_and_a_damaged_one_is_not(tiny_ds, tmp_path):
    spec = _spec(tmp_path / "g", imputers=["linear"], cofe="off", seeds=[1])
    plan = plan_grid(spec, tiny_ds, {"linear": False}, "cache")
    cell = plan.cells[0]
    run(RunConfig(**{**cell.config.__dict__, "folds": ("eth",)}))
    assert fold_finished(cell.run_dir, "eth") and not fold_finished(cell.run_dir, "hotel")
    plan = plan_grid(spec, tiny_ds, {"linear": False}, "cache")
    assert plan.skipped == [(cell.name, "eth")]
    assert [t.fold for t in plan.fold_tasks] == ["hotel"]
    pred = cell.run_dir / "predictions" / "eth.npz"
    pred.write_bytes(pred.read_bytes() + b"x")
    assert not fold_finished(cell.run_dir, "eth")
    assert len(plan_grid(spec, tiny_ds, {"linear": False}, "cache").fold_tasks) == 2


def test_bad_predictor_name_gets_did_you_mean():
    spec = GridSpec(imputers=["linear"], predictors=["vrnn", "avrnnn"])
    with pytest.raises(PluginError, match="did you mean 'avrnn'"):
        check_names(spec)


def test_trainable_imputers_are_found():
    spec = GridSpec(imputers=["linear", "naomi", "smooth"], predictors=["vrnn"])
    assert check_names(spec) == {"linear": False, "naomi": True, "smooth": False}


@pytest.mark.parametrize(("kw", "needle"), [
    ({"cofe": "maybe"}, "--cofe"), ({"folds": ["mars"]}, "unknown fold mars"),
    ({"seeds": []}, "at least one of --seeds"),
    # a negative seed named as the grid's option (not the runner's --seed), before planning
    ({"seeds": [1, -1]}, r"^--seeds -1: expected an integer from 0"),
    ({"cofe_mode": "e2e", "cofe_options": {"mode": "faithful"}}, "contradicts"),
    ({"cofe": "off", "cofe_options": {"replace": "all"}}, "--cofe off")])
def test_spec_errors(kw, needle):
    with pytest.raises(GridError, match=needle):
        GridSpec(**{"imputers": ["linear"], "predictors": ["vrnn"], **kw})


def _finished_by_hand(run_dir: Path, run_fp: str, fold_fp: str) -> None:
    from t2fpv_bench.jsonio import write_json_atomic
    from t2fpv_bench.raw import sha256_file

    (run_dir / "predictions").mkdir(parents=True)
    (run_dir / "folds").mkdir()
    pred = run_dir / "predictions" / "eth.npz"
    pred.write_bytes(b"predictions")
    write_json_atomic({"fingerprint": run_fp}, run_dir / "run.json")
    write_json_atomic({"fingerprint": fold_fp, "predictions": "predictions/eth.npz",
                       "predictions_sha256": sha256_file(pred)}, run_dir / "folds" / "eth.json")


def test_finished_fold_of_another_fingerprint_is_not_finished(tmp_path):
    _finished_by_hand(tmp_path / "same", "f" * 64, "f" * 64)
    assert fold_finished(tmp_path / "same", "eth")
    _finished_by_hand(tmp_path / "other", "f" * 64, "e" * 64)  # run.json changed since
    assert not fold_finished(tmp_path / "other", "eth")


def test_cofe_options_reach_every_cofe_cell(tmp_path):
    spec = _spec(tmp_path / "g", imputers=["linear"], seeds=[1], cofe_mode="e2e",
                 cofe_options={"replace": "all"})
    plan = plan_grid(spec, tmp_path / "ds", {"linear": False}, "cache")
    by_cofe = {c.cofe: c for c in plan.cells}
    assert by_cofe[True].config.corrector_options == {"replace": "all", "mode": "e2e"}
    assert by_cofe[False].config.corrector_options == {} and by_cofe[False].config.corrector is None
    alone = RunConfig(imputer="linear", predictor=TINY, corrector="cofe", profile="smoke",
                      corrector_options={"mode": "e2e", "replace": "all"})
    assert by_cofe[True].name == default_run_dir(alone).name != "linear-cofe-tiny-smoke-seed1"
    for task in plan.fold_tasks:
        assert task.config.corrector_options == (
            {"replace": "all", "mode": "e2e"} if task.config.corrector else {})
    check_names(spec)
    with pytest.raises(RunError, match="stage"):  # a bad value fails before any work
        check_names(_spec(tmp_path, cofe_options={"stage": "apart"}))


def test_correctors_list_gives_one_cell_per_corrector_with_its_own_options(tmp_path):
    spec = _spec(tmp_path / "g", imputers=["linear"], seeds=[1], cofe="both",
                 correctors=["none", "cofe", "egofix", "cofe"], cofe_mode="e2e",
                 corrector_options={"egofix": {"hidden_size": 16}})
    plan = plan_grid(spec, tmp_path / "ds", {"linear": False}, "cache")
    by = {c.corrector: c for c in plan.cells}
    # Catches: "none" loaded as a plugin name, a repeated name giving two cells, one
    # corrector's options given to another, the run directory not named after the corrector.
    assert list(by) == [None, "cofe", "egofix"]
    assert by[None].config.corrector is None and by[None].config.corrector_options == {}
    assert by["cofe"].config.corrector_options == {"mode": "e2e"} and by["cofe"].cofe
    assert by["egofix"].config.corrector_options == {"hidden_size": 16}
    assert not by["egofix"].cofe
    alone = RunConfig(imputer="linear", predictor=TINY, corrector="egofix", profile="smoke",
                      corrector_options={"hidden_size": 16})
    assert by["egofix"].name == default_run_dir(alone).name
    assert by[None].name == "linear-none-tiny-smoke-seed1"
    check_names(spec)
    with pytest.raises(PluginError, match="did you mean 'egofix'"):
        check_names(_spec(tmp_path, correctors=["none", "egofx"]))
    with pytest.raises(RunError, match="hidden_size"):  # a bad value fails before any work
        check_names(_spec(tmp_path, correctors=["egofix"],
                          corrector_options={"egofix": {"hidden_size": 0}}))


@pytest.mark.parametrize(("kw", "needle"), [
    ({"cofe": "on", "correctors": ["cofe"]}, "--cofe and --correctors both given"),
    ({"correctors": []}, "--correctors: expected comma-separated corrector names"),
    ({"correctors": ["none", "egofix"], "cofe_mode": "e2e"},
     "CoFE options given with --correctors without cofe"),
    ({"correctors": ["none"], "corrector_options": {"egofix": {"hidden_size": 8}}},
     "options given for egofix, which is not among the grid's correctors")])
def test_corrector_list_errors(kw, needle):
    with pytest.raises(GridError, match=needle):
        GridSpec(**{"imputers": ["linear"], "predictors": ["vrnn"], **kw})
