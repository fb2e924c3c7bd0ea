"""Where the network meets the rig contract: feature-map sampling coordinates and ERP-point projection.

Every projection goes through `rigsim` (Rig.project, ErpGrid.pixel_to_dir, InverseDepthIndex); this
module only converts the contract's pixel positions (col, row) into `grid_sample` coordinates of a
feature map, and combines the contract's validity (FOV) with the image bounds and the invalid masks.
`RigFrames` holds the rig's poses as plain numbers, read once from `rigsim.Pose` (whose rotation comes from
scipy on every call), so that the per-iteration projection is torch operations only (`torch.compile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from rigsim import ErpGrid, InverseDepthIndex, Rig


@dataclass(frozen=True)
class FeatureGrid:
    """Affine map from contract pixels (col, row) of one camera image to `grid_sample` coordinates
    (align_corners=True) of a feature map computed from that image: g = scale * pix + offset, per axis.

    * `image_aligned`: spec 3.2, gx = col / (W - 1) * 2 - 1 (the OmniMVS/RomniStereo LUT convention,
      also applied by RomniStereo to its 1/2-resolution feature map).
    * `patch_cells`: a ViT-style map whose cell j covers resized pixels [p j, p (j + 1)), centred at
      p j + (p - 1) / 2, after resizing the image by `resized / image` (pixel centres map as
      x' = s (x + 0.5) - 0.5) and zero-padding bottom/right.
    """

    image_hw: tuple[int, int]
    feature_hw: tuple[int, int]
    scale_xy: tuple[float, float]
    offset_xy: tuple[float, float]

    @classmethod
    def image_aligned(cls, image_hw: tuple[int, int], feature_hw: tuple[int, int]) -> FeatureGrid:
        h, w = image_hw
        return cls(tuple(image_hw), tuple(feature_hw), (2.0 / (w - 1), 2.0 / (h - 1)), (-1.0, -1.0))

    @classmethod
    def patch_cells(
        cls, image_hw: tuple[int, int], resized_hw: tuple[int, int], patch: int, feature_hw: tuple[int, int]
    ) -> FeatureGrid:
        scales, offsets = [], []
        for n_img, n_res, n_feat in zip(image_hw[::-1], resized_hw[::-1], feature_hw[::-1]):  # x then y
            s = n_res / n_img
            # feature coordinate f = (s (x + 0.5) - 0.5 - (p - 1) / 2) / p ; g = f * 2 / (n_feat - 1) - 1
            norm = 2.0 / max(n_feat - 1, 1)
            scales.append(s / patch * norm)
            offsets.append((0.5 * s - 0.5 - (patch - 1) / 2) / patch * norm - 1.0)
        return cls(tuple(image_hw), tuple(feature_hw), tuple(scales), tuple(offsets))

    def pixel_to_grid(self, pix: Tensor) -> Tensor:
        """(..., 2) (col, row) image pixels -> (..., 2) grid_sample coordinates (gx, gy)."""
        scale = pix.new_tensor(self.scale_xy)
        offset = pix.new_tensor(self.offset_xy)
        return pix * scale + offset

    def grid_to_pixel(self, grid: Tensor) -> Tensor:
        """Inverse of `pixel_to_grid`."""
        return (grid - grid.new_tensor(self.offset_xy)) / grid.new_tensor(self.scale_xy)

    def cells_to_grid_delta(self, delta_cells: Tensor) -> Tensor:
        """(..., 2) displacements in feature cells -> displacements in grid coordinates."""
        h, w = self.feature_hw
        return delta_cells * delta_cells.new_tensor((2.0 / max(w - 1, 1), 2.0 / max(h - 1, 1)))


def in_image(pix: Tensor, image_hw: tuple[int, int]) -> Tensor:
    """True where (col, row) lies within the pixel-centre rectangle [0, W-1] x [0, H-1] (a bilinear read
    there touches no zero padding)."""
    h, w = image_hw
    return (pix[..., 0] >= 0) & (pix[..., 0] <= w - 1) & (pix[..., 1] >= 0) & (pix[..., 1] <= h - 1)


def mask_lookup(valid_image: Tensor, pix: Tensor) -> Tensor:
    """Nearest-pixel read of per-camera validity images.

    valid_image: (B, N, H, W) bool (True = valid pixel, i.e. not in the invalid mask).
    pix: (B or 1, N, ..., 2) (col, row); positions outside the image are clamped (callers AND the result
    with `in_image`). Returns (B, N, ...) bool.
    """
    b, n, h, w = valid_image.shape
    col = pix[..., 0].round().clamp(0, w - 1).long()
    row = pix[..., 1].round().clamp(0, h - 1).long()
    flat = (row * w + col).expand(b, n, *pix.shape[2:-1]).reshape(b, n, -1)
    out = torch.gather(valid_image.reshape(b, n, h * w), 2, flat)
    return out.reshape(b, n, *pix.shape[2:-1])


def sweep_pixels(rig: Rig, erp: ErpGrid, index: InverseDepthIndex, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Fisheye pixels of every (camera, sphere, ERP row, ERP col) of the spherical sweep (spec 8.1).

    Sphere k has radius 1 / hypotheses[stride k] (rigsim.InverseDepthIndex.sweep_invdepths) and the
    points are ERP rays (rigsim.ErpGrid.directions) from the rig origin, projected with rigsim.Rig.project
    in float64 exactly like the reference LUT. Returns pix (N, D, h, w, 2) float64 and FOV validity
    (N, D, h, w) bool.
    """
    dirs = erp.directions(np.float64)  # (h, w, 3) unit rays, spec 4.3
    invdepth = index.sweep_invdepths(stride)  # (D,) 1/m
    points = dirs[None] / invdepth[:, None, None, None]  # (D, h, w, 3) metres
    pix, valid = rig.project_all(points)
    return pix, valid & np.isfinite(pix).all(-1)


def erp_points(erp_dirs: Tensor, invdepth: Tensor) -> Tensor:
    """ERP rays (h, w, 3) and inverse depth (B, h, w) in 1/m (> 0) -> rig-frame points (B, h, w, 3) in metres.

    Index 0 (invdepth = EPS) puts a point ~4.5e15 m away: finite in float32, and the camera projection
    only needs its direction.
    """
    return erp_dirs[None] / invdepth[..., None]


@dataclass(frozen=True)
class RigFrames:
    """Rig-to-camera transforms of a rig's cameras as Python floats, read once from the rigsim poses:
    `to_camera` computes exactly `rigsim.Pose.rig_to_cam` (R^T (P - t), the same float operations and
    constants rounded to the points' dtype), without its scipy/numpy calls, so a compiled forward
    traces it as torch operations."""

    rig_to_cam_rot: tuple[tuple[tuple[float, float, float], ...], ...]
    """(N, 3, 3): R^T per camera, R the camera-to-rig rotation (rigsim.Pose.rotation)."""
    centres_m: tuple[tuple[float, float, float], ...]
    """(N, 3): camera centres in the rig frame, metres (rigsim.Pose.centre_m)."""

    @classmethod
    def of(cls, rig: Rig) -> RigFrames:
        rot = tuple(tuple(map(tuple, pose.rotation.T.tolist())) for pose in rig.poses)
        return cls(rot, tuple(tuple(pose.centre_m.tolist()) for pose in rig.poses))

    def to_camera(self, points_rig: Tensor, cam_index: int) -> Tensor:
        """Rig-frame points (..., 3) -> camera-frame points (..., 3) of camera `cam_index`, metres."""
        rot = points_rig.new_tensor(self.rig_to_cam_rot[cam_index])
        return (points_rig - points_rig.new_tensor(self.centres_m[cam_index])) @ rot.T


def project_points(
    rig: Rig, points_rig: Tensor, image_hw: tuple[int, int], frames: RigFrames | None = None
) -> tuple[Tensor, Tensor]:
    """Rig-frame points (B, ..., 3) -> pixels (B, N, ..., 2) in every camera and validity (B, N, ...):
    inside the camera's FOV (rigsim) and inside the image. `frames` (`RigFrames.of(rig)`, built once by the
    caller) gives the same values as `rig.project` without calling scipy at every projection."""
    pix, valid = [], []
    for k in range(rig.num_cameras):
        if frames is None:
            p, v = rig.project(points_rig, k)  # differentiable torch path of the contract
        else:  # the same contract: rigsim.Rig.project = camera.ray_to_pixel(pose.rig_to_cam(points))
            p, v = rig.cameras[k].ray_to_pixel(frames.to_camera(points_rig, k))
        pix.append(p)
        valid.append(v & in_image(p, image_hw) & torch.isfinite(p).all(-1))
    pix_t = torch.stack(pix, 1)
    valid_t = torch.stack(valid, 1)
    # Out-of-FOV positions stay finite but are masked; zero them so no NaN/inf ever reaches grid_sample.
    return torch.where(valid_t[..., None], pix_t, torch.zeros_like(pix_t)), valid_t


def radial_distance(pix: Tensor, image_hw: tuple[int, int]) -> Tensor:
    """min(||2 p - 1||_2, 1) with p = (col / (W - 1), row / (H - 1)) in [0, 1]^2 (paper eq. 4): 0 at the
    image centre, 1 at the edge midpoints and beyond."""
    h, w = image_hw
    p = pix / pix.new_tensor((w - 1, h - 1))
    return torch.linalg.vector_norm(2 * p - 1, dim=-1).clamp(max=1.0)


def masked_softmax(logits: Tensor, valid: Tensor, dim: int) -> Tensor:
    """Softmax over `dim` restricted to the valid entries; entries that are invalid get weight 0, and a
    slice without any valid entry gets all-zero weights (so its weighted sum is 0, not NaN)."""
    valid = valid.expand_as(logits)
    # Shift by the max over the valid entries only (keeps exp() in range); invalid entries get exp(0) * 0.
    lowest = torch.finfo(logits.dtype).min
    shift = torch.where(valid, logits, torch.full_like(logits, lowest)).amax(dim, keepdim=True)
    shift = torch.where(shift > lowest, shift, torch.zeros_like(shift)).detach()
    arg = torch.where(valid, logits - shift, torch.zeros_like(logits))
    e = torch.exp(arg) * valid
    return e / e.sum(dim, keepdim=True).clamp(min=torch.finfo(logits.dtype).tiny)


def sinusoidal_encoding(x: Tensor, num_frequencies: int) -> Tensor:
    """(B, 1, h, w) values in [0, 1] -> (B, 2 F, h, w): sin/cos(2^f pi x), f = 0..F-1."""
    freqs = (2.0 ** torch.arange(num_frequencies, device=x.device, dtype=x.dtype)) * math.pi
    arg = x * freqs.view(1, -1, 1, 1)
    return torch.cat([torch.sin(arg), torch.cos(arg)], 1)


def camera_azimuths_deg(rig: Rig) -> np.ndarray:
    """Azimuth of every camera around the rig's vertical axis (rig frame: Y down), in degrees clockwise
    seen from above, 0 = front (+Z), 90 = right (+X): the direction of the camera centre from the rig
    axis, or of its optical axis where the centre lies on the vertical axis (e.g. cameras stacked
    vertically). Returns (N,) in [0, 360)."""
    out = []
    scale = max(rig.radius_m(), 1e-9)
    for pose in rig.poses:
        c = pose.centre_m
        v = c if math.hypot(c[0], c[2]) > 1e-6 * scale else pose.rotation[:, 2]
        out.append(math.degrees(math.atan2(v[0], v[2])) % 360.0 if math.hypot(v[0], v[2]) > 1e-12 else 0.0)
    return np.asarray(out)


def interleaved_camera_sets(rig: Rig) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The automatic reference / target camera sets of the correlation profile for N >= 2 cameras: the
    cameras ordered by azimuth (`camera_azimuths_deg`) relative to camera 0, ties by index, then every
    other one: reference = positions 0, 2, 4, ..., target = positions 1, 3, 5, ... Neighbours around the
    rig (which share the most field of view) always fall in different sets. Four cameras front / right /
    back / left give ([0, 2], [1, 3]), RomniStereo's arrangement; two cameras give ([0], [1])."""
    n = rig.num_cameras
    if n < 2:
        raise ValueError(f"interleaved_camera_sets: the correlation profile needs >= 2 cameras, the rig has {n}")
    az = camera_azimuths_deg(rig)
    rel = np.round((az - az[0]) % 360.0, 6) % 360.0
    order = sorted(range(n), key=lambda k: (rel[k], k))
    return tuple(sorted(order[0::2])), tuple(sorted(order[1::2]))
