"""Predictions: the folder format, in-memory predictions, and the policies for what does not fit.

Folder format (one file per frame, frame numbers as in the dataset):

* `%05d.tiff`: the OmniMVS two-page TIFF of the GT (uint8 thumbnail, float32 inverse depth in 1/m), read
  with `rigsim.dataset.read_invdepth_tiff`. Always inverse depth.
* `%05d.npy`: a 2-D float array, inverse depth in 1/m (`kind='invdepth'`) or the continuous inverse index
  (`kind='index'`, spec 6.2); the caller says which.

Both for one frame is an error (which one would be scored?). Everything is converted to the float32
inverse index of the dataset (`InverseDepthIndex.invdepth_to_index`, float32 as the GT, spec 6.3), the
quantity the reference scores.

Policies (docs/benchmark.md "Predictions"):

* missing frame: `error` (default for folders: a benchmark over fewer frames than asked is not the same
  benchmark), `skip` (left out of every mean, listed in the results) or `empty` (scored as a prediction
  with no finite pixel: 0 coverage, maximal error in the strict variant, no legacy numbers for that frame);
* NaN or +-inf pixels: never scored, counted as not covered (NaN is exactly the reference; the reference
  would let inf into MAE and RMS, making them inf, see docs/benchmark.md); finite values too large for a
  float32 index are clamped (`HUGE_INDEX_FACTOR`) and scored;
* a `%05d.png` without a `.tiff` / `.npy` of its frame is refused (a colour picture is not a prediction), and so
  is a frame file in another spelling or format (`%05d.tif`, `.TIFF`, `.NPY`, `.npz`, `.exr`, `.pfm`, ...),
  by name, instead of being silently left out;
* file headers are checked before any pixel is read: a `.npy` or TIFF declaring another shape than the
  evaluation grid (with resize 'error'), more than `rigsim.dataset.MAX_MAP_PIXELS` pixels, or a non-float
  dtype is refused, so a few-byte file cannot ask for gigabytes;
* another size than the evaluation grid: `error` (default, as the reference, spec 5.3), or `nearest` /
  `bilinear` resampling on the sphere, assuming the prediction is an ERP over the same latitude range
  as the evaluation grid unless its grid is given.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from omnicore.errors import UserError, show
from rigsim.dataset import MAX_MAP_PIXELS, DatasetError, MapShapeError, check_map_shape, read_invdepth_tiff
from rigsim.erp import ErpGrid, resample
from rigsim.invdepth import InverseDepthIndex

PredKind = Literal["invdepth", "index"]
MissingPolicy = Literal["error", "skip", "empty"]
ResizePolicy = Literal["error", "nearest", "bilinear"]
PRED_KINDS: tuple[str, ...] = ("invdepth", "index")
MISSING_POLICIES: tuple[str, ...] = ("error", "skip", "empty")
RESIZE_POLICIES: tuple[str, ...] = ("error", "nearest", "bilinear")

_NAME = re.compile(r"^(\d{5,})\.(tiff|npy)$")
_PICTURE = re.compile(r"^(\d{5,})\.png$")
_OTHER_FORMAT = re.compile(r"^(\d{5,})\.(tiff?|npy|npz|exr|pfm|hdr|flo|dpt|pt|pth|mat|h5|hdf5|txt|csv|bin|raw)$", re.I)
"""A frame file that is not `%05d.tiff` / `%05d.npy` exactly: refused by name rather than silently ignored."""

HUGE_INDEX_FACTOR = 1e6
"""Finite predictions whose inverse index exceeds this many times N in magnitude (e.g. an inverse depth of 3e38
1/m, whose float32 index would overflow to infinity) are clamped to +-HUGE_INDEX_FACTOR * N: they stay
scored, with an enormous error, instead of turning into 'not covered'; the results warn with the count."""


class PredictionError(UserError, ValueError):
    """A prediction file or array that cannot be scored; the message names the file or frame."""


@dataclass(frozen=True)
class RawPrediction:
    """One frame's prediction as read: the array, its kind, and where it came from (for messages)."""

    array: np.ndarray
    kind: PredKind
    origin: str


class PredictionSource:
    """Predictions from a folder (`%05d.tiff` / `%05d.npy`) or from memory ({frame: array})."""

    def __init__(
        self, arrays: Mapping[int, np.ndarray] | None = None, folder: Path | None = None, kind: PredKind = "invdepth"
    ) -> None:
        if kind not in PRED_KINDS:
            raise ValueError(f"prediction kind must be one of {PRED_KINDS}, got {kind!r}")
        self.kind = kind
        self.folder = folder
        self._arrays = arrays
        self._files: dict[int, Path] = {}
        if folder is not None:
            if not folder.is_dir():
                raise PredictionError(f"{folder}: predictions folder does not exist")
            for p in sorted(folder.iterdir()):
                m = _NAME.match(p.name)
                if not m:
                    if _OTHER_FORMAT.match(p.name):
                        raise PredictionError(_other_format_message(p))
                    continue
                frame = int(m.group(1))
                if frame in self._files:
                    raise PredictionError(
                        f"{folder}: frame {frame} has both {self._files[frame].name} and {p.name}; keep one"
                    )
                self._files[frame] = p
            pictures = [
                p
                for p in sorted(folder.iterdir())
                if _PICTURE.match(p.name) and int(_PICTURE.match(p.name).group(1)) not in self._files
            ]
            if pictures:
                raise PredictionError(
                    f"{pictures[0]}: a PNG without a %05d.tiff or %05d.npy of the same frame "
                    f"({len(pictures)} such file(s)); PNGs are colour pictures, omnibench scores "
                    "the inverse depth (.tiff) or .npy arrays"
                )

    @classmethod
    def open(
        cls, predictions: Mapping[int, np.ndarray] | str | os.PathLike, kind: PredKind = "invdepth"
    ) -> PredictionSource:
        if isinstance(predictions, Mapping):
            return cls(arrays=predictions, kind=kind)
        return cls(folder=Path(predictions), kind=kind)

    @property
    def description(self) -> str:
        return str(self.folder) if self.folder is not None else "memory"

    def frames(self) -> list[int]:
        """Frame numbers available, sorted."""
        if self._arrays is not None:
            return sorted(int(f) for f in self._arrays)
        return sorted(self._files)

    def has(self, frame: int) -> bool:
        return frame in (self._arrays if self._arrays is not None else self._files)

    def load(self, frame: int, expected_shape: tuple[int, int] | None = None) -> RawPrediction | None:
        """The frame's prediction, or None when there is none.

        A file's declared shape is checked before its data is read: at most `MAX_MAP_PIXELS`, and exactly
        `expected_shape` (rows, columns) when given (the evaluation grid, when predictions are not resized)."""
        if self._arrays is not None:
            if frame not in self._arrays:
                return None
            # np.asarray also takes CPU torch tensors (through __array__).
            return RawPrediction(np.asarray(self._arrays[frame]), self.kind, f"predictions[{frame}]")
        p = self._files.get(frame)
        if p is None:
            return None
        try:
            if p.suffix == ".tiff":
                return RawPrediction(read_invdepth_tiff(p, expected_shape=expected_shape), "invdepth", str(p))
            return RawPrediction(read_prediction_npy(p, expected_shape), self.kind, str(p))
        except MapShapeError as exc:  # the message of fit_to_grid, before the data is read
            (ph, pw), (h, w) = exc.declared, exc.expected
            raise PredictionError(
                f"{p}: prediction is {ph}x{pw}, the evaluation grid is {h}x{w}; resample it or pass "
                "--resize nearest|bilinear"
            ) from None
        except DatasetError as exc:
            raise PredictionError(str(exc)) from None


def _other_format_message(p: Path) -> str:
    frame = _OTHER_FORMAT.match(p.name).group(1)
    ext = p.suffix.lower()
    if ext in (".tif", ".tiff", ".npy"):
        right = f"{frame}.{'npy' if ext == '.npy' else 'tiff'}"
        return f"{p}: prediction files are named %05d.tiff or %05d.npy exactly; rename it to {right}"
    return (
        f"{p}: omnibench does not read {ext} predictions; write %05d.npy (a 2-D float array) or the two-page "
        "%05d.tiff of rigsim.dataset.write_invdepth_tiff"
    )


def read_prediction_npy(path: Path, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """A `.npy` prediction: the header (shape, dtype) is checked before the data is read (see `load`)."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise PredictionError(f"{path}: .npy format version {version} is not read; save it with numpy.save")
            if dtype.hasobject:
                raise PredictionError(f"{path}: cannot read .npy: it holds Python objects (pickles are never loaded)")
            if not np.issubdtype(dtype, np.floating):
                raise PredictionError(
                    f"{path}: expected a floating-point array, the header declares {show(str(dtype))}"
                )
            try:
                check_map_shape(shape, str(path), expected_shape, MAX_MAP_PIXELS)
            except MapShapeError:
                raise
            except DatasetError as exc:
                raise PredictionError(str(exc)) from None
            count = int(np.prod(shape, dtype=np.int64))
            arr = np.empty(count, dtype=dtype)
            got = f.readinto(arr.view(np.uint8)) if count else 0
            extra = f.read(1)
    except (PredictionError, MapShapeError):
        raise
    except OSError as exc:
        raise PredictionError(f"{path}: cannot read .npy: {exc.strerror or exc}") from None
    except ValueError as exc:  # numpy's header parser: not a .npy file, a malformed header
        raise PredictionError(f"{path}: cannot read .npy: {show(str(exc), 200)}") from None
    if got != arr.nbytes or extra:
        found = f"found {got}" if got != arr.nbytes else "the file is longer"
        raise PredictionError(
            f"{path}: truncated or damaged .npy: the header declares {arr.nbytes} data bytes, {found}"
        )
    return arr.reshape(shape, order="F" if fortran else "C")


def to_inverse_index(pred: RawPrediction, index: InverseDepthIndex) -> np.ndarray:
    """A prediction -> float32 (h, w) continuous inverse index of the dataset's index scale.

    Inverse depth is converted with `index.invdepth_to_index` in float32 (as the GT, spec 6.3); an index is
    cast to float32 (the networks' output dtype, which the reference scores).
    """
    arr = pred.array
    if arr.ndim == 3 and arr.shape[0] == 1:
        arr = arr[0]  # (1, h, w) as a network writes it
    if arr.ndim != 2:
        raise PredictionError(f"{pred.origin}: expected a 2-D (h, w) map, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise PredictionError(f"{pred.origin}: expected floating-point {pred.kind}, got dtype {arr.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):
        arr32 = arr.astype(np.float32, copy=False)
        out = np.asarray(index.invdepth_to_index(arr32), dtype=np.float32) if pred.kind == "invdepth" else arr32
    finite = np.isfinite(arr)
    limit = np.float32(HUGE_INDEX_FACTOR * index.num_invdepth)
    huge = finite & ~(np.abs(out) <= limit)  # also catches overflow to +-inf and NaN from inf - inf
    if huge.any():
        out = out.copy() if out is arr else out
        out[huge] = np.where(np.isnan(out[huge]), limit, np.clip(np.nan_to_num(out[huge]), -limit, limit))
    return out


def huge_count(pred: RawPrediction, pred_index: np.ndarray, num_invdepth: int) -> int:
    """How many finite prediction pixels were clamped by `to_inverse_index` (|index| at the limit)."""
    limit = np.float32(HUGE_INDEX_FACTOR * num_invdepth)
    arr = pred.array[0] if pred.array.ndim == 3 and pred.array.shape[0] == 1 else pred.array
    if arr.shape != pred_index.shape:
        return 0
    with np.errstate(invalid="ignore"):
        return int(np.count_nonzero(np.isfinite(arr) & (np.abs(pred_index) >= limit)))


def fit_to_grid(
    pred_index: np.ndarray,
    grid: ErpGrid,
    policy: ResizePolicy = "error",
    origin: str = "prediction",
    pred_grid: ErpGrid | None = None,
) -> tuple[np.ndarray, bool]:
    """Bring a (h', w') index map onto the evaluation grid; returns (h, w) float32 map and whether it was resampled.

    policy 'error' raises on any size mismatch. 'nearest' / 'bilinear' resample on the sphere: every
    evaluation pixel's direction is looked up in the prediction's grid (`pred_grid`, default: the
    prediction's size over the evaluation grid's latitude range), columns wrapping around. Bilinear output
    is not covered (NaN) wherever a non-finite prediction pixel contributes, and so is any pixel outside
    the prediction's latitude range.
    """
    h, w = grid.shape
    if pred_index.shape == (h, w):
        return pred_index, False
    if policy == "error":
        raise PredictionError(
            f"{origin}: prediction is {pred_index.shape[0]}x{pred_index.shape[1]}, the evaluation "
            f"grid is {h}x{w}; resample it or pass --resize nearest|bilinear"
        )
    if policy not in RESIZE_POLICIES:
        raise ValueError(f"resize policy must be one of {RESIZE_POLICIES}, got {policy!r}")
    ph, pw = pred_index.shape
    src_grid = pred_grid or ErpGrid(ph, pw, grid.phi_max_deg)
    if src_grid.shape != (ph, pw):
        raise PredictionError(
            f"{origin}: prediction is {ph}x{pw}, its stated grid is {src_grid.height}x{src_grid.width}"
        )
    return resample(pred_index, src_grid, grid, policy), True


@dataclass(frozen=True)
class PredictionDiagnostics:
    """What was wrong with a frame's prediction, in pixel counts on the evaluation grid."""

    nan: int = 0
    posinf: int = 0
    neginf: int = 0
    below_zero: int = 0  # index < -0.001: farther than infinity (negative inverse depth; 0 itself is index -EPS/step)
    above_n: int = 0  # index > N: closer than the dataset's nearest valid depth
    huge: int = 0  # finite values clamped to +-HUGE_INDEX_FACTOR * N (see to_inverse_index)
    resized: bool = False
    missing: bool = False

    @classmethod
    def of(cls, pred_index: np.ndarray, num_invdepth: int, resized: bool, huge: int = 0) -> PredictionDiagnostics:
        with np.errstate(invalid="ignore"):
            return cls(
                nan=int(np.isnan(pred_index).sum()),
                posinf=int(np.isposinf(pred_index).sum()),
                neginf=int(np.isneginf(pred_index).sum()),
                below_zero=int((np.isfinite(pred_index) & (pred_index < -1e-3)).sum()),
                above_n=int((np.isfinite(pred_index) & (pred_index > num_invdepth)).sum()),
                huge=huge,
                resized=resized,
            )

    def to_dict(self) -> dict:
        return {
            "nan": self.nan,
            "posinf": self.posinf,
            "neginf": self.neginf,
            "below_zero": self.below_zero,
            "above_n": self.above_n,
            "huge": self.huge,
            "resized": self.resized,
            "missing": self.missing,
        }
