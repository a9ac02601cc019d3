"""The example plugins pass t2fpv-bench's conformance kit, check by check."""

from __future__ import annotations

from t2fpv_example.cv import ConstantVelocityPredictor
from t2fpv_example.rts import KalmanRTSImputer

from t2fpv_bench.testing import parametrize_with_checks


@parametrize_with_checks(
    [KalmanRTSImputer, KalmanRTSImputer(keeps_observed=False), ConstantVelocityPredictor]
)
def test_conformance(check) -> None:
    check()
