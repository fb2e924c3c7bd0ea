"""rigsim.render: the Mitsuba 3 renderer of the rig contract (the only package that imports Mitsuba).

Modules (imported lazily: `import rigsim.render` imports neither Mitsuba nor the scenes package):

    variant     choose the Mitsuba variant (cuda_ad_rgb > llvm_ad_rgb > scalar_rgb), `mitsuba()`, doctor
    translate   scenes.Scene -> mi.load_dict (meshes, analytic shapes, BSDFs, textures, emitters)
    sensor      the whole rig as one Python mi.Sensor on one film; rays from the contract; pixel filters
    raycast     pixel-centre ray casts (scene.ray_intersect / ray_test) -> RayHits
    groundtruth ERP inverse depth, ids, normals, visibility / back-face / thin masks; fisheye range maps
    denoise     Open Image Denoise of the radiance, guided by albedo / normal AOVs of the same samples
    frame       RenderSettings (typed, render_settings_from_plain), RigRenderer (one frame), encode_frame, frame_record
    generate    `rigsim render`: datasets, resumable, reproducible, --jobs
    preview     `rigsim preview` contact sheet

The Mitsuba-free parts live in the core and are re-exported here: `rigsim.riginfo` (`rigsim info` /
`rigsim masks`) and `rigsim.extras` (file layout, EXR I/O, reader, writer and verification of the extra
ground truth).

Typical use::

    from rigsim.render import DatasetJob, SceneSource, RenderSettings, render_dataset
    render_dataset(DatasetJob(out=Path("data/demo"), rig_source="omnimvs-urban",
                              scene=SceneSource("things"), frames=(1, 2, 3), seed=0, scale=0.25))
"""

from __future__ import annotations

import importlib
from typing import Any

_CORE = {"riginfo", "extras"}
_EXPORTS = {
    "mitsuba": "variant",
    "choose_variant": "variant",
    "doctor_report": "variant",
    "VariantChoice": "variant",
    "VariantError": "variant",
    "ScalarFallbackWarning": "variant",
    "scene_to_mitsuba": "translate",
    "MitsubaScene": "translate",
    "ShapeTable": "translate",
    "PixelFilter": "sensor",
    "FilmLayout": "sensor",
    "make_rig_sensor": "sensor",
    "build_ray_table": "sensor",
    "RayCaster": "raycast",
    "RayHits": "raycast",
    "MeshOcclusion": "raycast",
    "RayExecutor": "ray_executor",
    "RayOptions": "ray_executor",
    "GroundTruthSettings": "groundtruth",
    "ErpGroundTruth": "groundtruth",
    "FisheyeGroundTruth": "groundtruth",
    "RigRays": "groundtruth",
    "erp_ground_truth": "groundtruth",
    "fisheye_ground_truth": "groundtruth",
    "narrow_regions": "groundtruth",
    "RenderSettings": "frame",
    "RenderSettingsError": "errors",
    "render_settings_from_plain": "frame",
    "oidn_denoise": "denoise",
    "RigRenderer": "frame",
    "FrameResult": "frame",
    "encode_frame": "frame",
    "DatasetJob": "generate",
    "SceneSource": "generate",
    "RenderSummary": "generate",
    "render_dataset": "generate",
    "frame_seeds": "generate",
    "contact_sheet": "preview",
    "render_preview": "preview",
    "rig_summary": "riginfo",
    "format_rig_summary": "riginfo",
    "camera_coverage": "riginfo",
    "write_masks_folder": "riginfo",
    "read_extra": "extras",
    "read_exr": "extras",
    "read_frame_record": "extras",
    "verify_frame": "extras",
    "bit_planes": "extras",
    "extra_relpath": "extras",
    "write_extra": "extras",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rigsim.render' has no attribute {name!r}")
    package = "rigsim" if module in _CORE else __name__
    return getattr(importlib.import_module(f"{package}.{module}"), name)
