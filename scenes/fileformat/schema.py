"""The scene format's vocabulary: version, axis conventions, units and the keys each section allows."""

from __future__ import annotations

import numpy as np

from ..model import (
    SceneError,
)

SCENE_FORMAT_VERSION = "omnirig-scene/1"

#: file-frame -> project-frame rotations (project: X right, Y down, Z forward)
UP_AXES: dict[str, np.ndarray] = {
    "-y": np.eye(3),  # the project frame itself
    "+y": np.diag([1.0, -1.0, -1.0]),  # Y up, Z towards the viewer (OpenGL / glTF / OBJ)
    "+z": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),  # Z up, Y forward (Blender, many STL)
    "-z": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),  # Z down, Y backward
}

#: length units -> metres
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0, "in": 0.0254, "ft": 0.3048}

MAX_SCENE_OBJECTS = 65535
"""Most objects and area lights a scene holds: each takes one instance id of the uint16 instance maps."""
MAX_SCENE_FILE_BYTES = 16 * 1024 * 1024
"""Largest scene file read (a scene of thousands of objects is well under a megabyte; meshes live in their own
files)."""

RANDOM_KEYS = ("uniform", "loguniform", "normal", "randint", "choice")

TOP_KEYS = (
    "format",
    "name",
    "description",
    "up_axis",
    "bounds",
    "film_gain",
    "rig",
    "textures",
    "materials",
    "objects",
    "lights",
    "validate",
)
SHAPE_KEYS = {
    "box": ("size",),
    "sphere": ("radius", "subdivisions"),
    "cylinder": ("radius", "height", "sections"),
    "capsule": ("radius", "height"),
    "cone": ("radius", "height", "sections"),
    "torus": ("major_radius", "minor_radius"),
    "plane": ("size",),
    "mesh": ("file", "units", "up_axis", "origin"),
}
OBJECT_KEYS = (
    "name",
    "shape",
    "transform",
    "material",
    "semantic_class",
    "tags",
    "instance_id",
    "uv_mapping",
    "uv_axis",
    "uv_scale_m",
    "smooth",
    "watertight",
    "repeat",
    "probability",
)
MATERIAL_KEYS = (
    "type",
    "albedo",
    "texture",
    "roughness",
    "ior",
    "metal",
    "specular_tint",
    "emission",
    "two_sided",
    "metallic",
    "specular",
    "library",
    "resolution",
)
LIGHT_KEYS = {
    "sun": ("type", "direction", "elevation_deg", "azimuth_deg", "irradiance", "angular_diameter_deg"),
    "environment": ("type", "radiance", "sky"),
    "point": ("type", "position", "intensity"),
    "sunsky": (
        "type",
        "direction",
        "elevation_deg",
        "azimuth_deg",
        "turbidity",
        "ground_albedo",
        "sun_scale",
        "sky_scale",
    ),
    "area": ("type", "name", "size", "transform", "radiance", "two_sided", "instance_id", "probability"),
}
SKY_KEYS = ("zenith", "horizon", "ground", "sun_direction", "glow", "glow_exponent", "resolution")
RIG_KEYS = ("transform", "radius_m", "clearance_m", "camera_centres")
TRANSFORM_KEYS = ("translate", "rotate_deg", "scale", "matrix")
UV_MAPPINGS = ("auto", "box", "planar", "fit", "cylindrical", "spherical", "file")


def up_axis_matrix(up_axis: str) -> np.ndarray:
    """3x3 rotation from a frame whose up is ``up_axis`` into the project frame."""
    if up_axis not in UP_AXES:
        raise SceneError(f"up_axis must be one of {list(UP_AXES)}, got {up_axis!r}")
    return UP_AXES[up_axis]
