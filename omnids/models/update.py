"""Iterative refinement (paper 3.5): motion encoder, ConvGRU, residual depth head and convex upsampling
(RAFT-Stereo / RomniStereo structure). Every spatial operation runs on ERP maps and takes `seam`
('circular': wraps at the 0/360 deg seam, see `seam.py`; 'zeros': version 1)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .seam import ErpConv2d, unfold3x3


class MotionEncoder(nn.Module):
    """Look-ups (B, L, h, w) and the current estimate (B, 1, h, w) -> motion feature (B, motion_dim, h, w),
    whose last channel is the estimate itself (RAFT-Stereo)."""

    def __init__(self, *, lookup_channels: int, motion_dim: int = 128, seam: str = "circular") -> None:
        super().__init__()
        c = max(motion_dim // 2, 1)
        self.convc1 = nn.Conv2d(lookup_channels, c, 1)
        self.convc2 = ErpConv2d(c, c, 3, padding=1, seam=seam)
        self.convd1 = ErpConv2d(1, c, 7, padding=3, seam=seam)
        self.convd2 = ErpConv2d(c, c, 3, padding=1, seam=seam)
        self.conv = ErpConv2d(2 * c, motion_dim - 1, 3, padding=1, seam=seam)
        self.out_channels = motion_dim

    def forward(self, lookups: Tensor, inv_index: Tensor) -> Tensor:
        cor = F.relu(self.convc2(F.relu(self.convc1(lookups))))
        dep = F.relu(self.convd2(F.relu(self.convd1(inv_index))))
        out = F.relu(self.conv(torch.cat([cor, dep], 1)))
        return torch.cat([out, inv_index], 1)


class ConvGRU(nn.Module):
    """h' = (1 - z) h + z tanh(conv_q([r h; x])), z, r = sigmoid(conv([h; x]))."""

    def __init__(self, *, hidden_dim: int, input_dim: int, kernel: int = 3, seam: str = "circular") -> None:
        super().__init__()
        pad = kernel // 2
        self.convz = ErpConv2d(hidden_dim + input_dim, hidden_dim, kernel, padding=pad, seam=seam)
        self.convr = ErpConv2d(hidden_dim + input_dim, hidden_dim, kernel, padding=pad, seam=seam)
        self.convq = ErpConv2d(hidden_dim + input_dim, hidden_dim, kernel, padding=pad, seam=seam)

    def forward(self, h: Tensor, x: Tensor) -> Tensor:
        hx = torch.cat([h, x], 1)
        z = torch.sigmoid(self.convz(hx))
        r = torch.sigmoid(self.convr(hx))
        q = torch.tanh(self.convq(torch.cat([r * h, x], 1)))
        return (1 - z) * h + z * q


class UpdateBlock(nn.Module):
    """One refinement step: motion encoding, GRU on [context; motion], residual head, upsampling mask."""

    def __init__(
        self,
        *,
        lookup_channels: int,
        context_dim: int,
        hidden_dim: int = 64,
        motion_dim: int = 128,
        head_hidden: int = 128,
        mask_hidden: int = 128,
        upsample: int = 2,
        seam: str = "circular",
    ) -> None:
        super().__init__()
        self.encoder = MotionEncoder(lookup_channels=lookup_channels, motion_dim=motion_dim, seam=seam)
        self.gru = ConvGRU(hidden_dim=hidden_dim, input_dim=context_dim + motion_dim, seam=seam)
        self.depth_head = nn.Sequential(
            ErpConv2d(hidden_dim, head_hidden, 3, padding=1, seam=seam),
            nn.ReLU(inplace=True),
            ErpConv2d(head_hidden, 1, 3, padding=1, seam=seam),
        )
        self.mask_head = nn.Sequential(
            ErpConv2d(hidden_dim, mask_hidden, 3, padding=1, seam=seam),
            nn.ReLU(inplace=True),
            nn.Conv2d(mask_hidden, 9 * upsample * upsample, 1),
        )
        self.upsample = upsample
        self.seam = seam

    def forward(
        self, hidden: Tensor, context: Tensor, lookups: Tensor, inv_index: Tensor, with_mask: bool = True
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """-> new hidden (B, hidden, h, w), residual (B, 1, h, w), upsampling logits (B, 9 s^2, h, w) or None."""
        motion = self.encoder(lookups, inv_index)
        hidden = self.gru(hidden, torch.cat([context, motion], 1))
        delta = self.depth_head(hidden)
        # RAFT's 0.25 scale on the mask logits balances their gradients against the residual's.
        mask = 0.25 * self.mask_head(hidden) if with_mask else None
        return hidden, delta, mask


def convex_upsample(
    inv_index: Tensor, mask_logits: Tensor, spatial: int, depth: float, seam: str = "circular"
) -> Tensor:
    """Convex upsampling (RAFT): every output pixel is a softmax-weighted combination of the 3x3
    neighbours of its source pixel, applied to the index scaled by `depth` (x2 along the depth-bin axis:
    sweep bin k is index depth * k of the N hypotheses, spec 6.2). The neighbours of border pixels come
    from `seam.unfold3x3`: across the seam and replicated at the latitude limits ('circular'), or zeros
    ('zeros', version 1: a constant index c reads about 2/3 c on the border and 4/9 c in the corners
    until the mask learns to avoid the padding).

    inv_index (B, 1, h, w), mask_logits (B, 9 s^2, h, w) -> (B, 1, s h, s w).
    """
    b, _, h, w = inv_index.shape
    s = spatial
    mask = torch.softmax(mask_logits.view(b, 1, 9, s, s, h, w), dim=2)
    neigh = unfold3x3(depth * inv_index, seam).view(b, 1, 9, 1, 1, h, w)
    up = (mask * neigh).sum(2)  # (B, 1, s, s, h, w)
    return up.permute(0, 1, 4, 2, 5, 3).reshape(b, 1, s * h, s * w)
