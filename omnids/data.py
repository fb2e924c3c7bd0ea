"""Training and evaluation data over OmniMVS-layout folders (official or written by `rigsim`).

One sample = one frame: the N fisheye images normalised as the reference loaders do (spec 7.3), the
cameras' invalid masks, and the GT inverse index with its validity on the evaluation ERP grid, made by
the same function the benchmark scores with (`rigsim.gt_index_and_valid`, spec 6.3).

Memory: a sample holds N x C x H x W float32 images, N x H x W bool masks and two h x w maps. For 4 grey
768x800 cameras and a 160x640 grid that is 9.8 MB + 2.5 MB + 0.5 MB = 12.8 MB (0.8 MB at 1/4 scale; RGB
triples the image part). A DataLoader with W workers and prefetch factor P holds about
(W * P + 1) * batch_size samples at once, plus each worker's copy of the masks.

Frame cache (`cache_mb`, off by default; the training loop turns it on with `train.frame_cache_mb`):
each frame's images are decoded from PNG and resized once and kept as 8-bit arrays (N x H x W bytes
grey, 3x that in colour: 0.6 MB per frame for 4 grey 384x400 cameras), its GT on the output grid once
(h x w x 5 bytes); every later draw only augments and normalises. Augmentation and normalisation run
after the cache, so a sample is the same with or without it. Each DataLoader worker fills its own cache.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage
from torch.utils.data import Dataset

from rigsim import DatasetError, ErpGrid, OmniMVSDataset, gt_index_and_valid
from rigsim.erp import ERP_PRESETS, resample

LEGACY_GRID = ERP_PRESETS["legacy"]
"""The reference evaluation grid (160 x 640, +-45 deg, spec 4.4): the default output grid."""


def corruption_settings_problem(
    corruptions: tuple[str, ...], prob: float, max_severity: int
) -> tuple[str, str, object] | None:
    """The one check of the corruption augmentation's settings (PhotometricAugment, TrainConfig): None, or
    (field, what was expected, what was given) of the first bad one; field is PhotometricAugment's name."""
    if corruptions:
        from benchmark.corruptions import PER_CAMERA_NAMES

        bad = [c for c in corruptions if c not in PER_CAMERA_NAMES]
        if bad:
            return "corruptions", f"names of {', '.join(PER_CAMERA_NAMES)}", bad
    if not 0.0 <= prob <= 1.0:
        return "corruption_prob", "a probability in [0, 1]", prob
    if not 1 <= max_severity <= 5:
        return "corruption_max_severity", "a severity 1-5", max_severity
    return None


@dataclass
class PhotometricAugment:
    """Per-camera photometric changes that keep the geometry true (no warps, crops or flips: those would
    break the calibration). Applied to images in [0, 1] before normalisation."""

    enabled: bool = False
    gain: tuple[float, float] = (0.7, 1.3)  # multiplicative brightness per camera
    gamma: tuple[float, float] = (0.8, 1.25)
    noise_std: tuple[float, float] = (0.0, 0.02)  # additive Gaussian, in [0, 1] intensity units
    blur_prob: float = 0.2
    blur_sigma_px: tuple[float, float] = (0.3, 1.2)
    corruptions: tuple[str, ...] = ()
    """Per-camera corruptions of the robustness benchmark (benchmark.corruptions: e.g. exposure_mismatch,
    white_balance_mismatch, gaussian_noise, defocus_blur, jpeg) drawn after the changes above; () = none."""
    corruption_prob: float = 0.0
    """Chance per camera and draw that one of `corruptions` (uniformly chosen) is applied."""
    corruption_max_severity: int = 1
    """Its severity is drawn uniformly from 1 to this (1-5)."""

    def __post_init__(self) -> None:
        bad = corruption_settings_problem(self.corruptions, self.corruption_prob, self.corruption_max_severity)
        if bad:
            field, expected, got = bad
            raise ValueError(f"augmentation {field}: expected {expected}, got {got!r}")

    def __call__(
        self, image: np.ndarray, rng: np.random.Generator, invalid: np.ndarray | None = None, camera: int = 0
    ) -> np.ndarray:
        """image (H, W) or (H, W, C) float32 in [0, 1] -> augmented, clipped to [0, 1]. `invalid` (H, W) and
        `camera` are what a corruption may look at (its invalid pixels stay as they are)."""
        if not self.enabled:
            return image
        out = self._basic(image, rng)
        if self.corruptions and rng.uniform() < self.corruption_prob:
            from benchmark.corruptions import corrupt_camera_image

            name = self.corruptions[int(rng.integers(len(self.corruptions)))]
            severity = int(rng.integers(1, self.corruption_max_severity + 1))
            mask = np.zeros(out.shape[:2], bool) if invalid is None else invalid
            out = corrupt_camera_image(name, out, mask, severity, rng, camera=camera)
        return out

    def _basic(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = image * np.float32(rng.uniform(*self.gain))
        out = np.clip(out, 0, 1) ** np.float32(rng.uniform(*self.gamma))
        if rng.uniform() < self.blur_prob:
            sigma = rng.uniform(*self.blur_sigma_px)
            axes_sigma = (sigma, sigma, 0) if out.ndim == 3 else (sigma, sigma)
            out = ndimage.gaussian_filter(out, axes_sigma)
        std = rng.uniform(*self.noise_std)
        if std > 0:
            out = out + rng.standard_normal(out.shape).astype(np.float32) * np.float32(std)
        return np.clip(out, 0, 1).astype(np.float32)


def normalize_image(image: np.ndarray, invalid: np.ndarray, use_rgb: bool) -> np.ndarray:
    """Spec 7.3: float32; masked pixels excluded; subtract the mean and divide by the population std of the
    valid pixels (per channel for RGB); masked pixels set to 0. Returns (C, H, W) float32, C = 3 if
    use_rgb else 1 (a grey image is replicated to 3 channels when use_rgb)."""
    from rigsim.refmath import ref_nanmean_f32, ref_nanstd_f32

    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if not use_rgb and img.shape[2] == 3:
        raise ValueError("normalize_image: grey input expected when use_rgb is False (convert first)")
    invalid = np.asarray(invalid, bool)
    if invalid.all():
        raise ValueError("normalize_image: every pixel is masked")
    out = np.zeros((img.shape[2], *img.shape[:2]), np.float32)
    for c in range(img.shape[2]):
        # the reference's own operations (NaN at masked pixels, nanmean / nanstd over the whole image) with
        # the float32 summation of the reference's numpy (< 2.3, rigsim.refmath): every bit is the same
        # under any installed numpy
        x = img[..., c].copy()
        x[invalid] = np.nan
        std = ref_nanstd_f32(x)
        x = (x - ref_nanmean_f32(x)) / (std if std > 0 else np.float32(1))
        x[invalid] = 0
        out[c] = x
    if use_rgb and out.shape[0] == 1:
        out = np.repeat(out, 3, axis=0)
    return out


def to_grey(image: np.ndarray) -> np.ndarray:
    """Spec 7.2: plain mean of R, G, B, truncated back to the source dtype."""
    if image.ndim == 3:
        return image.astype(np.float64).mean(axis=2).astype(image.dtype)
    return image


@dataclass
class FrameSample:
    images: torch.Tensor  # (N_cam, C, H, W) float32, normalised (spec 7.3)
    invalid: torch.Tensor  # (N_cam, H, W) bool, True = outside the FOV (mask%d.png)
    gt_index: torch.Tensor  # (h, w) float32 inverse index on the evaluation ERP grid (spec 6.3)
    gt_valid: torch.Tensor  # (h, w) bool
    frame: int
    dataset: str
    intensities: torch.Tensor | None = None  # (N_cam, 1 or 3, H, W) float32 in [0, 1], RGB where the data has it


class OmniFrames(Dataset):
    """Frames of one OmniMVS-layout folder.

    Args:
        root: dataset folder.
        frames: a split name ('train', 'test', ...), a range ('701-1000'), or an explicit list.
        erp: the evaluation/output ERP grid; GT taller than it is centre-cropped as the reference (spec 5.3).
        use_rgb: RGB (3 channels) or grey (1 channel, the reference default).
        augment: photometric augmentation, drawn from `seed`, the epoch (`set_epoch`) and the index.
        require_gt: raise if a frame has no GT (training); else GT maps are all-invalid.
        image_scale: resample the images by this factor (cv2.INTER_AREA) to feed a model built for
            `rig.scaled(image_scale)`; the masks are the scaled calibration's OR the resampled mask files.
        with_intensities: also return each camera's augmented intensities in [0, 1] (RGB where the data
            has colour, else grey) for a DINO stream that normalises them itself
            (`ModelConfig.dino_reads_intensities`); the network input is then the grey of the augmented
            colour image (spec 7.2), so both see the same augmentation draw.
        cache_mb: keep decoded frames and their GT in memory up to this many MiB (module doc); 0 = off.
    """

    def __init__(
        self,
        root: str | Path,
        frames: str | Sequence[int] | None = "train",
        erp: ErpGrid | None = None,
        use_rgb: bool = False,
        augment: PhotometricAugment | None = None,
        seed: int = 0,
        require_gt: bool = True,
        image_scale: float = 1.0,
        with_intensities: bool = False,
        cache_mb: float = 0.0,
        read_gt: bool = True,
    ) -> None:
        # read_gt False: the GT is never opened (prediction needs none: a damaged or odd GT must not stop it);
        # every sample then carries an empty GT (nothing valid)
        self.read_gt = bool(read_gt)
        self.ds = OmniMVSDataset.open(root)
        self.frames = (
            list(frames) if isinstance(frames, Sequence) and not isinstance(frames, str) else self.ds.frames(frames)
        )
        if not self.frames:
            raise DatasetError(f"{root}: no frames selected by {frames!r}")
        self.erp = erp or LEGACY_GRID
        self.use_rgb = use_rgb
        self.augment = augment or PhotometricAugment()
        self.seed = seed
        self.epoch = 0
        self.require_gt = require_gt
        self.image_scale = float(image_scale)
        self.with_intensities = bool(with_intensities)
        self.rig = self.ds.rig.scaled(self.image_scale) if self.image_scale != 1.0 else self.ds.rig
        self.invalid = np.stack([self._mask(k) for k in range(self.ds.num_cameras)])
        self.index = self.ds.index
        self.cache_mb = float(cache_mb)
        self._cache: dict[tuple[str, int], tuple[np.ndarray, ...]] = {}
        self._cache_bytes = 0

    def _cached(self, key: tuple[str, int], make) -> tuple[np.ndarray, ...]:
        """`make()` (a tuple of arrays), kept under `key` while the cache has room (cache_mb)."""
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        value = make()
        size = sum(a.nbytes for a in value)
        if self._cache_bytes + size <= self.cache_mb * 2**20:
            for a in value:
                a.setflags(write=False)  # shared by every later draw: nothing may write into it
            self._cache[key] = value
            self._cache_bytes += size
        return value

    def _mask(self, k: int) -> np.ndarray:
        full = self.ds.invalid_mask(k)
        if self.image_scale == 1.0:
            return full
        import cv2

        cam = self.rig.cameras[k]
        area = cv2.resize(full.astype(np.float32), (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        return (area > 0.5) | cam.invalid_mask()

    def _resize(self, img: np.ndarray, k: int) -> np.ndarray:
        if self.image_scale == 1.0:
            return img
        import cv2

        cam = self.rig.cameras[k]
        return cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.frames)

    def load_images(self, frame: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N_cam, C, H, W) normalised float32 images of a frame."""
        return self._load(frame, rng)[0]

    def _decoded(self, frame: int) -> tuple[np.ndarray, ...]:
        """Every camera's 8-bit image of a frame at the model's size: colour where `with_intensities` needs
        it, else grey unless use_rgb (spec 7.2, before resizing as always); from the cache when it holds it."""

        def decode() -> tuple[np.ndarray, ...]:
            out = []
            for k in range(self.ds.num_cameras):
                raw = self.ds.read_image(k, frame)
                if raw.dtype != np.uint8:
                    raise DatasetError(f"{self.ds.image_path(k, frame)}: expected 8-bit images, got {raw.dtype}")
                colour = self.with_intensities or self.use_rgb
                out.append(np.ascontiguousarray(self._resize(raw if colour else to_grey(raw), k)))
            if any(img.ndim == 3 for img in out):
                # a grey camera image among colour ones: replicated to R = G = B, which gives the spec's
                # network input (7.3: a grey image normalised, then replicated) and intensities of one shape
                out = [np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img for img in out]
            return tuple(out)

        return self._cached(("images", frame), decode)

    def _load(self, frame: int, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Normalised network input and, with `with_intensities`, the (N_cam, 1 or 3, H, W) intensities."""
        out, raw_out = [], []
        for k, decoded in enumerate(self._decoded(frame)):
            if self.with_intensities:
                img = decoded
                if rng is not None and self.augment.enabled:
                    img = self.augment(img.astype(np.float32) / 255.0, rng, self.invalid[k], k) * 255.0
                colour = np.clip(img, 0, 255).astype(np.float32) / 255.0
                raw_out.append(colour.transpose(2, 0, 1) if colour.ndim == 3 else colour[None])
                net = img if self.use_rgb else to_grey(img)  # spec 7.2 on the (augmented) colour image
                out.append(normalize_image(net, self.invalid[k], self.use_rgb))
                continue
            img = decoded
            if rng is not None and self.augment.enabled:
                img = self.augment(img.astype(np.float32) / 255.0, rng, self.invalid[k], k) * 255.0
            out.append(normalize_image(img, self.invalid[k], self.use_rgb))
        return np.stack(out), (np.stack(raw_out).astype(np.float32) if self.with_intensities else None)

    def __getitem__(self, i: int) -> FrameSample:
        return self.get(i, (self.epoch, i))

    def get(self, i: int, draw: tuple[int, ...] = (0,)) -> FrameSample:
        """Sample `i`; its augmentation is a pure function of (seed, *draw), whatever the worker. The
        training loop passes (dataset number, global sample position), so every draw of a frame differs."""
        frame = self.frames[i]
        rng = np.random.default_rng([self.seed, *draw]) if self.augment.enabled else None
        images, intensities = self._load(frame, rng)
        h, w = self.erp.shape
        gt_width = self._gt_width(frame) if self.read_gt else None
        if gt_width is not None:
            g, valid = self._cached(("gt", frame), lambda: self.gt_on_grid(frame, gt_width))
        elif self.require_gt and self.read_gt:
            raise DatasetError(f"{self.ds.gt_path(frame, LEGACY_GRID.width)}: no ground truth for frame {frame}")
        else:
            g, valid = np.zeros((h, w), np.float32), np.zeros((h, w), bool)
        return FrameSample(
            torch.from_numpy(images),
            torch.from_numpy(self.invalid.copy()),
            torch.from_numpy(np.array(g, np.float32)),  # copies: the cache's arrays stay untouched
            torch.from_numpy(np.array(valid)),
            frame,
            self.ds.name,
            None if intensities is None else torch.from_numpy(intensities),
        )

    def _gt_width(self, frame: int) -> int | None:
        for width in dict.fromkeys((self.erp.width, LEGACY_GRID.width)):
            if self.ds.has_gt(frame, width):
                return width
        return None

    def gt_on_grid(self, frame: int, gt_width: int) -> tuple[np.ndarray, np.ndarray]:
        """GT inverse index and validity on this dataset's ERP grid.

        Same width as the GT: the reference path exactly (central-row crop, spec 5.3 and 6.3). Another grid
        (a CPU-sized model's coarser output, say): the GT inverse depth is resampled onto it by the one ERP
        resampler (`rigsim.erp.resample`, 'nearest', so depth edges stay sharp; NaN = not covered), then the
        spec 6.3 cleaning runs on the result. The GT's own grid comes from `OmniMVSDataset.gt_grid`.
        """
        h, w = self.erp.shape
        gt = self.ds.read_gt_invdepth(frame, gt_width)
        if gt.shape == (h, w) or (gt_width == w and self.erp == LEGACY_GRID and gt.shape[0] > h):
            # the reference path: identical grid, or the reference evaluation grid cut from a taller GT (5.3)
            return self.ds.gt_index(frame, erp_height=h, erp_width=w)
        src, _ = self.ds.gt_grid(gt.shape)
        return gt_index_and_valid(resample(gt, src, self.erp, "nearest"), self.index)


def collate_frames(samples: list[FrameSample]) -> dict[str, torch.Tensor | list]:
    """Batch samples: images (B, N, C, H, W), invalid (N, H, W) (one rig per batch), gt (B, h, w)."""
    inv = samples[0].invalid
    for s in samples[1:]:
        if s.invalid.shape != inv.shape or not torch.equal(s.invalid, inv):
            raise ValueError("collate_frames: a batch must come from one rig (same masks)")
    batch = {
        "images": torch.stack([s.images for s in samples]),
        "invalid": inv,
        "gt_index": torch.stack([s.gt_index for s in samples]),
        "gt_valid": torch.stack([s.gt_valid for s in samples]),
        "frame": [s.frame for s in samples],
        "dataset": [s.dataset for s in samples],
    }
    if all(s.intensities is not None for s in samples):
        batch["intensities"] = torch.stack([s.intensities for s in samples])  # (B, N, 1 or 3, H, W) in [0, 1]
    return batch
