"""The network's input size: an absolute number of pixels per camera (height x width), said out loud.

`model.input.image_scale` is relative to the data a model is given, so the same checkpoint would see 48x50
images on 1/8-scale data and 384x400 on full-size data. `omnids predict` therefore resizes every camera image
to one absolute input size, by default the size the checkpoint was trained at, logs it, and warns when the
rig or the images lie outside the checkpoint's training record.

Where the training input size comes from, first found wins:

1. the checkpoint's run record, `record.training_input` (what `omnids train` and `omnids distill` store in
   every checkpoint: `image_size_px` fed to the network per camera, `data_image_size_px` of the training
   images, `cameras`, `camera_models`);
2. for a shipped model without it, the sidecar record next to the file (`omnids/weights/NAME.record.json`,
   written by bench/ship_model.py), only if its `sha256` is the file's;
3. neither: the stored `model.input.image_scale` applied to the data at hand (the rule of checkpoints written
   before the record existed), with a warning that the checkpoint records no training input size.
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omnicore.errors import UserError
from omnicore.files import sha256_file
from rigsim import RigConfig

log = logging.getLogger("omnids")

RECORD_KEY = "training_input"
"""The key of the training input record, in a checkpoint's `record` and in a shipped model's sidecar record."""
FAR_FACTOR = 1.5
"""An input size more than this factor larger or smaller (either side) than the training input size is
'far from it': the network then sees objects at a pixel scale it was not trained on (a warning)."""


class InputSizeError(UserError, ValueError):
    """An input size that cannot be used (malformed, another aspect ratio than the images, not a whole size)."""


@dataclass(frozen=True)
class InputSize:
    """Pixels per camera fed to the network (or the sweep): `height_px` rows x `width_px` columns."""

    height_px: int
    width_px: int

    @classmethod
    def parse(cls, text: str, source: str = "--input-size") -> InputSize:
        """'96x100' (rows x columns) -> InputSize(96, 100)."""
        m = re.fullmatch(r"\s*(\d{1,5})\s*[xX]\s*(\d{1,5})\s*", str(text))
        if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
            raise InputSizeError(
                f"{source} {text!r}: expected HEIGHTxWIDTH in pixels per camera, e.g. 96x100 (rows x columns)"
            )
        return cls(int(m.group(1)), int(m.group(2)))

    @classmethod
    def of(cls, rig_config: RigConfig) -> InputSize:
        """The image size of the rig's first camera."""
        h, w = rig_config.cameras[0].camera.image_size
        return cls(int(h), int(w))

    def __str__(self) -> str:
        return f"{self.height_px}x{self.width_px}"

    def ratio_to(self, other: InputSize) -> float:
        """How many times larger this size is than `other` (the larger of the two sides' ratios, or the
        smaller when both shrink): 1.0 for the same size."""
        rh, rw = self.height_px / other.height_px, self.width_px / other.width_px
        return max(rh, rw) if max(rh, rw) >= 1 else min(rh, rw)


def scale_for(rig_config: RigConfig, size: InputSize, source: str = "--input-size") -> float:
    """The resampling factor that turns the rig's camera images into `size` (every camera the same size,
    the same aspect ratio, a whole number of pixels). Raises InputSizeError naming `source` otherwise."""
    sizes = {tuple(e.camera.image_size) for e in rig_config.cameras}
    data = InputSize.of(rig_config)
    if len(sizes) > 1:
        raise InputSizeError(
            f"{source} {size}: the rig's cameras have different image sizes {sorted(sizes)}; one input size per "
            "camera needs cameras of one size"
        )
    factor = size.height_px / data.height_px
    width = data.width_px * factor
    if abs(width - round(width)) > 1e-6 or round(width) != size.width_px:
        raise InputSizeError(
            f"{source} {size}: the data's images are {data}; an input size must keep their aspect ratio and be a "
            f"whole number of pixels (e.g. {data} itself, or {_example_sizes(data)})"
        )
    return factor


def requested_input_size(
    rig_config: RigConfig, input_size: str | InputSize | None, image_scale: float | None = None
) -> InputSize | None:
    """--input-size as an InputSize (checked against the data's images before any work), or the older relative
    --image-scale converted to one (the data's images times it, with a warning); None when neither is given."""
    if isinstance(input_size, str):
        input_size = InputSize.parse(input_size)
    if input_size is not None:
        scale_for(rig_config, input_size)  # the data's aspect ratio, a whole size: refused before any work
        return input_size
    if image_scale is None:
        return None
    if not (math.isfinite(image_scale) and image_scale > 0):
        raise InputSizeError(f"--image-scale {image_scale}: expected a positive factor")
    data = InputSize.of(rig_config)
    h, w = data.height_px * image_scale, data.width_px * image_scale
    if abs(h - round(h)) > 1e-6 or abs(w - round(w)) > 1e-6 or round(h) < 1:
        raise InputSizeError(
            f"--image-scale {image_scale:g} of the data's {data} images gives {h:g}x{w:g} px, not a whole size; "
            "give --input-size HEIGHTxWIDTH instead"
        )
    size = InputSize(round(h), round(w))
    log.warning("--image-scale %g is the older relative form: converted to --input-size %s", image_scale, size)
    return size


def _example_sizes(data: InputSize) -> str:
    out = []
    for f in (0.5, 0.25, 2.0):
        h, w = data.height_px * f, data.width_px * f
        if h == int(h) and w == int(w):
            out.append(f"{int(h)}x{int(w)}")
    return " or ".join(out) or "a whole multiple of it"


def training_input_record(fed: RigConfig, data: RigConfig) -> dict[str, Any]:
    """What a training run stores under `record.training_input`: the per-camera size fed to the network
    (`fed`, the scaled rig), the training images' size (`data`), the camera count and models."""
    fed_size, data_size = InputSize.of(fed), InputSize.of(data)
    return {
        "image_size_px": [fed_size.height_px, fed_size.width_px],
        "data_image_size_px": [data_size.height_px, data_size.width_px],
        "cameras": len(data.cameras),
        "camera_models": [e.camera.model_name for e in data.cameras],
    }


def _sidecar_record(path: Path) -> dict[str, Any] | None:
    """`record.training_input` of a shipped model's sidecar NAME.record.json whose sha256 is the file's."""
    side = path.with_name(path.stem + ".record.json")
    if not side.is_file():
        return None
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("sha256") != sha256_file(path):
        return None
    found = doc.get(RECORD_KEY)
    return found if isinstance(found, dict) else None


def _checked(found: Mapping[str, Any], where: str) -> dict[str, Any]:
    """A training input record with its fields checked (untrusted: it comes from a file)."""
    size = found.get("image_size_px")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and 0 < v < 100000 for v in size)):
        raise InputSizeError(f"{where}: field 'image_size_px': expected [height, width] in pixels, got {size!r}")
    out = {"image_size": InputSize(*size)}
    data = found.get("data_image_size_px")
    if isinstance(data, list) and len(data) == 2 and all(isinstance(v, int) and v > 0 for v in data):
        out["data_image_size"] = InputSize(*data)
    if isinstance(found.get("cameras"), int):
        out["cameras"] = found["cameras"]
    models = found.get("camera_models")
    if isinstance(models, list) and all(isinstance(m, str) for m in models):
        out["camera_models"] = list(models)
    return out


def training_input(path: str | Path, ckpt: Mapping[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """(the checked training input record of checkpoint `path` or None, where it came from) (module doc)."""
    path = Path(path)
    record = ckpt.get("record")
    if isinstance(record, Mapping) and isinstance(record.get(RECORD_KEY), Mapping):
        return _checked(record[RECORD_KEY], f"{path}: field 'record.{RECORD_KEY}'"), "its training record"
    side = _sidecar_record(path)
    if side is not None:
        where = path.with_name(path.stem + ".record.json")
        return _checked(side, f"{where}: field '{RECORD_KEY}'"), f"its shipped record {where.name}"
    return None, ""


@dataclass(frozen=True)
class ResolvedInput:
    """The input size a prediction uses: `size`, the factor from the data's images, and why."""

    size: InputSize
    image_scale: float
    reason: str
    data_size: InputSize


def resolve_model_input(
    path: str | Path,
    ckpt: Mapping[str, Any],
    stored_image_scale: float,
    rig_config: RigConfig,
    input_size: InputSize | None,
) -> ResolvedInput:
    """The input size of checkpoint `path` on data of `rig_config`: `input_size` if given, else its training
    input size, else its stored relative image_scale (module doc). Logs the size and warns when the rig or
    the size is outside the training record. Raises InputSizeError naming the checkpoint and --input-size."""
    data = InputSize.of(rig_config)
    trained, source = training_input(path, ckpt)
    if input_size is not None:
        size, reason = input_size, "--input-size"
    elif trained is not None:
        size, reason = trained["image_size"], f"the checkpoint's training input size, from {source}"
    else:
        h, w = data.height_px * stored_image_scale, data.width_px * stored_image_scale
        if abs(h - round(h)) > 1e-6 or abs(w - round(w)) > 1e-6 or round(h) < 1 or round(w) < 1:
            raise InputSizeError(
                f"{path}: records no training input size, and its model.input.image_scale {stored_image_scale:g} "
                f"of this data's {data} images gives {h:g}x{w:g} px per camera, not a whole size; give the size it "
                f"was trained at with --input-size HEIGHTxWIDTH (e.g. --input-size {data} feeds the images as they are)"
            )
        size = InputSize(round(h), round(w))
        reason = f"model.input.image_scale {stored_image_scale:g} of the data's images"
        log.warning(
            "%s records no training input size (checkpoints of `omnids train` record it from now on): feeding "
            "%s px per camera (%s); give --input-size HEIGHTxWIDTH to choose",
            path,
            size,
            reason,
        )
    try:
        factor = scale_for(rig_config, size, "--input-size" if input_size is not None else f"{path}: input size")
    except InputSizeError as exc:
        raise InputSizeError(f"{exc}; give another --input-size for checkpoint {path}") from None
    if trained is not None:
        _warn_outside(path, trained, rig_config, size)
    log.info("network input: %s px per camera (%s; the data's images are %s)", size, reason, data)
    return ResolvedInput(size, factor, reason, data)


def checkpoint_input(path: str | Path, rig_config: RigConfig, input_size: InputSize | None = None) -> ResolvedInput:
    """The input size checkpoint file `path` is run at on data of `rig_config`: the one decision behind
    `omnids predict --checkpoint`, `omnids eval` and `omnids export`, so that an exported file sees the images
    the PyTorch model sees. Reads the checkpoint's config and record, then `resolve_model_input` (logged)."""
    from .checkpoint import MODEL_KEYS, CheckpointError, read_checkpoint

    ckpt = read_checkpoint(path, MODEL_KEYS)
    stored = ckpt["config"].get("model") if isinstance(ckpt["config"], dict) else None
    inp = stored.get("input") if isinstance(stored, dict) else None
    scale = inp.get("image_scale", 1.0) if isinstance(inp, dict) else 1.0
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        raise CheckpointError(f"{path}: field 'config.model.input.image_scale': expected a positive factor")
    return resolve_model_input(path, ckpt, float(scale), rig_config, input_size)


def _warn_outside(path: Path, trained: Mapping[str, Any], rig_config: RigConfig, size: InputSize) -> None:
    """Warnings for a rig or an input size outside the checkpoint's training record."""
    n = len(rig_config.cameras)
    if "cameras" in trained and trained["cameras"] != n:
        log.warning("%s was trained on a %d-camera rig; this data has %d cameras", path, trained["cameras"], n)
    models = sorted({e.camera.model_name for e in rig_config.cameras})
    if "camera_models" in trained and sorted(set(trained["camera_models"])) != models:
        log.warning(
            "%s was trained on %s cameras; this data has %s cameras",
            path,
            sorted(set(trained["camera_models"])),
            models,
        )
    ratio = size.ratio_to(trained["image_size"])
    if ratio > FAR_FACTOR or ratio < 1 / FAR_FACTOR:
        log.warning(
            "%s: input %s px per camera is %.2gx its training input size %s: the network sees objects at a pixel "
            "scale it was not trained on",
            path,
            size,
            ratio,
            trained["image_size"],
        )
    data = InputSize.of(rig_config)
    if "data_image_size" in trained:
        ratio = data.ratio_to(trained["data_image_size"])
        if ratio > FAR_FACTOR or ratio < 1 / FAR_FACTOR:
            log.warning(
                "%s: this data's %s images are %.2gx the %s images it was trained on: resized to %s, they are "
                "sharper or blurrier than its training images",
                path,
                data,
                ratio,
                trained["data_image_size"],
                size,
            )
