"""The OmniDS configuration: typed nested dataclasses, YAML presets and dotted `key=value` overrides.

The dataclass defaults are the paper's values (sections 3 and 4.2 of shared/paper/omnids-paper.tex);
`presets/paper.yaml` spells every one of them out, `small.yaml` and `tiny.yaml` are CPU-sized variants.
A config is built once, validated, and never mutated afterwards: overrides are applied to the plain
mapping before the dataclasses are constructed. `config_to_dict` gives the resolved config that every
checkpoint and prediction record stores; `config_from_dict` reads it back.

Only `omnids.factory` turns a config into modules; nothing else reads it. docs/model.md has the table
paper statement -> module -> config field.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from omnicore import typed
from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes

PRESET_NAMES = ("paper", "small", "tiny")

CONFIG_VERSION = 2
"""Version of the config schema. Version 2 added the fidelity fields (similarity.blend, similarity.lookup,
erp.seam, dino.input_norm) whose defaults follow RomniStereo / RAFT-Stereo / DINOv3. A stored mapping
without `version` is a version-1 config (every checkpoint written before): its missing fidelity fields
take the version-1 behaviour (`LEGACY_V1`), so old checkpoints load and predict exactly as before."""

LEGACY_V1: dict[tuple[str, ...], Any] = {
    ("model", "similarity", "blend"): "both_valid",
    ("model", "similarity", "lookup"): "bin_centred",
    ("model", "erp", "seam"): "zeros",
    ("model", "dino", "input_norm"): "spec",
}
"""The version-1 value of every field added in version 2 (applied only where a version-1 mapping lacks it)."""

FIELDS_ADDED: dict[int, dict[tuple[str, ...], Any]] = {2: LEGACY_V1}
"""Per schema version, the fields it added, each with the value that every older config behaves as. A stored
mapping of version v gets, where it lacks them, the values of every version after v (the earliest table
first), so a checkpoint of any older version predicts as it did. Bumping CONFIG_VERSION to n adds the table n."""


class OmniDSConfigError(UserError, ValueError):
    """A bad config: the message names the source (file or override), the dotted key and what was expected."""


# ==================================================================================================
# Sections
# ==================================================================================================
@dataclass(frozen=True)
class InputConfig:
    """What the network is fed. Images are normalised per camera as spec 7.3 by the data pipeline."""

    image_scale: float = 1.0
    """The model is built for `rig.scaled(image_scale)` (rigsim.CameraModel.scaled): 1.0 = the rig's own
    image size (768x800 for the paper), 0.125 = 96x100. The data pipeline resizes images by the same factor."""
    use_rgb: bool = False
    """3-channel input (spec 7.3, per-channel normalisation) instead of grey (1 channel, the reference default)."""

    def __post_init__(self) -> None:
        _check(self.image_scale > 0, "input.image_scale", "a positive factor", self.image_scale)


@dataclass(frozen=True)
class ErpConfig:
    grid: str = "legacy"
    """The output / evaluation ERP grid: 'legacy' (160x640, +-45 deg), 'full', 'HxW' or 'HxW@PHI_DEG'
    (rigsim.ErpGrid.parse)."""
    inner_downsample: int = 2
    """The refinement loop runs on the output grid downsampled by this factor (RomniStereo: 80x320)."""
    seam: Literal["circular", "zeros"] = "circular"
    """Padding of the 2-D/3-D convolutions and of the convex upsampling on ERP maps at the 0/360 deg seam:
    'circular' wraps in longitude (zeros in latitude for convolutions, replicate for the upsampling);
    'zeros' = version-1 behaviour (zero padding on every side)."""

    def __post_init__(self) -> None:
        _check(self.inner_downsample >= 1, "erp.inner_downsample", "an integer >= 1", self.inner_downsample)


@dataclass(frozen=True)
class CnnConfig:
    """Geometric stream: the 18-layer residual CNN of OmniMVS/RomniStereo, shared across cameras (paper 3.2)."""

    channels: int = 32
    norm: Literal["batch", "instance", "none"] = "batch"

    def __post_init__(self) -> None:
        _check(self.channels >= 1, "cnn.channels", "an integer >= 1", self.channels)


@dataclass(frozen=True)
class DinoConfig:
    """Semantic stream: a frozen DINOv3 ViT from timm plus a learnable projection head (paper 3.2)."""

    model_name: str = "vit_small_patch16_dinov3"
    weights: str | None = None
    """Local weights file: Meta's DINOv3 .pth or a timm-format .safetensors/.pth. None: random init, with a
    loud warning and 'dino_weights: none (random init)' in the model's provenance."""
    depth: int | None = None
    """CPU-ONLY SHORTCUT: keep only the first `depth` transformer blocks (timm kwarg `depth`). None = the
    model's own depth (12 for ViT-S/16). Weights load into the kept blocks; the others are dropped."""
    input_scale: float = 1.0
    """Images are resized by this factor before DINO, then zero-padded (bottom/right) to a multiple of
    the patch size."""
    out_channels: int = 32
    head_hidden: int = 128
    """Hidden width of the 2-layer pointwise projection head; 0 = a single 1x1 conv."""
    layer: int = -1
    """Which block's output (negative = from the end) is taken, after the final norm."""
    input_norm: Literal["imagenet", "spec"] = "imagenet"
    """What the ViT is fed: 'imagenet' = the camera intensities in [0, 1] passed as `OmniDS.forward(...,
    dino_images=)` (RGB where the data has it, grey replicated to 3 channels), normalised with the ImageNet
    mean/std DINOv3 was trained with; without them the spec-7.3 network input as it is. 'spec' = version 1:
    always the spec-7.3 normalised input."""

    def __post_init__(self) -> None:
        _check(self.depth is None or self.depth >= 1, "dino.depth", "None or an integer >= 1", self.depth)
        _check(self.input_scale > 0, "dino.input_scale", "a positive factor", self.input_scale)
        _check(self.out_channels >= 1, "dino.out_channels", "an integer >= 1", self.out_channels)
        _check(self.head_hidden >= 0, "dino.head_hidden", "an integer >= 0", self.head_hidden)


@dataclass(frozen=True)
class StudentConfig:
    """The distilled encoder: a U-Net-style MobileNetV2 with two 1x1 heads (paper 3.6)."""

    backbone: str = "mobilenetv2_100"
    decoder_channels: tuple[int, ...] = (96, 64, 48, 32)
    """Decoder widths at strides 16, 8, 4, 2."""

    def __post_init__(self) -> None:
        _check(
            len(self.decoder_channels) == 4 and all(c >= 1 for c in self.decoder_channels),
            "student.decoder_channels",
            "4 positive widths (strides 16, 8, 4, 2)",
            self.decoder_channels,
        )


@dataclass(frozen=True)
class SimilarityConfig:
    """Spherical sweep, correlation profile and multi-view consensus volume (paper 3.4)."""

    features: Literal["cnn", "dino"] = "cnn"
    """Which feature map is swept (Table 3, 'Similarity' CNN / DINO)."""
    sweep_stride: int = 2
    """Spheres at the indices 0, stride, ... of the N hypotheses (spec 6.2: 96 of 192)."""
    reference_cameras: tuple[int, ...] | None = None
    """0-based cameras blended into the reference volume. None = automatic: the cameras ordered by azimuth
    around the rig's vertical axis starting at camera 0, every other one (0, 2, ... of that order); for the
    four-camera OmniMVS rig that is [0, 2], RomniStereo's cameras 1 and 3 (docs/model.md, N cameras)."""
    target_cameras: tuple[int, ...] | None = None
    """0-based cameras blended into the target volume. None = automatic: the other half of the azimuth
    order (1, 3, ...); [1, 3] on the four-camera rig. Give both or neither."""
    blend: Literal["everywhere", "both_valid"] = "everywhere"
    """How the learned per-voxel member weights act: 'everywhere' (RomniStereo) = the softmax over all
    members' logits weights every voxel, an invalid member contributing 0; 'both_valid' = version 1: the
    softmax runs over the valid members only, so a voxel seen by one member passes through unchanged."""
    blend_hidden: int = 32
    correlation: bool = True
    """The correlation profile S = <ref, tgt> / sqrt(C) (Table 4, 'Corr')."""
    spatial_aggregation: bool = True
    """The 2-D spatial aggregator on S (Table 4, '2D Aggr.')."""
    aggregator_layers: int = 3
    aggregator_channels: int = 16
    consensus: bool = True
    """The multi-view consensus volume (Tables 3 and 4, 'MVC')."""
    groups: int = 8
    variance: Literal["group", "channel"] = "group"
    """Cross-camera variance averaged within the correlation groups (G channels) or per channel (C)."""
    unet_channels: tuple[int, ...] = (16, 32, 48)
    """3-D U-Net widths at full, 1/2 and 1/4 volume resolution."""
    norm3d: Literal["batch", "instance", "none"] = "batch"
    pyramid_levels: int = 4
    radius: int = 4
    lookup: Literal["reference", "bin_centred"] = "reference"
    """Where the estimate x (sweep bins) reads pyramid level l: 'reference' = x / 2^l (RAFT-Stereo's
    CorrBlock1D, RomniStereo); 'bin_centred' = version 1: (x - (2^l - 1) / 2) / 2^l, the centre of the
    pooled bin that contains x."""

    def __post_init__(self) -> None:
        _check(self.sweep_stride >= 1, "similarity.sweep_stride", "an integer >= 1", self.sweep_stride)
        for name in ("reference_cameras", "target_cameras"):
            cams = getattr(self, name)
            _check(
                cams is None or (len(cams) >= 1 and len(set(cams)) == len(cams) and all(c >= 0 for c in cams)),
                f"similarity.{name}",
                "null (automatic) or distinct 0-based camera indices",
                cams,
            )
        _check(
            (self.reference_cameras is None) == (self.target_cameras is None),
            "similarity.reference_cameras / similarity.target_cameras",
            "both given or both null",
            (self.reference_cameras, self.target_cameras),
        )
        if self.reference_cameras is not None:
            _check(
                not set(self.reference_cameras) & set(self.target_cameras),
                "similarity.reference_cameras / similarity.target_cameras",
                "disjoint camera sets",
                (self.reference_cameras, self.target_cameras),
            )
        _check(
            self.correlation or self.consensus,
            "similarity.correlation / similarity.consensus",
            "at least one similarity volume enabled",
            (self.correlation, self.consensus),
        )
        _check(
            not self.spatial_aggregation or self.correlation,
            "similarity.spatial_aggregation",
            "false when similarity.correlation is false (it aggregates the correlation profile)",
            self.spatial_aggregation,
        )
        _check(self.aggregator_layers >= 2, "similarity.aggregator_layers", "an integer >= 2", self.aggregator_layers)
        _check(self.groups >= 1, "similarity.groups", "an integer >= 1", self.groups)
        _check(
            len(self.unet_channels) == 3 and all(c >= 1 for c in self.unet_channels),
            "similarity.unet_channels",
            "3 positive widths",
            self.unet_channels,
        )
        _check(self.pyramid_levels >= 1, "similarity.pyramid_levels", "an integer >= 1", self.pyramid_levels)
        _check(self.radius >= 0, "similarity.radius", "an integer >= 0", self.radius)


@dataclass(frozen=True)
class ContextConfig:
    """Dynamic context fusion, recomputed at every iteration (paper 3.3)."""

    use_cnn: bool = True
    """CNN features grid-sampled at the current estimate and fused by learned view weights (Table 3 'CNN')."""
    use_dino: bool = True
    """DINO features projected to the ERP (Table 3 'DINO')."""
    deformable: bool = True
    """Deformable cross-attention for the DINO features (Table 3 'Def.'); false = plain grid sampling with
    learned view weights, as for the CNN."""
    view_weight_mode: Literal["concat", "pooled"] = "concat"
    """'concat': Cam_weight sees the concatenation of all views (paper eq. 1; its first layer depends on the
    camera count). 'pooled': a scorer shared by the views sees [F_k; mean of the valid views], so the
    same weights serve any camera count."""
    view_weight_hidden: int = 64
    heads: int = 4
    points: int = 4
    depth_encoding_frequencies: int = 8
    bias_hidden: int = 16
    """Hidden width of the distortion-bias MLP b(r) (paper eq. 4)."""
    offset_init_px: float = 1.0
    """Initial sampling offsets: a ring of this radius, in DINO feature cells (Deformable DETR's init)."""

    def __post_init__(self) -> None:
        _check(
            self.use_cnn or self.use_dino,
            "context.use_cnn / context.use_dino",
            "at least one context stream enabled",
            (self.use_cnn, self.use_dino),
        )
        _check(
            not self.deformable or self.use_dino,
            "context.deformable",
            "false when context.use_dino is false (it attends over DINO features)",
            self.deformable,
        )
        _check(
            self.heads >= 1 and self.points >= 1,
            "context.heads / context.points",
            "integers >= 1",
            (self.heads, self.points),
        )


@dataclass(frozen=True)
class UpdateConfig:
    """Iterative refinement: motion encoder, ConvGRU, residual head, convex upsampling (paper 3.5)."""

    iters: int = 12
    """Default number of refinement iterations of `forward` (RomniStereo's 12; the paper does not say)."""
    hidden_dim: int = 64
    motion_dim: int = 128
    head_hidden: int = 128
    mask_hidden: int = 128
    init_index: float | None = None
    """Initial estimate in sweep-bin units; None = the midpoint D/2 (paper 4.2: 48 of 96)."""

    def __post_init__(self) -> None:
        _check(self.iters >= 1, "update.iters", "an integer >= 1", self.iters)
        _check(self.motion_dim >= 2, "update.motion_dim", "an integer >= 2", self.motion_dim)


@dataclass(frozen=True)
class ModelConfig:
    encoder: Literal["dual", "student"] = "dual"
    """'dual': CNN + frozen DINOv3 (training, the full model). 'student': the distilled MobileNetV2."""
    input: InputConfig = field(default_factory=InputConfig)
    erp: ErpConfig = field(default_factory=ErpConfig)
    cnn: CnnConfig = field(default_factory=CnnConfig)
    dino: DinoConfig = field(default_factory=DinoConfig)
    student: StudentConfig = field(default_factory=StudentConfig)
    similarity: SimilarityConfig = field(default_factory=SimilarityConfig)
    context: ContextConfig = field(default_factory=ContextConfig)
    update: UpdateConfig = field(default_factory=UpdateConfig)

    def __post_init__(self) -> None:
        if self.encoder == "student":
            _check(
                self.cnn.channels == self.dino.out_channels,
                "cnn.channels / dino.out_channels",
                "equal widths with the student encoder (one MobileNetV2 emits both maps)",
                (self.cnn.channels, self.dino.out_channels),
            )
        if self.context.use_cnn and self.context.use_dino:
            _check(
                self.cnn.channels == self.dino.out_channels,
                "cnn.channels / dino.out_channels",
                "equal widths when both context streams are fused (F_dino + Fuse([F_dino; F_cnn]))",
                (self.cnn.channels, self.dino.out_channels),
            )
        swept = self.cnn.channels if self.similarity.features == "cnn" else self.dino.out_channels
        _check(
            swept % self.similarity.groups == 0,
            "similarity.groups",
            f"a divisor of the swept feature width {swept}",
            self.similarity.groups,
        )
        if self.context.deformable:
            _check(
                self.dino.out_channels % self.context.heads == 0,
                "context.heads",
                f"a divisor of dino.out_channels {self.dino.out_channels}",
                self.context.heads,
            )

    # Which encoder streams the rest of the network reads: an ablation that needs no DINO builds none.
    @property
    def needs_cnn(self) -> bool:
        return self.context.use_cnn or self.similarity.features == "cnn"

    @property
    def needs_dino(self) -> bool:
        return self.context.use_dino or self.similarity.features == "dino"

    @property
    def dino_reads_intensities(self) -> bool:
        """The DINO stream wants the raw intensities in [0, 1] (RGB where the data has it) to normalise
        them the ImageNet way itself, next to the spec-7.3 network input (`OmniFrames(with_intensities=)`)."""
        return self.needs_dino and self.dino.input_norm == "imagenet"


@dataclass(frozen=True)
class LossConfig:
    """Training losses (omnids.losses)."""

    gamma: float = 0.9
    """Sequence-loss decay: iteration t of T has weight gamma^(T - t) (paper eq. 8)."""
    gamma_reference_iters: int | None = None
    """RAFT-Stereo's variant: gamma^(ref/T) so the weights do not depend on T (15 there). None = paper eq. 8."""
    distill_lambda_cnn: float = 1.0
    distill_lambda_dino: float = 10.0

    def __post_init__(self) -> None:
        _check(0 < self.gamma <= 1, "loss.gamma", "a number in (0, 1]", self.gamma)


@dataclass(frozen=True)
class OmniDSConfig:
    version: int = CONFIG_VERSION
    """Schema version (CONFIG_VERSION); a stored mapping without it is version 1 (see LEGACY_V1)."""
    preset: str = "paper"
    """Name of the preset this config was resolved from (informational)."""
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)


def _check(ok: bool, key: str, expected: str, got: Any) -> None:
    if not ok:
        raise OmniDSConfigError(f"config key '{key}': expected {expected}, got {got!r}")


# ==================================================================================================
# dict <-> dataclass, with type checks
# ==================================================================================================
def config_to_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain YAML/JSON-able values (tuples become lists)."""
    return typed.to_plain(cfg)


def with_version_defaults(data: dict[str, Any]) -> dict[str, Any]:
    """A copy of `data` in which a mapping of an older version (no `version` key: version 1) gets, for every
    field added after its version that it lacks, the value it behaved as (FIELDS_ADDED), and its `version`.
    A mapping of the current version is unchanged."""
    if not isinstance(data, dict):
        return data
    version = data.get("version", 1)
    tables = [FIELDS_ADDED[k] for k in sorted(FIELDS_ADDED) if k > version] if _is_version(version) else []
    if not tables and "version" in data:
        return data
    out = copy.deepcopy(data)
    for path, value in ((p, v) for table in tables for p, v in table.items()):
        node = out
        for key in path[:-1]:
            child = node.get(key)
            if child is None:
                child = node[key] = {}
            if not isinstance(child, dict):
                break  # a malformed section: the schema check below reports it
            node = child
        else:
            node.setdefault(path[-1], value)  # the earliest table's value wins: the oldest behaviour
    out["version"] = version
    return out


def _is_version(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= CONFIG_VERSION


def config_from_dict(data: dict[str, Any], source: str = "<dict>") -> OmniDSConfig:
    """Build and validate a config from a (possibly partial) mapping; missing keys take the defaults.

    A mapping without `version` is read as a version-1 config (what every checkpoint written before the
    fidelity fields stores), one of an older version with the old behaviour of every field added since: see
    `with_version_defaults`. Presets and `load_config` files get the current version when they do not name one.
    """
    _check(
        not isinstance(data, dict) or _is_version(data.get("version", 1)),
        "version",
        f"a schema version from 1 to {CONFIG_VERSION}",
        data.get("version") if isinstance(data, dict) else None,
    )
    return typed.from_mapping(OmniDSConfig, with_version_defaults(data), source=source, error=OmniDSConfigError)


def parse_override(text: str) -> tuple[list[str], Any]:
    """'model.context.deformable=false' -> (['model', 'context', 'deformable'], False). The value is YAML."""
    return typed.parse_override(text, OmniDSConfigError)


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply dotted overrides to a config mapping (a new mapping; the key must exist in the schema)."""
    return typed.apply_overrides(config_to_dict(OmniDSConfig()), data, overrides, OmniDSConfigError)


def _preset_text(name: str) -> tuple[str, str]:
    ref = resources.files("omnids") / "presets" / f"{name}.yaml"
    return ref.read_text(), f"omnids/presets/{name}.yaml"


def read_yaml_mapping(text: str, source: str) -> dict[str, Any]:
    """YAML text (safe_load) that must be a mapping at the top level -> a new dict; an empty text is {}.
    A bad text raises OmniDSConfigError naming `source` in one line."""
    try:
        data = typed.safe_load_yaml(text) or {}  # the one loader: alias bombs and deep nesting refused
    except yaml.YAMLError as e:
        raise OmniDSConfigError(f"{source}: not valid YAML ({typed.yaml_error_line(e)})") from None
    if not isinstance(data, dict):
        raise OmniDSConfigError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    return dict(data)


def load_config(preset: str | Path = "paper", overrides: list[str] | tuple[str, ...] = ()) -> OmniDSConfig:
    """A preset name (PRESET_NAMES) or a YAML file, then dotted `key=value` overrides.

    Example: load_config("tiny", ["model.context.deformable=false", "model.dino.weights=/data/dinov3.pth"]).
    """
    if str(preset) in PRESET_NAMES:
        text, source = _preset_text(str(preset))
        name = str(preset)
    else:
        p = Path(preset)
        if not p.is_file():
            raise OmniDSConfigError(f"config {str(preset)!r}: not a preset ({list(PRESET_NAMES)}) nor a file")
        text, source, name = p.read_text(), str(p), p.stem
    data = read_yaml_mapping(text, source)
    data.setdefault("preset", name)
    data.setdefault("version", CONFIG_VERSION)
    src = source + (f" with overrides {list(overrides)}" if overrides else "")
    return config_from_dict(apply_overrides(data, list(overrides)), src)


def dump_config(cfg: OmniDSConfig) -> str:
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=None, width=110)


def save_config(cfg: OmniDSConfig, path: str | Path) -> None:
    """Write the resolved config as YAML, atomically; `load_config(path)` reads it back equal."""
    atomic_write_bytes(path, dump_config(cfg).encode())
