"""The OmniMVS `config.yaml` (spec section 2): lossless reading and writing, with clear errors.

A config has three required mappings, `config`, `dataset` and `cameras`. We add one optional
top-level mapping, `rigsim`, which the reference loaders ignore (they read only the three). It holds
what our own tools need beyond the reference (the GT ERP grid, the sky value, the split file, ...).

Non-OCam cameras (equidistant, kannala_brandt, double_sphere, ucm, eucm, mei, fov: `CAMERA_MODELS`) are
written with `model` set to their name and their exact parameters under `params` (the fields of the model's
`params_dict()`), and ALSO with fitted OCam `poly`/`inv_poly`/`center`/`affine`, because the reference loaders
ignore `model` and always use OCam. Our reader uses the exact model; the fitted OCam agrees with it to better
than 0.01 px (Mei: its radial part; a lens no OCam polynomial fits is written with the exact model only).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import yaml

from omnicore.errors import UnsafePathError, UserError, show
from omnicore.files import atomic_write_bytes, read_text_capped
from omnicore.typed import coerce, from_mapping, optional_key, other_keys, safe_load_yaml, to_plain

from .cameras import CAMERA_MODELS, CameraError, CameraModel, OcamCamera, camera_from_params
from .erp import ErpGrid
from .invdepth import InverseDepthIndex
from .rig import Pose, Rig
from .section import RigsimSection, parse_rigsim_section


class ConfigError(UserError, ValueError):
    """A malformed config.yaml: the message names the file, the field and what was expected."""


class ConfigPathError(ConfigError, UnsafePathError):
    """A path field of config.yaml that would leave the dataset folder (both a ConfigError and an
    UnsafePathError, for either kind of `except`)."""


DATASET_DEFAULTS: dict[str, Any] = {
    "img_fmt": "cam%d/%04d.png",
    "lut_fmt": "lt_(%d,%d,%d).hwd",
    "trajectory_file": "trajectory.txt",
    "frame_index_file": "idxs.txt",
    "start": 1,
    "step": 1,
    "end": 1,
}
GT_DEPTH_FMT_DEFAULT = "omnidepth_gt_%d/%05d.tiff"
MAX_IMAGE_SIDE_PX = 16384
"""Largest image height or width accepted in a config (a 16384 x 16384 RGB image is 800 MB)."""
MAX_CONFIG_BYTES = 256 * 1024
"""Largest config.yaml read (a 4-camera OCam config is about 5 kB): a bigger file is refused before parsing
(PyYAML needs tens of seconds for a megabyte of numbers)."""
MAX_POLY_COEFFS = 64
"""Most polynomial coefficients accepted (OCamCalib writes 5 to 20; rigsim's fits stay below 26)."""
MAX_CAMERAS = 64
"""Most cameras in a rig (the visibility ground truth holds 16; a config or calibration with more is refused)."""
MAX_NUM_INVDEPTH = 1024
"""Largest `num_invdepth` accepted (the reference uses 192). The classical sweep and the network build
num_invdepth / 2 sweep spheres, each a float32 sample of every camera over the ERP grid: at the bound, a
4-camera 320 x 640 grid needs 512 x 4 x 204,800 x 4 B = 1.7 GB per feature channel, about what a 16 GB machine
holds for a few channels; 1e9 hypotheses would need 8 GB for the list of inverse depths alone."""
NAME_MAX_BYTES = 255
"""Longest file or folder name (one path component, UTF-8 bytes) on Linux, macOS and Windows file systems."""
PATH_MAX_BYTES = 4096
"""Longest path the Linux kernel accepts (PATH_MAX); a relative name from a config must stay below it."""
MAX_FIELD_WIDTH = 20
"""Widest `%0Nd` field accepted in a file-name pattern (a 64-bit integer has at most 20 digits)."""
LONGEST_FIELD_VALUE = 2**31 - 1
"""Value each pattern field is formatted with to check the name limits (frames, cameras, ERP widths fit in it)."""
COVERAGE_FILE = "coverage_erp.png"
"""The coverage picture `rigsim masks` writes beside the masks (rigsim.riginfo.write_masks_folder)."""


# --------------------------------------------------------------------------------------------------
# The file as written: typed by the one mechanism (omnicore.typed), with `to_plain` its inverse
# --------------------------------------------------------------------------------------------------
Number = int | float
"""A number kept as the file wrote it (`13` stays an int, `13.0` a float), for a lossless write."""


@dataclass(frozen=True, kw_only=True)
class ConfigSection:
    """`config:` (spec 2.1): the sweep's minimum depth and whatever else the file holds there."""

    omnimvs_sweep_min_depth: float
    others: dict[str, Any] = other_keys()


@dataclass(frozen=True, kw_only=True)
class DatasetSection:
    """`dataset:` (spec 2.3): the file-name patterns and the frame range; keys the file leaves out stay out.
    `num_invdepth`, `min_depth` and `max_depth` (spec 2.1) and every other key are kept as written."""

    img_fmt: str | None = optional_key()
    lut_fmt: str | None = optional_key()
    trajectory_file: str | None = optional_key()
    frame_index_file: str | None = optional_key()
    start: int | None = optional_key()
    step: int | None = optional_key()
    end: int | None = optional_key()
    gt_depth_fmt: str | None = optional_key()
    others: dict[str, Any] = other_keys()


@dataclass(frozen=True, kw_only=True)
class CameraSection:
    """One `cameras:` entry (spec 2.4), in the reference files' key order. `model` and `params` are ours (the
    exact non-OCam models); `poly`/`inv_poly` carry their coefficient count first."""

    cam_id: int | None = optional_key()
    img_dir: str | None = optional_key()
    model: str | None = optional_key()
    poly: tuple[Number, ...] | None = optional_key()
    inv_poly: tuple[Number, ...] | None = optional_key()
    center: tuple[float, float] | None = optional_key()
    affine: tuple[float, float, float] | None = optional_key()
    image_size: tuple[Number, Number]
    invalid_mask: str
    pose: tuple[float, float, float, float, float, float]
    max_fov: float
    params: dict[str, Any] | None = optional_key()
    others: dict[str, Any] = other_keys()


@dataclass(frozen=True, kw_only=True)
class ConfigFile:
    """A whole config.yaml as written: the three sections the reference loaders read, our `rigsim:` section
    (typed on its own by rigsim.section) and any other top-level section, kept."""

    config: ConfigSection
    dataset: DatasetSection
    cameras: tuple[CameraSection, ...]
    rigsim: dict[str, Any] | None = optional_key()
    others: dict[str, Any] = other_keys()


@dataclass(frozen=True)
class CameraEntry:
    """One `cameras:` entry: the camera model, its pose and the bookkeeping fields of spec 2.4."""

    camera: CameraModel
    pose: Pose
    cam_id: int
    invalid_mask: str
    img_dir: str = ""
    # Raw values kept for a lossless write: the coefficient counts as written (13 or 13.0), extra keys.
    poly_count: Any = None
    inv_poly_count: Any = None
    extra: dict[str, Any] = field(default_factory=dict)
    ocam_compat: OcamCamera | None = None  # the OCam fields as read, for non-OCam models


@dataclass(frozen=True)
class RigConfig:
    """A parsed config.yaml: the rig's camera models and poses, with everything else the file holds.

    Built from a `ConfigFile` (`parse_config`) and turned back into one (`to_file`) for writing."""

    min_depth_m: float
    cameras: tuple[CameraEntry, ...]
    dataset: dict[str, Any] = field(default_factory=lambda: dict(DATASET_DEFAULTS))
    config_extra: dict[str, Any] = field(default_factory=dict)
    rigsim: dict[str, Any] = field(default_factory=dict)
    extra_sections: dict[str, Any] = field(default_factory=dict)
    header: str = ""

    @property
    def rig(self) -> Rig:
        return Rig(tuple(c.camera for c in self.cameras), tuple(c.pose for c in self.cameras))

    @property
    def index(self) -> InverseDepthIndex:
        """The index scale with the loaders' option precedence (spec 2.1): dataset keys override config keys."""

        def opt(key, default):
            return self.dataset.get(key, self.config_extra.get(key, default))

        n = int(opt("num_invdepth", 192))
        min_depth = float(self.dataset.get("min_depth", self.min_depth_m))
        max_depth = opt("max_depth", None)
        return InverseDepthIndex(min_depth, n, max_depth_m=None if max_depth is None else float(max_depth))

    @property
    def img_fmt(self) -> str:
        return str(self.dataset.get("img_fmt", DATASET_DEFAULTS["img_fmt"]))

    @property
    def gt_depth_fmt(self) -> str:
        return str(self.dataset.get("gt_depth_fmt", GT_DEPTH_FMT_DEFAULT))

    @property
    def rigsim_section(self) -> RigsimSection:
        """The typed `rigsim:` section (validated when the config was read; see rigsim.section)."""
        return parse_rigsim_section(self.rigsim, "config.yaml", error=ConfigError)

    @property
    def gt_grid(self) -> ErpGrid | None:
        """The GT grid recorded in `rigsim.gt_erp`, or None (the one accessor: rigsim.section)."""
        return self.rigsim_section.gt_grid

    def frame_list(self) -> list[int]:
        """range(start, end + step, step) exactly as the loaders (spec 2.3)."""
        d = self.dataset
        start, step, end = int(d.get("start", 1)), int(d.get("step", 1)), int(d.get("end", 1000))
        return list(range(start, end + step, step))

    def with_overrides(self, min_depth_m: float | None = None) -> RigConfig:
        """A new config with the command-line overrides applied; this one is not touched.

        min_depth_m replaces `config.omnimvs_sweep_min_depth` and drops a `dataset.min_depth` (which the
        loaders would otherwise prefer, spec 2.1): the one place where `--min-depth` is applied.
        """
        if min_depth_m is None:
            return self
        if isinstance(min_depth_m, bool) or not (
            isinstance(min_depth_m, int | float) and math.isfinite(min_depth_m) and min_depth_m > 0
        ):
            raise ConfigError(f"--min-depth: expected a positive distance in metres, got {min_depth_m!r}")
        dataset = {k: v for k, v in self.dataset.items() if k != "min_depth"}
        return replace(self, min_depth_m=float(min_depth_m), dataset=dataset)

    @classmethod
    def from_rig(
        cls,
        rig: Rig,
        min_depth_m: float,
        img_fmt: str = "cam%d/%05d.png",
        frames: tuple[int, int] = (1, 1),
        rigsim: dict[str, Any] | None = None,
    ) -> RigConfig:
        entries = [
            CameraEntry(camera=cam, pose=pose, cam_id=i + 1, invalid_mask=f"mask{i + 1}.png", img_dir=f"cam{i + 1}")
            for i, (cam, pose) in enumerate(zip(rig.cameras, rig.poses))
        ]
        ds = dict(DATASET_DEFAULTS)
        ds.update(img_fmt=img_fmt, start=int(frames[0]), step=1, end=int(frames[1]))
        return cls(min_depth_m=float(min_depth_m), cameras=tuple(entries), dataset=ds, rigsim=dict(rigsim or {}))

    def scaled(self, factor: float) -> RigConfig:
        """Every camera resampled by `factor` (see CameraModel.scaled); OCam compat refitted. A new config."""
        cams = tuple(
            replace(
                e,
                camera=e.camera.scaled(factor),
                ocam_compat=None,
                poly_count=None,
                inv_poly_count=None,
                extra=dict(e.extra),
            )
            for e in self.cameras
        )
        return replace(
            self,
            cameras=cams,
            dataset=dict(self.dataset),
            config_extra=dict(self.config_extra),
            rigsim=dict(self.rigsim),
            extra_sections=dict(self.extra_sections),
        )


# ==================================================================================================
# Reading
# ==================================================================================================
def _err(path, field_name: str, expected: str, got: Any) -> ConfigError:
    return ConfigError(f"{path}: field '{field_name}': expected {expected}, got {got!r}")


def _num(path, name: str, value: Any) -> float:
    """A finite number from a key the typed file keeps unchecked (`num_invdepth`, `min_depth`, `max_depth` among
    the other keys of `config:` and `dataset:`): the typed mechanism's number check, then `_finite`."""
    return _finite(path, name, coerce(value, float, name, str(path), ConfigError))


def _finite(path, name: str, value: float) -> float:
    """A number the typed mechanism let through, refused unless finite (YAML reads .nan and .inf)."""
    if not math.isfinite(value):
        raise _err(path, name, "a finite number", value)
    return float(value)


def _finite_list(path, name: str, values: tuple[float, ...]) -> list[float]:
    return [_finite(path, f"{name}[{i}]", v) for i, v in enumerate(values)]


def _coeffs(path, name: str, value: tuple[float, ...]) -> tuple[Any, tuple[float, ...]]:
    """(the count as written, the coefficients) of a `poly`/`inv_poly` list: the count first, then that many."""
    if len(value) > MAX_POLY_COEFFS + 1:
        raise _err(path, name, f"at most {MAX_POLY_COEFFS} coefficients after the count", f"{len(value) - 1} values")
    if len(value) < 2:
        raise _err(path, name, "a list of at least 2 numbers", list(value))
    vals = _finite_list(path, name, value)
    count = value[0]
    if float(count) != int(float(count)) or int(float(count)) < 1:
        raise _err(path, f"{name}[0]", "the coefficient count (a positive integer)", count)
    # Like the reference, every element after the count is a coefficient; a mismatch is only a warning
    # there. We are stricter because a silent mismatch usually means a truncated list.
    if int(float(count)) != len(vals) - 1:
        raise _err(
            path,
            name,
            f"{int(float(count))} coefficients after the count (the first element)",
            f"{len(vals) - 1} coefficients",
        )
    return count, tuple(vals[1:])


def check_relpath(path, name: str, value: Any) -> str:
    """A path from a config field: a non-empty relative path that stays inside the dataset folder
    (no absolute path, no drive, no '..' part, no NUL). Symlinks are checked when the file is opened
    (`confined_path`)."""
    if not isinstance(value, str) or not value.strip():
        raise _err(path, name, "a relative file name inside the dataset folder", value)
    if (
        "\0" in value
        or PurePosixPath(value).is_absolute()
        or PureWindowsPath(value).is_absolute()
        or PureWindowsPath(value).drive
        or ".." in PurePosixPath(value.replace("\\", "/")).parts
    ):
        raise ConfigPathError(
            f"{path}: field '{name}': expected a relative path inside the dataset folder "
            f"(no absolute path, no '..'), got {value!r}"
        )
    check_name_limits(path, name, value)
    return value


def check_name_limits(path, name: str, value: str) -> None:
    """Refuse a relative file name longer than the file systems allow (NAME_MAX_BYTES per folder or file name,
    PATH_MAX_BYTES in all) now, instead of when the first file is written."""
    encoded = value.encode("utf-8", "surrogateescape")
    if len(encoded) >= PATH_MAX_BYTES:
        raise _err(path, name, f"a file name shorter than {PATH_MAX_BYTES} bytes", f"{len(encoded)} bytes")
    for part in PurePosixPath(value).parts:
        n = len(part.encode("utf-8", "surrogateescape"))
        if n > NAME_MAX_BYTES:
            raise _err(
                path,
                name,
                f"folder and file names of at most {NAME_MAX_BYTES} bytes (the file-system limit)",
                f"a name of {n} bytes ({part[:24]}...)",
            )


_CONVERSION = re.compile(r"%(?:%|(?:0\d+)?d)")  # %d or zero-padded %0Nd: no spaces in names
_ANY_CONVERSION = re.compile(r"%(?:%|[-+ #0-9.]*[A-Za-z]?)")


def check_pattern(path, name: str, value: Any, fields: tuple[str, ...]) -> str:
    """A file-name pattern with one integer field per name in `fields` (e.g. camera, frame), each written
    %d / %04d / %05d: nothing else is accepted (no other conversion, no path outside the folder), and
    different values must give different names."""
    expected = f"a relative path pattern with {len(fields)} %d fields ({', '.join(fields)}), e.g. 'cam%d/%05d.png'"
    if not isinstance(value, str):
        raise _err(path, name, expected, value)
    stripped = _CONVERSION.sub(lambda m: "" if m.group() == "%%" else "#", value)
    if "%" in stripped:
        bad = next(m.group() for m in _ANY_CONVERSION.finditer(value) if not _CONVERSION.fullmatch(m.group()))
        raise _err(path, name, expected + f"; '{bad}' is not an integer field", value)
    n = stripped.count("#")
    if n != len(fields):
        raise _err(path, name, expected, value)
    widths = [int(w) for w in re.findall(r"%0?(\d+)d", value.replace("%%", ""))]
    if any(w > MAX_FIELD_WIDTH for w in widths):
        raise _err(path, name, expected + f"; a field width of at most {MAX_FIELD_WIDTH} digits", value)
    check_name_limits(path, name, value % tuple(LONGEST_FIELD_VALUE for _ in fields))
    samples = [value % tuple(1 for _ in fields)]
    for i in range(len(fields)):
        samples.append(value % tuple(12345 if j == i else 1 for j in range(len(fields))))
    for text in samples:
        check_relpath(path, name, text)
    if len(set(samples)) != len(samples):
        raise _err(path, name, expected + " (every field must change the file name)", value)
    return value


_PATH_FIELDS = {"trajectory_file": None, "frame_index_file": None}
_PATTERN_FIELDS = {
    "img_fmt": ("camera", "frame"),
    "gt_depth_fmt": ("ERP width", "frame"),
    "lut_fmt": ("camera", "a", "b"),
}


# --------------------------------------------------------------------------------------------------
# Every configured name is a file of its own (no mask that is an image, no image that is config.yaml)
# --------------------------------------------------------------------------------------------------
_TOKEN = re.compile(r"%%|%(0?)(\d*)d|.", re.S)
_ANY = ("any",)


def _name_tokens(text: str, pattern: bool) -> list[tuple]:
    """The file names a pattern (or one plain name) can produce, as tokens of a small automaton:
    ('lit', char), ('digits', width) for %d (width 1) / %0Nd of a non-negative integer."""
    if not pattern:
        return [("lit", ch) for ch in text]
    tokens: list[tuple] = []
    for m in _TOKEN.finditer(text):
        t = m.group()
        if t == "%%":
            tokens.append(("lit", "%"))
        elif m.group(2) is not None and t.startswith("%") and t.endswith("d") and len(t) > 1:
            tokens.append(("digits", max(int(m.group(2) or 1), 1)))
        else:
            tokens.append(("lit", t))
    return tokens


def _closure(tokens: list[tuple], states: set[tuple[int, int]]) -> set[tuple[int, int]]:
    pending, seen = list(states), set(states)
    while pending:
        k, c = pending.pop()
        if k < len(tokens):
            kind = tokens[k][0]
            if kind == "any" or (kind == "digits" and c // 2 >= tokens[k][1]):
                nxt = (k + 1, 0)
                if nxt not in seen:
                    seen.add(nxt)
                    pending.append(nxt)
    return seen


def _step(tokens: list[tuple], state: tuple[int, int], ch: str) -> tuple[int, int] | None:
    k, c = state
    if k >= len(tokens):
        return None
    tok = tokens[k]
    if tok[0] == "lit":
        return (k + 1, 0) if tok[1] == ch else None
    if tok[0] == "digits":  # c = 2 * digits read (capped at the width) + 1 if the first digit was '0'
        if not (ch.isdigit() and ch.isascii()):
            return None
        count, zero = divmod(c, 2)
        if count == 0:
            return (k, 2 + (ch == "0"))
        if count < tok[1]:
            return (k, c + 2)
        return None if zero else (k, c)  # past the width only without a leading zero ('%04d' % 1 is '0001')
    return (k, 0)  # any


_DIGITS = frozenset("1234567890")


def _next_chars(tokens: list[tuple], states) -> set[str] | None:
    """The characters some state can read next (None: any character)."""
    chars: set[str] = set()
    for k, _ in states:
        if k < len(tokens):
            kind = tokens[k][0]
            if kind == "any":
                return None
            chars |= {tokens[k][1]} if kind == "lit" else _DIGITS
    return chars


def _common_name(a: list[tuple], b: list[tuple]) -> str | None:
    """A file name both token lists produce, or None when there is none (breadth-first search of the product
    automaton: exact, and bounded by the lengths of the two names)."""
    order = {ch: i for i, ch in enumerate("1234567890 ")}  # '1' first: example names use camera / frame 1
    start = (frozenset(_closure(a, {(0, 0)})), frozenset(_closure(b, {(0, 0)})))
    parent: dict[Any, Any] = {start: None}
    queue = [start]
    for sa, sb in queue:
        if any(k == len(a) for k, _ in sa) and any(k == len(b) for k, _ in sb):
            chars = []
            node = (sa, sb)
            while parent[node] is not None:
                node, ch = parent[node]
                chars.append(ch)
            return "".join(reversed(chars))
        ca, cb = _next_chars(a, sa), _next_chars(b, sb)
        both = {"x"} if ca is None and cb is None else (cb if ca is None else ca if cb is None else ca & cb)
        for ch in sorted(both, key=lambda c: (order.get(c, len(order)), c)):
            na = frozenset(_closure(a, {s for s in (_step(a, st, ch) for st in sa) if s is not None}))
            nb = frozenset(_closure(b, {s for s in (_step(b, st, ch) for st in sb) if s is not None}))
            if na and nb and (na, nb) not in parent:
                parent[(na, nb)] = ((sa, sb), ch)
                queue.append((na, nb))
    return None


def _dataset_names(data: RigConfig) -> list[tuple[str, str, str, bool]]:
    """(field, what it is, name or pattern, is a pattern) of every name a dataset folder holds: the suite's own
    files first, then the configured patterns and names (normalised: 'a//./b' is 'a/b')."""
    from .dataset import SPLIT_FILE  # imported here: rigsim.dataset imports this module
    from .extras import GT_ROOT

    ds = data.dataset
    out = [
        ("config.yaml", "the dataset's config", "config.yaml", False),
        (SPLIT_FILE, "the dataset's split file", SPLIT_FILE, False),
        (COVERAGE_FILE, "the coverage picture of `rigsim masks`", COVERAGE_FILE, False),
        (f"{GT_ROOT}/", "the folder of rigsim's frame records and extra ground truth", GT_ROOT, False),
    ]
    kinds = {"img_fmt": "a camera image", "gt_depth_fmt": "a GT inverse-depth file", "lut_fmt": "a lookup table"}
    for key, what in kinds.items():
        value = ds.get(key, GT_DEPTH_FMT_DEFAULT if key == "gt_depth_fmt" else DATASET_DEFAULTS[key])
        out.append((f"dataset.{key}", what, str(PurePosixPath(value)), True))
    for key in _PATH_FIELDS:
        value = ds.get(key, DATASET_DEFAULTS[key])
        out.append((f"dataset.{key}", "an input file of the reference loaders", str(PurePosixPath(value)), False))
    for i, e in enumerate(data.cameras):
        out.append((f"cameras[{i}].invalid_mask", f"camera {i + 1}'s mask", str(PurePosixPath(e.invalid_mask)), False))
    return out


def _conflict(text_i: str, pat_i: bool, text_j: str, pat_j: bool) -> tuple[str, str] | None:
    """How the names of i and j collide, as (how, example name), or None: 'same' (one file), 'j inside i' (a
    name of j lies in a folder that is a file of i), 'i inside j'."""
    if not pat_i and not pat_j:  # two plain names: string comparisons
        if text_i == text_j:
            return "same", text_i
        if text_j.startswith(text_i + "/"):
            return "j inside i", text_j
        if text_i.startswith(text_j + "/"):
            return "i inside j", text_i
        return None
    tok_i, tok_j = _name_tokens(text_i, pat_i), _name_tokens(text_j, pat_j)
    inside = [("lit", "/"), _ANY]
    for how, a, b in (
        ("same", tok_i, tok_j),
        ("j inside i", tok_i + inside, tok_j),
        ("i inside j", tok_i, tok_j + inside),
    ):
        common = _common_name(a, b)
        if common is not None:
            return how, common
    return None


def _folder_of(common: str, text: str, pattern: bool) -> str:
    """The folder part of `common` that is a name of `text` (a plain name or a pattern)."""
    for k in (i for i, ch in enumerate(common) if ch == "/"):
        prefix = common[:k]
        if prefix == text or (pattern and _common_name(_name_tokens(text, True), _name_tokens(prefix, False))):
            return prefix
    return common.rsplit("/", 1)[0]


def check_distinct_names(cfg: RigConfig, path) -> None:
    """Every configured name must be a file of its own kind: no mask that is a camera image, a GT file or
    config.yaml, no two cameras sharing a mask, no image pattern that writes into rigsim_gt/, no file where
    another name needs a folder (else `rigsim render` / `masks` would overwrite the dataset's own files)."""
    names = _dataset_names(cfg)
    for j in range(1, len(names)):
        field_j, what_j, text_j, pat_j = names[j]
        for i in range(j):
            field_i, what_i, text_i, pat_i = names[i]
            found = _conflict(text_i, pat_i, text_j, pat_j)
            if found is None:
                continue
            how, common = found
            if how == "same":
                detail = f"{show(common)} is also"
            elif how == "j inside i":
                detail = f"{show(common)} lies inside {show(_folder_of(common, text_i, pat_i))}, which is"
            else:
                folder = _folder_of(common, text_j, pat_j)
                detail = f"{show(folder)} would be a folder holding {show(common)}, which is"
            raise ConfigError(
                f"{path}: field '{field_j}' ({what_j}): expected a name no other file of the dataset uses, "
                f"but {detail} {what_i} ({field_i})"
            )


def parse_config(data: Any, path: str | os.PathLike = "<config>") -> RigConfig:
    """Validate and parse a loaded config mapping (see `read_config`): its shape and types by the one typed
    mechanism (`ConfigFile`), then what types cannot say (ranges, paths inside the dataset, coefficient counts,
    distinct file names)."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: expected a mapping with 'config', 'dataset' and 'cameras', got {type(data).__name__}"
        )
    cams = data.get("cameras")
    if isinstance(cams, list) and len(cams) > MAX_CAMERAS:  # refused before each entry is looked at
        raise _err(path, "cameras", f"at most {MAX_CAMERAS} camera entries", f"{len(cams)} entries")
    return rig_config(from_mapping(ConfigFile, data, source=str(path), error=ConfigError), path)


def rig_config(file: ConfigFile, path: str | os.PathLike = "<config>") -> RigConfig:
    """The `RigConfig` of a typed config file, with every check types cannot make (ConfigError naming the field)."""
    min_depth = _finite(path, "config.omnimvs_sweep_min_depth", file.config.omnimvs_sweep_min_depth)
    if min_depth <= 0:
        raise _err(path, "config.omnimvs_sweep_min_depth", "a positive distance in metres", min_depth)
    ds = file.dataset
    for key, fields in _PATTERN_FIELDS.items():
        if getattr(ds, key) is not None:
            check_pattern(path, f"dataset.{key}", getattr(ds, key), fields)
    for key in _PATH_FIELDS:
        if getattr(ds, key) is not None:
            check_relpath(path, f"dataset.{key}", getattr(ds, key))
    if ds.step is not None and ds.step < 1:
        raise _err(path, "dataset.step", "an integer >= 1", ds.step)
    if len(file.cameras) < 2:
        raise _err(path, "cameras", "a list of at least 2 camera entries", f"{len(file.cameras)} entries")
    entries = tuple(_parse_camera(path, i, c) for i, c in enumerate(file.cameras))
    rigsim = dict(file.rigsim or {})
    parse_rigsim_section(rigsim, path, error=ConfigError)
    parsed = RigConfig(
        min_depth_m=min_depth,
        cameras=entries,
        dataset=to_plain(ds),
        config_extra=dict(file.config.others),
        rigsim=rigsim,
        extra_sections=dict(file.others),
    )
    _check_index_options(path, parsed)
    check_distinct_names(parsed, path)
    return parsed


def _check_index_options(path, cfg: RigConfig) -> None:
    """`num_invdepth`, `min_depth`, `max_depth` (config: or dataset:, spec 2.1) give a usable index scale."""
    for section, mapping in (("config", cfg.config_extra), ("dataset", cfg.dataset)):
        if "num_invdepth" in mapping:
            n = mapping["num_invdepth"]
            if (
                isinstance(n, bool)
                or not isinstance(n, int | float)
                or not math.isfinite(n)
                or n != int(n)
                or not 2 <= n <= MAX_NUM_INVDEPTH
            ):
                raise _err(
                    path,
                    f"{section}.num_invdepth",
                    f"an integer number of inverse-depth hypotheses in [2, {MAX_NUM_INVDEPTH}] (the reference uses 192)",
                    n,
                )
        for key in ("min_depth", "max_depth"):
            if key in mapping and (_num(path, f"{section}.{key}", mapping[key]) <= 0):
                raise _err(path, f"{section}.{key}", "a positive distance in metres", mapping[key])
    index = cfg.index
    if index.max_depth_m is not None and not index.max_depth_m > index.min_depth_m:
        where = "dataset.max_depth" if "max_depth" in cfg.dataset else "config.max_depth"
        raise _err(path, where, f"a distance beyond the minimum depth {index.min_depth_m} m", index.max_depth_m)


def _parse_camera(path, i: int, c: CameraSection) -> CameraEntry:
    p = f"cameras[{i}]"
    model = "ocam" if c.model is None else c.model
    if model not in CAMERA_MODELS:
        raise _err(path, f"{p}.model", f"one of {sorted(CAMERA_MODELS)}", model)
    size = _finite_list(path, f"{p}.image_size", c.image_size)
    if any(v <= 0 or v != int(v) for v in size):
        raise _err(path, f"{p}.image_size", "[height, width] as positive integers", list(c.image_size))
    if any(v > MAX_IMAGE_SIDE_PX for v in size):
        raise _err(
            path, f"{p}.image_size", f"[height, width] of at most {MAX_IMAGE_SIDE_PX} pixels each", list(c.image_size)
        )
    pose = Pose.from_vector(_finite_list(path, f"{p}.pose", c.pose))
    max_fov = _finite(path, f"{p}.max_fov", c.max_fov)
    if not 0 < max_fov < 360:
        raise _err(path, f"{p}.max_fov", "a full field of view in degrees, in (0, 360)", c.max_fov)
    check_relpath(path, f"{p}.invalid_mask", c.invalid_mask)
    if c.img_dir is not None:
        check_relpath(path, f"{p}.img_dir", c.img_dir)
    ocam = None
    poly_count = inv_count = None
    if model == "ocam" or c.poly is not None:
        for key in ("poly", "inv_poly", "center", "affine"):
            if getattr(c, key) is None:
                raise ConfigError(f"{path}: missing required field '{p}.{key}'")
        poly_count, poly = _coeffs(path, f"{p}.poly", c.poly)
        inv_count, inv = _coeffs(path, f"{p}.inv_poly", c.inv_poly)
        center = _finite_list(path, f"{p}.center", c.center)
        affine = _finite_list(path, f"{p}.affine", c.affine)
        try:
            ocam = OcamCamera(
                image_size=(int(size[0]), int(size[1])),
                max_fov_deg=max_fov,
                poly=poly,
                inv_poly=inv,
                center_rc=(center[0], center[1]),
                affine=(affine[0], affine[1], affine[2]),
            )
        except CameraError as exc:
            raise ConfigError(f"{path}: {p}: {exc}") from None
    if model == "ocam":
        camera: CameraModel = ocam  # type: ignore[assignment]
    else:
        if c.params is None:
            raise _err(path, f"{p}.params", f"a mapping of {model} parameters", c.params)
        try:
            camera = camera_from_params(model, size, max_fov, c.params, source=str(path), prefix=f"{p}.params")
        except CameraError as exc:
            raise ConfigError(str(exc)) from None
    return CameraEntry(
        camera=camera,
        pose=pose,
        cam_id=i + 1 if c.cam_id is None else c.cam_id,
        invalid_mask=c.invalid_mask,
        img_dir=f"cam{i + 1}" if c.img_dir is None else c.img_dir,
        poly_count=poly_count,
        inv_poly_count=inv_count,
        ocam_compat=ocam if model != "ocam" else None,
        extra=dict(c.others),
    )


def read_config(path: str | os.PathLike) -> RigConfig:
    """Read and validate an OmniMVS config.yaml (the suite's one YAML loader, in YAML 1.1 as the reference loaders; the
    typed `ConfigFile`, then `rig_config`). Raises ConfigError naming the field."""
    path = Path(path)
    text = read_text_capped(
        path,
        ConfigError,
        MAX_CONFIG_BYTES,
        "a rig config.yaml is a few kB (thousands of polynomial coefficients?)",
        "save config.yaml as UTF-8",
    )
    try:
        data = safe_load_yaml(text, yaml12=False)  # the one loader (alias bombs refused), YAML 1.1 as the reference
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    cfg = parse_config(data, path)
    header = []
    for line in text.splitlines():  # keep the leading comment block (e.g. "# sunny/config.yaml")
        if not line.startswith("#"):
            break
        header.append(line + "\n")
    return replace(cfg, header="".join(header))


# ==================================================================================================
# Writing
# ==================================================================================================
OCAM_COMPAT_TOL_PX = (1e-3, 1e-2)
"""Radial tolerances tried, in order, when fitting the OCam fields written for a non-OCam camera."""


def ocam_compat(cam: CameraModel) -> OcamCamera | None:
    """The OCam camera written next to a non-OCam model for the reference loaders: fitted within 0.001 px, else
    within 0.01 px (long focal lengths), else None (then config.yaml carries the exact model only)."""
    for tol in OCAM_COMPAT_TOL_PX:
        try:
            return cam.to_ocam(tol)
        except CameraError:
            continue
    return None


def _camera_section(e: CameraEntry) -> CameraSection:
    """The `cameras:` entry of one camera: a non-OCam model also carries its fitted OCam fields."""
    cam = e.camera
    ocam = cam if isinstance(cam, OcamCamera) else (e.ocam_compat or ocam_compat(cam))
    poly = inv_poly = center = affine = None
    if ocam is not None:

        def count(written: Any, coeffs: tuple[float, ...]) -> Any:  # 13 or 13.0 as read, if still right
            return written if written is not None and int(float(written)) == len(coeffs) else len(coeffs)

        poly = (count(e.poly_count, ocam.poly), *ocam.poly)
        inv_poly = (count(e.inv_poly_count, ocam.inv_poly), *ocam.inv_poly)
        center, affine = tuple(ocam.center_rc), tuple(ocam.affine)
    return CameraSection(
        cam_id=e.cam_id,
        img_dir=e.img_dir or f"cam{e.cam_id}",
        model=cam.model_name,
        poly=poly,
        inv_poly=inv_poly,
        center=center,
        affine=affine,
        image_size=(cam.height, cam.width),
        invalid_mask=e.invalid_mask,
        pose=tuple(e.pose.as_vector()),
        max_fov=float(cam.max_fov_deg),
        params=None if isinstance(cam, OcamCamera) else cam.params_dict(),
        others=dict(e.extra),
    )


def config_file(cfg: RigConfig) -> ConfigFile:
    """The typed file of a config (the inverse of `rig_config`); the dataset keys in the reference files' order."""
    return ConfigFile(
        config=ConfigSection(omnimvs_sweep_min_depth=float(cfg.min_depth_m), others=dict(cfg.config_extra)),
        dataset=from_mapping(
            DatasetSection, cfg.dataset, source="RigConfig.dataset", prefix="dataset", error=ConfigError
        ),
        cameras=tuple(_camera_section(e) for e in cfg.cameras),
        rigsim=dict(cfg.rigsim) or None,
        others=dict(cfg.extra_sections),
    )


def config_to_dict(cfg: RigConfig) -> dict[str, Any]:
    """The YAML mapping of a config, in the order of the reference files (`to_plain` of `config_file`)."""
    return to_plain(config_file(cfg))


class _Dumper(yaml.SafeDumper):
    pass


def _repr_float(dumper: yaml.SafeDumper, value: float):
    # Spec 2.7: a float must carry a decimal point, or PyYAML reads '1e-05' back as a string.
    # repr() is the shortest string that round-trips the double exactly.
    if math.isnan(value):
        text = ".nan"
    elif math.isinf(value):
        text = ".inf" if value > 0 else "-.inf"
    else:
        text = repr(float(value))
        if "e" in text and "." not in text.split("e")[0]:
            mant, exp = text.split("e")
            text = f"{mant}.0e{exp}"
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


def _repr_list(dumper: yaml.SafeDumper, value: list):
    flow = all(isinstance(v, int | float | str) for v in value)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=flow)


_Dumper.add_representer(float, _repr_float)
_Dumper.add_representer(list, _repr_list)
_Dumper.add_representer(tuple, lambda d, v: _repr_list(d, list(v)))


def dump_yaml(data: Any) -> str:
    """Plain YAML the suite writes everywhere a mapping becomes a file: floats exact (repr) with a decimal
    point, lists of numbers in flow style, keys in the given order."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)


def dump_config(cfg: RigConfig) -> str:
    body = dump_yaml(config_to_dict(cfg))
    header = cfg.header or "# OmniMVS-layout config.yaml written by rigsim\n"
    return header + "\n" + body


def write_config(cfg: RigConfig, path: str | os.PathLike) -> None:
    """Write config.yaml atomically; the result reads back equal (see `read_config`)."""
    text = dump_config(cfg)
    parse_config(safe_load_yaml(text, yaml12=False), path)  # never write something we could not read back
    atomic_write_bytes(path, text.encode())


def with_min_depth(cfg: RigConfig, min_depth_m: float) -> RigConfig:
    return replace(cfg, min_depth_m=float(min_depth_m))
