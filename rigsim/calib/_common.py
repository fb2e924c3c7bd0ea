"""What every calibration format shares: reading untrusted files, checked numbers, poses, the rig frame,
clamping the field of view to what a model reaches. No Mitsuba, no torch."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from omnicore.errors import UserError, show
from omnicore.files import read_text_capped
from omnicore.typed import safe_load_yaml

from ..cameras import CameraError, CameraModel
from ..config import MAX_CAMERAS, MAX_IMAGE_SIDE_PX, OCAM_COMPAT_TOL_PX, RigConfig, ocam_compat
from ..rig import Pose, Rig

MAX_CALIB_BYTES = 1024 * 1024
"""Largest calibration file read (Kalibr, Basalt, OpenCV, OCamCalib, COLMAP cameras.txt): a rig's calibration
is a few kB; Basalt's vignette tables make it tens of kB."""
MAX_COLMAP_IMAGES_BYTES = 64 * 1024 * 1024
"""Largest COLMAP images.txt read: a reconstruction lists every image with its 2-D points (read line by line)."""
RIG_FRAMES = ("centroid", "cam0", "file")
"""How the rig frame is chosen on import (docs/rig-contract.md, 'Rigs from calibration tools')."""
DEFAULT_MAX_FOV_DEG = 220.0
DEFAULT_MIN_DEPTH_M = 1.65
FOV_MARGIN_DEG = 0.5
"""A field of view clamped to a model's reach stays this far inside it (the edge is where it folds back)."""


class CalibError(UserError, ValueError):
    """A calibration file that cannot be used: the message names the file, the field and what was expected."""


def err(path, field_name: str, expected: str, got: Any) -> CalibError:
    return CalibError(f"{path}: field '{field_name}': expected {expected}, got {show(got)}")


def read_text(path: str | os.PathLike, limit: int = MAX_CALIB_BYTES) -> str:
    """The file's text: at most `limit` bytes, UTF-8, or a CalibError naming the file."""
    return read_text_capped(
        path, CalibError, limit, "a rig calibration is a few kB (wrong file?)", "expected a text calibration file"
    )


def load_yaml(path, text: str) -> Any:
    import yaml

    try:
        return safe_load_yaml(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CalibError(f"{path}: not valid YAML: {first}") from None


def num(path, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise err(path, name, "a number", value)
    if not math.isfinite(float(value)):
        raise err(path, name, "a finite number", value)
    return float(value)


def num_list(path, name: str, value: Any, length: int | None = None) -> list[float]:
    if not isinstance(value, list | tuple):
        raise err(path, name, "a list of numbers" if length is None else f"a list of {length} numbers", value)
    if length is not None and len(value) != length:
        raise err(path, name, f"a list of {length} numbers", value)
    return [num(path, f"{name}[{i}]", v) for i, v in enumerate(value)]


def image_size(path, name: str, width: Any, height: Any) -> tuple[int, int]:
    """(height, width) from two numbers that must be positive integers of at most MAX_IMAGE_SIDE_PX."""
    w, h = num(path, name, width), num(path, name, height)
    if not (w == int(w) and h == int(h) and 0 < w <= MAX_IMAGE_SIDE_PX and 0 < h <= MAX_IMAGE_SIDE_PX):
        raise err(
            path, name, f"width and height as positive integers of at most {MAX_IMAGE_SIDE_PX} px", [width, height]
        )
    return int(h), int(w)


def rigid(path, name: str, matrix: Any) -> np.ndarray:
    """A 4x4 rigid transform (list of 4 rows, or a flat 16-list) checked: rotation orthonormal, det +1."""
    rows = matrix
    if isinstance(matrix, list) and len(matrix) == 16 and not isinstance(matrix[0], list):
        rows = [matrix[4 * i : 4 * i + 4] for i in range(4)]
    if not isinstance(rows, list) or len(rows) != 4:
        raise err(path, name, "a 4x4 transform (4 rows of 4 numbers)", matrix)
    m = np.array([num_list(path, f"{name}[{i}]", r, 4) for i, r in enumerate(rows)])
    return rigid_from_rt(path, name, m[:3, :3], m[:3, 3], last_row=m[3])


def rigid_from_rt(path, name: str, rotation: np.ndarray, translation, last_row=None) -> np.ndarray:
    rot = np.asarray(rotation, dtype=np.float64)
    if last_row is not None and not np.allclose(last_row, [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise err(path, name, "a rigid transform with last row [0, 0, 0, 1]", np.asarray(last_row).tolist())
    if not (np.allclose(rot.T @ rot, np.eye(3), atol=1e-5) and np.linalg.det(rot) > 0):
        raise err(path, name, "a rotation (orthonormal, determinant +1)", rot.round(6).tolist())
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = np.asarray(translation, dtype=np.float64)
    return out


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def pose_matrix(pose: Pose) -> np.ndarray:
    """Camera-to-rig 4x4 of a rigsim pose."""
    return pose.cam_to_rig_matrix()


@dataclass
class ImportedCamera:
    """One camera as a calibration file describes it, before the rig frame is chosen.

    model: a class of rigsim.cameras; params: its parameters (without image_size and max_fov_deg);
    image_size: (height, width); ref_from_cam: 4x4 camera-to-reference transform (the file's own frame:
    Kalibr's cam0 or IMU, Basalt's IMU, COLMAP's world, OpenCV's reference), or None when the file has none;
    label: how the file names the camera and its model, for messages ("cam1 (kalibr ds-none)").
    """

    model: type[CameraModel]
    params: dict[str, Any]
    image_size: tuple[int, int]
    ref_from_cam: np.ndarray | None
    label: str
    notes: list[str] = field(default_factory=list)


def build_camera(path, cam: ImportedCamera, max_fov_deg: float) -> tuple[CameraModel, list[str]]:
    """The rigsim camera with `max_fov_deg` clamped to what the parameters reach, and the warnings to print."""
    cam.params = {  # plain Python floats (numpy scalars from matrices would not serialise to YAML)
        k: tuple(float(x) for x in v) if isinstance(v, tuple | list | np.ndarray) else float(v)
        for k, v in cam.params.items()
    }
    try:
        probe = cam.model(image_size=cam.image_size, max_fov_deg=1.0, **cam.params)
    except CameraError as exc:
        raise CalibError(f"{path}: {cam.label}: {exc}") from None
    warnings = list(cam.notes)
    limit = probe.fov_limit_deg()
    fov = float(max_fov_deg)
    if limit < fov + FOV_MARGIN_DEG:
        reach = math.floor((limit - FOV_MARGIN_DEG) * 10.0) / 10.0
        if reach < 1.0:
            raise CalibError(f"{path}: {cam.label}: the model's parameters reach no field of view ({limit:.2f} deg)")
        warnings.append(
            f"{cam.label}: the model reaches only {reach:.1f} deg of the requested {fov:g} deg field of view "
            f"(its parameters fold back or leave the model's domain beyond); max_fov set to {reach:.1f} deg"
        )
        fov = reach
    try:
        return cam.model(image_size=cam.image_size, max_fov_deg=fov, **cam.params), warnings
    except CameraError as exc:
        raise CalibError(f"{path}: {cam.label}: {exc}") from None


def build_rig(
    path,
    cameras: list[ImportedCamera],
    *,
    max_fov_deg: float = DEFAULT_MAX_FOV_DEG,
    rig_frame: str = "centroid",
    min_depth_m: float = DEFAULT_MIN_DEPTH_M,
) -> tuple[RigConfig, list[str]]:
    """A RigConfig from imported cameras: fields of view clamped, poses in the chosen rig frame.

    rig_frame 'centroid': axes of the first camera, origin at the mean of the camera centres (the OmniMVS
    rigs' frame); 'cam0': the first camera's frame; 'file': the file's own reference frame.
    """
    if rig_frame not in RIG_FRAMES:
        raise CalibError(f"--rig-frame: expected one of {list(RIG_FRAMES)}, got {show(rig_frame)}")
    if not (math.isfinite(max_fov_deg) and 0 < max_fov_deg < 360):
        raise CalibError(f"--max-fov: expected a full field of view in degrees, in (0, 360), got {max_fov_deg}")
    if not (math.isfinite(min_depth_m) and min_depth_m > 0):
        raise CalibError(f"--min-depth: expected a positive distance in metres, got {min_depth_m}")
    if len(cameras) < 2:
        raise CalibError(f"{path}: a rig needs at least 2 cameras, the calibration has {len(cameras)}")
    if len(cameras) > MAX_CAMERAS:
        raise CalibError(f"{path}: at most {MAX_CAMERAS} cameras, the calibration has {len(cameras)}")
    missing = [c.label for c in cameras if c.ref_from_cam is None]
    if missing:
        raise CalibError(f"{path}: no pose for {', '.join(missing)}")
    ref = [np.asarray(c.ref_from_cam, dtype=np.float64) for c in cameras]
    if rig_frame == "file":
        rig_from_cam = ref
    else:
        cam0_from_ref = invert(ref[0])
        rig_from_cam = [cam0_from_ref @ t for t in ref]
        if rig_frame == "centroid":
            centroid = np.mean([t[:3, 3] for t in rig_from_cam], axis=0)
            for t in rig_from_cam:
                t[:3, 3] -= centroid
    built, warnings = [], []
    for c in cameras:
        cam, w = build_camera(path, c, max_fov_deg)
        built.append(cam)
        warnings += w
    poses = tuple(Pose.from_matrix(t[:3, :3], t[:3, 3]) for t in rig_from_cam)
    rig = Rig(tuple(built), poses)
    cfg = RigConfig.from_rig(rig, min_depth_m=float(min_depth_m))
    for entry, c in zip(cfg.cameras, cameras):
        if entry.camera.model_name != "ocam" and ocam_compat(entry.camera) is None:
            warnings.append(
                f"{c.label}: no OCam polynomial fits this lens within {OCAM_COMPAT_TOL_PX[-1]} px, so config.yaml "
                f"carries only the exact {entry.camera.model_name} model (rigsim reads it; the reference OmniMVS "
                "loaders, which read only OCam, cannot)"
            )
    return cfg, warnings


class UnsupportedModel(CalibError):
    """A camera model the target format cannot express."""


def unsupported(fmt: str, index: int, cam: CameraModel, accepted: str) -> UnsupportedModel:
    return UnsupportedModel(
        f"camera {index + 1} ({cam.model_name} model): {fmt} cannot express it; {fmt} takes {accepted}"
    )


def fmt_float(v: float) -> str:
    """The shortest text that reads back as the same double."""
    return repr(float(v))


__all__ = [
    "CalibError",
    "ImportedCamera",
    "build_rig",
    "MAX_CALIB_BYTES",
    "MAX_COLMAP_IMAGES_BYTES",
    "RIG_FRAMES",
]
