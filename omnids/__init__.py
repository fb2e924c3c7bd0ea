"""omnids: the OmniDS network (dual-stream CNN + DINOv3 encoder, spherical sweep, correlation and consensus
volumes, dynamic context fusion, ConvGRU refinement), its distilled MobileNetV2 student, the classical
sweep baseline, training, distillation, prediction and the demo pipeline. See docs/model.md and
docs/training.md."""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import OmniDSConfig, OmniDSConfigError, load_config
from .factory import build_model
from .losses import distillation_loss, sequence_loss

__all__ = [
    "OmniDSConfig",
    "OmniDSConfigError",
    "load_config",
    "build_model",
    "CheckpointError",
    "load_checkpoint",
    "save_checkpoint",
    "distillation_loss",
    "sequence_loss",
]
