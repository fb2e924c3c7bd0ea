"""OCamCalib (Scaramuzza's toolbox) `calib_results.txt`, one file per camera.

After '#' comment lines the file holds, in order: the forward polynomial `ss` (count, then a0, a1, ...
ascending; a0 < 0), the inverse polynomial `invpol` (count, then ascending coefficients), the distortion
centre "row column" starting from 0 (C convention), the affine parameters "c d e", and the image size
"height width". This is exactly rigsim's `OcamCamera` (spec 3.3-3.5: the ray (u, v, f(rho)) of OCamCalib is
rigsim's (v, u, -f) with x right, y down, z forward). OCamCalib calibrates each camera alone: the poses come
from another rig (`--poses`, a preset or config.yaml with as many cameras), taken as the file frame.
"""

from __future__ import annotations

from pathlib import Path

from omnicore.errors import show

from ..cameras import CameraError, OcamCamera
from ..config import MAX_POLY_COEFFS
from ..rig import Rig
from ._common import CalibError, ImportedCamera, fmt_float, image_size, read_text

FORMAT = "ocamcalib"


def _numbers(path, what: str, line_no: int, line: str, count: int | None = None) -> list[float]:
    try:
        vals = [float(t) for t in line.split()]
    except ValueError:
        raise CalibError(f"{path}: line {line_no}: field '{what}': expected numbers, got {show(line)}") from None
    if not all(v == v and abs(v) != float("inf") for v in vals):
        raise CalibError(f"{path}: line {line_no}: field '{what}': expected finite numbers, got {show(line)}")
    if count is not None and len(vals) != count:
        raise CalibError(f"{path}: line {line_no}: field '{what}': expected {count} numbers, got {len(vals)}")
    return vals


def _poly(path, what: str, line_no: int, line: str) -> tuple[float, ...]:
    vals = _numbers(path, what, line_no, line)
    if not vals or vals[0] != int(vals[0]) or not 2 <= vals[0] <= MAX_POLY_COEFFS:
        raise CalibError(
            f"{path}: line {line_no}: field '{what}': expected the coefficient count (2 to {MAX_POLY_COEFFS}) first, "
            f"got {show(line)}"
        )
    if len(vals) - 1 != int(vals[0]):
        raise CalibError(
            f"{path}: line {line_no}: field '{what}': expected {int(vals[0])} coefficients after the count, got {len(vals) - 1}"
        )
    return tuple(vals[1:])


def read_one(path: Path, index: int) -> ImportedCamera:
    lines = [
        (i + 1, line.strip())
        for i, line in enumerate(read_text(path).splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    fields = (
        "ss (forward polynomial)",
        "invpol (inverse polynomial)",
        "center (row, column)",
        "affine (c, d, e)",
        "image size (height, width)",
    )
    if len(lines) < 5:
        raise CalibError(f"{path}: expected 5 data lines ({', '.join(fields)}), got {len(lines)}")
    (n1, l1), (n2, l2), (n3, l3), (n4, l4), (n5, l5) = lines[:5]
    poly = _poly(path, "ss", n1, l1)
    inv = _poly(path, "invpol", n2, l2)
    xc, yc = _numbers(path, "center", n3, l3, 2)
    c, d, e = _numbers(path, "affine", n4, l4, 3)
    h, w = _numbers(path, "image size", n5, l5, 2)
    size = image_size(path, "image size (height width)", w, h)
    params = {"poly": poly, "inv_poly": inv, "center_rc": (xc, yc), "affine": (c, d, e)}
    return ImportedCamera(OcamCamera, params, size, None, f"camera {index + 1} ({path.name}, ocamcalib)")


def read(paths: list[Path], poses: Rig) -> list[ImportedCamera]:
    if len(paths) != len(poses.poses):
        raise CalibError(
            f"--poses: the pose rig has {len(poses.poses)} cameras but {len(paths)} calib_results files were given"
        )
    cams = [read_one(p, i) for i, p in enumerate(paths)]
    for c, pose in zip(cams, poses.poses):
        c.ref_from_cam = pose.cam_to_rig_matrix()
    return cams


def write(rig: Rig, out: Path) -> tuple[dict[Path, bytes], list[str]]:
    """`out` is a folder: calib_results_cam{k}.txt per camera (the poses are not part of the format)."""
    files, warnings = {}, []
    for i, cam in enumerate(rig.cameras):
        if isinstance(cam, OcamCamera):
            ocam = cam
        else:
            try:
                ocam = cam.to_ocam()
            except CameraError as exc:
                raise CalibError(f"camera {i + 1} ({cam.model_name}): cannot be written as OCamCalib: {exc}") from None
            extra = " (its radial part: OCam has no tangential distortion)" if cam.model_name == "mei" else ""
            warnings.append(
                f"camera {i + 1} ({cam.model_name}) written as a fitted OCam polynomial{extra}, within 0.001 px of the exact model"
                if not extra
                else f"camera {i + 1} ({cam.model_name}) written as a fitted OCam polynomial{extra}"
            )
        lines = [
            "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These are used by cam2world",
            "",
            " ".join([str(len(ocam.poly)), *map(fmt_float, ocam.poly)]),
            "",
            "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). These are used by world2cam",
            "",
            " ".join([str(len(ocam.inv_poly)), *map(fmt_float, ocam.inv_poly)]),
            "",
            '#center: "row" and "column", starting from 0 (C convention)',
            "",
            " ".join(map(fmt_float, ocam.center_rc)),
            "",
            '#affine parameters "c", "d", "e"',
            "",
            " ".join(map(fmt_float, ocam.affine)),
            "",
            '#image size: "height" and "width"',
            "",
            f"{cam.height} {cam.width}",
            "",
        ]
        files[out / f"calib_results_cam{i + 1}.txt"] = "\n".join(lines).encode()
    warnings.append("OCamCalib stores no poses: give the rig's poses again on import (--poses)")
    return files, warnings
