"""Training machinery of the benchmark runner: profiles, the training loop, checkpoints and
result records.  :mod:`t2fpv_bench.runner` puts them together."""

from t2fpv_bench.training.loop import StageSettings, TrainingFailed, train_stage
from t2fpv_bench.training.profiles import PROFILES, Profile, get_profile

__all__ = ["PROFILES", "Profile", "StageSettings", "TrainingFailed", "get_profile", "train_stage"]
