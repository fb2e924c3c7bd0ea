"""The one pair of checkpoint functions of omnids: `save_checkpoint` and `load_checkpoint`.

A model checkpoint holds the weights, the resolved config and the provenance (DINO weight source), plus
any extra entries of the caller (the training state of a run, its record, the step).
"""

from __future__ import annotations

import dataclasses
import io
import os
import warnings
from pathlib import Path
from typing import Any

import torch

from rigsim import RigConfig
from rigsim.config import atomic_write_bytes

from .config import config_from_dict
from .factory import build_model
from .models.encoders import DualStreamEncoder
from .models.network import OmniDS


def checkpoint_dict(model: OmniDS, **extra: Any) -> dict[str, Any]:
    """What a checkpoint holds: weights, the resolved config and the provenance (DINO weight source)."""
    return {"state_dict": model.state_dict(), "config": model.config, "provenance": model.provenance, **extra}


def save_checkpoint(path: str | os.PathLike, model: OmniDS, **extra: Any) -> None:
    """torch.save of `checkpoint_dict`, written atomically."""
    buf = io.BytesIO()
    torch.save(checkpoint_dict(model, **extra), buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike, rig_config: RigConfig, map_location: str | torch.device = "cpu"
                    ) -> tuple[OmniDS, dict[str, Any]]:
    """Rebuild the model of a checkpoint for `rig_config` and load its weights (the DINO weights come from
    the checkpoint itself, so the original weights file is not needed). Returns (model, checkpoint)."""
    path = Path(path)
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    for key in ("state_dict", "config", "provenance"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {str(path)!r}: missing '{key}' (expected a file of omnids.checkpoint.save_checkpoint)")
    cfg = config_from_dict(ckpt["config"], f"{path} config")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(
        cfg.model, dino=dataclasses.replace(cfg.model.dino, weights=None)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the random init is overwritten just below
        model = build_model(cfg, rig_config)
    model.load_state_dict(ckpt["state_dict"], strict=True)
    if isinstance(model.encoder, DualStreamEncoder) and model.encoder.dino is not None:
        model.encoder.dino.backbone.provenance = ckpt["provenance"].get("dino_weights", "unknown")
    model.config = dict(ckpt["config"])
    return model, ckpt
