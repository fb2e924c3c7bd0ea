"""Training losses: the sequence loss of the paper (eq. 8) and the feature-distillation loss (paper 3.6)."""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from .models.encoders import EncoderFeatures


class SequenceLoss(NamedTuple):
    loss: Tensor
    """Scalar: sum_t w_t * mean over valid pixels of |pred_t - gt| (differentiable)."""
    per_iteration: Tensor
    """(T,) the unweighted mean L1 of each iteration (detached), in index units."""
    num_valid: int
    """Number of valid pixels in the batch (the mean's denominator)."""


def sequence_weights(num_predictions: int, gamma: float = 0.9, reference_iters: int | None = None) -> Tensor:
    """w_t = gamma^(T - t) for t = 1..T (paper eq. 8). With `reference_iters` (RAFT-Stereo uses 15) the
    decay is gamma^(reference_iters / T) instead, so the weights do not depend on T."""
    g = gamma if reference_iters is None else gamma ** (reference_iters / num_predictions)
    return g ** torch.arange(num_predictions - 1, -1, -1, dtype=torch.float64)


def sequence_loss(
    predictions: list[Tensor], gt_index: Tensor, valid: Tensor, gamma: float = 0.9, reference_iters: int | None = None
) -> SequenceLoss:
    """L = sum_t gamma^(T - t) ||pred_t - gt||_1 over valid pixels (paper eq. 8, after RAFT-Stereo).

    predictions: list of (B, H, W) upsampled inverse indices (OmniDS.forward); gt_index (B, H, W) the GT
    index (rigsim.gt_index_and_valid, spec 6.3); valid (B, H, W) bool. The L1 is averaged over all valid
    pixels of the batch; with no valid pixel the loss is 0 (still connected to the graph).
    """
    if not predictions:
        raise ValueError("sequence_loss: no predictions")
    if valid.dtype != torch.bool:
        raise ValueError(f"sequence_loss: valid must be bool, got {valid.dtype}")
    for t, p in enumerate(predictions):
        if p.shape != gt_index.shape or p.shape != valid.shape:
            raise ValueError(
                f"sequence_loss: prediction {t} has shape {tuple(p.shape)}, gt {tuple(gt_index.shape)}, "
                f"valid {tuple(valid.shape)}: expected all (B, H, W) on the output ERP grid"
            )
    weights = sequence_weights(len(predictions), gamma, reference_iters)
    num_valid = int(valid.sum())
    gt = torch.where(valid, gt_index, torch.zeros_like(gt_index))  # invalid GT (e.g. -1 holes) never enters
    denom = max(num_valid, 1)
    total = predictions[0].new_zeros(())
    per_iter = []
    for w, p in zip(weights.tolist(), predictions):
        l1 = ((p - gt).abs() * valid).sum() / denom
        total = total + w * l1
        per_iter.append(l1.detach())
    return SequenceLoss(total, torch.stack(per_iter), num_valid)


class DistillationLoss(NamedTuple):
    loss: Tensor
    cnn_mse: Tensor
    dino_mse: Tensor


def distillation_loss(
    student: EncoderFeatures, teacher: EncoderFeatures, lambda_cnn: float = 1.0, lambda_dino: float = 10.0
) -> DistillationLoss:
    """lambda_cnn MSE(F_cnn^s, F_cnn^t) + lambda_dino MSE(F_dino^s, F_dino^t) (paper 3.6, lambdas 1 and 10).

    Teacher features are detached (the teachers are frozen during distillation)."""
    for name in ("cnn", "dino"):
        s, t = getattr(student, name), getattr(teacher, name)
        if s is None or t is None:
            raise ValueError(
                f"distillation_loss: the {name!r} features are missing from the "
                f"{'student' if s is None else 'teacher'} (the teacher must have both streams)"
            )
        if s.shape != t.shape:
            raise ValueError(
                f"distillation_loss: {name} shapes differ: student {tuple(s.shape)}, teacher {tuple(t.shape)}"
            )
    cnn = F.mse_loss(student.cnn, teacher.cnn.detach())
    dino = F.mse_loss(student.dino, teacher.dino.detach())
    return DistillationLoss(lambda_cnn * cnn + lambda_dino * dino, cnn.detach(), dino.detach())
