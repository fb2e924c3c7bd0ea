"""The two training tasks that share one loop (omnids.engine): supervised training and distillation.

A task says what is trained, the loss of a batch, and how its result is exported as a model checkpoint
that `omnids predict` and `omnids train --init` read (omnids.checkpoint.save_checkpoint format).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from rigsim import RigConfig

from . import factory
from .checkpoint import save_checkpoint
from .losses import distillation_loss, sequence_loss
from .models.network import OmniDS


class SupervisedTask:
    """Sequence loss (paper eq. 8) on the upsampled inverse index over the valid GT pixels."""

    name = "train"

    def __init__(self, model: nn.Module, gamma: float = 0.9, reference_iters: int | None = None) -> None:
        self.model = model
        self.gamma = gamma
        self.reference_iters = reference_iters

    def trainable(self) -> nn.Module:
        return self.model

    def loss(
        self, module: nn.Module, batch: dict[str, Any], iters: int | None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        extra = {"dino_images": batch["intensities"]} if "intensities" in batch else {}  # an ImageNet DINO stream
        preds = module(batch["images"], batch["invalid"], iters=iters, **extra)  # list of (B, h, w) inverse index
        out = sequence_loss(
            preds, batch["gt_index"], batch["gt_valid"], gamma=self.gamma, reference_iters=self.reference_iters
        )
        return out.loss, {"l1_last_index": float(out.per_iteration[-1])}

    def export(self, path: Path, **extra: Any) -> None:
        if isinstance(self.model, OmniDS):
            save_checkpoint(path, self.model, **extra)


class DistillTask:
    """Feature-level MSE from the frozen dual-stream teacher encoder to the student (paper 3.6, eq. 9).
    Only the student is optimised; the exported model is the teacher network with the student in place of
    both streams (factory.student_from_teacher), ready for end-to-end fine-tuning."""

    name = "distill"

    def __init__(
        self,
        teacher: OmniDS,
        student_encoder: nn.Module,
        rig_config: RigConfig,
        lambda_cnn: float = 1.0,
        lambda_dino: float = 10.0,
    ) -> None:
        self.teacher = teacher.eval()
        for p in self.teacher.parameters():
            p.requires_grad_(False)
        self.student = student_encoder
        self.rig_config = rig_config
        self.lambda_cnn, self.lambda_dino = lambda_cnn, lambda_dino

    def trainable(self) -> nn.Module:
        return self.student

    def loss(
        self, module: nn.Module, batch: dict[str, Any], iters: int | None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        images = batch["images"]
        self.teacher.to(images.device).eval()
        with torch.no_grad():
            target = self.teacher.encode(images, batch.get("intensities"))
        out = distillation_loss(module(images), target, self.lambda_cnn, self.lambda_dino)
        return out.loss, {"mse_cnn": float(out.cnn_mse), "mse_dino": float(out.dino_mse)}

    def export(self, path: Path, **extra: Any) -> None:
        model = factory.student_from_teacher(self.teacher, self.student, self.rig_config)
        save_checkpoint(path, model, **extra)
