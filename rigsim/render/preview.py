"""`rigsim preview`: one low-spp contact sheet of a scene, to look at it before a long render.

Row 1: every fisheye image (the full rectangle; the max_fov circle drawn in grey).
Row 2: the ERP inverse depth from the rig origin (magma, 0 to 1/min_depth; sky black) and the number
of cameras seeing each ERP pixel's point (the visibility bitmask's bit count; 0 dark red).
"""

from __future__ import annotations

import numpy as np

from ..config import RigConfig
from ..riginfo import coverage_image
from .frame import FrameResult, RigRenderer
from .groundtruth import ErpGroundTruth

PANEL_HEIGHT_PX = 240
LABEL_HEIGHT_PX = 22


def _resize(img: np.ndarray, height: int) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    width = max(1, round(w * height / h))
    interp = cv2.INTER_AREA if height < h else cv2.INTER_NEAREST
    return cv2.resize(img, (width, height), interpolation=interp)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    bar = np.full((LABEL_HEIGHT_PX, img.shape[1], 3), 24, np.uint8)
    cv2.putText(bar, text, (4, LABEL_HEIGHT_PX - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def _pad_width(img: np.ndarray, width: int) -> np.ndarray:
    if img.shape[1] >= width:
        return img
    pad = np.zeros((img.shape[0], width - img.shape[1], 3), np.uint8)
    return np.concatenate([img, pad], axis=1)


def invdepth_image(invdepth: np.ndarray, max_invdepth: float) -> np.ndarray:
    """Colour (h, w, 3) uint8 of an inverse-depth map: magma over [0, max_invdepth], 0 (sky) black."""
    from ..colour import InvDepthScale

    inv = np.asarray(invdepth, np.float64)
    return InvDepthScale(float(max_invdepth)).rgb(inv, inv > 0, invalid=(0, 0, 0))


def _fov_outline(img: np.ndarray, invalid: np.ndarray) -> np.ndarray:
    import cv2

    edge = cv2.morphologyEx(invalid.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    out = img.copy()
    out[edge] = (160, 160, 160)
    return out


def contact_sheet(images: list[np.ndarray], erp: ErpGroundTruth, cfg: RigConfig, title: str = "") -> np.ndarray:
    """The preview picture (H, W, 3) uint8 (see the module docstring)."""
    rig = cfg.rig
    fisheyes = []
    for k, (img, cam) in enumerate(zip(images, rig.cameras)):
        panel = _resize(_fov_outline(img, cam.invalid_mask()), PANEL_HEIGHT_PX)
        fisheyes.append(_label(panel, f"cam{k + 1} ({cam.model_name}, {cam.max_fov_deg:g} deg)"))
    row1 = np.concatenate(fisheyes, axis=1)
    half = row1.shape[1] // 2
    inv = invdepth_image(erp.invdepth, cfg.index.max_invdepth)
    vis = coverage_image(erp.visible_count(), rig.num_cameras)
    vis[~erp.hit] = (60, 60, 60)
    h_erp = max(2, round(half * erp.invdepth.shape[0] / erp.invdepth.shape[1]))
    inv = _label(_resize(inv, h_erp), f"ERP inverse depth 0..{cfg.index.max_invdepth:.3g} 1/m (sky black)")
    vis = _label(_resize(vis, h_erp), f"cameras seeing each point: 0 dark red .. {rig.num_cameras} yellow (sky grey)")
    row2 = np.concatenate([inv[:, :half], vis[:, : row1.shape[1] - half]], axis=1)
    width = max(row1.shape[1], row2.shape[1])
    sheet = np.concatenate([_pad_width(row1, width), _pad_width(row2, width)], axis=0)
    return _label(sheet, title) if title else sheet


def render_preview(
    renderer: RigRenderer, cfg: RigConfig, scene, mitsuba_seed: int, title: str = ""
) -> tuple[np.ndarray, FrameResult]:
    """Render one frame of `scene` and return (contact sheet, the frame's in-memory result)."""
    result = renderer.render(scene, mitsuba_seed)
    return contact_sheet(result.images, result.erp, cfg, title), result


__all__ = ["contact_sheet", "render_preview", "invdepth_image"]
