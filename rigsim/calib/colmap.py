"""COLMAP text models: `cameras.txt` (intrinsics) and `images.txt` (poses), in one folder.

cameras.txt: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...` with MODEL one of OPENCV_FISHEYE (fx, fy, cx, cy,
k1..k4), RADIAL_FISHEYE (f, cx, cy, k1, k2), SIMPLE_RADIAL_FISHEYE (f, cx, cy, k) (all Kannala-Brandt) and FOV
(fx, fy, cx, cy, omega). images.txt: per image a line `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME` and a
line of 2-D points (ignored). The quaternion and translation are WORLD-TO-CAMERA: x_cam = R(q) x_world + t,
so the camera centre is -R^T t. COLMAP's pixel convention puts the centre of the top-left pixel at
(0.5, 0.5); rigsim's at (0, 0): principal points move by half a pixel both ways. Camera axes: x right,
y down, z forward, as rigsim's.

Which images make the rig: if every camera has exactly one image, those; otherwise the first image file
name (without its folder, e.g. 00001.png in cam1/00001.png and cam2/00001.png) that every camera has.
The file's own frame is COLMAP's world frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from omnicore.errors import show

from ..cameras import CameraModel, EquidistantCamera, FovCamera, KannalaBrandtCamera
from ..rig import Rig
from ._common import (
    MAX_CALIB_BYTES,
    MAX_CAMERAS,
    MAX_COLMAP_IMAGES_BYTES,
    CalibError,
    ImportedCamera,
    fmt_float,
    image_size,
    invert,
    read_text,
    rigid_from_rt,
    unsupported,
)

FORMAT = "colmap"
PIXEL_SHIFT = 0.5
"""COLMAP principal point minus rigsim's, in pixels (both coordinates)."""
_PARAMS = {
    "OPENCV_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
    "RADIAL_FISHEYE": ("f", "cx", "cy", "k1", "k2"),
    "SIMPLE_RADIAL_FISHEYE": ("f", "cx", "cy", "k"),
    "FOV": ("fx", "fy", "cx", "cy", "omega"),
}


def _float(path, line_no: int, name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise CalibError(f"{path}: line {line_no}: field '{name}': expected a number, got {show(text)}") from None
    if not np.isfinite(v):
        raise CalibError(f"{path}: line {line_no}: field '{name}': expected a finite number, got {show(text)}")
    return v


def _data_lines(text: str) -> list[tuple[int, str]]:
    return [(i + 1, line.strip()) for i, line in enumerate(text.splitlines()) if not line.lstrip().startswith("#")]


def _read_cameras(path: Path) -> dict[int, ImportedCamera]:
    cams: dict[int, ImportedCamera] = {}
    for line_no, line in _data_lines(read_text(path)):
        if not line:
            continue
        parts = line.split()
        if len(parts) < 4:
            raise CalibError(
                f"{path}: line {line_no}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...', got {show(line)}"
            )
        if not parts[0].isdigit():
            raise CalibError(
                f"{path}: line {line_no}: field 'CAMERA_ID': expected a positive integer, got {show(parts[0])}"
            )
        cam_id, model = int(parts[0]), parts[1]
        if model not in _PARAMS:
            raise CalibError(
                f"{path}: line {line_no}: field 'MODEL': expected one of {sorted(_PARAMS)}, got {show(model)}"
            )
        names = _PARAMS[model]
        if len(parts) != 4 + len(names):
            raise CalibError(
                f"{path}: line {line_no}: field 'PARAMS': expected {len(names)} numbers for {model} "
                f"({', '.join(names)}), got {len(parts) - 4}"
            )
        size = image_size(
            path,
            f"line {line_no} WIDTH/HEIGHT",
            _float(path, line_no, "WIDTH", parts[2]),
            _float(path, line_no, "HEIGHT", parts[3]),
        )
        v = {n: _float(path, line_no, n, t) for n, t in zip(names, parts[4:])}
        pp = (v["cx"] - PIXEL_SHIFT, v["cy"] - PIXEL_SHIFT)
        if model == "FOV":
            cls: type[CameraModel] = FovCamera
            params = {"focal_px": (v["fx"], v["fy"]), "principal_point": pp, "w": v["omega"]}
        else:
            focal = (v["fx"], v["fy"]) if "fx" in v else (v["f"], v["f"])
            k = tuple(v.get(n, 0.0) for n in ("k1", "k2", "k3", "k4")) if "k1" in v else (v["k"], 0.0, 0.0, 0.0)
            cls, params = KannalaBrandtCamera, {"focal_px": focal, "principal_point": pp, "k": k}
        if cam_id in cams:
            raise CalibError(f"{path}: line {line_no}: field 'CAMERA_ID': camera {cam_id} is listed twice")
        if len(cams) >= MAX_CAMERAS:
            raise CalibError(f"{path}: more than {MAX_CAMERAS} cameras")
        cams[cam_id] = ImportedCamera(cls, params, size, None, f"camera {cam_id} (colmap {model})")
    return cams


def _read_images(path: Path, cam_ids: set[int]) -> list[tuple[int, str, np.ndarray]]:
    """(camera id, image name, camera-to-world 4x4) per image, in file order."""
    lines = _data_lines(read_text(path, MAX_COLMAP_IMAGES_BYTES))
    while lines and not lines[-1][1]:  # trailing blank lines after the last points line
        lines.pop()
    images = []
    for line_no, line in lines[0::2]:  # each image line is followed by its POINTS2D line
        parts = line.split()
        if len(parts) < 10:
            raise CalibError(
                f"{path}: line {line_no}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got {show(line)}"
            )
        qw, qx, qy, qz, tx, ty, tz = (
            _float(path, line_no, n, t) for n, t in zip(("QW", "QX", "QY", "QZ", "TX", "TY", "TZ"), parts[1:8])
        )
        if not parts[8].isdigit() or int(parts[8]) not in cam_ids:
            raise CalibError(
                f"{path}: line {line_no}: field 'CAMERA_ID': expected one of {sorted(cam_ids)}, got {show(parts[8])}"
            )
        q = np.array([qx, qy, qz, qw])
        if abs(np.linalg.norm(q) - 1.0) > 1e-5:
            raise CalibError(
                f"{path}: line {line_no}: field 'QW QX QY QZ': expected a unit quaternion, got {q[[3, 0, 1, 2]].tolist()}"
            )
        rot = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        cam_from_world = rigid_from_rt(path, f"line {line_no}", rot, [tx, ty, tz])
        images.append((int(parts[8]), " ".join(parts[9:]), invert(cam_from_world)))
    return images


def _folder(paths: list[Path]) -> Path:
    if len(paths) != 1:
        raise CalibError(f"colmap: expected one folder holding cameras.txt and images.txt, got {len(paths)} paths")
    p = paths[0]
    return p.parent if p.name == "cameras.txt" or p.name == "images.txt" else p


def read(paths: list[Path], rig_frame: str) -> list[ImportedCamera]:
    folder = _folder(paths)
    for name in ("cameras.txt", "images.txt"):
        if not (folder / name).is_file():
            raise CalibError(f"{folder / name}: no such file (a COLMAP text model has cameras.txt and images.txt)")
    cams = _read_cameras(folder / "cameras.txt")
    if not cams:
        raise CalibError(f"{folder / 'cameras.txt'}: no cameras")
    images = _read_images(folder / "images.txt", set(cams))
    per_cam: dict[int, list[tuple[str, np.ndarray]]] = {i: [] for i in cams}
    for cam_id, name, world_from_cam in images:
        per_cam[cam_id].append((name, world_from_cam))
    unseen = [i for i, v in per_cam.items() if not v]
    if unseen:
        raise CalibError(
            f"{folder / 'images.txt'}: no image of camera(s) {unseen}: every camera of cameras.txt needs a pose"
        )
    if all(len(v) == 1 for v in per_cam.values()):
        chosen = {i: v[0][1] for i, v in per_cam.items()}
    else:
        chosen = {}
        for _, name, _ in images:
            base = name.replace("\\", "/").rsplit("/", 1)[-1]
            hits = {i: [t for n, t in v if n.replace("\\", "/").rsplit("/", 1)[-1] == base] for i, v in per_cam.items()}
            if all(len(h) == 1 for h in hits.values()):
                chosen = {i: h[0] for i, h in hits.items()}
                break
        if not chosen:
            raise CalibError(
                f"{folder / 'images.txt'}: no image file name that every camera has exactly once (e.g. cam1/00001.png, "
                "cam2/00001.png): cannot tell which images were taken together"
            )
    out = []
    for cam_id in sorted(cams):
        c = cams[cam_id]
        c.ref_from_cam = chosen[cam_id]
        out.append(c)
    return out


def _camera_line(index: int, cam: CameraModel) -> str:
    def pp(c):
        return [c.principal_point[0] + PIXEL_SHIFT, c.principal_point[1] + PIXEL_SHIFT]

    if isinstance(cam, KannalaBrandtCamera):
        model, vals = "OPENCV_FISHEYE", [*cam.focal_px, *pp(cam), *cam.k]
    elif isinstance(cam, EquidistantCamera):
        model, vals = "OPENCV_FISHEYE", [cam.focal_px, cam.focal_px, *pp(cam), 0.0, 0.0, 0.0, 0.0]
    elif isinstance(cam, FovCamera):
        model, vals = "FOV", [*cam.focal_px, *pp(cam), cam.w]
    else:
        raise unsupported(FORMAT, index, cam, "kannala_brandt, equidistant (OPENCV_FISHEYE) and fov (FOV)")
    return f"{index + 1} {model} {cam.width} {cam.height} " + " ".join(fmt_float(v) for v in vals)


def write(rig: Rig, out: Path) -> tuple[dict[Path, bytes], list[str]]:
    """`out` is a folder: cameras.txt and images.txt (one image cam{k}/00001.png per camera, world = rig frame)."""
    cam_lines = [_camera_line(i, c) for i, c in enumerate(rig.cameras)]
    img_lines = []
    for i, pose in enumerate(rig.poses):
        cam_from_rig = invert(pose.cam_to_rig_matrix())
        qx, qy, qz, qw = Rotation.from_matrix(cam_from_rig[:3, :3]).as_quat()
        vals = " ".join(fmt_float(v) for v in (qw, qx, qy, qz, *cam_from_rig[:3, 3]))
        img_lines += [f"{i + 1} {vals} {i + 1} cam{i + 1}/00001.png", ""]
    head = "# written by rigsim (rigsim rig export); principal points in COLMAP's convention (pixel centres at +0.5)\n"
    cameras = head + "# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n" + "\n".join(cam_lines) + "\n"
    images = (
        head
        + "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME (world-to-camera; the world is the rig frame)\n"
        + "# POINTS2D[] as (X, Y, POINT3D_ID)\n"
        + "\n".join(img_lines)
        + "\n"
    )
    return {out / "cameras.txt": cameras.encode(), out / "images.txt": images.encode()}, []


__all__ = ["read", "write", "MAX_CALIB_BYTES"]
