"""t2fpv-bench: a benchmark harness for first-person-view pedestrian trajectory prediction.

The public plugin API lives in :mod:`t2fpv_bench.api` and the batch types in
:mod:`t2fpv_bench.batch`; both are re-exported here.
"""

from t2fpv_bench.api import API_VERSION, Corrector, Imputer, Plugin, Predictor
from t2fpv_bench.batch import GroundTruthUnavailable, SceneBatch, TrainingBatch

__version__ = "0.1.0"

__all__ = [
    "API_VERSION",
    "Corrector",
    "GroundTruthUnavailable",
    "Imputer",
    "Plugin",
    "Predictor",
    "SceneBatch",
    "TrainingBatch",
    "__version__",
]
