"""scenes: renderer-agnostic scene model, procedural generators and a scene file format.

No rendering code lives here and nothing imports Mitsuba: ``rigsim.render`` translates a
:class:`Scene` (plain dataclasses of numpy arrays, floats and tuples) into a renderer.

Quick start::

    import numpy as np, scenes
    scene = scenes.build_scene("urban", {"weather": "sunset"}, np.random.default_rng(3))
    print(scene.summary(), scene.content_hash())
    scene = scenes.load_scene_file("my_scene.yaml", np.random.default_rng(0))

Modules
-------
:mod:`scenes.model`       dataclasses (Scene, SceneObject, Material, Texture, lights),
                          SEMANTIC_CLASSES, SceneError, hashing; the conventions
                          (frame, UVs, colour spaces, light units, ERP) are documented there
:mod:`scenes.geometry`    transforms, primitives, UV mappings, area-light rectangles
:mod:`scenes.textures`    procedural textures, sRGB helpers, gradient sky images
:mod:`scenes.validate`    validate_scene / find_problems, default_rig_centres
:mod:`scenes.registry`    list_generators, build_scene, param declarations
:mod:`scenes.generators`  things, house, urban, stress, analytic
:mod:`scenes.fileformat`  load_scene_file (YAML scene format, see docs/scene-format.md)
:mod:`scenes.examples`    the example scene file and a writer for its assets
"""

__version__ = "0.1.0"

from .fileformat import SCENE_FORMAT_VERSION, load_scene_dict, load_scene_file
from .geometry import make_area_light
from .model import (
    KNOWN_TAGS,
    MATERIAL_KINDS,
    SEMANTIC_CLASSES,
    EnvironmentLight,
    Light,
    Material,
    PointLight,
    Scene,
    SceneError,
    SceneObject,
    SunLight,
    SunSkyLight,
    Texture,
)
from .registry import GeneratorInfo, GeneratorParams, ParamInfo, build_scene, list_generators, make_params
from .textures import TEXTURE_KINDS, make_texture, random_texture, srgb_to_linear
from .validate import default_rig_centres, find_problems, validate_scene

__all__ = [
    "__version__",
    "SCENE_FORMAT_VERSION",
    "KNOWN_TAGS",
    "MATERIAL_KINDS",
    "SEMANTIC_CLASSES",
    "TEXTURE_KINDS",
    "EnvironmentLight",
    "GeneratorInfo",
    "GeneratorParams",
    "Light",
    "Material",
    "ParamInfo",
    "PointLight",
    "Scene",
    "SceneError",
    "SceneObject",
    "SunLight",
    "SunSkyLight",
    "Texture",
    "build_scene",
    "default_rig_centres",
    "find_problems",
    "list_generators",
    "load_scene_dict",
    "load_scene_file",
    "make_area_light",
    "make_params",
    "make_texture",
    "random_texture",
    "srgb_to_linear",
    "validate_scene",
]
