"""Simulated first-person perception (the dataset builder's ``sim`` source).

Per ego pedestrian and frame: camera pose from the GT trajectory (:mod:`.camera`) ->
instance-segmentation render of the other pedestrians (:mod:`.render`) -> simulated 3D
detector (:mod:`.detector`) -> per-window Kalman + Hungarian tracker (:mod:`.tracker`).
:func:`perceive_windows` runs all of it for a set of windows of one raw split file; every
parameter is in :class:`PerceptionParams`.
"""

from t2fpv_bench.perception.params import PerceptionParams, step_seconds
from t2fpv_bench.perception.perceive import (
    ImagePerception,
    WindowDetections,
    WindowPerception,
    observe_windows,
    perceive_images,
    perceive_windows,
    scene_headings,
    track_detections,
)
from t2fpv_bench.perception.tracker import KalmanNoise

__all__ = [
    "ImagePerception",
    "KalmanNoise",
    "PerceptionParams",
    "WindowDetections",
    "WindowPerception",
    "observe_windows",
    "perceive_images",
    "perceive_windows",
    "scene_headings",
    "step_seconds",
    "track_detections",
]
