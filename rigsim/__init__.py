"""rigsim: the rig contract (camera models, rig poses, ERP geometry, inverse-depth index, OmniMVS
config and dataset layout, the typed `rigsim:` section (`rigsim.section`), the extras reader/writer
(`rigsim.extras`), rig summaries (`rigsim.riginfo`)) and, in `rigsim.render` only, the Mitsuba 3 renderer.

`import rigsim` never imports Mitsuba (nor torch): the geometry here is shared by the renderer,
the network and the benchmark. Spec: shared/spec/omnimvs-format.md.
"""

from omnicore.errors import UnsafePathError, UserError

from ._xp import EPS
from .cameras import (
    CAMERA_MODELS,
    CameraError,
    CameraModel,
    DoubleSphereCamera,
    EquidistantCamera,
    KannalaBrandtCamera,
    OcamCamera,
    camera_from_params,
    fit_inv_poly,
    fit_poly,
)
from .config import CameraEntry, ConfigError, RigConfig, read_config, write_config
from .dataset import (
    MAX_FRAMES,
    OFFICIAL_SPLITS,
    DatasetError,
    DatasetLock,
    DatasetWriter,
    FrameSpecError,
    OmniMVSDataset,
    parse_frame_spec,
    read_invdepth_tiff,
    write_invdepth_tiff,
)
from .erp import ERP_PRESETS, ErpGrid
from .invdepth import (
    InverseDepthIndex,
    crop_gt_rows,
    gt_index_and_valid,
    invdepth_to_range,
    range_to_invdepth,
)
from .presets import PRESET_NAMES, equidistant_ring, load_rig
from .rig import Pose, Rig
from .section import RigsimSection, resolve_gt_grid

__version__ = "0.1.0"

__all__ = [
    "EPS",
    "CAMERA_MODELS",
    "CameraError",
    "CameraModel",
    "DoubleSphereCamera",
    "EquidistantCamera",
    "KannalaBrandtCamera",
    "OcamCamera",
    "camera_from_params",
    "fit_inv_poly",
    "fit_poly",
    "CameraEntry",
    "ConfigError",
    "RigConfig",
    "read_config",
    "write_config",
    "OFFICIAL_SPLITS",
    "DatasetError",
    "DatasetWriter",
    "OmniMVSDataset",
    "parse_frame_spec",
    "read_invdepth_tiff",
    "write_invdepth_tiff",
    "ERP_PRESETS",
    "ErpGrid",
    "InverseDepthIndex",
    "crop_gt_rows",
    "gt_index_and_valid",
    "invdepth_to_range",
    "range_to_invdepth",
    "PRESET_NAMES",
    "equidistant_ring",
    "load_rig",
    "Pose",
    "Rig",
    "UserError",
    "UnsafePathError",
    "MAX_FRAMES",
    "DatasetLock",
    "FrameSpecError",
    "RigsimSection",
    "resolve_gt_grid",
]
