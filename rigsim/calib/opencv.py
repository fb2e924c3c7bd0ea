"""OpenCV `cv2.fisheye` / `cv2.omnidir` calibrations stored with `cv2.FileStorage` (YAML or JSON).

OpenCV's calibration functions return matrices, not files; a rig file is what `cv2.FileStorage` writes from
them. rigsim reads (and `rigsim rig export` writes) a sequence `cameras`, one mapping per camera:

    model: fisheye | omnidir          # optional: omnidir when `xi` is present, else fisheye
    image_width, image_height         # pixels
    camera_matrix: 3x3 K              # [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; skew must be 0
    distortion_coefficients: 1x4 D    # fisheye: k1..k4 (Kannala-Brandt); omnidir: k1, k2, p1, p2 (Mei)
    xi: number                        # omnidir only
    R: 3x3, T: 3x1                    # reference-to-camera, x_cam = R x_ref + T (cv2.stereoCalibrate's R, T);
                                      # optional on the first camera (then the reference is camera 0)

A file without `cameras` is one camera at the top level; several such files make a rig. Other keys (the
metadata OpenCV's calibration sample writes: calibration_time, avg_reprojection_error, ...) are ignored, but a
key that looks like a misspelt one of the above (image_widht) is refused. Pixels and camera
axes: OpenCV's convention (integers at pixel centres, x right, y down, z forward), the same as rigsim's.
The YAML starts with `%YAML:1.0` (OpenCV 4) or `%YAML 1.2` (OpenCV 5) and tags matrices `!!opencv-matrix`:
the directive line and that tag are removed and the rest is read by the suite's safe YAML loader, so nothing
but plain values is ever constructed. JSON files are read with `json`.
"""

from __future__ import annotations

import difflib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..cameras import CameraModel, EquidistantCamera, KannalaBrandtCamera, MeiCamera, UnifiedCamera
from ..rig import Rig
from ._common import (
    CalibError,
    ImportedCamera,
    err,
    image_size,
    invert,
    load_yaml,
    num,
    read_text,
    rigid_from_rt,
    unsupported,
)

FORMAT = "opencv"
SUFFIX = "rig.yaml"
_DIRECTIVE = re.compile(r"\A\ufeff?%YAML[: ]1\.[0-9]+[ \t]*\r?\n")
_MATRIX_TAG = re.compile(r"(:[ \t]*)!!opencv-matrix(?=[ \t]*\r?\n)")
_CAMERA_KEYS = {"model", "image_width", "image_height", "camera_matrix", "distortion_coefficients", "xi", "R", "T"}


def _load(path: Path) -> Any:
    text = read_text(path)
    stripped = text.lstrip("\ufeff \t\r\n")
    if stripped.startswith("{"):
        try:
            return json.loads(stripped)
        except json.JSONDecodeError as exc:
            raise CalibError(f"{path}: not valid JSON: {exc.msg} (line {exc.lineno})") from None
    m = _DIRECTIVE.match(text)
    if not m:
        raise CalibError(f"{path}: expected an OpenCV FileStorage file: YAML starting with '%YAML:1.0' or JSON")
    body = text[m.end() :]
    if "!!opencv-nd-matrix" in body:
        raise CalibError(f"{path}: an n-dimensional matrix (!!opencv-nd-matrix); calibration matrices are 2-D")
    return load_yaml(path, _MATRIX_TAG.sub(r"\1", body))


def _matrix(path, name: str, value: Any, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    want = " or ".join(f"{r}x{c}" for r, c in shapes)
    if not isinstance(value, dict) or not {"rows", "cols", "data"} <= set(value):
        raise err(path, name, f"an opencv-matrix ({want}) with rows, cols, dt, data", value)
    rows, cols = value["rows"], value["cols"]
    if (rows, cols) not in shapes:
        raise err(path, name, f"a {want} matrix", f"{rows}x{cols}")
    if value.get("dt", "d") not in ("d", "f"):
        raise err(path, f"{name}.dt", "'d' (float64) or 'f' (float32)", value.get("dt"))
    data = value["data"]
    if not isinstance(data, list) or len(data) != rows * cols:
        raise err(path, f"{name}.data", f"{rows * cols} numbers", data)
    return np.array([num(path, f"{name}.data[{i}]", v) for i, v in enumerate(data)]).reshape(rows, cols)


def _camera(path, name: str, c: Any, first: bool) -> ImportedCamera:
    if not isinstance(c, dict):
        raise err(path, name, "a camera mapping (image_width, image_height, camera_matrix, ...)", c)
    for key in sorted(set(c) - _CAMERA_KEYS, key=str):  # other keys (calibration_time, ...) are metadata: ignored,
        close = difflib.get_close_matches(str(key), _CAMERA_KEYS, n=1, cutoff=0.8)  # but not a misspelt one
        if close:
            raise CalibError(f"{path}: field '{name}.{key}': unknown key; expected '{close[0]}'?")
    for key in ("image_width", "image_height", "camera_matrix", "distortion_coefficients"):
        if key not in c:
            raise CalibError(f"{path}: missing field '{name}.{key}'")
    model = c.get("model", "omnidir" if "xi" in c else "fisheye")
    if model not in ("fisheye", "omnidir"):
        raise err(path, f"{name}.model", "'fisheye' (cv2.fisheye) or 'omnidir' (cv2.omnidir)", model)
    if (model == "omnidir") != ("xi" in c):
        raise err(path, f"{name}.xi", "xi exactly for model omnidir", c.get("xi"))
    size = image_size(path, f"{name}.image_width/image_height", c["image_width"], c["image_height"])
    k = _matrix(path, f"{name}.camera_matrix", c["camera_matrix"], ((3, 3),))
    if not (k[1, 0] == k[2, 0] == k[2, 1] == 0 and k[2, 2] == 1):
        raise err(path, f"{name}.camera_matrix", "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]", k.tolist())
    if k[0, 1] != 0:
        raise err(path, f"{name}.camera_matrix", "zero skew (K[0][1] = 0; rigsim's models have no skew)", k[0, 1])
    d = _matrix(path, f"{name}.distortion_coefficients", c["distortion_coefficients"], ((1, 4), (4, 1))).ravel()
    params: dict[str, Any] = {"focal_px": (k[0, 0], k[1, 1]), "principal_point": (k[0, 2], k[1, 2])}
    if model == "fisheye":
        cls: type[CameraModel] = KannalaBrandtCamera
        params["k"] = tuple(float(v) for v in d)
    else:
        cls = MeiCamera
        params.update(xi=num(path, f"{name}.xi", c["xi"]), k=(float(d[0]), float(d[1])), p=(float(d[2]), float(d[3])))
    if "R" in c or "T" in c:
        if not ("R" in c and "T" in c):
            raise CalibError(
                f"{path}: field '{name}': R and T come together (reference-to-camera rotation and translation)"
            )
        rot = _matrix(path, f"{name}.R", c["R"], ((3, 3),))
        t = _matrix(path, f"{name}.T", c["T"], ((3, 1), (1, 3))).ravel()
        ref_from_cam = invert(rigid_from_rt(path, f"{name}.R", rot, t))
    elif first:
        ref_from_cam = np.eye(4)
    else:
        raise CalibError(f"{path}: missing field '{name}.R' / '{name}.T' (the pose of every camera but the first)")
    return ImportedCamera(cls, params, size, ref_from_cam, f"{name} (opencv {model})")


def read(paths: list[Path], rig_frame: str) -> list[ImportedCamera]:
    cams: list[ImportedCamera] = []
    for path in paths:
        data = _load(path)
        if not isinstance(data, dict):
            raise CalibError(
                f"{path}: expected a FileStorage mapping ('cameras', or one camera), got {type(data).__name__}"
            )
        if "cameras" in data:
            seq = data["cameras"]
            if not isinstance(seq, list):
                raise err(path, "cameras", "a sequence of camera mappings", seq)
            cams += [_camera(path, f"cameras[{i}]", c, first=not cams and i == 0) for i, c in enumerate(seq)]
        else:
            cams.append(_camera(path, f"camera {len(cams)}", data, first=not cams))
    return cams


def _entry(index: int, cam: CameraModel) -> tuple[str, np.ndarray, np.ndarray, float | None]:
    if isinstance(cam, KannalaBrandtCamera):
        (fx, fy), (cx, cy) = cam.focal_px, cam.principal_point
        return "fisheye", np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array([cam.k]), None
    if isinstance(cam, EquidistantCamera):
        f, (cx, cy) = cam.focal_px, cam.principal_point
        return "fisheye", np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), np.zeros((1, 4)), None
    if isinstance(cam, MeiCamera):
        (fx, fy), (cx, cy) = cam.focal_px, cam.principal_point
        return "omnidir", np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array([[*cam.k, *cam.p]]), cam.xi
    if isinstance(cam, UnifiedCamera):  # Mei's xi form without distortion
        a = cam.alpha
        (fx, fy), (cx, cy) = (cam.focal_px[0] / (1 - a), cam.focal_px[1] / (1 - a)), cam.principal_point
        return "omnidir", np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.zeros((1, 4)), a / (1 - a)
    raise unsupported(FORMAT, index, cam, "kannala_brandt, equidistant (cv2.fisheye), mei, ucm (cv2.omnidir)")


def write(rig: Rig, out: Path) -> tuple[dict[Path, bytes], list[str]]:
    """One FileStorage file, JSON when `out` ends in .json, else YAML; R, T from the rig frame to each camera."""
    import cv2

    entries = [_entry(i, c) for i, c in enumerate(rig.cameras)]
    fs = cv2.FileStorage(
        "rig.json" if out.suffix.lower() == ".json" else "rig.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
    )
    fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
    for cam, pose, (model, k, d, xi) in zip(rig.cameras, rig.poses, entries):
        cam_from_rig = invert(pose.cam_to_rig_matrix())
        fs.startWriteStruct("", cv2.FileNode_MAP)
        fs.write("model", model)
        fs.write("image_width", int(cam.width))
        fs.write("image_height", int(cam.height))
        fs.write("camera_matrix", np.asarray(k, np.float64))
        fs.write("distortion_coefficients", np.asarray(d, np.float64))
        if xi is not None:
            fs.write("xi", float(xi))
        fs.write("R", np.ascontiguousarray(cam_from_rig[:3, :3]))
        fs.write("T", np.ascontiguousarray(cam_from_rig[:3, 3:4]))
        fs.endWriteStruct()
    fs.endWriteStruct()
    return {out: fs.releaseAndGetString().encode()}, []
