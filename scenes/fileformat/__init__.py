"""The YAML scene format for users' own scenes (``docs/scene-format.md`` documents it).

:func:`load_scene_file` reads a file with the suite's one YAML loader (`omnicore.typed`: safe, alias bombs
and deep nesting refused), checks every key and type (unknown keys, bad types, missing files and paths
escaping the scene's folder raise :class:`SceneError` naming the file and the key path, e.g.
``scene.yaml: objects[2].transform.rotate_deg: expected 3 numbers``), resolves randomisation specs
(``{uniform: [a, b]}``, ``{normal: [mu, sigma]}``, ``{loguniform: [a, b]}``, ``{randint: [lo, hi]}``,
``{choice: [...]}``) with the ``rng`` passed in, so one file generates many frames, and returns a validated
:class:`Scene`.

Mesh files (OBJ, PLY, STL, GLB / glTF, ...) are loaded with trimesh; ``units`` and ``up_axis`` convert them
into the project frame (metres, Y down). The whole file may be authored in another up-axis convention with
the top-level ``up_axis``.

One job per module:

* `schema`: the vocabulary (format version, up axes, units, allowed keys, limits);
* `context`: the typed readers of one document (numbers, vectors, colours, paths, transforms);
* `randomness`: randomisation specs replaced by samples;
* `appearance`: textures and materials;
* `meshes`: primitive shapes and mesh files;
* `objects`: scene objects and their instance ids;
* `lights`: sun, sky, environment, point and area lights;
* `loader`: the entry points `load_scene_file` and `load_scene_dict`.
"""

from __future__ import annotations

from .loader import load_scene_dict, load_scene_file
from .schema import MAX_SCENE_OBJECTS, SCENE_FORMAT_VERSION, UNITS, UP_AXES, up_axis_matrix

__all__ = [
    "MAX_SCENE_OBJECTS",
    "SCENE_FORMAT_VERSION",
    "UP_AXES",
    "UNITS",
    "load_scene_file",
    "load_scene_dict",
    "up_axis_matrix",
]
