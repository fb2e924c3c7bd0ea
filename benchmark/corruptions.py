"""Image and rig corruptions of the robustness benchmark (`omnibench robustness`, docs/robustness.md).

Every corruption has five severities (1 = mild ... 5 = severe) and is a pure function of the frame's
images, the cameras' invalid masks, the rig, the severity and a seed:

    from benchmark.corruptions import apply_corruption
    out = apply_corruption("lens_soiling", images, invalid, rig, severity=3, seed=0, frame=7)

* images: one uint8 array per camera, (H, W, 3) RGB or (H, W) grey, as `OmniMVSDataset.read_image` gives;
  invalid: one (H, W) bool array per camera, True = invalid (spec 3.6). Pixels marked invalid are
  returned unchanged; the input arrays are never modified; the output has the input's shapes and dtype.
* Randomness comes only from `corruption_rng(seed, name, severity, frame, camera)`, a numpy Generator of
  SeedSequence([seed, crc32(name), severity, frame, camera]): same arguments, same bytes. The noise of
  a severity is drawn from its own Generator; the layout of a fault (blur direction, blob and sun
  positions, the sign of an exposure or colour error) from the severity-0 Generator of the same frame
  and camera, so that a severity contains the one below it and only the strength grows. Two faults are
  drawn per rig rather than per frame (a failed camera stays the same camera; a knocked camera keeps its
  direction of drift): the camera of `camera_black` / `camera_frozen` and the drift of
  `calibration_drift` come from `corruption_rng(seed, name, 0, 0, camera)`.
* Photometric faults of the light (exposure, low light, flare, vignetting) act on linear intensity
  (the sRGB transfer function undone and re-applied); noise, blur and JPEG act on the stored values.
* Ground truth is never an input: a corruption cannot change it.

Calibration drift is a rig fault, not an image operation: `drift_rig_config` gives the perturbed
calibration (each camera rotated by up to `DRIFT_ROTATION_DEG[s]` degrees about a seeded axis through its
centre and shifted by up to `DRIFT_SHIFT_M[s]` metres), which the runner (omnirig.robustness) renders with
rigsim so that parallax is exact, while the method is given the nominal config.yaml.
"""

from __future__ import annotations

import copy
import dataclasses
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from omnicore.errors import UserError
from rigsim.config import RigConfig
from rigsim.rig import Pose, Rig

SEVERITIES: tuple[int, ...] = (1, 2, 3, 4, 5)


class CorruptionError(UserError, ValueError):
    """An unknown corruption name or a severity outside 1-5."""


# ==================================================================================================
# Seeds and helpers
# ==================================================================================================
def corruption_rng(seed: int, name: str, severity: int, frame: int, camera: int) -> np.random.Generator:
    """The Generator of one (seed, corruption, severity, frame, camera): SeedSequence of those five numbers
    (the name as its CRC-32, stable across Python processes, unlike hash())."""
    key = zlib.crc32(name.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence([int(seed), key, int(severity), int(frame), int(camera)]))


def _to_float(img: np.ndarray) -> np.ndarray:
    """uint8 -> float32 in [0, 1], (H, W, C) with C = 1 for grey."""
    x = np.asarray(img, dtype=np.float32) / 255.0
    return x[..., None] if x.ndim == 2 else x


def _to_uint8(x: np.ndarray, like: np.ndarray) -> np.ndarray:
    out = np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    return out[..., 0] if like.ndim == 2 else out


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear intensity (IEC 61966-2-1)."""
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def _valid_centre_radius(invalid: np.ndarray) -> tuple[float, float, float]:
    """(row, col, radius in px) of the valid image area: its centroid and the radius of a disc of equal
    area (the image circle of a fisheye), or the image centre and half diagonal when nothing is masked."""
    h, w = invalid.shape
    valid = ~invalid
    if valid.all() or not valid.any():
        return (h - 1) / 2, (w - 1) / 2, 0.5 * float(np.hypot(h, w))
    rows, cols = np.nonzero(valid)
    return float(rows.mean()), float(cols.mean()), float(np.sqrt(valid.sum() / np.pi))


def _random_valid_points(rng: np.random.Generator, invalid: np.ndarray, n: int) -> np.ndarray:
    """n (row, col) pixel positions drawn uniformly among the valid pixels."""
    rows, cols = np.nonzero(~invalid)
    if len(rows) == 0:
        rows, cols = np.nonzero(np.ones_like(invalid))
    pick = rng.integers(0, len(rows), size=n)
    return np.stack([rows[pick], cols[pick]], axis=1).astype(np.float64)


def _scale_px(invalid: np.ndarray) -> float:
    """The length that blur and blob sizes are relative to: the radius of the valid image area (px)."""
    return _valid_centre_radius(invalid)[2]


def _increasing(values: Sequence[float], step: float) -> list[float]:
    """values, each raised to at least the previous one + step (keeps small images monotone in severity)."""
    out: list[float] = []
    for v in values:
        out.append(max(float(v), out[-1] + step) if out else float(v))
    return out


# ==================================================================================================
# Per-camera image corruptions: f(x float (H, W, C) in [0, 1], invalid, severity, rng, ctx) -> x'
# ==================================================================================================
@dataclass(frozen=True)
class CameraContext:
    """What a per-camera corruption may look at besides the image: its index, the camera count, the rig,
    and the layout Generator for what must not change with the severity (blur direction, blob and sun
    positions, the sign of an exposure error), so that each severity contains the one below it."""

    camera: int
    num_cameras: int
    rig: Rig | None
    layout: np.random.Generator  # corruption_rng(seed, name, 0, frame, camera): the same at every severity


GAUSSIAN_SIGMA = (0.04, 0.08, 0.12, 0.18, 0.26)  # std of the added noise, in units of the full range
SHOT_PHOTONS = (60.0, 25.0, 12.0, 5.0, 3.0)  # photons at full scale (ImageNet-C's shot noise)
MOTION_LENGTH = (0.02, 0.04, 0.07, 0.10, 0.14)  # blur length / radius of the image circle
DEFOCUS_RADIUS = (0.01, 0.02, 0.03, 0.045, 0.06)  # disc radius / radius of the image circle
JPEG_QUALITY = (25, 18, 12, 8, 5)
LOW_LIGHT_GAIN = (0.4, 0.25, 0.15, 0.09, 0.05)  # on linear intensity, with photon and read noise
LOW_LIGHT_PHOTONS = 400.0  # photons at full scale of the normally exposed image
LOW_LIGHT_READ_SIGMA = 0.002  # read noise (linear units)
OVER_EXPOSURE_GAIN = (1.6, 2.2, 3.0, 4.5, 7.0)
SOILING_BLOBS = (4, 6, 8, 11, 15)
SOILING_RADIUS = (0.08, 0.09, 0.11, 0.13, 0.16)  # blob radius / radius of the image circle
SOILING_OPACITY = (0.45, 0.55, 0.65, 0.75, 0.85)
FLARE_GLOW = (0.2, 0.35, 0.55, 0.8, 1.2)  # peak added linear intensity of the glow around the sun
FLARE_VEIL = (0.03, 0.06, 0.1, 0.16, 0.25)  # veiling glare: share of the light scattered uniformly
VIGNETTING_STRENGTH = (0.3, 0.45, 0.6, 0.75, 0.9)  # light lost at the edge of the image circle
EXPOSURE_MISMATCH_EV = (0.3, 0.6, 1.0, 1.5, 2.0)  # |EV offset| of a camera, up to
WB_MISMATCH = (0.06, 0.12, 0.2, 0.3, 0.45)  # |log gain| of the red and blue channels, up to
SECTOR_SHARE = (0.2, 0.4, 0.6, 0.8, 1.0)  # share of the camera's image affected (black / frozen)


def gaussian_noise(x, invalid, severity, rng, ctx):
    return x + rng.normal(0.0, GAUSSIAN_SIGMA[severity - 1], size=x.shape).astype(np.float32)


def shot_noise(x, invalid, severity, rng, ctx):
    c = SHOT_PHOTONS[severity - 1]
    return (rng.poisson(np.clip(x, 0, 1) * c) / c).astype(np.float32)


def _filter(x: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    import cv2

    out = cv2.filter2D(x, -1, kernel.astype(np.float32), borderType=cv2.BORDER_REFLECT)
    return out.reshape(x.shape)


def motion_blur(x, invalid, severity, rng, ctx):
    """Linear motion blur of a seeded direction (per camera)."""
    lengths = _increasing([max(2.0, f * _scale_px(invalid)) for f in MOTION_LENGTH], 1.0)
    length = lengths[severity - 1]
    angle = np.radians(float(ctx.layout.uniform(0, 180)))
    half = int(np.ceil(length / 2)) + 1
    kernel = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    for t in np.linspace(-length / 2, length / 2, int(8 * length) + 1):  # bilinear splat of the segment
        px, py = half + t * np.cos(angle), half + t * np.sin(angle)
        x0, y0 = int(np.floor(px)), int(np.floor(py))
        fx, fy = px - x0, py - y0
        kernel[y0, x0] += (1 - fx) * (1 - fy)
        kernel[y0, x0 + 1] += fx * (1 - fy)
        kernel[y0 + 1, x0] += (1 - fx) * fy
        kernel[y0 + 1, x0 + 1] += fx * fy
    kernel /= kernel.sum()
    return _filter(x, kernel)


def defocus_blur(x, invalid, severity, rng, ctx):
    """Disc (pillbox) blur, anti-aliased by supersampling the disc 4x."""
    radii = _increasing([f * _scale_px(invalid) for f in DEFOCUS_RADIUS], 0.5)
    r = max(0.75, radii[severity - 1])
    size = 2 * int(np.ceil(r)) + 1
    ss = 4
    g = (np.arange(size * ss) + 0.5) / ss - size / 2
    yy, xx = np.meshgrid(g, g, indexing="ij")
    disc = (xx**2 + yy**2 <= r**2).astype(np.float32)
    kernel = disc.reshape(size, ss, size, ss).mean(axis=(1, 3))
    kernel /= kernel.sum()
    return _filter(x, kernel)


def jpeg(x, invalid, severity, rng, ctx):
    import cv2

    u8 = np.clip(np.rint(x * 255), 0, 255).astype(np.uint8)
    img = u8[..., ::-1] if u8.shape[2] == 3 else u8[..., 0]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY[severity - 1]])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    dec = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    dec = dec[..., ::-1] if dec.ndim == 3 else dec[..., None]
    return dec.astype(np.float32) / 255.0


def low_light(x, invalid, severity, rng, ctx):
    """Less light (linear gain) with the photon and read noise of the dimmer exposure."""
    lin = srgb_to_linear(np.clip(x, 0, 1)) * LOW_LIGHT_GAIN[severity - 1]
    photons = rng.poisson(lin * LOW_LIGHT_PHOTONS) / LOW_LIGHT_PHOTONS
    noisy = photons + rng.normal(0.0, LOW_LIGHT_READ_SIGMA, size=x.shape)
    return linear_to_srgb(noisy.astype(np.float32))


def over_exposure(x, invalid, severity, rng, ctx):
    return linear_to_srgb(srgb_to_linear(np.clip(x, 0, 1)) * OVER_EXPOSURE_GAIN[severity - 1])


def _gaussian_blur(x: np.ndarray, sigma: float) -> np.ndarray:
    import cv2

    return cv2.GaussianBlur(x, (0, 0), sigmaX=max(sigma, 0.3), borderType=cv2.BORDER_REFLECT).reshape(x.shape)


def lens_soiling(x, invalid, severity, rng, ctx):
    """Dirt and water drops on the lens: blurred translucent blobs; behind a blob the scene is seen
    blurred (out of focus through the drop) and mixed with the blob's muddy colour."""
    h, w = invalid.shape
    scale = _scale_px(invalid)
    n = SOILING_BLOBS[severity - 1]
    lay = ctx.layout  # blobs of severity s are the first SOILING_BLOBS[s - 1] of one sequence
    blobs = [
        (
            _random_valid_points(lay, invalid, 1)[0],
            lay.uniform(0.5, 1.3),
            lay.uniform(0.7, 1.0),
            lay.uniform(0.7, 1.3),
            lay.uniform(0.7, 1.3),
        )
        for _ in range(max(SOILING_BLOBS))
    ][:n]
    alpha = np.zeros((h, w), np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for (r0, c0), size, opac, ex, ey in blobs:
        rad = SOILING_RADIUS[severity - 1] * scale * size
        ax, ay = rad * ex, rad * ey  # slightly elliptic
        inside = ((xx - c0) / ax) ** 2 + ((yy - r0) / ay) ** 2 <= 1.0
        alpha = np.maximum(alpha, inside * opac)
    alpha = _gaussian_blur(alpha[..., None], 0.35 * SOILING_RADIUS[severity - 1] * scale)[..., 0]
    alpha = np.clip(alpha * SOILING_OPACITY[severity - 1], 0, 1)[..., None]
    behind = _gaussian_blur(x, 0.5 * SOILING_RADIUS[severity - 1] * scale)
    mud = np.array([0.32, 0.27, 0.20], np.float32)[: x.shape[2]] if x.shape[2] == 3 else np.float32([0.27])
    blob = 0.5 * behind + 0.5 * mud
    return (1 - alpha) * x + alpha * blob


def sun_flare(x, invalid, severity, rng, ctx):
    """A sun just inside the image: a bright glow around it, ghosts mirrored through the image centre,
    and veiling glare (stray light scattered over the whole image, lifting the blacks)."""
    h, w = invalid.shape
    r0, c0, radius = _valid_centre_radius(invalid)
    sun = _random_valid_points(ctx.layout, invalid, 1)[0]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d = np.hypot(yy - sun[0], xx - sun[1]) / radius
    glow = FLARE_GLOW[severity - 1] * (np.exp(-((d / 0.08) ** 2)) + 0.35 * np.exp(-d / 0.35))
    ghosts = np.zeros((h, w), np.float32)
    for t, size in zip((0.5, -0.3, -0.8), (0.06, 0.1, 0.045)):  # positions along the line sun -> centre
        gr, gc = r0 + t * (sun[0] - r0), c0 + t * (sun[1] - c0)
        ghosts += 0.25 * np.exp(-((np.hypot(yy - gr, xx - gc) / (radius * size)) ** 4))
    tint = np.array([1.0, 0.92, 0.75], np.float32)[: x.shape[2]] if x.shape[2] == 3 else np.float32([0.9])
    lin = srgb_to_linear(np.clip(x, 0, 1))
    veil = FLARE_VEIL[severity - 1]
    mean = float(lin[~invalid].mean()) if (~invalid).any() else float(lin.mean())
    lin = (1 - veil) * lin + veil * (mean + 0.5)
    lin = lin + (glow + FLARE_GLOW[severity - 1] * ghosts)[..., None] * tint
    return linear_to_srgb(lin)


def vignetting(x, invalid, severity, rng, ctx):
    """Radial light fall-off towards the edge of the image circle (cos^4-like, deterministic)."""
    h, w = invalid.shape
    r0, c0, radius = _valid_centre_radius(invalid)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rr = np.clip(np.hypot(yy - r0, xx - c0) / radius, 0, 1.5)
    gain = 1.0 - VIGNETTING_STRENGTH[severity - 1] * np.clip(rr, 0, 1) ** 2.5
    return linear_to_srgb(srgb_to_linear(np.clip(x, 0, 1)) * gain[..., None])


def exposure_mismatch(x, invalid, severity, rng, ctx):
    """Each camera's exposure off by a seeded EV: sign random, size in [0.5, 1] x EXPOSURE_MISMATCH_EV[s]."""
    ev = EXPOSURE_MISMATCH_EV[severity - 1] * ctx.layout.uniform(0.5, 1.0) * ctx.layout.choice([-1.0, 1.0])
    return linear_to_srgb(srgb_to_linear(np.clip(x, 0, 1)) * np.float32(2.0**ev))


def white_balance_mismatch(x, invalid, severity, rng, ctx):
    """Each camera's red and blue gains off by seeded factors exp(+-[0.5, 1] x WB_MISMATCH[s]) (green kept).
    A grey image gets the luminance change of those gains (Rec. 709 weights)."""
    m = WB_MISMATCH[severity - 1]
    gains = np.exp(m * ctx.layout.uniform(0.5, 1.0, size=2) * ctx.layout.choice([-1.0, 1.0], size=2))
    g = np.array([gains[0], 1.0, gains[1]], np.float32)
    lin = srgb_to_linear(np.clip(x, 0, 1))
    if x.shape[2] == 3:
        return linear_to_srgb(lin * g)
    return linear_to_srgb(lin * np.float32(0.2126 * g[0] + 0.7152 + 0.0722 * g[2]))


# ==================================================================================================
# Rig faults on stored images: one camera black or frozen
# ==================================================================================================
def failing_camera(seed: int, name: str, num_cameras: int) -> int:
    """The camera (0-based) that fails in `camera_black` / `camera_frozen`: drawn from (seed, name) only,
    the same at every severity and frame."""
    return int(corruption_rng(seed, name, 0, 0, 0).integers(0, num_cameras))


def sector_mask(shape: tuple[int, int], invalid: np.ndarray, share: float, start_rad: float) -> np.ndarray:
    """(H, W) bool: the pixels whose angle about the centre of the valid area lies in a sector of
    `share` x 360 degrees starting at `start_rad` (share 1: the whole image)."""
    if share >= 1.0:
        return np.ones(shape, bool)
    r0, c0, _ = _valid_centre_radius(invalid)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    ang = np.mod(np.arctan2(yy - r0, xx - c0) - start_rad, 2 * np.pi)
    return ang < share * 2 * np.pi


def _sector_fault(name: str, images, invalid, severity: int, seed: int, replacement) -> list[np.ndarray]:
    k = failing_camera(seed, name, len(images))
    start = float(corruption_rng(seed, name, 0, 0, 1).uniform(0, 2 * np.pi))
    out = [np.array(im, copy=True) for im in images]
    hit = sector_mask(images[k].shape[:2], invalid[k], SECTOR_SHARE[severity - 1], start) & ~invalid[k]
    out[k][hit] = replacement(k)[hit]
    return out


# ==================================================================================================
# Calibration drift
# ==================================================================================================
DRIFT_ROTATION_DEG = (0.25, 0.5, 1.0, 2.0, 3.0)  # rotation of a camera, up to
DRIFT_SHIFT_M = (0.005, 0.01, 0.02, 0.03, 0.05)  # shift of a camera centre, up to


def drift_poses(rig: Rig, severity: int, seed: int) -> list[Pose]:
    """The camera-to-rig poses after a knock: camera k rotated about a seeded axis through its centre by
    u_k x DRIFT_ROTATION_DEG[s] and shifted along a seeded direction by v_k x DRIFT_SHIFT_M[s], with
    u_k, v_k in [0.5, 1] drawn from corruption_rng(seed, 'calibration_drift', 0, 0, k): a higher severity
    moves every camera the same way, further."""
    from scipy.spatial.transform import Rotation

    _check_severity(severity)
    poses = []
    for k, pose in enumerate(rig.poses):
        rng = corruption_rng(seed, "calibration_drift", 0, 0, k)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift_dir = rng.normal(size=3)
        shift_dir /= np.linalg.norm(shift_dir)
        u, v = rng.uniform(0.5, 1.0, size=2)
        delta = Rotation.from_rotvec(axis * np.radians(DRIFT_ROTATION_DEG[severity - 1] * u))
        rot = delta.as_matrix() @ pose.rotation
        centre = pose.centre_m + shift_dir * DRIFT_SHIFT_M[severity - 1] * v
        poses.append(Pose.from_matrix(rot, centre))
    return poses


def drift_rig_config(cfg: RigConfig, severity: int, seed: int) -> RigConfig:
    """A copy of `cfg` with the cameras at `drift_poses` (intrinsics, masks and everything else kept)."""
    poses = drift_poses(cfg.rig, severity, seed)
    cameras = tuple(dataclasses.replace(e, pose=p) for e, p in zip(copy.deepcopy(cfg.cameras), poses))
    return dataclasses.replace(copy.deepcopy(cfg), cameras=cameras)


def drift_magnitudes(nominal: Rig, drifted: Sequence[Pose]) -> tuple[np.ndarray, np.ndarray]:
    """Per camera: the rotation angle (deg) and the centre shift (m) between the nominal and drifted poses."""
    from scipy.spatial.transform import Rotation

    ang, shift = [], []
    for a, b in zip(nominal.poses, drifted):
        ang.append(np.degrees(Rotation.from_matrix(b.rotation @ a.rotation.T).magnitude()))
        shift.append(float(np.linalg.norm(b.centre_m - a.centre_m)))
    return np.array(ang), np.array(shift)


def camera_black(images, invalid, severity: int, seed: int, old_images=None) -> list[np.ndarray]:
    """One camera (seeded) delivers black over a sector growing with the severity."""
    return _sector_fault("camera_black", images, invalid, severity, seed, lambda k: np.zeros_like(images[k]))


def camera_frozen(images, invalid, severity: int, seed: int, old_images=None) -> list[np.ndarray]:
    """One camera (seeded) shows `old_images` (an earlier frame's) over a sector growing with the severity."""
    if old_images is None or len(old_images) != len(images):
        raise ValueError("camera_frozen needs old_images: the images of an earlier frame, one per camera")
    return _sector_fault("camera_frozen", images, invalid, severity, seed, lambda k: np.asarray(old_images[k]))


# ==================================================================================================
# Registry and the one entry point
# ==================================================================================================
@dataclass(frozen=True)
class CorruptionInfo:
    """One corruption: adding one is one entry of `CORRUPTIONS` with its function.

    per_camera: `f(x, invalid, severity, rng, ctx) -> x` on one camera's float image in [0, 1] (H, W, C), its
        invalid mask, the severity 1-5, a generator seeded per (corruption, severity, frame, camera) and the
        camera's `CameraContext`; or
    per_frame: `f(images, invalid, severity, seed, old_images) -> images` on one frame's uint8 images (faults that
        pick a camera); neither for corruptions that are rendered (group 'render').
    """

    name: str
    group: str  # 'image' (per camera), 'rig' (between cameras, on stored images), 'render' (re-rendered)
    description: str
    levels: str  # what grows with the severity, with the five values
    per_camera: Callable | None = None
    per_frame: Callable | None = None


def _levels(label: str, values: Sequence) -> str:
    return f"{label}: " + ", ".join(f"{v:g}" for v in values)


CORRUPTIONS: dict[str, CorruptionInfo] = {
    c.name: c
    for c in (
        CorruptionInfo(
            "gaussian_noise",
            "image",
            "additive Gaussian noise per pixel and channel",
            _levels("sigma (full range 1)", GAUSSIAN_SIGMA),
            per_camera=gaussian_noise,
        ),
        CorruptionInfo(
            "shot_noise",
            "image",
            "Poisson photon noise",
            _levels("photons at full scale", SHOT_PHOTONS),
            per_camera=shot_noise,
        ),
        CorruptionInfo(
            "motion_blur",
            "image",
            "linear motion blur, seeded direction per camera",
            _levels("length / image-circle radius", MOTION_LENGTH),
            per_camera=motion_blur,
        ),
        CorruptionInfo(
            "defocus_blur",
            "image",
            "disc (out-of-focus) blur",
            _levels("disc radius / image-circle radius", DEFOCUS_RADIUS),
            per_camera=defocus_blur,
        ),
        CorruptionInfo(
            "jpeg", "image", "JPEG compression artefacts (OpenCV)", _levels("quality", JPEG_QUALITY), per_camera=jpeg
        ),
        CorruptionInfo(
            "low_light",
            "image",
            "less light, with the photon and read noise of the dim exposure",
            _levels("linear gain", LOW_LIGHT_GAIN),
            per_camera=low_light,
        ),
        CorruptionInfo(
            "over_exposure",
            "image",
            "too much light, highlights clipped",
            _levels("linear gain", OVER_EXPOSURE_GAIN),
            per_camera=over_exposure,
        ),
        CorruptionInfo(
            "lens_soiling",
            "image",
            "dirt / water drops: blurred translucent blobs on the lens",
            _levels("blobs", SOILING_BLOBS),
            per_camera=lens_soiling,
        ),
        CorruptionInfo(
            "sun_flare",
            "image",
            "sun glow, lens ghosts and veiling glare",
            _levels("veiling glare share", FLARE_VEIL),
            per_camera=sun_flare,
        ),
        CorruptionInfo(
            "vignetting",
            "image",
            "radial light fall-off",
            _levels("light lost at the edge", VIGNETTING_STRENGTH),
            per_camera=vignetting,
        ),
        CorruptionInfo(
            "exposure_mismatch",
            "rig",
            "each camera's exposure off by a seeded EV",
            _levels("|EV| up to", EXPOSURE_MISMATCH_EV),
            per_camera=exposure_mismatch,
        ),
        CorruptionInfo(
            "white_balance_mismatch",
            "rig",
            "each camera's red/blue gains off by seeded factors",
            _levels("|log gain| up to", WB_MISMATCH),
            per_camera=white_balance_mismatch,
        ),
        CorruptionInfo(
            "camera_black",
            "rig",
            "one camera (seeded) delivers black over a growing sector",
            _levels("share of its image", SECTOR_SHARE),
            per_frame=camera_black,
        ),
        CorruptionInfo(
            "camera_frozen",
            "rig",
            "one camera (seeded) shows an old frame over a growing sector",
            _levels("share of its image", SECTOR_SHARE),
            per_frame=camera_frozen,
        ),
        CorruptionInfo(
            "calibration_drift",
            "render",
            "cameras rotated and shifted (rendered); method gets the nominal calibration",
            _levels("rotation up to (deg)", DRIFT_ROTATION_DEG) + "; " + _levels("shift up to (m)", DRIFT_SHIFT_M),
        ),
    )
}
CORRUPTION_NAMES: tuple[str, ...] = tuple(CORRUPTIONS)
RENDERED: tuple[str, ...] = tuple(n for n, c in CORRUPTIONS.items() if c.group == "render")


def _check_severity(severity: int) -> None:
    if int(severity) not in SEVERITIES:
        raise CorruptionError(f"severity {severity!r}: expected an integer in 1-5")


def parse_corruptions(text: str) -> list[str]:
    """'all' or a comma list of names -> the names, in registry order for 'all'."""
    if text.strip() == "all":
        return list(CORRUPTION_NAMES)
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in CORRUPTIONS]
    if bad or not names:
        raise CorruptionError(
            f"--corruptions {text!r}: unknown {bad or 'empty list'}; expected 'all' or a comma list "
            f"of {', '.join(CORRUPTION_NAMES)}"
        )
    return list(dict.fromkeys(names))


def apply_corruption(
    name: str,
    images: Sequence[np.ndarray],
    invalid: Sequence[np.ndarray],
    rig: Rig | None,
    severity: int,
    seed: int,
    frame: int,
    old_images: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Corrupt one frame's images (see the module docstring). `old_images`: the images of an earlier
    frame, needed by `camera_frozen` only. Calibration drift is rendered, not applied here."""
    if name not in CORRUPTIONS:
        raise CorruptionError(f"unknown corruption {name!r}; expected one of {', '.join(CORRUPTION_NAMES)}")
    _check_severity(severity)
    if name in RENDERED:
        raise CorruptionError(f"{name} is rendered with the perturbed rig (omnirig.robustness), not applied to images")
    if len(images) != len(invalid):
        raise ValueError(f"{len(images)} images but {len(invalid)} masks")
    for k, (im, m) in enumerate(zip(images, invalid)):
        if im.dtype != np.uint8 or im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] != 3):
            raise ValueError(f"camera {k + 1}: expected a uint8 (H, W) or (H, W, 3) image, got {im.dtype} {im.shape}")
        if m.shape != im.shape[:2]:
            raise ValueError(f"camera {k + 1}: mask shape {m.shape} != image shape {im.shape[:2]}")
    invalid = [np.asarray(m, bool) for m in invalid]
    info = CORRUPTIONS[name]
    if info.per_frame is not None:
        out = info.per_frame(images, invalid, severity, seed, old_images)
    else:
        fn = info.per_camera
        out = []
        for k, (im, m) in enumerate(zip(images, invalid)):
            rng = corruption_rng(seed, name, severity, frame, k)
            ctx = CameraContext(k, len(images), rig, corruption_rng(seed, name, 0, frame, k))
            y = _to_uint8(fn(_to_float(im), m, severity, rng, ctx), im)
            out.append(y)
    for y, im, m in zip(out, images, invalid):
        y[m] = np.asarray(im)[m]  # invalid pixels stay as they are
    return out


PER_CAMERA_NAMES: tuple[str, ...] = tuple(n for n, c in CORRUPTIONS.items() if c.per_camera is not None)
"""The corruptions that act on one camera's image alone (`corrupt_camera_image` accepts these)."""


def corrupt_camera_image(
    name: str,
    image: np.ndarray,
    invalid: np.ndarray,
    severity: int,
    rng: np.random.Generator,
    camera: int = 0,
    num_cameras: int = 1,
    rig: Rig | None = None,
) -> np.ndarray:
    """One per-camera corruption of one float image in [0, 1], (H, W) or (H, W, C), for callers that draw
    their own randomness (training augmentation, omnids.data): the noise and the layout (blur direction,
    exposure sign) both come from `rng`. Returns float32 of the input's shape, clipped to [0, 1], with the
    invalid pixels unchanged. The benchmark itself uses `apply_corruption` (seeded per frame and camera)."""
    info = CORRUPTIONS.get(name)
    if info is None or info.per_camera is None:
        raise CorruptionError(f"{name!r} is not a per-camera corruption; expected one of {', '.join(PER_CAMERA_NAMES)}")
    _check_severity(severity)
    x = np.asarray(image, np.float32)
    x3 = x[..., None] if x.ndim == 2 else x
    ctx = CameraContext(int(camera), int(num_cameras), rig, rng)
    y = np.clip(info.per_camera(x3.copy(), np.asarray(invalid, bool), int(severity), rng, ctx), 0, 1)
    y = y.astype(np.float32).reshape(x.shape)
    y[np.asarray(invalid, bool)] = x[np.asarray(invalid, bool)]
    return y


def psnr(
    a: np.ndarray | Sequence[np.ndarray],
    b: np.ndarray | Sequence[np.ndarray],
    valid: np.ndarray | Sequence[np.ndarray] | None = None,
) -> float:
    """PSNR (dB) of uint8 images over their `valid` pixels (inf when equal). Lists (one array per camera)
    are pooled: the mean squared error over every valid pixel of every camera."""
    a_list, b_list = (list(a), list(b)) if isinstance(a, (list, tuple)) else ([a], [b])
    v_list = [None] * len(a_list) if valid is None else (list(valid) if isinstance(valid, (list, tuple)) else [valid])
    sq = []
    for x, y, v in zip(a_list, b_list, v_list):
        d = np.asarray(x, np.float64) - np.asarray(y, np.float64)
        sq.append((d[np.asarray(v, bool)] if v is not None else d).ravel() ** 2)
    mse = float(np.mean(np.concatenate(sq)))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


__all__ = [
    "SEVERITIES",
    "CORRUPTIONS",
    "CORRUPTION_NAMES",
    "RENDERED",
    "CorruptionInfo",
    "CorruptionError",
    "corruption_rng",
    "apply_corruption",
    "corrupt_camera_image",
    "PER_CAMERA_NAMES",
    "parse_corruptions",
    "drift_poses",
    "drift_rig_config",
    "drift_magnitudes",
    "failing_camera",
    "sector_mask",
    "psnr",
    "srgb_to_linear",
    "linear_to_srgb",
]
