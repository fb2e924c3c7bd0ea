"""OmniMVS dataset layout (spec sections 1, 3.6, 5): reading and writing.

    <root>/config.yaml
    <root>/cam1/ ... camN/            images named by dataset.img_fmt % (camera number, frame)
    <root>/omnidepth_gt_640/%05d.tiff two-page TIFF: uint8 RGB thumbnail, then float32 inverse depth (1/m)
    <root>/mask1.png ... maskN.png    8-bit grey, 255 = invalid (spec 3.6)
    <root>/splits.yaml                our split file, for dataset names without a hard-coded split

Extra ground truth written by `rigsim render` lives in further folders (documented in
docs/dataset-format.md) that the reference loaders never look at.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import io
import logging
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
import yaml

from omnicore.errors import UserError, show
from omnicore.files import atomic_write_bytes, confined_path
from omnicore.typed import load_yaml_file

from .config import ConfigError, RigConfig, read_config, write_config
from .erp import ERP_PRESETS, ErpGrid
from .invdepth import InverseDepthIndex, gt_index_and_valid
from .section import resolve_gt_grid

log = logging.getLogger(__name__)


class DatasetError(UserError, ValueError):
    """A dataset file that is missing or malformed; the message names the file."""


# --------------------------------------------------------------------------------------------------
# Splits (spec 1.3): hard-coded by lower-cased folder name in the reference loaders
# --------------------------------------------------------------------------------------------------
def _r(a: int, b: int) -> list[int]:
    return list(range(a, b + 1))


OFFICIAL_SPLITS: dict[str, dict[str, list[int]]] = {
    "sunny": {"train": _r(1, 700), "test": _r(701, 1000)},
    "cloudy": {"train": _r(1, 700), "test": _r(701, 1000)},
    "sunset": {"train": _r(1, 700), "test": _r(701, 1000)},
    "omnithings": {"train": _r(1, 4096) + _r(5121, 10240), "test": _r(4097, 5120)},
    "omnihouse": {"train": _r(1, 2048), "test": _r(2049, 2560)},
}
GT_PHI_LABEL = {"sunny": 45, "cloudy": 45, "sunset": 45, "omnithings": 90, "omnihouse": 90}
SPLIT_FILE = "splits.yaml"


MAX_FRAMES = 1_000_000
"""Most frames a frame list may hold (the official OmniThings has 10240): a larger list is refused at once
instead of being built (`--frames 1-100000000` used to grow to gigabytes before anything happened)."""


class FrameSpecError(UserError, ValueError):
    """A frame list that cannot be parsed or is too long; the message names where it came from."""


def frame_spec_ranges(text: str, source: str = "frame list") -> list[range]:
    """'701-1000', '1,3,5-7' -> inclusive ranges as `range`s (nothing expanded), checked against MAX_FRAMES."""
    ranges: list[range] = []
    total = 0
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        try:
            lo, hi = int(a), int(b) if sep else int(a)
        except ValueError:
            raise FrameSpecError(f"{source} {text!r}: expected frame numbers such as '701-1000' or '1,3,5-7'") from None
        if hi < lo:
            raise FrameSpecError(f"{source} {text!r}: range {part!r} ends before it starts")
        total += hi - lo + 1
        if total > MAX_FRAMES:
            raise FrameSpecError(
                f"{source} {text!r}: more than {MAX_FRAMES:,} frames; split the work into smaller frame lists"
            )
        ranges.append(range(lo, hi + 1))
    return ranges


def parse_frame_spec(text: str, source: str = "frame list") -> list[int]:
    """'701-1000', '1,3,5-7' -> frame numbers (inclusive ranges), at most MAX_FRAMES of them."""
    return [f for r in frame_spec_ranges(text, source) for f in r]


def _ranges(frames: list[int]) -> list[str]:
    """Compact inclusive ranges for the split file: [1,2,3,7] -> ['1-3', '7']."""
    out, frames = [], sorted(set(frames))
    i = 0
    while i < len(frames):
        j = i
        while j + 1 < len(frames) and frames[j + 1] == frames[j] + 1:
            j += 1
        out.append(f"{frames[i]}-{frames[j]}" if j > i else f"{frames[i]}")
        i = j + 1
    return out


def write_split_file(root: str | os.PathLike, splits: dict[str, list[int]]) -> None:
    """Our split file: {split name: list of 'a-b' inclusive ranges}, e.g. train: ['1-6'], test: ['7-8']."""
    doc = {"format": "rigsim-splits/1", "splits": {k: _ranges(v) for k, v in splits.items()}}
    atomic_write_bytes(Path(root) / SPLIT_FILE, yaml.safe_dump(doc, sort_keys=False).encode())


MAX_SPLIT_FILE_BYTES = 1024 * 1024
"""Largest splits.yaml read (ours hold a few ranges per split)."""


def read_split_file(path: str | os.PathLike) -> dict[str, list[int]]:
    """Our split file -> {split name: frame numbers}, through the suite's one YAML loader (bounded)."""
    path = Path(path)
    doc = load_yaml_file(path, DatasetError, max_bytes=MAX_SPLIT_FILE_BYTES)
    if not isinstance(doc, dict) or not isinstance(doc.get("splits"), dict):
        raise DatasetError(f"{path}: field 'splits': expected a mapping of split name -> list of ranges")
    out = {}
    for name, ranges in doc["splits"].items():
        if not isinstance(ranges, list):
            raise DatasetError(
                f"{path}: field 'splits.{show(name)}': expected a list of 'a-b' ranges, got {show(ranges)}"
            )
        try:
            out[str(name)] = [
                f for r in ranges for f in parse_frame_spec(str(r), f"{path}: field 'splits.{show(name)}':")
            ]
        except FrameSpecError as exc:
            raise DatasetError(str(exc)) from None
    return out


# --------------------------------------------------------------------------------------------------
# Inverse-depth TIFF (spec 5.1)
# --------------------------------------------------------------------------------------------------
def _thumbnail(invdepth: np.ndarray) -> np.ndarray:
    """Half-resolution colour-mapped uint8 RGB rendering of an inverse-depth map (content is ignored
    by the readers; only its dtype matters, spec 5.1)."""
    from .colour import InvDepthScale

    small = np.nan_to_num(np.asarray(invdepth, np.float64)[::2, ::2], nan=0.0, posinf=0.0, neginf=0.0)
    hi = np.percentile(small, 99) if np.any(small > 0) else 1.0
    return InvDepthScale(float(hi) if hi > 0 else 1.0).rgb(small)


def encode_invdepth_tiff(invdepth: np.ndarray) -> bytes:
    """Two-page TIFF bytes: page 0 uint8 RGB thumbnail (uncompressed), page 1 float32 (zlib)."""
    data = np.ascontiguousarray(invdepth, dtype=np.float32)
    if data.ndim != 2:
        raise ValueError(f"inverse depth must be 2-D (h, w), got shape {data.shape}")
    buf = io.BytesIO()
    with tifffile.TiffWriter(buf) as tif:
        tif.write(_thumbnail(data), photometric="rgb", planarconfig="contig")
        tif.write(data, photometric="minisblack", compression="zlib", compressionargs={"level": 9})
    return buf.getvalue()


def write_invdepth_tiff(path: str | os.PathLike, invdepth: np.ndarray) -> None:
    """Write inverse depth (1/m) as the OmniMVS two-page TIFF, atomically."""
    atomic_write_bytes(path, encode_invdepth_tiff(invdepth))


MAX_MAP_PIXELS = 1 << 26
"""Most pixels an inverse-depth map may declare (64 Mi: a 5792x11584 ERP, 256 MiB of float32); a TIFF or .npy
header declaring more is refused before anything is read (a 100000x100000 header would ask for 37 GiB)."""

_DECODE_ERRORS = (OSError, ValueError, RuntimeError, EOFError, IndexError, KeyError, struct.error, zlib.error)
"""What decoding a damaged file raises (tifffile, imagecodecs' codecs, numpy): all mean "cannot read"."""


class MapShapeError(DatasetError):
    """A file header declaring another map shape than the grid it is read for (`check_map_shape`)."""

    def __init__(self, message: str, declared: tuple[int, int], expected: tuple[int | None, int | None]) -> None:
        super().__init__(message)
        self.declared, self.expected = declared, expected


class _Quiet(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return False


@contextlib.contextmanager
def _quiet_tifffile():
    """tifffile logs what it finds wrong with a damaged file; the error raised here says it in one line."""
    logger, quiet = logging.getLogger("tifffile"), _Quiet()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)


def check_map_shape(
    shape: tuple[int, ...],
    origin: str,
    expected_shape: tuple[int | None, int | None] | None = None,
    max_pixels: int = MAX_MAP_PIXELS,
) -> None:
    """Refuse a declared 2-D map shape (from a file header, before its data is read) that is not 2-D, not the
    `expected_shape` ((rows or None, columns or None)), or larger than `max_pixels`."""
    dims = tuple(int(d) for d in shape)
    if len(dims) == 3 and dims[0] == 1:
        dims = dims[1:]  # (1, h, w) as a network writes it
    if len(dims) != 2:
        raise DatasetError(f"{origin}: expected a 2-D (rows, columns) map, the header declares shape {shape}")
    if expected_shape is not None:
        for axis, (got, want) in enumerate(zip(dims, expected_shape)):
            if want is not None and got != want:
                what = "rows" if axis == 0 else "columns"
                raise MapShapeError(
                    f"{origin}: the header declares {dims[0]}x{dims[1]}, expected {want} {what} (the grid being read)",
                    (dims[0], dims[1]),
                    (expected_shape[0], expected_shape[1]),
                )
    if dims[0] * dims[1] > max_pixels:
        raise DatasetError(
            f"{origin}: the header declares a {dims[0]}x{dims[1]} map, more than {max_pixels:,} pixels; "
            "not an inverse-depth map of this suite"
        )


def read_invdepth_tiff(
    path: str | os.PathLike,
    expected_shape: tuple[int | None, int | None] | None = None,
    max_pixels: int = MAX_MAP_PIXELS,
) -> np.ndarray:
    """Read an OmniMVS inverse-depth TIFF: exactly two pages, page 0 uint8, page 1 float32 2-D.

    Single-page files are rejected, as the reference loaders cannot read them (spec 5.1). The inverse-depth
    page's declared shape is checked (`check_map_shape`: `expected_shape`, `max_pixels`) and its dtype before
    its data is read; a damaged or truncated file is a `DatasetError` naming it.
    """
    path = Path(path)
    try:
        with _quiet_tifffile(), tifffile.TiffFile(path) as tif:
            pages = tif.pages
            if len(pages) != 2:
                raise DatasetError(
                    f"{path}: expected a two-page TIFF (uint8 thumbnail, float32 inverse depth), "
                    f"found {len(pages)} page(s)"
                )
            if pages[0].dtype != np.uint8:
                raise DatasetError(f"{path}: page 0 must be the uint8 thumbnail, found {pages[0].dtype}")
            page = pages[1]
            if len(page.shape) != 2:
                raise DatasetError(f"{path}: page 1 must be a 2-D inverse-depth map, found shape {page.shape}")
            if page.dtype != np.float32:
                raise DatasetError(f"{path}: page 1 must be float32 inverse depth, found {page.dtype}")
            check_map_shape(page.shape, f"{path}: page 1", expected_shape, max_pixels)
            data = page.asarray()
    except tifffile.TiffFileError as exc:
        raise DatasetError(f"{path}: cannot read TIFF: {exc}") from None
    except _DECODE_ERRORS as exc:
        if isinstance(exc, DatasetError):
            raise
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise DatasetError(f"{path}: cannot read TIFF (damaged or truncated?): {reason}") from None
    if data.ndim != 2 or data.dtype != np.float32:  # the header said otherwise; a codec did not agree
        raise DatasetError(f"{path}: page 1 decoded to {data.dtype} {data.shape}, not a float32 2-D map")
    return data


# --------------------------------------------------------------------------------------------------
# Images and masks
# --------------------------------------------------------------------------------------------------
def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a uint8 grey/RGB or uint16 grey image (OpenCV; RGB given in RGB order)."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = img[..., ::-1]
    elif img.ndim != 2:
        raise ValueError(f"PNG image must be (H, W) or (H, W, 3), got {img.shape}")
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"PNG image must be uint8 or uint16, got {img.dtype}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    atomic_write_bytes(path, encode_png(image))


def read_png(path: str | os.PathLike, grey: bool = False) -> np.ndarray:
    """Read a PNG as uint8/uint16 (H, W) or RGB (H, W, 3). grey=True averages RGB like the reference
    loaders: floor((R + G + B) / 3) (spec 7.2)."""
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: missing or not a readable image")
    if img.ndim == 3:
        if img.shape[2] == 4:
            raise DatasetError(f"{path}: RGBA images are not usable by the OmniMVS loaders (spec 7.1); write RGB")
        img = img[..., ::-1].copy()
        if grey:
            img = (img.astype(np.float64).mean(axis=2)).astype(img.dtype)
    return img


def mask_png_array(invalid: np.ndarray) -> np.ndarray:
    """bool invalid mask -> the uint8 array of mask%d.png: 255 invalid, 0 valid (spec 3.6)."""
    return np.where(np.asarray(invalid, bool), 255, 0).astype(np.uint8)


# --------------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------------
@dataclass
class OmniMVSDataset:
    """An OmniMVS-layout folder (official or written by rigsim)."""

    root: Path
    config: RigConfig
    _split_warned: bool = field(default=False, init=False, repr=False, compare=False)

    @classmethod
    def open(cls, root: str | os.PathLike) -> OmniMVSDataset:
        root = Path(root)
        if not (root / "config.yaml").is_file():
            raise DatasetError(f"{root}: not an OmniMVS dataset folder (no config.yaml)")
        try:
            return cls(root, read_config(root / "config.yaml"))
        except ConfigError as exc:
            raise DatasetError(str(exc)) from None

    @property
    def name(self) -> str:
        """The folder name as given (symlinks are not followed), which selects the hard-coded split
        (spec 1.3: the loaders join the lower-cased name to the root, so only an exactly lower-case folder
        named sunny, cloudy, sunset, omnithings or omnihouse gets the official split)."""
        return Path(os.path.abspath(self.root)).name

    @property
    def rig(self):
        return self.config.rig

    @property
    def index(self) -> InverseDepthIndex:
        return self.config.index

    @property
    def num_cameras(self) -> int:
        return len(self.config.cameras)

    @property
    def is_official(self) -> bool:
        """Official data: a folder named like an official dataset (`OFFICIAL_SPLITS`) without what rigsim
        writes (a splits.yaml, a `rigsim:` section in config.yaml). Only official data gets the official split."""
        return self.name in OFFICIAL_SPLITS and not (self.root / SPLIT_FILE).is_file() and not self.config.rigsim

    def splits(self) -> dict[str, list[int]]:
        """The official split for official data (`is_official`); else our splits.yaml; else {'all': frames}.

        A folder named like an official dataset that rigsim wrote (`rigsim render --out runs/sunny`) keeps its
        own split, and a warning names the rule: the reference loaders would use the official frames there."""
        if self.is_official:
            return OFFICIAL_SPLITS[self.name]
        f = self.root / SPLIT_FILE
        if self.name in OFFICIAL_SPLITS and not self._split_warned:
            self._split_warned = True
            official = OFFICIAL_SPLITS[self.name]["test"]
            found = "a splits.yaml" if f.is_file() else "a 'rigsim:' section in config.yaml"
            log.warning(
                "%s: the folder is named %r like the official dataset, but it has %s (rigsim wrote it): using its "
                "own split, not the official test frames %d-%d (the official split applies only to official data, "
                "without splits.yaml or a rigsim: section; the reference loaders go by the folder name)",
                self.root,
                self.name,
                found,
                official[0],
                official[-1],
            )
        if f.is_file():
            return read_split_file(f)
        return {"all": self.config.frame_list()}

    def frames(self, selection: str | None = None) -> list[int]:
        """Frames of a split name ('train', 'test', ...), a range ('701-1000'), or None = the config's
        frame list (spec 2.3)."""
        if selection is None or selection == "config":
            return self.config.frame_list()
        splits = self.splits()
        if selection in splits:
            return list(splits[selection])
        if selection == "all":
            return sorted({f for v in splits.values() for f in v})
        try:
            return parse_frame_spec(selection)
        except ValueError:
            raise DatasetError(
                f"{self.root}: unknown split {selection!r}; known: {sorted(splits)} (or give a range such as 701-1000)"
            ) from None

    @property
    def config_path(self) -> Path:
        return self.root / "config.yaml"

    def image_path(self, cam_index: int, frame: int) -> Path:
        """Path of camera `cam_index` (0-based) for `frame` (1-based): img_fmt % (cam_index + 1, frame)."""
        return confined_path(
            self.root, self.config.img_fmt % (cam_index + 1, frame), self.config_path, "dataset.img_fmt"
        )

    def gt_path(self, frame: int, erp_width: int = ERP_PRESETS["legacy"].width) -> Path:
        return confined_path(
            self.root, self.config.gt_depth_fmt % (erp_width, frame), self.config_path, "dataset.gt_depth_fmt"
        )

    def mask_path(self, cam_index: int) -> Path:
        return confined_path(
            self.root,
            self.config.cameras[cam_index].invalid_mask,
            self.config_path,
            f"cameras[{cam_index}].invalid_mask",
        )

    def recorded_gt_grid(self) -> ErpGrid | None:
        """The GT grid recorded in config.yaml (`rigsim.gt_erp`), or None (official datasets)."""
        return self.config.gt_grid

    def gt_grid(self, gt_shape: tuple[int, int], same_shape: ErpGrid | None = None) -> tuple[ErpGrid, bool]:
        """(grid of this dataset's GT maps of shape (H_gt, W), assumed): the one rule of the suite
        (`rigsim.section.resolve_gt_grid`): recorded, else `same_shape` if it fits, else legacy for 160x640,
        else a full sphere (assumed=True)."""
        return resolve_gt_grid(self.recorded_gt_grid(), gt_shape, self.config_path, same_shape, error=DatasetError)

    def read_image(self, cam_index: int, frame: int, grey: bool = False) -> np.ndarray:
        img = read_png(self.image_path(cam_index, frame), grey=grey)
        h, w = self.config.cameras[cam_index].camera.image_size
        if img.shape[:2] != (h, w):
            raise DatasetError(
                f"{self.image_path(cam_index, frame)}: image is {img.shape[1]}x{img.shape[0]}, "
                f"config.yaml cameras[{cam_index}].image_size says {w}x{h}"
            )
        return img

    def read_images(self, frame: int, grey: bool = False) -> list[np.ndarray]:
        return [self.read_image(i, frame, grey) for i in range(self.num_cameras)]

    def invalid_mask(self, cam_index: int) -> np.ndarray:
        """(H, W) bool, True = invalid. Read from mask%d.png if present (any non-zero = invalid, as the
        loaders), else computed from the calibration (spec 3.6)."""
        p = self.mask_path(cam_index)
        cam = self.config.cameras[cam_index].camera
        if p.is_file():
            m = read_png(p)
            if m.ndim != 2 or m.shape != cam.image_size:
                raise DatasetError(
                    f"{p}: mask must be a single-channel {cam.width}x{cam.height} image, found shape {m.shape}"
                )
            return m != 0
        return cam.invalid_mask()

    def has_gt(self, frame: int, erp_width: int = ERP_PRESETS["legacy"].width) -> bool:
        return self.gt_path(frame, erp_width).is_file()

    def check_gt(self, frames: list[int], erp_width: int | None = None) -> None:
        """Refuse, before any work, frames whose GT file is missing (`omnids eval` scores every frame it
        predicts). erp_width: the GT folder's width; default the recorded GT grid's, else the legacy 640."""
        if erp_width is None:
            recorded = self.recorded_gt_grid()
            erp_width = recorded.width if recorded is not None else ERP_PRESETS["legacy"].width
        missing = [f for f in frames if not self.has_gt(f, erp_width)]
        if missing:
            shown = _ranges(missing)
            listed = ",".join(shown[:5]) + (",..." if len(shown) > 5 else "")
            raise DatasetError(
                f"{self.gt_path(missing[0], erp_width)}: ground truth missing for {len(missing)} of {len(frames)} "
                f"frame(s) ({listed}); give --frames that have GT, or use `omnids predict` (it needs none)"
            )

    def read_gt_invdepth(self, frame: int, erp_width: int = ERP_PRESETS["legacy"].width) -> np.ndarray:
        """Raw GT inverse depth (1/m), float32 (H_gt, W); uncropped."""
        p = self.gt_path(frame, erp_width)
        if not p.is_file():
            raise DatasetError(f"{p}: ground truth for frame {frame} is missing")
        gt = read_invdepth_tiff(p, expected_shape=(None, erp_width))
        if gt.shape[1] != erp_width:
            raise DatasetError(f"{p}: GT is {gt.shape[1]} columns wide, expected {erp_width} (the folder name)")
        return gt

    def gt_index(
        self, frame: int, erp_height: int = ERP_PRESETS["legacy"].height, erp_width: int = ERP_PRESETS["legacy"].width
    ) -> tuple[np.ndarray, np.ndarray]:
        """GT inverse index map and validity on the central `erp_height` rows, exactly spec 6.3."""
        gt = self.read_gt_invdepth(frame, erp_width)
        if gt.shape[0] < erp_height:
            raise DatasetError(f"{self.gt_path(frame, erp_width)}: GT has {gt.shape[0]} rows, fewer than {erp_height}")
        return gt_index_and_valid(gt, self.index, erp_height=erp_height)


class DatasetWriter:
    """Writes an OmniMVS-layout folder file by file, each atomically (temporary name, then rename)."""

    def __init__(self, root: str | os.PathLike, config: RigConfig) -> None:
        self.root = Path(root)
        self.config = config

    def write_config(self) -> None:
        write_config(self.config, self.root / "config.yaml")

    def mask_paths(self) -> list[Path]:
        """Every camera's mask file, each checked to stay inside the folder (before anything is written)."""
        return [
            confined_path(self.root, e.invalid_mask, self.root / "config.yaml", f"cameras[{i}].invalid_mask")
            for i, e in enumerate(self.config.cameras)
        ]

    def write_masks(self) -> list[Path]:
        paths = self.mask_paths()
        for e, p in zip(self.config.cameras, paths):
            write_png(p, mask_png_array(e.camera.invalid_mask()))
        return paths

    def write_splits(self, splits: dict[str, list[int]]) -> None:
        write_split_file(self.root, splits)

    def image_path(self, cam_index: int, frame: int) -> Path:
        return confined_path(
            self.root, self.config.img_fmt % (cam_index + 1, frame), self.root / "config.yaml", "dataset.img_fmt"
        )

    def gt_path(self, frame: int, erp_width: int) -> Path:
        return confined_path(
            self.root, self.config.gt_depth_fmt % (erp_width, frame), self.root / "config.yaml", "dataset.gt_depth_fmt"
        )

    def write_image(self, cam_index: int, frame: int, image: np.ndarray) -> Path:
        cam = self.config.cameras[cam_index].camera
        if image.shape[:2] != cam.image_size:
            raise ValueError(f"camera {cam_index + 1}: image shape {image.shape[:2]} != image_size {cam.image_size}")
        p = self.image_path(cam_index, frame)
        write_png(p, image)
        return p

    def write_gt(self, frame: int, invdepth: np.ndarray) -> Path:
        p = self.gt_path(frame, invdepth.shape[1])
        write_invdepth_tiff(p, invdepth)
        return p


class DatasetLock:
    """An exclusive `fcntl.flock` on the dataset folder itself: one `rigsim render` per folder at a time.

    The kernel releases the lock when the holder's process ends, however it ends (kill -9 included), so
    there is no stale lock to clean up, and no file is created: taking the lock is atomic.
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self._fd: int | None = None

    def __enter__(self) -> DatasetLock:
        try:
            fd = os.open(self.out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError as exc:
            raise DatasetError(f"{self.out}: cannot open the output folder: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise DatasetError(
                    f"{self.out}: another `rigsim render` is writing this dataset; wait for it to "
                    "finish (the lock goes with its process)"
                ) from None
            raise DatasetError(f"{self.out}: cannot lock the output folder: {exc.strerror}") from None
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def dataset_summary(ds: OmniMVSDataset) -> dict[str, Any]:
    return {
        "root": str(ds.root),
        "name": ds.name,
        "cameras": ds.num_cameras,
        "min_depth_m": ds.config.min_depth_m,
        "splits": {k: len(v) for k, v in ds.splits().items()},
    }


# --------------------------------------------------------------------------------------------------
# Outputs never land in a dataset
# --------------------------------------------------------------------------------------------------
DATASET_CONFIG_MAX_BYTES = 1024 * 1024  # a dataset's config.yaml is a few kB; a larger one is not probed


class InsideDatasetError(DatasetError):
    """An output path that lies in (or is) a folder holding a dataset: writing there could overwrite its
    images, ground truth or masks."""


def dataset_kind(folder: str | os.PathLike) -> str | None:
    """What kind of dataset `folder` holds, or None: 'a rigsim dataset' (its config.yaml has a `rigsim:`
    section), 'an OmniMVS dataset' (config.yaml with the layout's `config:`, `dataset:` and `cameras:`), or
    'a dataset (unreadable config.yaml)' when config.yaml cannot be read but the layout's folders (cam1/,
    omnidepth_gt_*/) are there. A config.yaml of anything else (a training run's resolved config) is not one."""
    folder = Path(folder)
    cfg = folder / "config.yaml"
    if not cfg.is_file():
        return None
    try:
        doc = load_yaml_file(cfg, DatasetError, max_bytes=DATASET_CONFIG_MAX_BYTES)
    except DatasetError:
        doc = None
    if isinstance(doc, dict):
        if "rigsim" in doc:
            return "a rigsim dataset"
        if {"config", "dataset", "cameras"} <= set(doc):
            return "an OmniMVS dataset"
        return None
    with contextlib.suppress(OSError):
        if (folder / "cam1").is_dir() or any(p.is_dir() for p in folder.glob("omnidepth_gt_*")):
            return "a dataset (unreadable config.yaml)"
    return None


def refuse_inside_dataset(
    out: str | os.PathLike, allow: str | os.PathLike | None = None, option: str = "--out"
) -> None:
    """Refuse an output path `out` (a file or a folder, existing or not) that is, or lies inside, a folder
    holding a dataset (`dataset_kind`): raises `InsideDatasetError` naming the dataset found. Symlinks are
    followed, so a link into a dataset is inside it. `allow` exempts that one folder (not its parents):
    `rigsim render` writes into its own dataset folder by design, and refuses only a parent holding another."""
    target = Path(out).expanduser().resolve()
    allowed = Path(allow).expanduser().resolve() if allow is not None else None
    for folder in (target, *target.parents):
        if folder == allowed or not folder.is_dir():
            continue
        kind = dataset_kind(folder)
        if kind is None:
            continue
        where = "is the folder of" if folder == target else "lies inside"
        raise InsideDatasetError(
            f"{option} {out}: {where} {kind} at {folder} (it holds config.yaml); writing there could overwrite "
            "its images, ground truth or masks: give a folder outside every dataset"
        )
