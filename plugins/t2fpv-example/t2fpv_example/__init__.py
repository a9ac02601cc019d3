"""Example third-party plugins for t2fpv-bench.

* ``cv`` (predictor): :class:`~t2fpv_example.cv.ConstantVelocityPredictor`
* ``rts`` (imputer): :class:`~t2fpv_example.rts.KalmanRTSImputer`

Both are registered through entry points in this package's ``pyproject.toml``; nothing in
t2fpv-bench names them.
"""

__version__ = "0.1.0"
