"""The semantic stream: a frozen DINOv3 ViT from timm and its learnable projection head (paper 3.2).

Weights never come from the network: `pretrained=False` always, and a user-supplied local file is
loaded through timm's own key conversion (`timm.models.eva.checkpoint_filter_fn`, which maps Meta's
DINOv3 names such as `storage_tokens` and `ls1.gamma` onto timm's). Accepted files:

* Meta's DINOv3 checkpoint (`dinov3_vits16_pretrain_lvd1689m-*.pth`), a flat state dict in Meta's names;
* a timm state dict (`model.safetensors` of the `timm/vit_small_patch16_dinov3.lvd1689m` hub repo, or a
  `.pth` of `timm_model.state_dict()`), optionally nested under 'state_dict' / 'model'.

Without a file the ViT is randomly initialised, a loud warning is emitted and the provenance reads
'none (random init)'. Frozen means: no parameter requires a gradient, the forward runs under no_grad,
and the module stays in eval mode even inside a `model.train()` call.

Images enter the ViT as follows (documented in docs/model.md, dino.input_norm):

* 'imagenet' (the default of new configs): DINOv3 was trained on RGB in [0, 1] normalised with the
  ImageNet mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225); the stream is fed exactly that when
  it is given the camera intensities in [0, 1] (mean / std from timm's `pretrained_cfg`) (`OmniDS.forward(..., dino_images=)`: RGB where the data
  has it, a grey image replicated to 3 channels). Given only the spec-7.3 network input (zero mean, unit
  variance per camera) there are no intensities to normalise, and the stream reads that input as it is
  (the 'spec' behaviour);
* 'spec' (version 1): the spec-7.3 normalised values, a grey image replicated to 3 channels.

Then the image is resized by `input_scale` (bilinear, antialiased) and zero-padded at the bottom and
right to a multiple of the patch size.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import re
import warnings
from pathlib import Path

import timm
import torch
import torch.nn.functional as F
from timm.models import eva as timm_eva
from torch import Tensor, nn

from omnicore.errors import UserError
from omnicore.files import sha256_file

from .geometry import FeatureGrid

_log = logging.getLogger(__name__)

RANDOM_INIT = "none (random init)"

INPUT_NORMS = ("imagenet", "spec")


class DinoWeightsError(UserError, ValueError):
    """A DINO weights file that cannot be used: the message names the file and what was expected."""


def _read_state_dict(path: Path) -> dict[str, Tensor]:
    try:
        sd = timm.models.load_state_dict(str(path), use_ema=False)
    except Exception as e:  # torch.load / safetensors give very different errors for a wrong file
        raise DinoWeightsError(
            f"DINO weights {str(path)!r}: cannot be read as a state dict ({type(e).__name__}: {e}); expected "
            "Meta's DINOv3 .pth or a timm .safetensors/.pth state dict"
        ) from None
    if not isinstance(sd, dict) or not sd or not all(isinstance(v, Tensor) for v in sd.values()):
        raise DinoWeightsError(f"DINO weights {str(path)!r}: expected a mapping of parameter names to tensors")
    return sd


def load_dino_weights(model: nn.Module, path: str | Path) -> str:
    """Load a local DINOv3 file into a timm DINOv3 `model` (strictly); returns the provenance string.

    When the model was built with fewer blocks (DinoConfig.depth, a CPU-only shortcut), the checkpoint's
    extra blocks are dropped and recorded in the provenance.
    """
    path = Path(path)
    if not path.is_file():
        raise DinoWeightsError(f"DINO weights {str(path)!r}: no such file")
    if not isinstance(model, timm_eva.Eva):
        raise DinoWeightsError(
            f"DINO weights {str(path)!r}: the backbone is a {type(model).__name__}, expected a timm DINOv3 (Eva) model"
        )
    raw = _read_state_dict(path)
    if "storage_tokens" in raw and any(k.startswith("blocks.") and k.endswith(".attn.qkv.bias") for k in raw):
        if not hasattr(model.blocks[0].attn, "q_bias"):
            # Meta's ViT-S/B/L checkpoints carry all-zero qkv biases that timm's non-'qkvb' models do not
            # have; timm's filter drops them (printing one line per block, which we keep out of the log).
            raw = {k: v for k, v in raw.items() if not k.endswith(".attn.qkv.bias")}
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            sd = timm_eva.checkpoint_filter_fn(raw, model)
    except Exception as e:  # timm's conversion fails on files of another architecture
        raise DinoWeightsError(
            f"DINO weights {str(path)!r}: timm's DINOv3 key conversion failed "
            f"({type(e).__name__}: {e}); expected Meta's DINOv3 .pth or a timm state dict"
        ) from None
    num_blocks = len(model.blocks)
    dropped = sorted(
        {int(k.split(".")[1]) for k in sd if k.startswith("blocks.") and int(k.split(".")[1]) >= num_blocks}
    )
    if dropped:
        sd = {k: v for k, v in sd.items() if not (k.startswith("blocks.") and int(k.split(".")[1]) >= num_blocks)}
    own = model.state_dict()
    wrong = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in sd.items()
        if k in own and tuple(v.shape) != tuple(own[k].shape)
    ]
    if wrong:
        raise DinoWeightsError(
            f"DINO weights {str(path)!r}: {len(wrong)} tensors have the wrong shape for timm model "
            f"{model.pretrained_cfg.get('architecture')!r} (width {model.embed_dim}), e.g. {wrong[:3]}; "
            "is it another model size? (check dino.model_name)"
        )
    result = model.load_state_dict(sd, strict=False)
    missing = [k for k in result.missing_keys if "rope" not in k]  # rope periods are recomputed by timm
    if missing or result.unexpected_keys:
        raise DinoWeightsError(
            f"DINO weights {str(path)!r}: does not match timm model {model.pretrained_cfg.get('architecture')!r} "
            f"({len(model.blocks)} blocks, width {model.embed_dim}): {len(missing)} missing keys "
            f"{missing[:4]}, {len(result.unexpected_keys)} unexpected keys {result.unexpected_keys[:4]}. "
            "Expected Meta's DINOv3 .pth or a timm state dict of the same model (check dino.model_name); "
            "Hugging Face transformers-format checkpoints (keys 'embeddings.*', 'layer.*') are not supported"
        )
    for name, value in model.state_dict().items():
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise DinoWeightsError(f"DINO weights {str(path)!r}: parameter {name!r} has non-finite values")
    note = f", kept blocks 0-{num_blocks - 1} of {num_blocks + len(dropped)}" if dropped else ""
    return f"{path.resolve()} (sha256 {sha256_file(path)[:16]}{note})"


def patch_size_of(model_name: str) -> int:
    """Patch size from a timm ViT name ('vit_small_patch16_dinov3' -> 16)."""
    m = re.search(r"patch(\d+)", model_name)
    if m is None:
        raise ValueError(f"dino.model_name {model_name!r}: cannot tell the patch size (expected '..._patchNN_...')")
    return int(m.group(1))


def dino_input_geometry(image_hw: tuple[int, int], patch: int, input_scale: float) -> FeatureGrid:
    """The patch-cell FeatureGrid of the DINO map for camera images of `image_hw` (see module docstring):
    resize by `input_scale`, zero-pad bottom/right to a multiple of `patch`."""
    resized = tuple(max(1, round(n * input_scale)) for n in image_hw)
    padded = tuple(math.ceil(n / patch) * patch for n in resized)
    return FeatureGrid.patch_cells(tuple(image_hw), resized, patch, tuple(n // patch for n in padded))


class DinoBackbone(nn.Module):
    """A frozen timm DINOv3 ViT that maps images (M, C, H, W) to patch features (M, D_vit, H', W').

    Args (keyword-only):
        model_name: a timm DINOv3 name, e.g. 'vit_small_patch16_dinov3' (timm.list_models('*dinov3*')).
        image_hw: size of the camera images the network is built for.
        weights: local weights file or None (random init + warning).
        depth: keep only this many blocks (CPU-only shortcut) or None.
        input_scale: resize factor before the ViT.
        layer: block whose (normed) output is returned, negative from the end.
        input_norm: 'imagenet' or 'spec' (module docstring).
    """

    def __init__(
        self,
        *,
        model_name: str,
        image_hw: tuple[int, int],
        weights: str | None = None,
        depth: int | None = None,
        input_scale: float = 1.0,
        layer: int = -1,
        input_norm: str = "imagenet",
    ) -> None:
        super().__init__()
        if input_norm not in INPUT_NORMS:
            raise ValueError(f"dino.input_norm {input_norm!r}: expected one of {INPUT_NORMS}")
        self.input_norm = input_norm
        if model_name not in timm.list_models("*dinov3*"):
            raise ValueError(
                f"dino.model_name {model_name!r}: expected one of timm's DINOv3 models {timm.list_models('*dinov3*')}"
            )
        kwargs = {"depth": depth} if depth is not None else {}
        self.vit = timm.create_model(model_name, pretrained=False, num_classes=0, dynamic_img_size=True, **kwargs)
        self.model_name = model_name
        self.layer = layer
        if not -len(self.vit.blocks) <= layer < len(self.vit.blocks):
            raise ValueError(f"dino.layer {layer}: the ViT has {len(self.vit.blocks)} blocks")
        if weights is None:
            warnings.warn(
                f"DINOv3 '{model_name}' has NO pretrained weights (random init): the semantic stream is "
                "meaningless until you pass model.dino.weights=PATH (Meta .pth or timm safetensors)",
                UserWarning,
                stacklevel=2,
            )
            self.provenance = RANDOM_INIT
        else:
            self.provenance = load_dino_weights(self.vit, weights)
        self.vit.requires_grad_(False)
        self.vit.eval()
        # The normalisation DINOv3 was trained with, as timm records it (ImageNet mean / std).
        cfg = self.vit.pretrained_cfg
        self.register_buffer("imagenet_mean", torch.tensor(cfg["mean"]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("imagenet_std", torch.tensor(cfg["std"]).view(1, 3, 1, 1), persistent=False)

        self.patch = int(self.vit.patch_embed.patch_size[0])
        self.image_hw = (int(image_hw[0]), int(image_hw[1]))
        self.resized_hw = tuple(max(1, round(n * input_scale)) for n in self.image_hw)
        self.padded_hw = tuple(math.ceil(n / self.patch) * self.patch for n in self.resized_hw)
        self.feature_hw = tuple(n // self.patch for n in self.padded_hw)
        self.embed_dim = int(self.vit.embed_dim)
        self.feature_grid = dino_input_geometry(self.image_hw, self.patch, input_scale)

    def train(self, mode: bool = True) -> DinoBackbone:
        """Frozen: the ViT stays in eval mode whatever `mode` is."""
        super().train(mode)
        self.vit.eval()
        return self

    def prepare(self, images: Tensor, intensities: bool = False) -> Tensor:
        """(M, 1 or 3, H, W) images -> (M, 3, H_pad, W_pad) ViT input (see module docstring).

        intensities=False: spec-7.3 normalised images, fed as they are; True: intensities in [0, 1], which
        are ImageNet-normalised (only with input_norm 'imagenet')."""
        if images.shape[1] == 1:
            images = images.expand(-1, 3, -1, -1)
        if intensities:
            if self.input_norm != "imagenet":
                raise ValueError("DinoBackbone: intensities are only read with dino.input_norm 'imagenet'")
            images = (images - self.imagenet_mean.to(images.dtype)) / self.imagenet_std.to(images.dtype)
        if tuple(images.shape[-2:]) != self.resized_hw:
            images = F.interpolate(images, size=self.resized_hw, mode="bilinear", align_corners=False, antialias=True)
        pad_h = self.padded_hw[0] - self.resized_hw[0]
        pad_w = self.padded_hw[1] - self.resized_hw[1]
        return F.pad(images, (0, pad_w, 0, pad_h)) if pad_h or pad_w else images

    def forward(self, images: Tensor, intensities: bool = False) -> Tensor:
        """(M, C, H, W) -> (M, embed_dim, H_pad / p, W_pad / p) normed patch features, no gradient
        (`intensities`: see `prepare`)."""
        x = self.prepare(images, intensities)
        index = self.layer % len(self.vit.blocks)
        with torch.no_grad():
            feats = self.vit.forward_intermediates(
                x, indices=[index], norm=True, output_fmt="NCHW", intermediates_only=True
            )
        return feats[0]


class DinoStream(nn.Module):
    """Frozen DINOv3 + learnable projection head: images (M, C, H, W) -> F_dino (M, out_channels, H/16, W/16)."""

    def __init__(self, *, backbone: DinoBackbone, out_channels: int, head_hidden: int) -> None:
        super().__init__()
        self.backbone = backbone
        d = backbone.embed_dim
        if head_hidden > 0:
            self.head = nn.Sequential(nn.Conv2d(d, head_hidden, 1), nn.GELU(), nn.Conv2d(head_hidden, out_channels, 1))
        else:
            self.head = nn.Conv2d(d, out_channels, 1)
        self.out_channels = out_channels

    @property
    def feature_grid(self) -> FeatureGrid:
        return self.backbone.feature_grid

    def forward(self, images: Tensor, intensities: bool = False) -> Tensor:
        return self.head(self.backbone(images, intensities))
