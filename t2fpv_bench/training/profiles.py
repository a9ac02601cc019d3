"""Training profiles: how much of the reference training budget a run spends.

A profile never changes the model or the data a run is *scored* on: the test split is scored
completely, except under ``smoke``, which scores a fixed seeded subset of test scenes and says so
in every fold record (``scored_subset``; such records are never ranked).  It bounds the training
budget (epochs, train batches per epoch) and the size of the validation subset used for model
selection, and it may carry per-model settings (epochs, peak learning rate, warm-up, cosine or
step decay, selection window) that replace the model's reference hyperparameters.  Every record
carries the profile in full, with the settings that differ from the model's reference ones
(:func:`deviation`).  The profile's name is part of every result record and of the run directory
name, so numbers from different profiles never mix.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

from t2fpv_bench.api import LR_DECAYS, TrainingSpec
from t2fpv_bench.errors import BenchError

if TYPE_CHECKING:  # the loop imports torch; the command line's parser must not
    from t2fpv_bench.training.loop import StageSettings

#: The rule a budget profile meets against a ``paper`` run of the same cell and fold (issue 16):
#: at most this share of the reference's optimiser steps ...
BUDGET_MAX_STEP_SHARE = 0.25
#: ... for a test minADE at most this much (relative) above the reference's.
BUDGET_MAX_EXCESS = 0.03

#: The stages a profile budgets: a trainable imputer's own stage, and the corrector + predictor.
STAGES = ("imputer", "predictor")


@dataclass(frozen=True)
class ModelBudget:
    """A profile's settings for one model (keyed by the plugin's registry name), each replacing
    the reference value when not None.

    ``epochs``: epochs of the model's stage; ``lr``: the peak learning rate; ``warmup_steps``:
    optimiser steps of linear warm-up to ``lr``; ``lr_decay``: ``step`` or ``cosine``
    (:data:`~t2fpv_bench.api.LR_DECAYS`); ``lr_schedule``: the ``(epoch, factor)`` steps
    of a step decay, in this budget's epochs (None: the reference steps, scaled);
    ``select_from``: the first epoch eligible for model selection (None: the reference epoch,
    scaled).
    """

    epochs: int | None = None
    lr: float | None = None
    warmup_steps: int = 0
    lr_decay: str | None = None
    lr_schedule: tuple[tuple[int, float], ...] | None = None
    select_from: int | None = None

    def __post_init__(self) -> None:
        if self.lr_decay is not None and self.lr_decay not in LR_DECAYS:
            raise BenchError(f"model budget lr_decay {self.lr_decay!r}: expected one of "
                             f"{', '.join(LR_DECAYS)}")
        if self.epochs is not None and int(self.epochs) < 1:
            raise BenchError(f"model budget epochs {self.epochs}: expected >= 1")
        if self.lr is not None and not self.lr > 0:
            raise BenchError(f"model budget lr {self.lr}: expected > 0")


@dataclass(frozen=True)
class Profile:
    """A training budget.

    ``epochs``: epochs of the predictor (+ corrector) stage; None = the model's reference count
    (its ``training_spec.epochs``).  ``max_train_batches``: at most this many batches per epoch
    (a fresh seeded shuffle every epoch, so successive epochs see different scenes); None = the
    whole train split.  ``max_val_scenes``: model selection on a fixed seeded subset of this
    many val scenes; None = all.  ``imputer_epochs``: epochs of a trainable imputer's own stage;
    None = the imputer's reference count.  ``description``: what the profile is for (its numbers
    are described by :meth:`budget`).  ``models``: per-model settings by plugin name.
    ``max_test_scenes``: score only a fixed seeded subset of this many test scenes (the record's
    ``scored_subset`` says so); None = all.
    """

    name: str
    epochs: int | None
    max_train_batches: int | None
    max_val_scenes: int | None
    imputer_epochs: int | None
    description: str
    models: Mapping[str, ModelBudget] = field(default_factory=dict)
    max_test_scenes: int | None = None

    def budget(self) -> str:
        """The profile's numbers in words (generated, so it cannot disagree with them)."""
        def count(n: int | None, what: str, default: str) -> str:
            return default if n is None else f"{n} {what}"

        parts = [
            count(self.epochs, "epochs", "the model's reference epochs"),
            count(self.max_train_batches, "train batches per epoch", "the whole train split"),
            count(self.max_val_scenes, "val scenes for model selection",
                  "model selection on the whole val split"),
            count(self.imputer_epochs, "imputer epochs", "the imputer's reference epochs"),
        ]
        if self.max_test_scenes is not None:
            parts.append(f"{self.max_test_scenes} test scenes scored (a fixed seeded subset)")
        for name, b in sorted(self.models.items()):
            set_ = {f.name: getattr(b, f.name) for f in fields(b)}
            given = ", ".join(f"{k} {v}" for k, v in set_.items()
                              if v is not None and not (k == "warmup_steps" and v == 0))
            parts.append(f"{name}: {given or 'reference'}")
        return "; ".join(parts)

    def stage_settings(self, spec: TrainingSpec, model: str, stage: str = "predictor",
                       lr: float | None = None) -> StageSettings:
        """The settings a ``stage`` (:data:`STAGES`) of plugin ``model`` trains with under this
        profile: the reference ``spec``, scaled to the profile's epochs, with the model's
        settings applied; ``lr`` (a run's explicit learning rate) overrides them all."""
        from t2fpv_bench.training.loop import StageSettings

        if stage not in STAGES:
            raise BenchError(f"unknown stage {stage!r}: expected one of {', '.join(STAGES)}")
        b = self.models.get(model, ModelBudget())
        epochs = b.epochs if b.epochs is not None else (
            self.epochs if stage == "predictor" else self.imputer_epochs)
        s = StageSettings.from_spec(spec, epochs, self.max_train_batches,
                                    lr=lr if lr is not None else b.lr)
        changes: dict[str, Any] = {"warmup_steps": int(b.warmup_steps)}
        if b.lr_decay is not None:
            changes["lr_decay"] = b.lr_decay
        if b.lr_schedule is not None:
            changes["lr_schedule"] = tuple((int(e), float(f)) for e, f in b.lr_schedule)
        if b.select_from is not None:
            changes["select_from"] = min(s.epochs, int(b.select_from))
        return replace(s, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Return the profile as a JSON-ready dict (with its :meth:`budget` in words;
        ``max_test_scenes`` only when set, so the profiles that score everything keep their
        recorded form)."""
        out = asdict(self)
        if out["max_test_scenes"] is None:
            del out["max_test_scenes"]
        out["models"] = {k: asdict(v) for k, v in sorted(self.models.items())}
        out["budget"] = self.budget()
        return out


def profile_view(definition: Mapping[str, Any],
                 models: Iterable[str] | None = None) -> dict[str, Any]:
    """The part of a profile definition (:meth:`Profile.to_dict`, or a record's ``profile``)
    that bears on a run of the plugins named ``models`` (None: all of them): every field but
    ``deviation`` (the run's own, derived) and ``budget`` (words generated from every model's
    settings), with ``models`` narrowed to those named.  Two runs agree on their profile when
    their views agree (:func:`views_agree`), so that a change to one model's settings leaves
    the records of the other models valid."""
    out = {k: v for k, v in definition.items() if k not in ("deviation", "budget")}
    if models is not None and isinstance(out.get("models"), Mapping):
        names = set(models)
        out["models"] = {k: v for k, v in sorted(out["models"].items()) if k in names}
    return out


def view_differences(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """What two :func:`profile_view` s disagree on, one item per field (``epochs: 100 / None``)
    and per model named in both (``models.sgnet``); ``description`` is words about the
    settings, not a setting, and a view without ``models`` has none."""
    ma, mb = a.get("models") or {}, b.get("models") or {}
    out = [f"{k}: {a.get(k)!r} / {b.get(k)!r}" for k in sorted(set(a) | set(b))
           if k not in ("models", "description") and a.get(k) != b.get(k)]
    return out + [f"models.{k}" for k in sorted(set(ma) & set(mb)) if ma[k] != mb[k]]


def views_agree(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two :func:`profile_view` s describe the same training: every setting but
    ``models`` equal, and the settings of every model named in both equal
    (:func:`view_differences` finds nothing)."""
    return not view_differences(a, b)


def deviation(reference: StageSettings, actual: StageSettings) -> dict[str, dict[str, Any]]:
    """The settings of ``actual`` that differ from the ``reference`` ones:
    ``{field: {"reference": value, "profile": value}}`` (JSON-ready)."""
    ref, act = reference.to_dict(), actual.to_dict()
    return {k: {"reference": ref[k], "profile": act[k]} for k in ref if ref[k] != act[k]}


#: ``fast``'s peak learning rate per built-in model (25 of the reference's 100 epochs): ten
#: times the reference's constant rate (SGNet and CoFE 1e-4, VRNN and A-VRNN 1e-5).  In a
#: corrector + predictor stage the predictor's budget applies; ``cofe``'s is that of CoFE
#: trained alone (``stage=separate``, ``impute --corrector``).
FAST_PEAK_LR: dict[str, float] = {"sgnet": 1e-3, "cofe": 1e-3, "vrnn": 1e-4, "avrnn": 1e-4}

PROFILES: dict[str, Profile] = {
    "paper": Profile(
        name="paper",
        epochs=None,
        max_train_batches=None,
        max_val_scenes=None,
        imputer_epochs=None,
        description="the reference hyperparameters of every model",
    ),
    "fast": Profile(
        name="fast",
        epochs=25,
        max_train_batches=None,
        max_val_scenes=None,
        imputer_epochs=12,
        description="a quarter of the reference optimiser steps or less over the whole train "
        "split, model selection on the whole val split; the built-in models train with a "
        "higher peak learning rate, a linear warm-up and a cosine decay (a recorded deviation "
        "from their reference hyperparameters; chosen from learning curves against `paper`, "
        "docs/running.md)",
        models={**{name: ModelBudget(epochs=25, lr=lr, warmup_steps=100, lr_decay="cosine")
                   for name, lr in FAST_PEAK_LR.items()},
                # trained alone (its reference: 50 epochs at 3e-3, a tenth of it from epoch 35,
                # which 12 epochs scale to epoch 9)
                "egofix": ModelBudget(epochs=12)},
    ),
    "quick": Profile(
        name="quick",
        epochs=10,
        max_train_batches=80,
        max_val_scenes=300,
        imputer_epochs=5,
        description="same model and optimiser, a tenth of the reference epochs or less; the "
        "train batches come from a fresh seeded shuffle each epoch, the val scenes are a fixed "
        "seeded subset",
    ),
    "smoke": Profile(
        name="smoke",
        epochs=2,
        max_train_batches=3,
        max_val_scenes=32,
        imputer_epochs=2,
        description="seconds per fold, for checking that a combination runs; scores a fixed "
        "seeded subset of the test scenes per fold (never ranked)",
        max_test_scenes=500,
    ),
}


def get_profile(name: str) -> Profile:
    """Return the named profile; a clear error lists the known ones."""
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise BenchError(
            f"unknown profile {name!r}: expected one of {', '.join(PROFILES)}"
        ) from None


def resolve_profile(profile: str | Profile) -> Profile:
    """``profile`` itself, or the built-in profile of that name (else a :class:`BenchError`)."""
    return profile if isinstance(profile, Profile) else get_profile(profile)
