"""Basalt calibration JSON (basalt_calibrate; `{"value0": {...}}` as cereal writes it).

`T_imu_cam`: per camera the camera-to-IMU pose {px, py, pz, qx, qy, qz, qw} (Hamilton quaternion, scalar
qw; p_imu = R p_cam + t). `intrinsics`: per camera {"camera_type": kb4 | ds | eucm | ucm | fov, "intrinsics":
{fx, fy, cx, cy, then k1..k4 (kb4), xi, alpha (ds), alpha, beta (eucm), alpha (ucm), w (fov)}}.
`resolution`: per camera [width, height]. Other keys (IMU noise, vignette, ...) are ignored on import.
Pixels and camera axes: OpenCV's convention, the same as rigsim's. The file's own frame is the IMU frame.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..cameras import (
    CameraModel,
    DoubleSphereCamera,
    EnhancedUnifiedCamera,
    EquidistantCamera,
    FovCamera,
    KannalaBrandtCamera,
    UnifiedCamera,
)
from ..rig import Rig
from ._common import CalibError, ImportedCamera, err, image_size, num, read_text, rigid_from_rt, unsupported

FORMAT = "basalt"
SUFFIX = "calibration.json"
_TYPES: dict[str, tuple[type[CameraModel], tuple[str, ...]]] = {
    "kb4": (KannalaBrandtCamera, ("k1", "k2", "k3", "k4")),
    "ds": (DoubleSphereCamera, ("xi", "alpha")),
    "eucm": (EnhancedUnifiedCamera, ("alpha", "beta")),
    "ucm": (UnifiedCamera, ("alpha",)),
    "fov": (FovCamera, ("w",)),
}
_POSE_KEYS = ("px", "py", "pz", "qx", "qy", "qz", "qw")


def _pose(path, name: str, value: Any) -> np.ndarray:
    if not isinstance(value, dict) or set(value) != set(_POSE_KEYS):
        raise err(path, name, f"a pose mapping with keys {list(_POSE_KEYS)}", value)
    v = {k: num(path, f"{name}.{k}", value[k]) for k in _POSE_KEYS}
    q = np.array([v["qx"], v["qy"], v["qz"], v["qw"]])
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-5:
        raise err(path, name, "a unit quaternion (qx, qy, qz, qw)", q.tolist())
    rot = Rotation.from_quat(q / norm).as_matrix()
    return rigid_from_rt(path, name, rot, [v["px"], v["py"], v["pz"]])


def _camera(path, i: int, intr: Any, res: Any, pose: Any) -> ImportedCamera:
    name = f"intrinsics[{i}]"
    if not isinstance(intr, dict) or "camera_type" not in intr or "intrinsics" not in intr:
        raise err(path, name, "a mapping with camera_type and intrinsics", intr)
    ctype = intr["camera_type"]
    if ctype not in _TYPES:
        raise err(path, f"{name}.camera_type", f"one of {sorted(_TYPES)}", ctype)
    cls, extra = _TYPES[ctype]
    vals = intr["intrinsics"]
    keys = ("fx", "fy", "cx", "cy", *extra)
    if not isinstance(vals, dict) or set(vals) != set(keys):
        raise err(path, f"{name}.intrinsics", f"a mapping with exactly the keys {list(keys)} for {ctype}", vals)
    v = {k: num(path, f"{name}.intrinsics.{k}", vals[k]) for k in keys}
    params: dict[str, Any] = {"focal_px": (v["fx"], v["fy"]), "principal_point": (v["cx"], v["cy"])}
    if ctype == "kb4":
        params["k"] = (v["k1"], v["k2"], v["k3"], v["k4"])
    else:
        params.update({k: v[k] for k in extra})
    if not isinstance(res, list) or len(res) != 2:
        raise err(path, f"resolution[{i}]", "[width, height] in pixels", res)
    size = image_size(path, f"resolution[{i}]", res[0], res[1])
    return ImportedCamera(cls, params, size, _pose(path, f"T_imu_cam[{i}]", pose), f"camera {i} (basalt {ctype})")


def read(paths: list[Path], rig_frame: str) -> list[ImportedCamera]:
    if len(paths) != 1:
        raise CalibError(f"basalt: expected one calibration JSON file, got {len(paths)} files")
    path = paths[0]
    try:
        data = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise CalibError(f"{path}: not valid JSON: {exc.msg} (line {exc.lineno})") from None
    if isinstance(data, dict) and "value0" in data:
        data = data["value0"]
    if not isinstance(data, dict):
        raise CalibError(f"{path}: expected a Basalt calibration object, got {type(data).__name__}")
    for key in ("T_imu_cam", "intrinsics", "resolution"):
        if key not in data:
            raise CalibError(f"{path}: missing field '{key}'")
        if not isinstance(data[key], list):
            raise err(path, key, "a list with one entry per camera", data[key])
    n = len(data["intrinsics"])
    for key in ("T_imu_cam", "resolution"):
        if len(data[key]) != n:
            raise err(path, key, f"{n} entries (one per camera, as 'intrinsics')", f"{len(data[key])} entries")
    return [
        _camera(path, i, *vals) for i, vals in enumerate(zip(data["intrinsics"], data["resolution"], data["T_imu_cam"]))
    ]


def _intrinsics(index: int, cam: CameraModel) -> dict[str, Any]:
    if isinstance(cam, EquidistantCamera):
        f = float(cam.focal_px)
        base = {"fx": f, "fy": f, "cx": cam.principal_point[0], "cy": cam.principal_point[1]}
        return {"camera_type": "kb4", "intrinsics": {**base, "k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0}}
    for ctype, (cls, extra) in _TYPES.items():
        if type(cam) is cls:
            base = {
                "fx": cam.focal_px[0],
                "fy": cam.focal_px[1],
                "cx": cam.principal_point[0],
                "cy": cam.principal_point[1],
            }
            if ctype == "kb4":
                rest = dict(zip(extra, cam.k))
            else:
                rest = {k: getattr(cam, k) for k in extra}
            return {"camera_type": ctype, "intrinsics": {k: float(v) for k, v in {**base, **rest}.items()}}
    raise unsupported(FORMAT, index, cam, "kannala_brandt (kb4), equidistant, double_sphere, eucm, ucm, fov")


def write(rig: Rig, out: Path) -> tuple[dict[Path, bytes], list[str]]:
    poses = []
    for p in rig.poses:
        qx, qy, qz, qw = Rotation.from_matrix(p.rotation).as_quat()
        t = p.translation_m
        poses.append({"px": t[0], "py": t[1], "pz": t[2], "qx": qx, "qy": qy, "qz": qz, "qw": qw})
    value = {
        "T_imu_cam": [{k: float(v) for k, v in q.items()} for q in poses],
        "intrinsics": [_intrinsics(i, c) for i, c in enumerate(rig.cameras)],
        "resolution": [[c.width, c.height] for c in rig.cameras],
    }
    return {out: (json.dumps({"value0": value}, indent=4) + "\n").encode()}, []
