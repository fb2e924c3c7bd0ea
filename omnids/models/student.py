"""The distilled encoder: a U-Net-style MobileNetV2 with two 1x1 heads (paper 3.6).

It replaces both teacher streams at once: a 1/2-resolution map in place of the CNN features and a
1/16-resolution map in place of the projected DINO features, both with the teacher's widths and exactly
the teacher's shapes and sampling geometry (`cnn_grid`, `dino_grid`), so the rest of the network is
unchanged. Backbone: timm `mobilenetv2_100`, features_only, pretrained=False, strides 2, 4, 8, 16, 32.
"""

from __future__ import annotations

import math

import timm
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .encoders import EncoderFeatures
from .geometry import FeatureGrid


class _UpBlock(nn.Module):
    """Upsample x to the skip's size, concatenate, 3x3 conv + BN + ReLU."""

    def __init__(self, cin: int, cskip: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(cin + cskip, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
        )

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv(torch.cat([x, skip], 1))


class StudentEncoder(nn.Module):
    """images (B, N_cam, C, H, W) -> EncoderFeatures(cnn (B, N, C_out, ceil(H/2), ceil(W/2)),
    dino (B, N, C_out, *dino_grid.feature_hw)).

    Args (keyword-only):
        in_channels: 1 (grey) or 3.
        out_channels: width of both heads (the teacher's CNN and DINO widths).
        image_hw: camera image size.
        dino_grid: the teacher's DINO FeatureGrid (its feature size is the 1/16 head's output size).
        backbone: a timm MobileNetV2 name.
        decoder_channels: decoder widths at strides 16, 8, 4, 2.
    """

    def __init__(
        self,
        *,
        in_channels: int,
        out_channels: int,
        image_hw: tuple[int, int],
        dino_grid: FeatureGrid,
        backbone: str = "mobilenetv2_100",
        decoder_channels: tuple[int, ...] = (96, 64, 48, 32),
    ) -> None:
        super().__init__()
        self.backbone = timm.create_model(backbone, pretrained=False, features_only=True, in_chans=in_channels)
        reductions = self.backbone.feature_info.reduction()
        if reductions != [2, 4, 8, 16, 32]:
            raise ValueError(
                f"student.backbone {backbone!r}: expected feature strides [2, 4, 8, 16, 32], got {reductions}"
            )
        ch = self.backbone.feature_info.channels()  # [16, 24, 32, 96, 320] for mobilenetv2_100
        d16, d8, d4, d2 = decoder_channels
        self.up16 = _UpBlock(ch[4], ch[3], d16)
        self.up8 = _UpBlock(d16, ch[2], d8)
        self.up4 = _UpBlock(d8, ch[1], d4)
        self.up2 = _UpBlock(d4, ch[0], d2)
        self.head_dino = nn.Conv2d(d16, out_channels, 1)  # replaces F_dino (1/16)
        self.head_cnn = nn.Conv2d(d2, out_channels, 1)  # replaces F_cnn (1/2)
        self.image_hw = tuple(image_hw)
        self.out_channels = out_channels
        self._dino_grid = dino_grid
        self.backbone_name = backbone

    cnn_channels = property(lambda self: self.out_channels)
    dino_channels = property(lambda self: self.out_channels)

    @property
    def cnn_grid(self) -> FeatureGrid:
        h, w = self.image_hw
        return FeatureGrid.image_aligned(self.image_hw, ((h + 1) // 2, (w + 1) // 2))

    @property
    def dino_grid(self) -> FeatureGrid:
        return self._dino_grid

    @property
    def provenance(self) -> dict[str, str]:
        return {"encoder": f"student ({self.backbone_name})", "dino_weights": "not used (distilled student encoder)"}

    def _single(self, x: Tensor) -> tuple[Tensor, Tensor]:
        h, w = x.shape[-2:]
        # Pad to a multiple of 32 so every stride divides exactly, then crop back to the teacher's sizes.
        ph, pw = math.ceil(h / 32) * 32 - h, math.ceil(w / 32) * 32 - w
        f2, f4, f8, f16, f32 = self.backbone(F.pad(x, (0, pw, 0, ph)) if ph or pw else x)
        y16 = self.up16(f32, f16)
        y2 = self.up2(self.up4(self.up8(y16, f8), f4), f2)
        cnn = self.head_cnn(y2)[..., : (h + 1) // 2, : (w + 1) // 2]
        dino = self.head_dino(y16)
        target = self._dino_grid.feature_hw
        if tuple(dino.shape[-2:]) != tuple(target):
            hd, wd = math.ceil(h / 16), math.ceil(w / 16)
            dino = dino[..., :hd, :wd]
            if (hd, wd) != tuple(target):  # DINO input resized (dino.input_scale != 1)
                dino = F.interpolate(dino, size=target, mode="bilinear", align_corners=True)
        return cnn, dino

    def forward(self, images: Tensor, dino_images: Tensor | None = None) -> EncoderFeatures:
        """images (B, N_cam, C, H, W) spec-7.3 normalised; `dino_images` is accepted for the teacher's
        signature and not used (the student reads the network input only)."""
        b, n = images.shape[:2]
        cnn, dino = self._single(images.flatten(0, 1))
        return EncoderFeatures(cnn.unflatten(0, (b, n)), dino.unflatten(0, (b, n)))
