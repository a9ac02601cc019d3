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
#: Seconds per step of the resampled ``eth`` scene content (REFERENCE.md "Data").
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
        p_detect_max: Detection probability of a fully visible, large body (AP_2D of DD3D in
            the paper is 0.91-0.97).
        occlusion_power: Exponent ``a`` of ``(1 - occlusion) ** a`` (occlusion = 1 - visible /
            in_image).  Misses grow quickly with occlusion.
        truncation_power: Exponent ``b`` of ``(1 - truncation) ** b`` (truncation = 1 -
            in_image / full, the part cut off by the image border).
        depth_sigma0: Depth error standard deviation at zero distance (m).
        depth_sigma_rel: Growth of the depth error standard deviation per metre of depth
            (monocular 3D detection is weak in depth; AP_BEV is about half of AP_2D in the
            paper).
        lateral_sigma0: Lateral (image-plane) error standard deviation at zero distance (m).
        lateral_sigma_rel: Growth of the lateral error standard deviation per metre of depth.
        heading_sigma: Standard deviation of the detected heading error (radians).
        heading_flip_prob: Probability that the detected heading is reversed (front/back
            confusion of a 3D box).
        false_positive_rate: Mean number of false positives per image (Poisson).
        false_positive_max_depth: False positives are placed uniformly in the horizontal FOV at
            depths between 1 m and this value (m).

    Tracker (per window over the 8 observed frames; constant-velocity Kalman filter on the
    ground plane with BEV IoU association and Hungarian assignment, after the probabilistic 3D
    MOT tracker used in the paper):

    Attributes:
        track_box_size: Side (m) of the axis-aligned BEV footprint box used for IoU
            association.  Larger than the body so that detections with depth noise still
            overlap their track's prediction.
        iou_threshold: Smallest BEV IoU of an accepted association.
        min_hits: A track is kept (confirmed) only once it has been matched this many times.
        max_age: A track is deleted after this many consecutive unmatched steps.
        process_noise: Variance (m^2/s^3) of the white-noise acceleration of the constant
            velocity model (filterpy ``Q_discrete_white_noise``).
        measurement_sigma: Standard deviation (m) of the isotropic measurement noise ``R``.
        init_velocity_sigma: Standard deviation (m/s) of the initial velocity of a new track.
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
    p_detect_max: float = 0.95
    occlusion_power: float = 2.0
    truncation_power: float = 1.0
    depth_sigma0: float = 0.05
    depth_sigma_rel: float = 0.08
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
