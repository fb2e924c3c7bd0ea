"""OmniDS network modules. One concept per file:

* `geometry`: contract pixels -> grid_sample coordinates, ERP-point projection, masked softmax, the
  automatic reference/target camera sets of an N-camera rig;
* `encoders`: the 18-layer residual CNN and the dual-stream encoder; `dino`: the frozen DINOv3 wrapper;
  `student`: the distilled MobileNetV2;
* `volumes`: feature sweep, reference/target blending of any number of cameras, correlation profile,
  consensus volume, depth pyramids; `seam`: padding of ERP maps at the 0/360 deg seam;
* `context`: dynamic context fusion (view weighting, deformable cross-attention);
* `update`: motion encoder, ConvGRU, heads, convex upsampling; `network`: OmniDS.

Build a model with `omnids.factory.build_model(cfg, rig_config)`.
"""

from .dino import RANDOM_INIT, DinoBackbone, DinoStream, DinoWeightsError, load_dino_weights
from .encoders import DualStreamEncoder, EncoderFeatures, ResidualCNN
from .network import OmniDS
from .student import StudentEncoder

__all__ = [
    "RANDOM_INIT",
    "DinoBackbone",
    "DinoStream",
    "DinoWeightsError",
    "load_dino_weights",
    "DualStreamEncoder",
    "EncoderFeatures",
    "ResidualCNN",
    "OmniDS",
    "StudentEncoder",
]
