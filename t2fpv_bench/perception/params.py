"""The one global parameter set of the simulated FPV perception (camera, bodies, detector, tracker).

The values are shared by every fold and split; nothing is tuned per fold.  See
:class:`PerceptionParams` for what each value means and how it was chosen.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import PurePath

#: Seconds per step of a standard ETH/UCY split file (frame ids step by 10 at 25 fps).
STEP_SECONDS = 0.4
#: Seconds per step of the resampled ``eth`` scene content (docs/reference.md, "Data").
ETH_STEP_SECONDS = 0.4 * 5.0 / 3.0


def step_seconds(name: str) -> float:
    """Return the real time between two steps of the raw split file ``name``.

    The ``eth`` scene content (files named ``biwi_eth*.txt``, in any fold) is the original
    annotation resampled, one step there is about 0.667 s; every other file steps by 0.4 s.
    """
    return ETH_STEP_SECONDS if PurePath(name).name.startswith("biwi_eth") else STEP_SECONDS


@dataclass(frozen=True)
class PerceptionParams:
    """Every parameter of the simulated perception, with how it was chosen.

    Calibration.  Camera and body values are the paper's (section IV-A) or plain human sizes.
    The detector and tracker values were set once, for all folds, so that the TEST splits of
    the ``sim`` dataset resemble the paper's Table IV.  Targets: FPV error rate and det ADE
    within +-35 % of the paper on >= 4 of 5 folds, dets per ego within a factor 2 on >= 4 of 5.

    Round 1.  Start from physically plausible values (DD3D-like recall and a depth error of
    several % of the distance), then perceive + assemble the 5 test splits and compare; the
    changes that moved the statistics were: ``depth_bias_share`` 0 -> 0.9 (per-frame
    independent depth noise made the tracker switch identities between neighbours far more
    than a real detector, whose depth error is mostly a per-person scale bias: FPV error rate
    -0.05..-0.08 on every fold, zara1 det ADE 1.23 -> 1.10), ``p_detect_max`` 0.95 -> 0.9 and
    ``depth_sigma_rel`` 0.08 -> 0.09.  Tried and rejected (no fold improved, or others got
    worse): ``truncation_power`` 3, ``occlusion_power`` 3-4, ``track_box_size`` 0.7-0.8,
    ``iou_threshold`` 0.1, ``max_age`` 1, ``process_noise`` 0.3, ``measurement_sigma`` 0.3.
    That left dets per ego at 1.42 (2.28x the paper) on zara1 and 1.68 (2.52x) on zara2.

    Round 2 (dets per ego).  The assembly matches every GT candidate of a window to any track
    with >= 3 points (Hungarian, no distance gate), so a window yields about min(candidates,
    tracks) detections, and on zara/hotel/eth there are more tracks (people not present in all
    20 frames) than candidates.  Fewer detections therefore need fewer tracks, and every way of
    getting them that leaves the candidates' own tracks fragmented lets other people's tracks
    take their place, which raises det ADE.  Measured (test splits, seed 0):

    * A maximum useful range (a factor ``1 / (1 + (h50 / h) ** 4)`` on the pixel height ``h``
      of the body, ``h50`` 30 and 45 px, i.e. 50 % recall at 21 m / 14 m), a larger
      ``min_pixels`` (100, 200) or ``pixel_scale`` (150, 300): dets per ego -1..-4 % on every
      fold; the detected people in these scenes are nearly all within 14 m and hundreds of
      pixels large.  Rejected (no effect).
    * ``min_hits`` 3: no change at all (a track with >= 3 points has >= 3 hits).  ``min_hits``
      4 (+ ``p_detect_max`` 0.8, ``occlusion_power`` 1): dets per ego in a factor 2 on 5 of 5,
      but eth det ADE 2.6-3.8 (1.3-1.9x) over seeds 0-3 and hotel FPV error rate 0.31 (0.61x):
      candidates lose their own 3-point tracks to other people's.  Rejected.
    * Lower per-frame recall alone (``p_detect_max`` 0.7 / 0.55): zara1 FPV error rate 1.5x /
      1.75x and eth det ADE 1.5x / 1.7x before zara2 gets into a factor 2.  Rejected.
      ``truncation_power`` 4: det ADE 1.4x on eth and zara2.  Rejected.
    * Correlated misses (``detect_pair_share``): a monocular detector misses a given person
      consistently (contrast, clothing, pose), so a pedestrian is tracked in most of the frames
      or hardly at all, not in scattered frames.  This removes whole tracks without
      fragmenting the others and lowers the FPV error rate, which lets ``p_detect_max`` come
      down.  Grid (seed 0): share 0.5-0.9 x ``p_detect_max`` 0.5-0.8; 0.9/0.6 gets every fold
      into the dets/ego band but zara2 det ADE 1.54 (1.46x) and eth 2.81; 0.8/0.65 zara2 ADE
      1.44; 0.7/0.68 passes on seed 0 but eth ADE 2.89 on seed 1; 0.6/0.72 and 0.6/0.70 pass on
      seeds 0 and 1.  Kept: ``detect_pair_share`` 0.6, ``p_detect_max`` 0.9 -> 0.7 (the
      probability for one image of a fully visible, large body at the detector's operating
      threshold; the paper's AP is over all thresholds).  ``depth_sigma_rel`` 0.09 -> 0.06
      brings zara2 det ADE from 1.41 (1.35x, on the limit) to 1.36 and univ from 1.20 to 1.13
      (6 % of the distance, 0.3 m at 5 m, is within the usual monocular pedestrian depth
      error).  ``false_positive_rate`` 0.02 and ``occlusion_power`` 1 changed nothing that
      mattered.

    Result (seed 0), paper in brackets:

    =====  ===============  =============  ==================================
    fold   FPV error rate   det ADE (m)    dets per ego (num dets)
    =====  ===============  =============  ==================================
    eth    0.52 (0.44)      2.44 (2.05)    0.23 (0.33)   41 (60)
    hotel  0.35 (0.51)      1.74 (2.03)    0.75 (0.43)   793 (449)
    univ   0.42 (0.45)      1.13 (1.13)    3.16 (4.93)   76,996 (120,072)
    zara1  0.35 (0.28)      1.25 (0.64)    1.18 (0.62)   2,649 (3,686)
    zara2  0.35 (0.32)      1.36 (1.05)    1.36 (0.67)   7,955 (11,775)
    =====  ===============  =============  ==================================

    Error rate within +-35 % of the paper on 5 of 5 folds, det ADE on 4 of 5 (zara1 is 1.95x:
    the paper's zara1 detector is far better than on the other scenes, AP_BEV 90 vs 43-74,
    which one geometric model cannot reproduce), dets per ego within a factor 2 on 4 of 5
    (zara1 1.89x; zara2 2.04x: the paper counts 2.6x/3.0x more egos (scenes) on zara1/zara2
    than the reference window rule gives on these files, eth, hotel and univ match exactly).
    Seeds 1 and 2 also pass all three targets; the tightest margins are the eth det ADE
    (2.74 / 2.59, limit 2.77; eth has only about 40 detections), the hotel FPV error rate
    (0.38 / 0.37, limit 0.33) and zara1 dets per ego (1.88x / 1.89x).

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
        body_height: Cylinder height in metres (1.75 m: adult height).  The top is 0.15 m above
            the camera, so a body's top edge lies just above the horizon.
        body_sections: Polygon sections of the trimesh cylinder (16: the silhouette of a
            16-gon differs from a circle's by < 2 % in width).

    Detector (a simulated monocular 3D detector on the rendered visibility; ``visible`` counts
    the pixels of the body in the instance image, ``in_image`` the un-occluded area inside the
    image, ``full`` the un-occluded area of the whole projected silhouette):

    Attributes:
        min_pixels: A body with fewer visible pixels is never detected (a detector cannot see
            a 20-pixel sliver).
        pixel_scale: Detection probability factor ``1 - exp(-visible / pixel_scale)`` for small
            bodies (at 100 px, the paper's visibility threshold, the factor is 0.86).
        p_detect_max: Detection probability, in one image, of a fully visible, large body
            (0.7 from the calibration above; AP_2D of DD3D in the paper is 0.91-0.97, but AP
            integrates over all score thresholds).
        occlusion_power: Exponent ``a`` of ``(1 - occlusion) ** a`` (occlusion = 1 - visible /
            in_image).  Misses grow quickly with occlusion.
        truncation_power: Exponent ``b`` of ``(1 - truncation) ** b`` (truncation = 1 -
            in_image / full, the part cut off by the image border).
        detect_pair_share: Share (0..1) of the variance of the latent detection variable
            that an ego keeps for one pedestrian (its detectability); the rest is drawn anew
            each image.  Each image keeps its detection probability, but misses of a pair are
            correlated over the window (0.6, from the calibration above).
        depth_sigma0: Depth error standard deviation at zero distance (m).
        depth_sigma_rel: Growth of the depth error standard deviation per metre of depth
            (monocular 3D detection is weak in depth; AP_BEV is about half of AP_2D in the
            paper).  6 % of the distance (0.35 m at 5 m), from the calibration above.
        depth_bias_share: Share (0..1) of the depth error variance that is a bias an ego keeps
            for one pedestrian; the rest is drawn anew each frame.
        lateral_sigma0: Lateral (image-plane) error standard deviation at zero distance (m).
        lateral_sigma_rel: Growth of the lateral error standard deviation per metre of depth
            (1 %: the bearing of a box is precise to a few pixels, unlike its depth).
        heading_sigma: Standard deviation of the detected heading error (radians, about
            17 degrees: the orientation of a walking person from one image is coarse).
        heading_flip_prob: Probability that the detected heading is reversed (front/back
            confusion of a 3D box).
        false_positive_rate: Mean number of false positives per image (Poisson); 0.05 keeps
            them rare (about 2 % of the detections), as a detector with AP_2D > 0.9 has.
        false_positive_max_depth: False positives are placed uniformly in the horizontal FOV at
            depths between 1 m and this value (m).

    Tracker (per window over the 8 observed frames; constant-velocity Kalman filter on the
    ground plane with BEV IoU association and Hungarian assignment, after the probabilistic 3D
    MOT tracker used in the paper):

    Attributes:
        track_box_size: Side (m) of the axis-aligned BEV footprint box used for IoU
            association.  Larger than the body (1.0 m) so that detections with depth noise
            still overlap their track's prediction; 0.7-0.8 m fragmented tracks (calibration).
        iou_threshold: Smallest BEV IoU of an accepted association.
        min_hits: A track is kept (confirmed) only once it has been matched this many times
            (2: one detection is no track; the assembly's k = 3 filter comes after).
        max_age: A track is deleted after more than this many consecutive unmatched steps
            (2: it may coast through one or two missed or occluded frames, as in SORT).
        process_noise: Variance (m^2/s^3) of the white-noise acceleration of the constant
            velocity model (filterpy ``Q_discrete_white_noise``); 1.0 lets a walker change
            speed by about 1 m/s within a second.
        measurement_sigma: Standard deviation (m) of the isotropic measurement noise ``R``,
            the detector's depth error at 7.5 m (0.05 + 0.06 * 7.5 = 0.5 m).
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
    body_height: float = 1.75
    body_sections: int = 16

    min_pixels: int = 20
    pixel_scale: float = 50.0
    p_detect_max: float = 0.7
    detect_pair_share: float = 0.6
    occlusion_power: float = 2.0
    truncation_power: float = 1.0
    depth_sigma0: float = 0.05
    depth_sigma_rel: float = 0.06
    depth_bias_share: float = 0.9
    lateral_sigma0: float = 0.03
    lateral_sigma_rel: float = 0.01
    heading_sigma: float = 0.3
    heading_flip_prob: float = 0.05
    false_positive_rate: float = 0.05
    false_positive_max_depth: float = 15.0

    track_box_size: float = 1.0
    iou_threshold: float = 0.01
    min_hits: int = 2
    max_age: int = 2
    process_noise: float = 1.0
    measurement_sigma: float = 0.5
    init_velocity_sigma: float = 1.5

    def __post_init__(self) -> None:
        positive = ("image_width", "image_height", "focal_px", "camera_height", "near_plane",
                    "body_radius", "body_height", "pixel_scale", "track_box_size",
                    "measurement_sigma", "init_velocity_sigma", "false_positive_max_depth")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionParams.{name} must be > 0, got "
                                 f"{getattr(self, name)!r}")
        for name in ("p_detect_max", "heading_flip_prob", "depth_bias_share",
                     "detect_pair_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PerceptionParams.{name} must be in [0, 1], got "
                                 f"{getattr(self, name)!r}")
        if self.body_sections < 3 or self.min_hits < 1 or self.max_age < 0:
            raise ValueError("PerceptionParams: body_sections >= 3, min_hits >= 1 and "
                             "max_age >= 0 are required")
        if self.false_positive_max_depth <= 1.0:
            raise ValueError("PerceptionParams.false_positive_max_depth must be > 1 m")

    def to_dict(self) -> dict[str, float | int]:
        """Return every parameter as a plain JSON-ready dict."""
        return asdict(self)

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
