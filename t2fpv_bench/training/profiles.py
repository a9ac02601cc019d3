"""Training profiles: how much of the reference training budget a run spends.

A profile never changes the model, the optimiser or the data a run is *scored* on: the test split
is scored completely, except under ``smoke``, which scores a fixed seeded subset of test scenes
and says so in every fold record (``scored_subset``; such records are never ranked).  Otherwise
it only bounds the training budget (epochs, train batches per epoch) and the size of the
validation subset used for model selection.  The profile's name is
part of every result record and of the run directory name, so numbers from different profiles
never mix.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from t2fpv_bench.errors import BenchError


@dataclass(frozen=True)
class Profile:
    """A training budget.

    ``epochs``: epochs of the predictor (+ corrector) stage.  ``max_train_batches``: at most this
    many batches of 32 scenes per epoch (a fresh seeded shuffle every epoch, so successive epochs
    see different scenes); None = the whole train split.  ``max_val_scenes``: validation minADE
    for model selection on a fixed seeded subset of this many val scenes; None = all.
    ``imputer_epochs``: epochs of a trainable imputer's own stage; None = the imputer's reference
    count (its ``default_epochs`` attribute).  ``max_test_scenes``: score only a fixed seeded
    subset of this many test scenes (the record's ``scored_subset`` says so); None = all.
    """

    name: str
    epochs: int
    max_train_batches: int | None
    max_val_scenes: int | None
    imputer_epochs: int | None
    description: str
    max_test_scenes: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """Return the profile as a JSON-ready dict (``max_test_scenes`` only when set, so the
        profiles that score everything keep their recorded form)."""
        out = asdict(self)
        if out["max_test_scenes"] is None:
            del out["max_test_scenes"]
        return out


PROFILES: dict[str, Profile] = {
    "paper": Profile(
        name="paper",
        epochs=100,
        max_train_batches=None,
        max_val_scenes=None,
        imputer_epochs=None,
        description="reference hyperparameters: 100 epochs over the whole train split, "
        "model selection on the whole val split",
    ),
    "quick": Profile(
        name="quick",
        epochs=10,
        max_train_batches=80,
        max_val_scenes=300,
        imputer_epochs=5,
        description="same model and optimiser; 10 epochs of at most 80 batches (2560 "
        "scenes, a fresh seeded shuffle each epoch), model selection on a fixed 300-scene val "
        "subset; imputer stage 5 epochs",
    ),
    "smoke": Profile(
        name="smoke",
        epochs=2,
        max_train_batches=3,
        max_val_scenes=32,
        imputer_epochs=2,
        description="seconds per fold, for checking that a combination runs: 2 epochs of 3 "
        "batches, model selection on 32 val scenes; scores a fixed seeded subset of 500 test "
        "scenes per fold (never ranked)",
        max_test_scenes=500,
    ),
}


def get_profile(name: str) -> Profile:
    """Return the named profile; a clear error lists the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise BenchError(
            f"unknown profile {name!r}: expected one of {', '.join(PROFILES)}"
        ) from None
