"""The example scene file and a procedural writer for the assets it references.

``example_scene.yaml`` (next to this module) is the complete example of
``docs/scene-format.md``.  Its mesh and image assets are not committed: they are
generated procedurally by :func:`write_example`, e.g.::

    python -m scenes.examples /tmp/example
    python -c "import scenes; print(scenes.load_scene_file('/tmp/example/example_scene.yaml', 0).summary())"
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import trimesh

from .. import geometry as g
from ..fileformat import UP_AXES
from ..textures import make_texture

__all__ = ["EXAMPLE_SCENE", "write_example", "write_example_assets"]

#: Path of the committed example scene file.
EXAMPLE_SCENE = Path(__file__).with_name("example_scene.yaml")


def _to_frame(mesh: trimesh.Trimesh, up_axis: str, scale: float = 1.0) -> trimesh.Trimesh:
    """Express a project-frame mesh (metres) in another up-axis convention and unit."""
    m = np.eye(4)
    m[:3, :3] = UP_AXES[up_axis].T / scale  # inverse of the loader's conversion
    return g.transformed(mesh, m)


def _write_obj(path: Path, mesh: trimesh.Trimesh, uv: np.ndarray) -> None:
    """Text OBJ with per-corner texture coordinates (OBJ's v axis points up: store 1 - v)."""
    lines = ["# procedurally generated example asset"]
    lines += [f"v {x:.6g} {y:.6g} {z:.6g}" for x, y, z in mesh.vertices]
    lines += [f"vt {u:.6g} {1.0 - v:.6g}" for u, v in uv]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")


def write_example_assets(folder: str | Path) -> list[Path]:
    """Write the assets of ``example_scene.yaml`` into ``folder/assets`` (all tiny).

    Returns the written paths.  Deterministic (fixed seeds).
    """
    from PIL import Image

    out = Path(folder) / "assets"
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(12345)
    written = []

    # label.png: a random blob image
    p = out / "label.png"
    Image.fromarray(make_texture("blobs", 128, rng, n_blobs=25).image).save(p)
    written.append(p)

    # crate.obj: a 50 cm box with UVs, in centimetres, Y up
    mesh, uv, _ = g.textured(g.box([0.5, 0.5, 0.5]), "atlas")
    p = out / "crate.obj"
    _write_obj(p, _to_frame(mesh, "+y", 0.01), uv)
    written.append(p)

    # statue.ply: a lumpy blob on a pedestal, metres, Z up
    blob = g.sphere(0.35, 2)
    v = np.asarray(blob.vertices) * rng.uniform(0.85, 1.15, (len(blob.vertices), 1))
    blob = g.transformed(trimesh.Trimesh(v, blob.faces, process=False), g.translation([0, -0.75, 0]))
    ped = g.box([0.5, 0.4, 0.5], [0, -0.2, 0])
    p = out / "statue.ply"
    _to_frame(g.concat([blob, ped]), "+z").export(p)
    written.append(p)

    # bollard.stl: a capped post, millimetres, Z up
    post = g.transformed(g.cylinder(0.1, 0.9, 24), g.translation([0, -0.45, 0]))
    cap = g.transformed(g.sphere(0.1, 2), g.translation([0, -0.88, 0]))
    p = out / "bollard.stl"
    _to_frame(g.concat([post, cap]), "+z", 0.001).export(p)
    written.append(p)

    # chair.glb: boxes with a UV-mapped embedded texture, Y up (glTF convention)
    parts = [g.box([0.45, 0.04, 0.45], [0, -0.45, 0]), g.box([0.45, 0.45, 0.04], [0, -0.68, -0.2])]
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append(g.box([0.04, 0.45, 0.04], [sx * 0.19, -0.225, sz * 0.19]))
    mesh, uv, _ = g.textured(g.concat(parts), "box", 0.5)
    tex = make_texture("wood", 64, rng)
    m = _to_frame(mesh, "+y")
    uv_gl = uv.astype(np.float64).copy()
    uv_gl[:, 1] = 1.0 - uv_gl[:, 1]  # trimesh uses OpenGL-style v (up)
    m.visual = trimesh.visual.TextureVisuals(uv=uv_gl, image=Image.fromarray(tex.image))
    p = out / "chair.glb"
    m.export(p)
    written.append(p)
    return written


def write_example(folder: str | Path) -> Path:
    """Copy ``example_scene.yaml`` into ``folder`` and write its assets; return the YAML path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / EXAMPLE_SCENE.name
    shutil.copyfile(EXAMPLE_SCENE, dst)
    write_example_assets(folder)
    return dst
