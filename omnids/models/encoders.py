"""Feature encoders: the geometric CNN stream and the dual-stream encoder (paper 3.2).

Every encoder maps images (B, N_cam, C, H, W) to `EncoderFeatures`:

* `cnn`: (B, N_cam, C_cnn, ceil(H/2), ceil(W/2)), sampled with an image-aligned grid (spec 3.2);
* `dino`: (B, N_cam, C_dino, H_pad/16, W_pad/16), sampled with a patch-cell grid (see FeatureGrid).

A stream the configuration does not use (e.g. no DINO in the Table-3 ablation (b)) is None.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from .dino import DinoStream
from .geometry import FeatureGrid


class EncoderFeatures(NamedTuple):
    cnn: Tensor | None
    """(B, N_cam, C, H/2, W/2) geometric features, or None."""
    dino: Tensor | None
    """(B, N_cam, C, H/16, W/16) projected semantic features, or None."""


def norm2d(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=True)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm {kind!r}: expected 'batch', 'instance' or 'none'")


class ConvNormAct(nn.Module):
    """conv -> norm -> (+ residual) -> ReLU (the OmniMVS/RomniStereo `Conv2D` unit)."""

    def __init__(
        self,
        cin: int,
        cout: int,
        kernel: int,
        stride: int = 1,
        dilation: int = 1,
        norm: str = "batch",
        act: bool = True,
    ) -> None:
        super().__init__()
        pad = dilation * (kernel - 1) // 2
        self.conv = nn.Conv2d(cin, cout, kernel, stride, pad, dilation=dilation, bias=norm == "none")
        self.norm = norm2d(norm, cout)
        self.act = act

    def forward(self, x: Tensor, residual: Tensor | None = None) -> Tensor:
        x = self.norm(self.conv(x))
        if residual is not None:
            x = x + residual
        return torch.relu(x) if self.act else x


class ResidualCNN(nn.Module):
    """The 18-layer residual CNN of OmniMVS / RomniStereo (paper 3.2, "18-layer residual CNN").

    conv1: 5x5 stride 2 (-> 1/2 resolution); conv2-11: five residual pairs of 3x3; conv12-17: residual
    pairs with dilation 2, 3, 4; conv18: 3x3 without norm or activation. Shared across cameras.
    Input (M, C_in, H, W) -> (M, channels, ceil(H/2), ceil(W/2)); output cell j is centred on pixel 2j.
    """

    def __init__(self, *, in_channels: int, channels: int = 32, norm: str = "batch") -> None:
        super().__init__()
        layers = [ConvNormAct(in_channels, channels, 5, stride=2, norm=norm)]
        layers += [ConvNormAct(channels, channels, 3, norm=norm) for _ in range(10)]
        for d in (2, 3, 4):
            layers += [ConvNormAct(channels, channels, 3, dilation=d, norm=norm) for _ in range(2)]
        layers.append(nn.Conv2d(channels, channels, 3, padding=1))
        self.layers = nn.ModuleList(layers)
        self.out_channels = channels

    def forward(self, x: Tensor) -> Tensor:
        x = self.layers[0](x)
        for i in range(1, 17, 2):  # 8 residual pairs (layers 2-17)
            x = self.layers[i + 1](self.layers[i](x), residual=x)
        return self.layers[17](x)


def _per_camera(fn, images: Tensor) -> Tensor:
    """Apply a per-image module to (B, N, C, H, W) as one batch of B*N images; returns (B, N, ...)."""
    b, n = images.shape[:2]
    out = fn(images.flatten(0, 1))  # (B*N, C', H', W')
    return out.unflatten(0, (b, n))


class DualStreamEncoder(nn.Module):
    """CNN stream + DINO stream (either may be None when no part of the network reads it)."""

    def __init__(self, *, cnn: ResidualCNN | None, dino: DinoStream | None, image_hw: tuple[int, int]) -> None:
        super().__init__()
        if cnn is None and dino is None:
            raise ValueError("DualStreamEncoder: at least one of cnn / dino is required")
        self.cnn = cnn
        self.dino = dino
        self.image_hw = tuple(image_hw)

    @property
    def cnn_channels(self) -> int | None:
        return None if self.cnn is None else self.cnn.out_channels

    @property
    def dino_channels(self) -> int | None:
        return None if self.dino is None else self.dino.out_channels

    @property
    def cnn_grid(self) -> FeatureGrid | None:
        if self.cnn is None:
            return None
        h, w = self.image_hw
        return FeatureGrid.image_aligned(self.image_hw, ((h + 1) // 2, (w + 1) // 2))

    @property
    def dino_grid(self) -> FeatureGrid | None:
        return None if self.dino is None else self.dino.feature_grid

    @property
    def provenance(self) -> dict[str, str]:
        if self.dino is None:
            return {"encoder": "dual", "dino_weights": "not used (no DINO stream in this configuration)"}
        return {
            "encoder": "dual",
            "dino_model": self.dino.backbone.model_name,
            "dino_weights": self.dino.backbone.provenance,
        }

    def forward(self, images: Tensor, dino_images: Tensor | None = None) -> EncoderFeatures:
        """images (B, N_cam, C, H, W) spec-7.3 normalised -> EncoderFeatures. dino_images: optional
        (B, N_cam, 1 or 3, H, W) intensities in [0, 1] for the DINO stream (dino.py, input_norm)."""
        cnn = _per_camera(self.cnn, images) if self.cnn is not None else None
        dino = None
        if self.dino is not None:
            if dino_images is not None and self.dino.backbone.input_norm == "imagenet":
                dino = _per_camera(lambda x: self.dino(x, intensities=True), dino_images)
            else:
                dino = _per_camera(self.dino, images)
        return EncoderFeatures(cnn, dino)
