"""The benchmark protocol's fixed sizes, in one place.

* ``OBS_LEN`` = 8 observed steps, ``PRED_LEN`` = 12 predicted steps (a 20-frame window);
* ``K`` = 20 sampled futures per agent, over which minADE/minFDE take the minimum.
"""

from __future__ import annotations

OBS_LEN = 8
PRED_LEN = 12
SEQ_LEN = OBS_LEN + PRED_LEN
K = 20
