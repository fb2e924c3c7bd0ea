"""The blind prior: the depth a method could give without looking at a single camera image.

At every ERP pixel of the prediction grid the prior is the median GT inverse index over the training frames
(the `train` split of each training dataset): the GT is read by the one dataset reader and put on the
prediction grid by the one GT path of the training data (`omnids.data.OmniFrames.gt_on_grid`: the
reference's central-row crop where the widths agree, else `rigsim.erp.resample`, then the spec 6.3
cleaning), invalid GT pixels are left out, and a pixel where no training frame has valid GT gets the median
of all valid GT values. The same map is then the prediction for every frame of every dataset: a method that
does not beat it has not learnt to read its images (docs/benchmark.md "Honest baselines").

The prior never opens a camera image, of the training datasets or of the predicted one, and never reads the
predicted dataset's GT. It is deterministic (a median does not depend on the order of the frames) and cached:
`<cache>/omnids-prior/<key>.npz`, where the key is the SHA-256 of the training datasets' config.yaml and GT
file hashes, the split, the prediction grid and the index scale. A cache file is used only when its own
record names that key and the SHA-256 of the map it holds matches; anything else is rebuilt and rewritten
(atomically).

Memory: building holds every training frame's map at once: 410 KB per frame on the 160x640 reference grid
(1000 frames: 0.4 GB).
"""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes, sha256_bytes, sha256_file, sha256_json
from rigsim import DatasetError, ErpGrid, InverseDepthIndex, OmniMVSDataset
from rigsim.erp import ERP_PRESETS

log = logging.getLogger("omnids.prior")

PRIOR_FORMAT = "omnids-prior/1"
"""Version of the prior's definition and cache file; a change of either makes new keys."""
CACHE_FOLDER = "omnids-prior"
METHOD_DESCRIPTION = (
    "blind prior: the per-pixel median GT inverse index of the training frames (their train split); the same "
    "map for every frame, computed without reading a camera image"
)


class PriorError(UserError, ValueError):
    """Training data the prior cannot be built from (no such split, no valid GT, mixed index scales)."""


@dataclass(frozen=True)
class PriorSource:
    """One training dataset as the prior used it: its folder, split, frames and the SHA-256 of its config.yaml
    and of every GT file read (the cache key is made of these)."""

    root: str
    split: str
    frames: tuple[int, ...]
    config_sha256: str
    gt_sha256: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "root": self.root,
            "split": self.split,
            "frames": list(self.frames),
            "config_sha256": self.config_sha256,
            "gt_sha256": list(self.gt_sha256),
        }


@dataclass(frozen=True)
class BlindPrior:
    """The prior map: `inv_index` (h, w) float32, the inverse index of `index` (the training datasets' scale)
    on `erp`; `fill_inv_index`: the median of all valid GT values, given to the `filled_px` pixels without
    any valid training GT; `key`: the cache key; `cache_file` / `from_cache`: where it is kept."""

    inv_index: np.ndarray
    erp: ErpGrid
    index: InverseDepthIndex
    sources: tuple[PriorSource, ...]
    key: str
    fill_inv_index: float
    filled_px: int
    valid_px: int
    cache_file: str | None = None
    from_cache: bool = False
    seconds: float = field(default=0.0, compare=False)

    @property
    def sha256(self) -> str:
        """SHA-256 of the map's float32 bytes (recorded in the cache file and in every prediction record)."""
        return sha256_bytes(np.ascontiguousarray(self.inv_index, np.float32).tobytes())

    def inv_index_for(self, target: InverseDepthIndex) -> np.ndarray:
        """The map as inverse index of `target` (another dataset's index scale: through inverse depth, 1/m)."""
        if target == self.index:
            return self.inv_index
        invdepth_per_m = self.index.index_to_invdepth(self.inv_index.astype(np.float64))
        return target.invdepth_to_index(invdepth_per_m).astype(np.float32)

    def record(self) -> dict[str, Any]:
        """What prediction.json says about the method."""
        return {
            "method": "prior",
            "description": METHOD_DESCRIPTION,
            "reads_images": False,
            "prior": {
                "format": PRIOR_FORMAT,
                "key": self.key,
                "sha256": self.sha256,
                "train": [s.to_dict() for s in self.sources],
                "train_frames": sum(len(s.frames) for s in self.sources),
                "grid": {"height": self.erp.height, "width": self.erp.width, "phi_max_deg": self.erp.phi_max_deg},
                "index": {"min_depth_m": self.index.min_depth_m, "num_invdepth": self.index.num_invdepth},
                "fill_inv_index": self.fill_inv_index,
                "filled_px": self.filled_px,
                "cache_file": self.cache_file,
                "from_cache": self.from_cache,
            },
        }


def default_cache_dir() -> Path:
    """The benchmark's cache folder (`$OMNIBENCH_CACHE`, else ~/.cache/omnibench), subfolder omnids-prior."""
    from benchmark.regions import default_cache_dir as benchmark_cache

    return benchmark_cache() / CACHE_FOLDER


def _gt_width(frames_ds, frame: int) -> int:
    """The ERP width of the frame's GT folder: the recorded GT grid's, else the prediction grid's, else 640."""
    ds = frames_ds.ds
    recorded = ds.recorded_gt_grid()
    candidates = (recorded.width if recorded is not None else None, frames_ds.erp.width, ERP_PRESETS["legacy"].width)
    for width in dict.fromkeys(w for w in candidates if w is not None):
        if ds.has_gt(frame, width):
            return width
    raise PriorError(
        f"{ds.gt_path(frame, candidates[1])}: no ground truth for training frame {frame} (the prior reads the GT "
        "of every training frame)"
    )


def _open_sources(train: Sequence[str | os.PathLike], split: str, erp: ErpGrid) -> list[tuple[Any, PriorSource]]:
    """Each training dataset as OmniFrames (GT only is ever read from it) and its PriorSource."""
    from .data import OmniFrames

    if not train:
        raise PriorError("--train: the prior needs at least one training dataset")
    out = []
    for root in train:
        ds = OmniMVSDataset.open(root)
        splits = ds.splits()
        if split not in splits:
            raise PriorError(
                f"{ds.root}: --train-split {split!r}: the dataset has no such split (its splits: {sorted(splits)})"
            )
        frames_ds = OmniFrames(root, list(splits[split]) or split, erp=erp, require_gt=True)
        hashes = tuple(sha256_file(ds.gt_path(f, _gt_width(frames_ds, f))) for f in frames_ds.frames)
        src = PriorSource(str(ds.root.resolve()), split, tuple(frames_ds.frames), sha256_file(ds.config_path), hashes)
        if out and frames_ds.index != out[0][0].index:
            first = out[0][0]
            raise PriorError(
                f"{ds.root / 'config.yaml'}: inverse-depth index (min depth {frames_ds.index.min_depth_m} m, "
                f"N = {frames_ds.index.num_invdepth}) differs from {first.ds.root}'s (min depth "
                f"{first.index.min_depth_m} m, N = {first.index.num_invdepth}); one prior needs one index scale"
            )
        out.append((frames_ds, src))
    return out


def prior_key(sources: Sequence[PriorSource], erp: ErpGrid, index: InverseDepthIndex) -> str:
    """The content address of a prior: SHA-256 of everything its map depends on."""
    return sha256_json(
        {
            "format": PRIOR_FORMAT,
            "grid": [erp.height, erp.width, erp.phi_max_deg],
            "index": [index.min_depth_m, index.num_invdepth, index.max_depth_m],
            "sources": [
                {"split": s.split, "frames": list(s.frames), "config": s.config_sha256, "gt": list(s.gt_sha256)}
                for s in sources
            ],
        }
    )


def prior_fingerprint(train: Sequence[str | os.PathLike], split: str = "train", erp: ErpGrid | None = None) -> str:
    """The cache key `build_prior` would use (hashes the training GT files; builds nothing)."""
    erp = erp or ERP_PRESETS["legacy"]
    opened = _open_sources(train, split, erp)
    return prior_key([src for _, src in opened], erp, opened[0][0].index)


def median_prior(maps: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, float, int]:
    """(F, h, w) GT inverse index maps and their validity -> the per-pixel median over the valid frames (h, w)
    float32, the median of all valid values (given to pixels without any), and how many pixels got it."""
    if not valid.any():
        raise PriorError("the training frames hold no valid GT pixel: no prior can be built")
    data = np.where(valid, maps, np.nan).astype(np.float32)
    fill = float(np.median(maps[valid].astype(np.float64)))
    seen = valid.any(axis=0)
    out = np.full(maps.shape[1:], np.float32(fill), np.float32)
    with np.errstate(invalid="ignore"):
        out[seen] = np.nanmedian(data[:, seen].astype(np.float64), axis=0).astype(np.float32)
    return out, fill, int((~seen).sum())


def _load_cached(path: Path, key: str, erp: ErpGrid) -> tuple[np.ndarray, dict[str, Any]] | None:
    """The map of a cache file if it is what `key` names, intact; None (and a warning why) otherwise."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            inv_index = np.array(z["inv_index"])
            meta = json.loads(bytes(np.array(z["meta"], np.uint8)).decode())
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        log.warning("%s: unreadable prior cache file (%s); rebuilding it", path, exc)
        return None
    ok = (
        isinstance(meta, dict)
        and meta.get("format") == PRIOR_FORMAT
        and meta.get("key") == key
        and inv_index.dtype == np.float32
        and inv_index.shape == erp.shape
        and bool(np.isfinite(inv_index).all())
        and meta.get("sha256") == sha256_bytes(np.ascontiguousarray(inv_index).tobytes())
    )
    if not ok:
        log.warning("%s: prior cache file does not match its key or its recorded SHA-256; rebuilding it", path)
        return None
    return inv_index, meta


def _store(path: Path, prior: BlindPrior) -> None:
    meta = {
        "format": PRIOR_FORMAT,
        "key": prior.key,
        "sha256": prior.sha256,
        "fill_inv_index": prior.fill_inv_index,
        "filled_px": prior.filled_px,
        "valid_px": prior.valid_px,
        "sources": [s.to_dict() for s in prior.sources],
    }
    buf = io.BytesIO()
    np.savez_compressed(
        buf, inv_index=prior.inv_index, meta=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    )
    atomic_write_bytes(path, buf.getvalue())


def build_prior(
    train: Sequence[str | os.PathLike],
    erp: ErpGrid | None = None,
    split: str = "train",
    cache_dir: str | os.PathLike | None = None,
    cache: bool = True,
    progress: bool = True,
) -> BlindPrior:
    """The prior of the `split` frames of the `train` datasets on `erp` (default: the reference grid,
    160x640 +-45 deg), from the cache when an intact entry for exactly these GT files exists.

    cache_dir: where cache files are kept (None: `default_cache_dir()`); cache=False reads and writes none.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    erp = erp or ERP_PRESETS["legacy"]
    opened = _open_sources(train, split, erp)
    sources = tuple(src for _, src in opened)
    index = opened[0][0].index
    key = prior_key(sources, erp, index)
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"{key}.npz"
    if cache:
        hit = _load_cached(path, key, erp)
        if hit is not None:
            inv_index, meta = hit
            log.info("prior: from the cache %s", path)
            return BlindPrior(
                inv_index,
                erp,
                index,
                sources,
                key,
                float(meta["fill_inv_index"]),
                int(meta["filled_px"]),
                int(meta["valid_px"]),
                str(path),
                True,
                time.perf_counter() - t0,
            )
    total = sum(len(src.frames) for src in sources)
    maps = np.empty((total, *erp.shape), np.float32)
    valid = np.empty((total, *erp.shape), bool)
    i = 0
    with tqdm(total=total, desc="prior", unit="frame", disable=not progress, dynamic_ncols=True) as bar:
        for frames_ds, src in opened:
            for frame in src.frames:
                maps[i], valid[i] = frames_ds.gt_on_grid(frame, _gt_width(frames_ds, frame))
                i += 1
                bar.update()
    if not valid.any():
        raise PriorError(
            f"--train {', '.join(s.root for s in sources)}: the {total} training frame(s) hold no valid GT "
            "pixel on the prediction grid; no prior can be built"
        )
    inv_index, fill, filled = median_prior(maps, valid)
    prior = BlindPrior(
        inv_index, erp, index, sources, key, fill, filled, int(valid.sum()), str(path) if cache else None, False, 0.0
    )
    if cache:
        _store(path, prior)
    return dataclasses.replace(prior, seconds=time.perf_counter() - t0)


def prior_predictor(prior: BlindPrior, target: InverseDepthIndex):
    """The prior as a `omnids.predict.Predictor`: the same map for any sample (the images are not looked at)."""
    inv_index = prior.inv_index_for(target)
    valid = np.isfinite(inv_index)

    def run(sample) -> tuple[np.ndarray, np.ndarray]:
        return inv_index.copy(), valid.copy()

    return run


def predict_prior(
    data: str | os.PathLike,
    out: str | os.PathLike,
    train: Sequence[str | os.PathLike],
    frames: str | Sequence[int] | None = None,
    split: str = "train",
    cache_dir: str | os.PathLike | None = None,
    cache: bool = True,
    progress: bool = True,
    record: dict[str, Any] | None = None,
):
    """`omnids predict --method prior`: write the prior as the prediction of every selected frame of `data`,
    in the output folder of `omnids.predict` (prediction.json says what it is). Reads no image and no GT of
    `data`: only its config.yaml (the index scale) and frame list. `record`: more fields for prediction.json."""
    from .predict import PredictionSummary, write_prediction, write_prediction_record

    ds = OmniMVSDataset.open(data)
    frame_list = list(frames) if isinstance(frames, Sequence) and not isinstance(frames, str) else ds.frames(frames)
    if not frame_list:
        raise DatasetError(f"{data}: no frames selected by {frames!r}")
    prior = build_prior(train, ERP_PRESETS["legacy"], split, cache_dir, cache, progress)
    inv_index = prior.inv_index_for(ds.index)
    valid = np.isfinite(inv_index)
    out_p = Path(out)
    out_p.mkdir(parents=True, exist_ok=True)
    for frame in frame_list:
        write_prediction(out_p, frame, inv_index, valid, ds.index, prior.erp)
    seconds = prior.seconds / len(frame_list)
    write_prediction_record(
        out_p, {**prior.record(), **(record or {})}, ds.root, frame_list, prior.erp, prior.erp, ds.index, seconds
    )
    return PredictionSummary(out_p, frame_list, seconds)


__all__ = [
    "PRIOR_FORMAT",
    "BlindPrior",
    "PriorError",
    "PriorSource",
    "build_prior",
    "default_cache_dir",
    "median_prior",
    "predict_prior",
    "prior_fingerprint",
    "prior_key",
    "prior_predictor",
]
