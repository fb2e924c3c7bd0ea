"""OmniDS: dual-stream context fusion with similarity volumes and ConvGRU refinement (paper section 3).

The network is assembled by `omnids.factory.build_model(cfg, rig_config)` from already-built parts,
which this class checks. Inputs and outputs:

* images (B, N_cam, C, H, W) float, each camera normalised as spec 7.3 (zero mean, unit population std
  over its valid pixels, 0 at invalid pixels); C = 1 (grey) or 3 (use_rgb); H x W = the model's image
  size (the rig's, scaled by cfg.model.input.image_scale);
* masks (N_cam, H, W) or (B, N_cam, H, W) bool, True = invalid pixel (the mask%d.png content, spec 3.6);
* output: the list of per-iteration predictions, each (B, H_erp, W_erp) continuous inverse index over
  the N hypotheses (0 = infinity, N-1 = min depth) on the output ERP grid; `to_invdepth` converts to 1/m.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from rigsim import ErpGrid, InverseDepthIndex

from .context import ContextFusion
from .encoders import DualStreamEncoder, EncoderFeatures
from .student import StudentEncoder
from .update import UpdateBlock, convex_upsample
from .volumes import (
    ConsensusVolume,
    CorrelationVolume,
    FeatureSweep,
    build_depth_pyramid,
    lookup_depth_pyramid,
)


class OmniDS(nn.Module):
    """Keyword-only parts:

    encoder: DualStreamEncoder or StudentEncoder; sweep: FeatureSweep of the swept stream;
    similarity_stream: 'cnn' or 'dino' (which encoder output is swept); correlation / consensus:
    CorrelationVolume / ConsensusVolume or None (ablations, at least one); context: ContextFusion;
    state_conv: context -> initial hidden state; update: UpdateBlock; index: InverseDepthIndex of the rig;
    output_erp / inner_erp: ErpGrid of the output and of the refinement loop; num_cameras; image_hw;
    in_channels; levels / radius of the depth pyramids; iters: default iteration count;
    init_index: initial estimate in sweep bins; lookup: pyramid look-up positions ('reference' x / 2^l or
    'bin_centred', volumes.lookup_depth_pyramid); seam: ERP seam padding of the convex upsampling
    ('circular' or 'zeros', seam.py; the convolutions get theirs at construction); config: the resolved
    config mapping (stored as is).
    """

    def __init__(
        self,
        *,
        encoder: DualStreamEncoder | StudentEncoder,
        sweep: FeatureSweep,
        similarity_stream: str,
        correlation: CorrelationVolume | None,
        consensus: ConsensusVolume | None,
        context: ContextFusion,
        state_conv: nn.Module,
        update: UpdateBlock,
        index: InverseDepthIndex,
        output_erp: ErpGrid,
        inner_erp: ErpGrid,
        num_cameras: int,
        image_hw: tuple[int, int],
        in_channels: int,
        levels: int,
        radius: int,
        iters: int,
        init_index: float,
        lookup: str = "reference",
        seam: str = "circular",
        config: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if correlation is None and consensus is None:
            raise ValueError("OmniDS: at least one of correlation / consensus volumes is required")
        if similarity_stream not in ("cnn", "dino"):
            raise ValueError(f"OmniDS: similarity_stream must be 'cnn' or 'dino', got {similarity_stream!r}")
        width = getattr(encoder, f"{similarity_stream}_channels")
        if width is None:
            raise ValueError(f"OmniDS: the encoder has no {similarity_stream!r} stream to sweep")
        if context.cnn_weighting is not None and encoder.cnn_channels is None:
            raise ValueError("OmniDS: CNN context is on but the encoder has no CNN stream")
        if (context.dino_attention is not None or context.dino_weighting is not None) and encoder.dino_channels is None:
            raise ValueError("OmniDS: DINO context is on but the encoder has no DINO stream")
        expected_lookup = levels * (2 * radius + 1) * ((correlation is not None) + (consensus is not None))
        got_lookup = update.encoder.convc1.in_channels
        if got_lookup != expected_lookup:
            raise ValueError(
                f"OmniDS: the update block expects {got_lookup} look-up channels, the volumes give "
                f"{expected_lookup} ({levels} levels x {2 * radius + 1} per volume)"
            )
        factor = output_erp.height // inner_erp.height
        if (inner_erp.height * factor, inner_erp.width * factor) != output_erp.shape or factor != update.upsample:
            raise ValueError(
                f"OmniDS: output ERP {output_erp.shape} is not {update.upsample} x the inner ERP {inner_erp.shape}"
            )
        self.encoder = encoder
        self.sweep = sweep
        self.similarity_stream = similarity_stream
        self.correlation = correlation
        self.consensus = consensus
        self.context = context
        self.state_conv = state_conv
        self.update = update
        self.index = index
        self.output_erp, self.inner_erp = output_erp, inner_erp
        self.num_cameras, self.image_hw, self.in_channels = num_cameras, tuple(image_hw), in_channels
        self.levels, self.radius = levels, radius
        self.iters = iters
        self.init_index = float(init_index)
        self.lookup, self.seam = lookup, seam
        self.num_spheres = sweep.num_spheres
        self.depth_factor = index.num_invdepth / sweep.num_spheres  # 192 / 96 = 2 (spec 6.2)
        self.config = dict(config or {})

    # -- provenance --------------------------------------------------------------------------------
    @property
    def provenance(self) -> dict[str, str]:
        """What checkpoints and prediction records must store: encoder kind and DINO weight source
        ('dino_weights: none (random init)' when no file was given)."""
        return dict(self.encoder.provenance)

    # -- helpers -----------------------------------------------------------------------------------
    def _check_inputs(self, images: Tensor, masks: Tensor) -> Tensor:
        h, w = self.image_hw
        if (
            images.ndim != 5
            or images.shape[1] != self.num_cameras
            or images.shape[2] != self.in_channels
            or tuple(images.shape[-2:]) != (h, w)
        ):
            raise ValueError(
                f"OmniDS: images must be (B, {self.num_cameras}, {self.in_channels}, {h}, {w}) "
                f"(spec-7.3 normalised), got {tuple(images.shape)}"
            )
        if masks.dtype != torch.bool:
            raise ValueError(f"OmniDS: masks must be bool (True = invalid pixel), got {masks.dtype}")
        if masks.ndim == 3:
            masks = masks[None]
        if masks.ndim != 4 or masks.shape[1:] != (self.num_cameras, h, w) or masks.shape[0] not in (1, images.shape[0]):
            raise ValueError(
                f"OmniDS: masks must be ({self.num_cameras}, {h}, {w}) or (B, {self.num_cameras}, "
                f"{h}, {w}) bool, got {tuple(masks.shape)}"
            )
        return (~masks).expand(images.shape[0], -1, -1, -1).to(images.device)

    def encode(self, images: Tensor, dino_images: Tensor | None = None) -> EncoderFeatures:
        """Encoder features for distillation: cnn (B, N, C, H/2, W/2) and dino (B, N, C, H/16, W/16)
        (the projected DINO features, after the head); a student returns the same shapes."""
        return self.encoder(images, dino_images)

    def to_invdepth(self, inv_index: Tensor) -> Tensor:
        """Predicted index (any shape) -> inverse depth in 1/m (rigsim.InverseDepthIndex.index_to_invdepth),
        after the reference's clamp to [0, N - 1]."""
        return self.index.index_to_invdepth(inv_index.clamp(0, self.index.num_invdepth - 1))

    # -- forward -----------------------------------------------------------------------------------
    def forward(
        self,
        images: Tensor,
        masks: Tensor,
        iters: int | None = None,
        all_iterations: bool = True,
        dino_images: Tensor | None = None,
    ) -> list[Tensor]:
        """Run `iters` refinement steps (default cfg.model.update.iters).

        dino_images: optional (B, N_cam, 1 or 3, H, W) intensities in [0, 1] before the spec-7.3
        normalisation, for a DINO stream with dino.input_norm 'imagenet' (see dino.py); without them the
        DINO stream reads `images`.

        Returns the list of upsampled predictions (B, H_erp, W_erp), one per iteration (torchvision RAFT);
        with all_iterations=False only the final one is upsampled and returned (a list of length 1), which
        skips the intermediate mask heads at inference. Values are not clamped (the loss sees the raw
        estimate); use `predict` / `to_invdepth` for the clamped reference output.
        """
        iters = self.iters if iters is None else int(iters)
        if iters < 1:
            raise ValueError(f"OmniDS: iters must be >= 1, got {iters}")
        valid_image = self._check_inputs(images, masks)
        feats = self.encoder(images, dino_images)
        swept = feats.cnn if self.similarity_stream == "cnn" else feats.dino
        sweep = self.sweep(swept, valid_image)

        pyramids = []
        if self.correlation is not None:
            pyramids.append(build_depth_pyramid(self.correlation(sweep), self.levels))
        if self.consensus is not None:
            pyramids.append(build_depth_pyramid(self.consensus(sweep), self.levels))
        del sweep  # the per-camera volumes are no longer needed: free them before the loop

        b = images.shape[0]
        h, w = self.inner_erp.shape
        inv_index = images.new_full((b, 1, h, w), self.init_index)  # sweep-bin units
        context = self.context(inv_index, feats.cnn, feats.dino, valid_image)
        hidden = torch.tanh(self.state_conv(context))

        predictions = []
        for t in range(iters):
            inv_index = inv_index.detach()  # RAFT: no gradient through the estimate between iterations
            if t > 0:
                context = self.context(inv_index, feats.cnn, feats.dino, valid_image)
            lookups = torch.cat([lookup_depth_pyramid(p, inv_index, self.radius, self.lookup) for p in pyramids], 1)
            last = t == iters - 1
            hidden, delta, mask = self.update(
                hidden, torch.relu(context), lookups, inv_index, with_mask=all_iterations or last
            )
            inv_index = inv_index + delta
            if mask is not None:
                up = convex_upsample(inv_index, mask, self.update.upsample, self.depth_factor, self.seam)
                predictions.append(up[:, 0])
        return predictions

    @torch.no_grad()
    def predict(
        self, images: Tensor, masks: Tensor, iters: int | None = None, dino_images: Tensor | None = None
    ) -> Tensor:
        """Inference: final index (B, H_erp, W_erp) clamped to [0, N - 1] (RomniStereo test mode)."""
        pred = self.forward(images, masks, iters=iters, all_iterations=False, dino_images=dino_images)[-1]
        return pred.clamp(0, self.index.num_invdepth - 1)
