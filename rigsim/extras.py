"""The one reader and writer of a dataset's extra ground truth (the files beside the OmniMVS layout).

Every package goes through this module for the extras: `rigsim render` encodes them here, the analytic
box datasets of `benchmark.synthetic` write them here, the benchmark's region sets and the network's data
read them here. Plain numpy / OpenEXR / OpenCV I/O: no Mitsuba, no scenes package. The layout is
documented in docs/dataset-format.md; every path is relative to the dataset root and frame numbers are
5-digit, like the GT TIFFs:

    rigsim_gt/instance_erp/%05d.png     uint16   object instance id, 0 = sky / miss
    rigsim_gt/semantic_erp/%05d.png     uint16   semantic class code (scenes.SEMANTIC_CLASSES), 0 = none
    rigsim_gt/normal_erp/%05d.exr       float32  R, G, B = unit normal (rig frame) facing the origin; 0 = miss
    rigsim_gt/visibility_erp/%05d.png   uint8 (uint16 beyond 8 cameras) bit k: camera k+1 sees the point
    rigsim_gt/backface_erp/%05d.png     same     bit k: camera k+1 sees the back of the surface
    rigsim_gt/thin_erp/%05d.png         uint8    255 = thin structure
    rigsim_gt/range_cam%d/%05d.exr      float32  Y = range (m) along the pixel-centre ray, 0 = miss
    rigsim_gt/instance_cam%d/%05d.png   uint16   instance id per fisheye pixel
    rigsim_gt/frames/%05d.json          per-frame record (provenance and SHA-256 of every file)
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from omnicore.files import atomic_write_bytes, sha256_file

from .dataset import DatasetError, encode_png, read_png

GT_ROOT = "rigsim_gt"
ERP_EXTRAS = ("instance_erp", "semantic_erp", "normal_erp", "visibility_erp", "backface_erp", "thin_erp")
CAMERA_EXTRAS = ("range_cam%d", "instance_cam%d")
RECORDS = "frames"
EXTENSIONS = {"normal_erp": "exr", "range_cam%d": "exr"}
FRAME_FORMAT = "rigsim-frame/1"
EXTRA_DTYPES = {
    "instance_erp": ("uint16",),
    "semantic_erp": ("uint16",),
    "normal_erp": ("float32",),
    "visibility_erp": ("uint8", "uint16"),
    "backface_erp": ("uint8", "uint16"),
    "thin_erp": ("uint8",),
    "range_cam%d": ("float32",),
    "instance_cam%d": ("uint16",),
}
"""The dtypes each kind is stored with (the bitmasks are uint16 beyond 8 cameras)."""


def extra_relpath(kind: str, frame: int, cam_index: int | None = None) -> str:
    """Relative path of one extra GT file. kind: a name of ERP_EXTRAS or CAMERA_EXTRAS; cam_index 0-based."""
    if kind in CAMERA_EXTRAS:
        if cam_index is None:
            raise ValueError(f"{kind}: a camera index is needed")
        folder = kind % (cam_index + 1)
    elif kind in ERP_EXTRAS:
        folder = kind
    else:
        raise ValueError(f"unknown extra ground truth {kind!r}; expected one of {ERP_EXTRAS + CAMERA_EXTRAS}")
    return f"{GT_ROOT}/{folder}/{frame:05d}.{EXTENSIONS.get(kind, 'png')}"


def extra_path(root: str | os.PathLike, kind: str, frame: int, cam_index: int | None = None) -> Path:
    """Absolute-or-relative path of one extra GT file under the dataset `root` (see `extra_relpath`)."""
    return Path(root) / extra_relpath(kind, frame, cam_index)


def extra_folder(root: str | os.PathLike, kind: str, cam_index: int | None = None) -> Path:
    """The folder holding every frame of one kind of extra, e.g. ROOT/rigsim_gt/visibility_erp."""
    return extra_path(root, kind, 0, cam_index).parent


def has_extra(root: str | os.PathLike, kind: str, cam_index: int | None = None) -> bool:
    """Whether the dataset has this kind of extra at all (its folder exists)."""
    return extra_folder(root, kind, cam_index).is_dir()


def record_relpath(frame: int) -> str:
    return f"{GT_ROOT}/{RECORDS}/{frame:05d}.json"


def extras_folders(num_cameras: int) -> list[str]:
    """The folder names listed in config.yaml's rigsim.extras."""
    return list(ERP_EXTRAS) + [k % (i + 1) for k in CAMERA_EXTRAS for i in range(num_cameras)] + [RECORDS]


# -- EXR ---------------------------------------------------------------------------------------------
def encode_exr(image: np.ndarray) -> bytes:
    """float32 (H, W) -> single channel 'Y', or (H, W, 3) -> channels R, G, B; ZIP compressed, bytes.

    The bytes depend only on the pixels (OpenEXR writes no time stamp), so identical data gives
    identical files.
    """
    import OpenEXR

    img = np.ascontiguousarray(image, dtype=np.float32)
    if img.ndim == 2:
        channels = {"Y": img}
    elif img.ndim == 3 and img.shape[2] == 3:
        channels = {"RGB": img}
    else:
        raise ValueError(f"EXR image must be (H, W) or (H, W, 3), got {img.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    buf = io.BytesIO()
    OpenEXR.File(header, channels).write(buf)
    return buf.getvalue()


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """float32 (H, W) for a 'Y' file, (H, W, 3) for an R, G, B file."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing EXR file")
    try:
        with OpenEXR.File(str(path)) as f:
            ch = f.channels()
            if "Y" in ch:
                return np.asarray(ch["Y"].pixels, dtype=np.float32)
            if "RGB" in ch:
                return np.asarray(ch["RGB"].pixels, dtype=np.float32)
            raise DatasetError(f"{path}: expected channel 'Y' or 'R', 'G', 'B', found {sorted(ch)}")
    except (OSError, RuntimeError) as exc:
        raise DatasetError(f"{path}: cannot read EXR: {exc}") from None


# -- writing and reading a frame's extras ------------------------------------------------------------
def encode_extra(kind: str, image: np.ndarray) -> bytes:
    """The file bytes of one extra map: EXR for the float kinds, PNG otherwise (dtype checked)."""
    img = np.asarray(image)
    allowed = EXTRA_DTYPES.get(kind)
    if allowed is None:
        raise ValueError(f"unknown extra ground truth {kind!r}; expected one of {ERP_EXTRAS + CAMERA_EXTRAS}")
    if img.dtype.name not in allowed:
        raise ValueError(f"{kind}: expected a {' or '.join(allowed)} map, got {img.dtype}")  # a caller's bug
    if EXTENSIONS.get(kind) == "exr":
        return encode_exr(img)
    return encode_png(img)


def write_extra(
    root: str | os.PathLike, kind: str, frame: int, image: np.ndarray, cam_index: int | None = None
) -> Path:
    """Write one extra map of a frame atomically; returns its path."""
    path = extra_path(root, kind, frame, cam_index)
    atomic_write_bytes(path, encode_extra(kind, image))
    return path


def read_extra(
    root: str | os.PathLike, kind: str, frame: int, cam_index: int | None = None, shape: tuple[int, int] | None = None
) -> np.ndarray:
    """One extra GT map of a dataset (see the module docstring for dtypes).

    `shape`: the (h, w) the map must have (the GT grid for the ERP kinds); a single-channel map of another
    shape is refused with the file named.
    """
    path = extra_path(root, kind, frame, cam_index)
    if path.suffix == ".exr":
        data = read_exr(path)
    else:
        data = read_png(path)
    channels_ok = data.ndim == (3 if kind == "normal_erp" else 2)
    if shape is not None and (data.shape[:2] != tuple(shape) or not channels_ok):
        what = "an RGB" if kind == "normal_erp" else "a single-channel"
        raise DatasetError(
            f"{path}: expected {what} {shape[1]}x{shape[0]} map on the GT grid, found shape {data.shape}"
        )
    return data


def bit_planes(bitmask: np.ndarray, num_cameras: int) -> np.ndarray:
    """(h, w) bitmask -> (num_cameras, h, w) bool: plane k is bit k (camera k+1)."""
    m = np.asarray(bitmask).astype(np.uint32)
    return np.stack([((m >> k) & 1).astype(bool) for k in range(num_cameras)])


def read_frame_record(root: str | os.PathLike, frame: int) -> dict[str, Any]:
    path = Path(root) / record_relpath(frame)
    try:
        rec = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: no record for frame {frame} (not rendered, or interrupted)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable frame record: {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != FRAME_FORMAT:
        raise DatasetError(
            f"{path}: field 'format': expected {FRAME_FORMAT!r}, got {rec.get('format') if isinstance(rec, dict) else rec!r}"
        )
    return rec


def verify_frame(root: str | os.PathLike, frame: int, settings_sha256: str | None = None) -> tuple[bool, str]:
    """(True, 'ok') when frame's record exists, matches `settings_sha256` (if given) and every file it lists
    is present with its recorded SHA-256; else (False, why)."""
    try:
        rec = read_frame_record(root, frame)
    except DatasetError as exc:
        return False, str(exc)
    if settings_sha256 is not None and rec.get("settings_sha256") != settings_sha256:
        return False, f"frame {frame} was rendered with other settings"
    files = rec.get("files")
    if not isinstance(files, dict) or not files:
        return False, f"frame {frame}: record lists no files"
    for rel, digest in files.items():
        actual = sha256_file(Path(root) / rel)
        if actual is None:
            return False, f"frame {frame}: {rel} is missing"
        if actual != digest:
            return False, f"frame {frame}: {rel} does not match its recorded SHA-256"
    return True, "ok"


__all__ = [
    "GT_ROOT",
    "ERP_EXTRAS",
    "CAMERA_EXTRAS",
    "RECORDS",
    "FRAME_FORMAT",
    "EXTRA_DTYPES",
    "extra_relpath",
    "extra_path",
    "extra_folder",
    "has_extra",
    "record_relpath",
    "extras_folders",
    "encode_exr",
    "read_exr",
    "encode_extra",
    "write_extra",
    "read_extra",
    "bit_planes",
    "read_frame_record",
    "verify_frame",
]
