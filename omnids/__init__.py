"""omnids: the OmniDS network (dual-stream CNN + DINOv3 encoder, spherical sweep, correlation and consensus
volumes, dynamic context fusion, ConvGRU refinement), its distilled MobileNetV2 student, the classical
sweep baseline, training, distillation, prediction and the demo pipeline. See docs/model.md and
docs/training.md.

The names below are imported on first use (PEP 562), so that `import omnids.config` or a CLI that rejects a
typo does not pay for importing torch and timm."""

from importlib import import_module

_LAZY = {
    "CheckpointError": "checkpoint",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "OmniDSConfig": "config",
    "OmniDSConfigError": "config",
    "load_config": "config",
    "build_model": "factory",
    "distillation_loss": "losses",
    "sequence_loss": "losses",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'omnids' has no attribute {name!r}")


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
