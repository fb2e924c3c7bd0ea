"""Named rigs.

* `omnimvs-urban`: the exact calibration of the Sunny sample (`shared/reference/sunny_single/config.yaml`):
  four OCam 220-degree fisheyes, 768x800, 0.6 m from the centre, min depth 1.65 m.
* `itbt`: the real captured rig of `shared/reference/itbt_sample/config.yaml` (1532x1600, ~0.21 m).
* `equidistant-220`: a synthetic ring of ideal equidistant 220-degree fisheyes with configurable
  radius (camera distance from the rig centre; opposite baseline = 2 radius, adjacent baseline of the
  four-camera ring = sqrt(2) radius), camera count and image size.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np

from ..cameras import EquidistantCamera
from ..config import MAX_CAMERAS, MAX_IMAGE_SIDE_PX, ConfigError, RigConfig, read_config
from ..rig import Pose, Rig

PRESET_NAMES = ("omnimvs-urban", "itbt", "equidistant-220")
MIN_RING_RADIUS_M = 0.01
"""Smallest camera distance from the rig centre of a synthetic ring (1 cm: below it the cameras nearly coincide
and nothing triangulates)."""


def _packaged(name: str) -> RigConfig:
    with resources.as_file(resources.files(__package__) / f"{name}.yaml") as p:
        return read_config(p)


def equidistant_ring(
    radius_m: float = 0.6,
    num_cameras: int = 4,
    image_size: tuple[int, int] = (768, 800),
    fov_deg: float = 220.0,
    min_depth_m: float = 1.65,
    fill: float = 0.995,
) -> RigConfig:
    """N equidistant fisheyes on a horizontal circle, optical axes pointing outwards, camera 1 to the front
    (+Z) and the others clockwise seen from above (front, right, back, left for N = 4: spec 4.2).

    The focal length puts the `fov_deg` circle at `fill` times the half image height.
    """
    if isinstance(num_cameras, bool) or not isinstance(num_cameras, int) or not 2 <= num_cameras <= MAX_CAMERAS:
        raise ValueError(f"n: an equidistant ring has 2 to {MAX_CAMERAS} cameras, got {num_cameras}")
    if not (isinstance(fov_deg, int | float) and 0 < fov_deg < 360):
        raise ValueError(f"fov: expected a full field of view in degrees, in (0, 360), got {fov_deg}")
    if not (isinstance(min_depth_m, int | float) and math.isfinite(min_depth_m) and min_depth_m > 0):
        raise ValueError(f"min depth: expected a positive distance in metres, got {min_depth_m}")
    if not (isinstance(radius_m, int | float) and math.isfinite(radius_m) and radius_m >= MIN_RING_RADIUS_M):
        raise ValueError(
            f"radius: expected a camera distance from the rig centre of at least {MIN_RING_RADIUS_M} m "
            f"(the cameras must not coincide), got {radius_m}"
        )
    h, w = image_size
    if not all(isinstance(v, int) and 1 <= v <= MAX_IMAGE_SIDE_PX for v in (h, w)):
        raise ValueError(f"image size: expected [height, width] of 1 to {MAX_IMAGE_SIDE_PX} pixels, got {image_size}")
    focal = fill * (h / 2) / math.radians(fov_deg / 2)
    cam = EquidistantCamera(
        image_size=(h, w), max_fov_deg=fov_deg, focal_px=focal, principal_point=((w - 1) / 2, (h - 1) / 2)
    )
    poses = []
    for k in range(num_cameras):
        yaw = 2 * math.pi * k / num_cameras  # rotation about +Y (down): front -> right -> back -> left
        centre = radius_m * np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        poses.append(Pose(rotvec=(0.0, yaw, 0.0), translation_m=tuple(float(v) for v in centre)))
    rig = Rig(tuple([cam] * num_cameras), tuple(poses))
    return RigConfig.from_rig(rig, min_depth_m=min_depth_m, img_fmt="cam%d/%05d.png")


def load_rig(spec: str, **kwargs) -> RigConfig:
    """A preset name (see PRESET_NAMES) or a path to an OmniMVS config.yaml."""
    if spec in ("omnimvs-urban", "itbt"):
        if kwargs:
            raise ConfigError(f"rig preset {spec!r} takes no parameters, got {sorted(kwargs)}")
        return _packaged(spec)
    if spec == "equidistant-220":
        return equidistant_ring(**kwargs)
    p = Path(spec)
    if p.is_dir():
        p = p / "config.yaml"
    if p.is_file():
        return read_config(p)
    raise ConfigError(
        f"--rig: unknown rig {spec!r}: expected one of {list(PRESET_NAMES)} or a path to a config.yaml (or the "
        "folder holding it); no such preset or file"
    )
