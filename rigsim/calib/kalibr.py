"""Kalibr `camchain.yaml` (kalibr_calibrate_cameras, and camchain-imucam.yaml of kalibr_calibrate_imu_camera).

Per camera `camN`: `camera_model` (pinhole, omni, ds, eucm), `intrinsics` (pinhole [fu, fv, pu, pv], omni
[xi, fu, fv, pu, pv], ds [xi, alpha, fu, fv, pu, pv], eucm [alpha, beta, fu, fv, pu, pv]), `distortion_model`
(radtan [k1, k2, p1, p2], equidistant [k1..k4], fov [w], none []), `resolution` [width, height], and for
N >= 1 `T_cn_cnm1`: the 4x4 transform of points from camera N-1 to camera N (p_cN = T_cn_cnm1 p_cN-1).
`T_cam_imu` (IMU-to-camera), when every camera has one, is the file's own frame (--rig-frame file).
Pixels: OpenCV's convention (integers at pixel centres), the same as rigsim's; camera axes x right, y down,
z forward, the same as rigsim's.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..cameras import (
    CameraModel,
    DoubleSphereCamera,
    EnhancedUnifiedCamera,
    EquidistantCamera,
    FovCamera,
    KannalaBrandtCamera,
    MeiCamera,
    UnifiedCamera,
)
from ..config import dump_yaml
from ..rig import Rig
from ._common import (
    CalibError,
    ImportedCamera,
    err,
    image_size,
    invert,
    load_yaml,
    num_list,
    read_text,
    rigid,
    unsupported,
)

FORMAT = "kalibr"
SUFFIX = "camchain.yaml"
_INTRINSICS = {
    "pinhole": ("fu", "fv", "pu", "pv"),
    "omni": ("xi", "fu", "fv", "pu", "pv"),
    "ds": ("xi", "alpha", "fu", "fv", "pu", "pv"),
    "eucm": ("alpha", "beta", "fu", "fv", "pu", "pv"),
}
_DISTORTION = {"radtan": 4, "equidistant": 4, "equi": 4, "fov": 1, "none": 0}
_SUPPORTED = {
    ("pinhole", "radtan"),
    ("pinhole", "equidistant"),
    ("pinhole", "fov"),
    ("pinhole", "none"),
    ("omni", "radtan"),
    ("omni", "none"),
    ("ds", "none"),
    ("eucm", "none"),
}
_CAM_KEY = re.compile(r"cam(\d+)")


def _camera(path, key: str, entry: Any) -> tuple[ImportedCamera, np.ndarray | None, np.ndarray | None]:
    if not isinstance(entry, dict):
        raise err(path, key, "a mapping with camera_model, intrinsics, distortion_model, resolution", entry)
    for f in ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs", "resolution"):
        if f not in entry:
            raise CalibError(f"{path}: missing field '{key}.{f}'")
    model, dist = entry["camera_model"], entry["distortion_model"]
    dist = "equidistant" if dist == "equi" else dist
    if model not in _INTRINSICS:
        raise err(path, f"{key}.camera_model", f"one of {sorted(_INTRINSICS)}", model)
    if dist not in _DISTORTION:
        raise err(path, f"{key}.distortion_model", "one of ['equidistant', 'fov', 'none', 'radtan']", dist)
    if (model, dist) not in _SUPPORTED:
        pairs = ", ".join(f"{m}-{d}" for m, d in sorted(_SUPPORTED))
        raise err(path, f"{key}.distortion_model", f"a combination rigsim models ({pairs})", f"{model}-{dist}")
    names = _INTRINSICS[model]
    vals = dict(zip(names, num_list(path, f"{key}.intrinsics", entry["intrinsics"], len(names))))
    coeffs = num_list(path, f"{key}.distortion_coeffs", entry["distortion_coeffs"], _DISTORTION[dist])
    res = entry["resolution"]
    if not isinstance(res, list) or len(res) != 2:
        raise err(path, f"{key}.resolution", "[width, height] in pixels", res)
    size = image_size(path, f"{key}.resolution", res[0], res[1])
    focal, pp = (vals["fu"], vals["fv"]), (vals["pu"], vals["pv"])
    cls: type[CameraModel]
    if model == "ds":
        cls, params = DoubleSphereCamera, {"xi": vals["xi"], "alpha": vals["alpha"]}
    elif model == "eucm":
        cls, params = EnhancedUnifiedCamera, {"alpha": vals["alpha"], "beta": vals["beta"]}
    elif dist == "equidistant":
        cls, params = KannalaBrandtCamera, {"k": tuple(coeffs)}
    elif dist == "fov":
        cls, params = FovCamera, {"w": coeffs[0]}
    else:  # pinhole or omni with radtan or none: Mei (xi = 0 for a pinhole)
        k, p = (coeffs[:2], coeffs[2:]) if coeffs else ((0.0, 0.0), (0.0, 0.0))
        cls, params = MeiCamera, {"xi": vals.get("xi", 0.0), "k": tuple(k), "p": tuple(p)}
    t_prev = rigid(path, f"{key}.T_cn_cnm1", entry["T_cn_cnm1"]) if "T_cn_cnm1" in entry else None
    t_imu = rigid(path, f"{key}.T_cam_imu", entry["T_cam_imu"]) if "T_cam_imu" in entry else None
    label = f"{key} (kalibr {model}-{dist})"
    return ImportedCamera(cls, {"focal_px": focal, "principal_point": pp, **params}, size, None, label), t_prev, t_imu


def read(paths: list[Path], rig_frame: str) -> list[ImportedCamera]:
    if len(paths) != 1:
        raise CalibError(f"kalibr: expected one camchain.yaml, got {len(paths)} files")
    path = paths[0]
    data = load_yaml(path, read_text(path))
    if not isinstance(data, dict) or not data:
        raise CalibError(f"{path}: expected a Kalibr camchain mapping cam0, cam1, ..., got {type(data).__name__}")
    keys = [k for k in data if isinstance(k, str) and _CAM_KEY.fullmatch(k)]
    order = sorted(keys, key=lambda k: int(k[3:]))
    if order != [f"cam{i}" for i in range(len(order))] or not order:
        raise CalibError(f"{path}: expected cameras named cam0, cam1, ... without gaps, got {sorted(map(str, data))}")
    cams, t_prev, t_imu = [], [], []
    for k in order:
        c, tp, ti = _camera(path, k, data[k])
        cams.append(c)
        t_prev.append(tp)
        t_imu.append(ti)
    if rig_frame == "file":
        if any(t is None for t in t_imu):
            raise CalibError(
                f"{path}: --rig-frame file needs T_cam_imu on every camera (a camchain-imucam.yaml); "
                "this file has none: use --rig-frame centroid or cam0"
            )
        for c, t in zip(cams, t_imu):
            c.ref_from_cam = invert(t)
        return cams
    cams[0].ref_from_cam = np.eye(4)
    cn_from_c0 = np.eye(4)
    for i in range(1, len(cams)):
        if t_prev[i] is None:
            raise CalibError(f"{path}: missing field 'cam{i}.T_cn_cnm1' (the transform from cam{i - 1} to cam{i})")
        cn_from_c0 = t_prev[i] @ cn_from_c0
        cams[i].ref_from_cam = invert(cn_from_c0)
    return cams


def _entry(index: int, cam: CameraModel) -> dict[str, Any]:
    def fp(c):
        return [*map(float, c.focal_px), *map(float, c.principal_point)]

    if isinstance(cam, KannalaBrandtCamera):
        model, dist, intr, coeffs = "pinhole", "equidistant", fp(cam), list(cam.k)
    elif isinstance(cam, EquidistantCamera):
        f = float(cam.focal_px)
        model, dist, intr, coeffs = "pinhole", "equidistant", [f, f, *cam.principal_point], [0.0] * 4
    elif isinstance(cam, MeiCamera):
        model = "pinhole" if cam.xi == 0 else "omni"
        intr = fp(cam) if cam.xi == 0 else [float(cam.xi), *fp(cam)]
        dist, coeffs = "radtan", [*cam.k, *cam.p]
    elif isinstance(cam, UnifiedCamera):  # Mei's xi form: xi = alpha / (1 - alpha), gamma = f / (1 - alpha)
        a = cam.alpha
        model, dist, coeffs = "omni", "none", []
        intr = [a / (1 - a), cam.focal_px[0] / (1 - a), cam.focal_px[1] / (1 - a), *cam.principal_point]
    elif isinstance(cam, DoubleSphereCamera):
        model, dist, intr, coeffs = "ds", "none", [float(cam.xi), float(cam.alpha), *fp(cam)], []
    elif isinstance(cam, EnhancedUnifiedCamera):
        model, dist, intr, coeffs = "eucm", "none", [float(cam.alpha), float(cam.beta), *fp(cam)], []
    elif isinstance(cam, FovCamera):
        model, dist, intr, coeffs = "pinhole", "fov", fp(cam), [float(cam.w)]
    else:
        raise unsupported(FORMAT, index, cam, "kannala_brandt, equidistant, mei, ucm, double_sphere, eucm, fov")
    return {
        "camera_model": model,
        "intrinsics": [float(v) for v in intr],
        "distortion_model": dist,
        "distortion_coeffs": [float(v) for v in coeffs],
        "resolution": [cam.width, cam.height],
        "rostopic": f"/cam{index}/image_raw",
    }


def write(rig: Rig, out: Path) -> tuple[dict[Path, bytes], list[str]]:
    """camchain.yaml at `out`: T_cn_cnm1 from the rig poses, and T_cam_imu with the rig frame as the 'IMU'."""
    chain: dict[str, Any] = {}
    rig_from = [p.cam_to_rig_matrix() for p in rig.poses]
    for i, cam in enumerate(rig.cameras):
        e = _entry(i, cam)
        if i > 0:
            e["T_cn_cnm1"] = (invert(rig_from[i]) @ rig_from[i - 1]).tolist()
        e["T_cam_imu"] = invert(rig_from[i]).tolist()
        chain[f"cam{i}"] = e
    text = "# Kalibr camchain written by rigsim (rigsim rig export); T_cam_imu: the rig frame as the IMU\n"
    return {out: (text + dump_yaml(chain)).encode()}, []
