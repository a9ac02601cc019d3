"""Profiles: the built-in budgets as documented, per-model settings and their recorded deviation
from the reference, the paper profile on the declared epochs, unknown names refused."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.errors import BenchError
from t2fpv_bench.grid.plan import GridSpec
from t2fpv_bench.runs import RunConfig
from t2fpv_bench.training.loop import StageSettings
from t2fpv_bench.training.profiles import (
    PROFILES,
    ModelBudget,
    Profile,
    deviation,
    get_profile,
    profile_view,
    view_differences,
    views_agree,
)

RUNNING = Path(__file__).resolve().parents[2] / "docs" / "running.md"


def _doc_rows() -> dict[str, list[str]]:
    """The profile table of docs/running.md: name -> its cells."""
    rows = {}
    text = RUNNING.read_text()
    section = text[text.index("\n## Profiles"):]
    section = section[:section.index("\n## ", 1)]
    section = section.split("\n### ", 1)[0]  # the profile table, not the tables measured below
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = [c.strip() for c in m.group(2).split("|")]
    return rows


def _number(cell: str) -> int | None:
    m = re.match(r"(\d[\d,]*)", cell)
    return int(m.group(1).replace(",", "")) if m else None


def test_builtin_numbers_match_the_documented_table() -> None:
    rows = _doc_rows()
    assert set(rows) == set(PROFILES)
    for name, p in PROFILES.items():
        epochs, batches, val, imputer, test = (_number(c) for c in rows[name][:5])
        assert (p.epochs, p.max_train_batches, p.max_val_scenes, p.imputer_epochs,
                p.max_test_scenes) == (epochs, batches, val, imputer, test), name
    q = PROFILES["quick"]
    assert (q.epochs, q.max_train_batches, q.max_val_scenes, q.imputer_epochs) == (10, 80, 300, 5)
    s = PROFILES["smoke"]
    assert (s.epochs, s.max_train_batches, s.max_val_scenes, s.imputer_epochs,
            s.max_test_scenes) == (2, 3, 32, 2, 500)
    # the recorded words are generated from the numbers
    assert q.to_dict()["budget"].startswith("10 epochs; 80 train batches per epoch; 300 val "
                                            "scenes for model selection; 5 imputer epochs")


def test_paper_trains_the_declared_budget_and_records_no_deviation() -> None:
    spec = TrainingSpec(lr=1e-3, epochs=250, lr_schedule=((151, 0.1),), select_from=30)
    s = PROFILES["paper"].stage_settings(spec, "ported")
    assert (s.epochs, s.lr_schedule, s.select_from) == (250, ((151, 0.1),), 30)
    assert deviation(StageSettings.from_spec(spec), s) == {}
    q = PROFILES["quick"].stage_settings(spec, "ported")
    assert (q.epochs, q.lr_schedule) == (10, ((7, 0.1),))
    assert set(deviation(StageSettings.from_spec(spec), q)) == {
        "epochs", "lr_schedule", "select_from", "max_train_batches"}


def test_model_budget_replaces_only_its_model_and_is_recorded_as_deviation() -> None:
    prof = Profile("try", epochs=10, max_train_batches=None, max_val_scenes=None,
                   imputer_epochs=None, description="test",
                   models={"sgnet": ModelBudget(epochs=25, lr=1e-3, warmup_steps=50,
                                                lr_decay="cosine", select_from=20)})
    spec = TrainingSpec(lr=1e-4, epochs=100)
    s = prof.stage_settings(spec, "sgnet")
    assert (s.epochs, s.lr, s.warmup_steps, s.lr_decay, s.select_from) == \
        (25, 1e-3, 50, "cosine", 20)
    assert deviation(StageSettings.from_spec(spec), s) == {
        "epochs": {"reference": 100, "profile": 25}, "lr": {"reference": 1e-4, "profile": 1e-3},
        "warmup_steps": {"reference": 0, "profile": 50},
        "lr_decay": {"reference": "step", "profile": "cosine"},
        "select_from": {"reference": 1, "profile": 20}}
    other = prof.stage_settings(spec, "vrnn")
    assert (other.epochs, other.lr, other.lr_decay, other.warmup_steps) == (10, 1e-4, "step", 0)
    assert prof.stage_settings(spec, "sgnet", lr=5e-4).lr == 5e-4  # an explicit --lr wins
    assert prof.to_dict()["models"]["sgnet"]["lr_decay"] == "cosine"
    assert "sgnet: epochs 25, lr 0.001, warmup_steps 50, lr_decay cosine" in prof.budget()


def test_unknown_profile_names_are_refused_by_the_library_and_grid_apis() -> None:
    for make in (lambda: RunConfig(imputer="linear", predictor="cv", profile="papr"),
                 lambda: GridSpec(imputers=["linear"], predictors=["cv"], cofe="off",
                                  profile="papr")):
        with pytest.raises(BenchError) as exc:
            make()
        line = str(exc.value)
        assert "\n" not in line and "'papr'" in line and "paper, fast, quick, smoke" in line
    with pytest.raises(BenchError, match="unknown profile"):
        get_profile(None)  # type: ignore[arg-type]


def _trainable_builtins() -> dict[str, tuple[type, str]]:
    """Every built-in plugin that trains: name -> (class, the stage its own budget is for:
    ``imputer`` for imputers, else ``predictor``)."""
    from t2fpv_bench.arrays import is_torch_module_class
    from t2fpv_bench.registry import available, load_plugin

    out = {}
    for kind in ("imputer", "corrector", "predictor"):
        for name in available(kind):
            cls = load_plugin(kind, name)
            if cls.__module__.startswith("t2fpv_bench.") and is_torch_module_class(cls):
                out[name] = (cls, "imputer" if kind == "imputer" else "predictor")
    return out


def test_fast_trains_every_builtin_on_at_most_a_quarter_of_its_reference_steps() -> None:
    # catches: a built-in model left out of fast's models (it would fall back to the profile's
    # 25 epochs: half of a 50-epoch reference such as egofix's), a budget above 25 %, a batch
    # size or batch cap that changes the steps per epoch, a model trained at its reference
    # settings (no recorded deviation) under a name that claims a budget
    fast = PROFILES["fast"]
    builtins = _trainable_builtins()
    assert {"sgnet", "vrnn", "avrnn", "cofe", "naomi", "egofix"} <= set(builtins)
    assert fast.max_train_batches is None and fast.max_test_scenes is None
    for name, (cls, stage) in builtins.items():
        spec = cls.training_spec
        s = fast.stage_settings(spec, name, stage)
        ref = StageSettings.from_spec(spec)
        assert s.batch_scenes == ref.batch_scenes and s.max_train_batches is None, name
        assert s.epochs * 4 <= ref.epochs, f"{name}: {s.epochs} of {ref.epochs} epochs"
        assert deviation(ref, s), name
    assert "fast" in __import__("t2fpv_bench.reports.protocol",
                                fromlist=["BUDGET_PROFILES"]).BUDGET_PROFILES


def test_fast_predictors_train_at_ten_times_the_reference_rate_with_warmup_and_cosine() -> None:
    # catches: the peak rate taken from the wrong model (VRNN's 1e-5 given SGNet's 1e-3), a
    # dropped warm-up, the step decay kept instead of the cosine
    fast = PROFILES["fast"]
    for name, (cls, stage) in _trainable_builtins().items():
        if stage != "predictor" or name == "egofix":
            continue
        s = fast.stage_settings(cls.training_spec, name, stage)
        assert s.lr == pytest.approx(10 * cls.training_spec.lr), name
        assert (s.epochs, s.warmup_steps, s.lr_decay) == (25, 100, "cosine"), name


def test_a_profile_view_holds_what_bears_on_the_run() -> None:
    # catches: the run's own deviation compared (an SGNet and a VRNN record under one profile
    # would disagree), the generated budget words compared (they name every model, so a change
    # to one model's settings would set all records apart), a shared model's settings ignored,
    # a non-model field (max_val_scenes) ignored
    fast = PROFILES["fast"].to_dict()
    sg = profile_view({**fast, "deviation": {"predictor": {"lr": 1}}}, ["linear", "sgnet"])
    vr = profile_view({**fast, "deviation": {"predictor": {"lr": 2}}}, ["linear", "vrnn"])
    assert set(sg["models"]) == {"sgnet"} and "budget" not in sg and "deviation" not in sg
    assert views_agree(sg, vr)
    other = {**fast, "models": {**fast["models"], "vrnn": {**fast["models"]["vrnn"], "lr": 1}}}
    other["budget"] = "changed words"
    assert views_agree(sg, profile_view(other, ["linear", "sgnet"]))
    assert not views_agree(vr, profile_view(other, ["linear", "vrnn"]))
    assert not views_agree(sg, profile_view({**fast, "max_val_scenes": 5}, ["sgnet"]))
    assert profile_view(fast)["models"] == fast["models"]  # no names: every model
    # catches: the description (words) compared, a differing field left out of the list
    assert views_agree(sg, {**sg, "description": "other words"})
    assert view_differences(sg, {**sg, "epochs": 3}) == ["epochs: 25 / 3"]
    assert view_differences(vr, profile_view(other, ["vrnn"])) == ["models.vrnn"]
