"""Rigs from (and to) the calibration tools people use: Kalibr, Basalt, OpenCV, COLMAP, OCamCalib.

`import_rig(paths, fmt, ...)` reads a calibration into a `RigConfig` (write it with `rigsim.write_config`);
`export_rig(cfg, fmt, out)` writes a rig in a tool's format. One module per tool; frames, axes and pixel
conventions of each are in its docstring and in docs/rig-contract.md ("Rigs from calibration tools").
Every file is untrusted: size limits, YAML through `omnicore.typed.safe_load_yaml`, JSON through `json`,
every field checked, and a one-line `CalibError` (a `UserError`) naming the file and the field.
No Mitsuba, no torch.
"""

from __future__ import annotations

import os
from pathlib import Path

from omnicore.errors import show
from omnicore.files import atomic_write_bytes

from ..config import RigConfig
from ..rig import Rig
from . import basalt, colmap, kalibr, ocamcalib, opencv
from ._common import (
    DEFAULT_MAX_FOV_DEG,
    DEFAULT_MIN_DEPTH_M,
    MAX_CALIB_BYTES,
    RIG_FRAMES,
    CalibError,
    ImportedCamera,
    UnsupportedModel,
    build_rig,
)

FORMATS = {
    "kalibr": kalibr,
    "basalt": basalt,
    "opencv": opencv,
    "colmap": colmap,
    "ocamcalib": ocamcalib,
}
"""Format name -> its module (read(paths, ...) -> cameras; write(rig, out) -> ({path: bytes}, warnings))."""
FOLDER_FORMATS = ("colmap", "ocamcalib")
"""Formats made of several files: `export_rig`'s `out` is a folder."""
FORMAT_HELP = {
    "kalibr": "Kalibr camchain.yaml (pinhole-radtan, pinhole-equi, pinhole-fov, omni-radtan, omni-none, ds, eucm)",
    "basalt": "Basalt calibration JSON (kb4, ds, eucm, ucm, fov)",
    "opencv": "cv2.fisheye / cv2.omnidir calibration in a cv2.FileStorage YAML or JSON file",
    "colmap": "COLMAP text model: a folder with cameras.txt and images.txt "
    "(OPENCV_FISHEYE, RADIAL_FISHEYE, SIMPLE_RADIAL_FISHEYE, FOV)",
    "ocamcalib": "OCamCalib calib_results.txt, one file per camera (poses from --poses)",
}


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise CalibError(f"--format: expected one of {list(FORMATS)}, got {show(fmt)}")


def import_rig(
    paths: list[str | os.PathLike],
    fmt: str,
    *,
    max_fov_deg: float = DEFAULT_MAX_FOV_DEG,
    rig_frame: str = "centroid",
    min_depth_m: float = DEFAULT_MIN_DEPTH_M,
    poses: Rig | None = None,
) -> tuple[RigConfig, list[str]]:
    """Read a calibration: (the rig as a RigConfig, warnings to show the user).

    max_fov_deg: the lenses' full field of view (220 for the suite's fisheyes), clamped per camera to what its
    model reaches, with a warning naming the camera and the angle. rig_frame: 'centroid' (axes of the first
    camera, origin at the mean camera centre), 'cam0' or 'file' (the file's own frame). poses: for OCamCalib,
    which stores no poses, the rig whose camera poses to use (taken as the file frame).
    """
    _check_format(fmt)
    files = [Path(p) for p in paths]
    if not files:
        raise CalibError(f"{fmt}: no calibration file given")
    if rig_frame not in RIG_FRAMES:
        raise CalibError(f"--rig-frame: expected one of {list(RIG_FRAMES)}, got {show(rig_frame)}")
    if fmt == "ocamcalib":
        if poses is None:
            raise CalibError("ocamcalib: calib_results.txt holds no poses; give the rig's poses with --poses RIG")
        cams = ocamcalib.read(files, poses)
    else:
        if poses is not None:
            raise CalibError(f"--poses: only for --format ocamcalib; {fmt} files carry their own poses")
        cams = FORMATS[fmt].read(files, rig_frame)
    source = files[0] if len(files) == 1 else files[0].parent
    return build_rig(source, cams, max_fov_deg=max_fov_deg, rig_frame=rig_frame, min_depth_m=min_depth_m)


def export_files(cfg: RigConfig, fmt: str, out: str | os.PathLike) -> tuple[dict[Path, bytes], list[str]]:
    """The files `export_rig` would write ({path: bytes}) and its warnings; nothing is written."""
    _check_format(fmt)
    return FORMATS[fmt].write(cfg.rig, Path(out))


def export_rig(cfg: RigConfig, fmt: str, out: str | os.PathLike) -> tuple[list[Path], list[str]]:
    """Write the rig in a tool's format at `out` (a folder for colmap and ocamcalib), each file atomically;
    every camera is converted before the first file is written. Returns (files written, warnings)."""
    files, warnings = export_files(cfg, fmt, out)
    for path, data in files.items():
        atomic_write_bytes(path, data)
    return list(files), warnings


__all__ = [
    "FORMATS",
    "FOLDER_FORMATS",
    "FORMAT_HELP",
    "RIG_FRAMES",
    "MAX_CALIB_BYTES",
    "CalibError",
    "UnsupportedModel",
    "ImportedCamera",
    "import_rig",
    "export_files",
    "export_rig",
]
