"""The one global parameter set of the simulated FPV perception (camera, bodies, detector, tracker).

The values are shared by every fold and split; nothing is tuned per fold.  See
:class:`PerceptionParams` for what each value means and how it was chosen.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import PurePath

#: Seconds per step of a standard ETH/UCY split file (frame ids step by 10 at 25 fps).
from t2fpv_bench.constants import STEP_SECONDS as STEP_SECONDS  # re-exported

#: Seconds per step of the resampled ``eth`` scene content (docs/reference.md, "Data").
ETH_STEP_SECONDS = STEP_SECONDS * 5.0 / 3.0
#: Sources of the tracker's Kalman noise (see ``PerceptionParams.kalman_noise``).
KALMAN_NOISE = ("train", "fixed")


def step_seconds(name: str) -> float:
    """Return the real time between two steps of the raw split file ``name``.

    The ``eth`` scene content (files named ``biwi_eth*.txt``, in any fold) is the original
    annotation resampled, one step there is about 0.667 s; every other file steps by 0.4 s.
    """
    return ETH_STEP_SECONDS if PurePath(name).name.startswith("biwi_eth") else STEP_SECONDS


@dataclass(frozen=True)
class PerceptionParams:
    """Every parameter of the simulated perception, with its real-world cause.

    Calibration.  Camera values are the paper's (section IV-A), body values plain human sizes.
    The detector and tracker values are one global set for all folds; how they were chosen
    and every measured figure, with the command that produced it, is in
    ``docs/perception-history.md`` (the current figures: ``docs/perception.md``).

    Camera (paper section IV-A: 18 mm lens on a 36x24 mm sensor, 640x480, zero lens shift,
    mounted 1.6 m above the pedestrian's base, looking along the direction of travel):

    Attributes:
        image_width: Image width in pixels (paper: 640).
        image_height: Image height in pixels (paper: 480).
        focal_px: Focal length in pixels.  18 mm on a 24 mm-high sensor rendered 480 px high
            gives 480 * 18 / 24 = 360 px (vertical FOV 2*atan(240/360) = 67.4 deg, as in the
            paper; square pixels give a horizontal FOV of 83.3 deg).
        camera_height: Camera height above the ground in metres (paper: 1.6 m).
        near_plane: Near clipping distance in metres.  Geometry closer than this to the camera
            plane is clipped away (a pinhole cannot image it); 0.1 m is a usual render default.
        standing_speed: Speed (m/s) below which a pedestrian counts as standing and keeps its
            previous heading.  0.2 m/s is well below a walking pace (about 1.3 m/s) and above
            the annotation jitter of a standing person in ETH/UCY.

    Bodies (other pedestrians, rendered as solid upright cylinders):

    Attributes:
        body_radius: Cylinder radius in metres (0.25 m: a 0.5 m wide adult with arms).
        body_height: Mean body height in metres (1.70 m: the mean stature of adult men and
            women together, about 1.76 m and 1.63 m in European populations).  Also the height
            of a body rendered without a per-pedestrian height.
        body_height_sd: Standard deviation of the body height over pedestrians (0.09 m: the
            spread of adult stature with both sexes mixed).  Every pedestrian gets one height,
            shared by every ego and frame.
        body_height_range: Heights are clipped to this range (m): no adult outside it.
        body_sections: Polygon sections of the trimesh cylinder (16: the silhouette of a
            16-gon differs from a circle's by < 2 % in width).

    Detector (a simulated monocular 3D detector, DD3D-like, on the rendered instance image;
    see :mod:`t2fpv_bench.perception.detector` for the model):

    Attributes:
        min_pixels: A body with fewer visible pixels is never reported (no detector fires on
            a 20-pixel sliver).
        score_threshold: Scores below it are not output (a detector's output threshold; the
            low-score detections above it are what the AP integrates over).
        score_bias: Logit of the score of a fully visible body whose visible box is
            ``score_ref_px`` high.
        score_size: Logit gain per unit of log box height (small, far people are harder:
            monocular detectors lose recall quickly below about 40 px of height).
        score_ref_px: Reference box height (px) of ``score_bias``.
        score_occlusion: Logit loss of a fully occluded body (occlusion is the main cause of
            missed pedestrians in crowds).
        score_truncation: Logit loss of a body fully cut off by the image border.
        score_sigma: Standard deviation of the logit noise (appearance: pose, clothing,
            contrast).
        score_pair_share: Share of that noise variance an ego keeps for one pedestrian (a
            detector misses a given person consistently).
        prior_height: The body height (m) the detector assumes when it infers depth from the
            apparent size (the mean of its training data); a taller person looks closer.
        amodal_completion: Share of the part of a body hidden by occlusion or the image
            border that the detector's box still covers (detectors partly complete bodies;
            the rest shrinks the box, so depth is overestimated and the centre shifts toward
            the visible part).
        depth_shrink: Share by which the log depth estimate is pulled toward that of
            ``depth_center`` (a learned depth regressor regresses toward the depths it was
            trained on; a few % of the distance: +10 % at 1 m, -4 % at 15 m with 0.05).
        depth_center: The depth (m) estimates are pulled toward (the typical training depth).
        depth_pair_sigma: Standard deviation of the log depth error an ego keeps for one
            pedestrian (posture, head wear and clothing mislead the size cue consistently;
            0.05: the build itself is the per-pedestrian body height, a separate 5.3 %).
        depth_jitter_rel: Standard deviation of the per-frame log depth error (the box
            height varies from frame to frame with the walking pose: the head rises and falls
            by about 5 cm over a stride, 3 % of the height; 0.04 with the detector's own
            frame-to-frame variation).
        box_px_sigma: Pixel noise of the box height (its per-frame relative effect is
            ``box_px_sigma / h``, large for small boxes).
        bearing_px_sigma: Pixel noise of the box centre column (the bearing of a 2D box is
            precise to a few pixels).
        heading_sigma: Standard deviation of the detected heading error (radians, about
            17 degrees: the orientation of a walking person from one image is coarse).
        heading_flip_prob: Probability that the detected heading is reversed (front/back
            confusion of a 3D box).
        false_positive_rate: Mean number of clutter false positives per image (Poisson).
        false_positive_max_depth: Clutter false positives are placed uniformly in the
            horizontal FOV at depths between 1 m and this value (m).
        false_positive_max_score: Clutter scores are uniform between ``score_threshold`` and
            this value (clutter is low-score).
        duplicate_rate: A detected body with occlusion ``o`` gets a duplicate box with
            probability ``duplicate_rate * o`` (non-maximum suppression leaves a second box
            at occlusion boundaries).
        duplicate_depth_rel: The duplicate's depth differs by up to this share of the depth.
        duplicate_score_factor: The duplicate's score is the body's times this factor.

    Tracker (per window over the 8 observed frames; constant-velocity Kalman filter on the
    ground plane with BEV IoU association and Hungarian assignment, after the probabilistic 3D
    MOT tracker used in the paper):

    Attributes:
        track_box_size: Side (m) of the axis-aligned BEV footprint box used for IoU
            association.  Larger than the body so that detections with depth noise still
            overlap their track's prediction.
        iou_threshold: Smallest BEV IoU of an accepted association.
        min_hits: A track is kept (confirmed) only once it has been matched this many times
            (2: one detection is no track; the assembly's k = 3 filter comes after).
        max_age: A track is deleted after more than this many consecutive unmatched steps
            (2: it may coast through one or two missed or occluded frames, as in SORT).
        birth_score: Only a detection with at least this score starts a track (score-aware
            birth: low-score detections only extend existing tracks).
        kalman_noise: Where the Kalman noise comes from.  ``"train"`` (default, as the paper):
            estimated per fold from its train split only, the measurement covariance from the
            detections against the GT and the process noise from the GT motion
            (:mod:`t2fpv_bench.perception.noise`), recorded in the manifest; ``"fixed"``:
            ``process_noise`` and ``measurement_sigma`` below, for every fold.
        process_noise: Variance (m^2/s^4) of the white-noise acceleration of the constant
            velocity model (filterpy ``Q_discrete_white_noise``), with ``kalman_noise``
            ``"fixed"`` or where no estimate is given.
        measurement_sigma: Standard deviation (m) of the isotropic measurement noise ``R``, with
            ``kalman_noise`` ``"fixed"`` or where no estimate is given.
        init_velocity_sigma: Standard deviation (m/s) of the initial velocity of a new track
            (1.5 m/s: a new track may walk in any direction at a normal pace).
    """

    image_width: int = 640
    image_height: int = 480
    focal_px: float = 360.0
    camera_height: float = 1.6
    near_plane: float = 0.1
    standing_speed: float = 0.2

    body_radius: float = 0.25
    body_height: float = 1.70
    body_height_sd: float = 0.09
    body_height_range: tuple[float, float] = (1.45, 1.95)
    body_sections: int = 16

    min_pixels: int = 20
    score_threshold: float = 0.1
    score_bias: float = 4.5
    score_size: float = 1.5
    score_ref_px: float = 60.0
    score_occlusion: float = 4.0
    score_truncation: float = 3.0
    score_sigma: float = 1.0
    score_pair_share: float = 0.5
    prior_height: float = 1.70
    amodal_completion: float = 0.85
    depth_shrink: float = 0.05
    depth_center: float = 7.0
    depth_pair_sigma: float = 0.05
    depth_jitter_rel: float = 0.04
    box_px_sigma: float = 2.0
    bearing_px_sigma: float = 2.0
    heading_sigma: float = 0.3
    heading_flip_prob: float = 0.05
    false_positive_rate: float = 0.05
    false_positive_max_depth: float = 15.0
    false_positive_max_score: float = 0.4
    duplicate_rate: float = 0.1
    duplicate_depth_rel: float = 0.2
    duplicate_score_factor: float = 0.5

    track_box_size: float = 1.0
    iou_threshold: float = 0.01
    min_hits: int = 2
    max_age: int = 2
    birth_score: float = 0.3
    kalman_noise: str = "train"
    process_noise: float = 1.0
    measurement_sigma: float = 0.5
    init_velocity_sigma: float = 1.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "body_height_range",
                           tuple(float(v) for v in self.body_height_range))
        positive = ("image_width", "image_height", "focal_px", "camera_height", "near_plane",
                    "body_radius", "body_height", "prior_height", "score_ref_px",
                    "track_box_size", "measurement_sigma", "init_velocity_sigma",
                    "false_positive_max_depth", "depth_center")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionParams.{name} must be > 0, got "
                                 f"{getattr(self, name)!r}")
        for name in ("heading_flip_prob", "score_pair_share", "amodal_completion",
                     "depth_shrink", "score_threshold", "birth_score", "duplicate_rate",
                     "duplicate_score_factor"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PerceptionParams.{name} must be in [0, 1], got "
                                 f"{getattr(self, name)!r}")
        if self.body_sections < 3 or self.min_hits < 1 or self.max_age < 0:
            raise ValueError("PerceptionParams: body_sections >= 3, min_hits >= 1 and "
                             "max_age >= 0 are required")
        if self.kalman_noise not in KALMAN_NOISE:
            raise ValueError(f"PerceptionParams.kalman_noise must be one of "
                             f"{', '.join(KALMAN_NOISE)}, got {self.kalman_noise!r}")
        lo, hi = self.body_height_range
        if not 0 < lo <= self.body_height <= hi:
            raise ValueError("PerceptionParams.body_height_range must hold body_height, got "
                             f"{self.body_height_range!r}")
        if self.false_positive_max_depth <= 1.0:
            raise ValueError("PerceptionParams.false_positive_max_depth must be > 1 m")

    def to_dict(self) -> dict[str, float | int | list[float]]:
        """Return every parameter as a plain JSON-ready dict."""
        out = asdict(self)
        out["body_height_range"] = list(self.body_height_range)
        return out

    @property
    def cx(self) -> float:
        """Principal point x (image centre, zero lens shift)."""
        return self.image_width / 2.0

    @property
    def cy(self) -> float:
        """Principal point y (image centre, zero lens shift)."""
        return self.image_height / 2.0

    @property
    def hfov(self) -> float:
        """Horizontal field of view in radians."""
        return 2.0 * math.atan(self.image_width / (2.0 * self.focal_px))

    @property
    def vfov(self) -> float:
        """Vertical field of view in radians."""
        return 2.0 * math.atan(self.image_height / (2.0 * self.focal_px))
