"""The benchmark protocol's fixed sizes, in one place.

* ``OBS_LEN`` = 8 observed steps, ``PRED_LEN`` = 12 predicted steps (a 20-frame window);
* ``K`` = 20 sampled futures per agent, over which minADE/minFDE take the minimum;
* ``STEP_SECONDS`` = 0.4 s between two steps of a window (frame ids step by 10 at 25 fps).  The
  ``eth`` scene content (``biwi_eth*.txt``) is the one exception: its annotation was resampled,
  so one of its steps is about 0.667 s of real time (``perception.params.step_seconds``).
"""

from __future__ import annotations

OBS_LEN = 8
PRED_LEN = 12
SEQ_LEN = OBS_LEN + PRED_LEN
K = 20
#: Seconds between two steps of a window (the ``eth`` scene content: about 0.667 s).
STEP_SECONDS = 0.4
