"""Built-in imputers: fill the missing points of every observed history.

* ``linear`` (:class:`~t2fpv_bench.imputers.linear.LinearImputer`): linear interpolation with
  linear extrapolation at both ends (the reference's pandas ``slinear`` fill).
* ``smooth`` (:class:`~t2fpv_bench.imputers.smooth.SmoothImputer`): the linear fill, then Holt
  double exponential smoothing of every history (after the corrector, as the reference orders it).
"""

from t2fpv_bench.imputers.linear import LinearImputer
from t2fpv_bench.imputers.smooth import SmoothImputer, holt_smooth

__all__ = ["LinearImputer", "SmoothImputer", "holt_smooth"]
