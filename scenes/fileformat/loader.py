"""The entry points: a scene file or an already parsed document -> a validated `Scene`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from omnicore.errors import show
from omnicore.typed import load_yaml_file

from ..model import (
    Scene,
    SceneError,
    SceneObject,
)
from ..validate import default_rig_centres, validate_scene
from .context import SceneContext
from .lights import build_light
from .objects import InstanceIds, build_object
from .randomness import resolve_random
from .schema import (
    MAX_SCENE_FILE_BYTES,
    MAX_SCENE_OBJECTS,
    RANDOM_KEYS,
    RIG_KEYS,
    SCENE_FORMAT_VERSION,
    TOP_KEYS,
    UP_AXES,
)


def load_scene_file(
    path: str | Path,
    rng: np.random.Generator | int | None = None,
    allow_outside: bool = False,
    *,
    validate: bool = True,
) -> Scene:
    """Load a YAML scene file (`omnicore.typed.load_yaml_file`: safe, bounded) into a validated :class:`Scene`.

    Args:
        path: the ``.yaml`` file.  Relative paths inside it resolve against its folder.
        rng: randomness for ``{uniform: ...}``-style specs and unseeded procedural
            textures (a Generator, an int seed, or None = seed 0).
        allow_outside: allow absolute paths and paths leaving the file's folder.
        validate: run :func:`scenes.validate_scene` with the file's ``rig`` settings.
    """
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"{p}: scene file not found")
    data = load_yaml_file(p, SceneError, max_bytes=MAX_SCENE_FILE_BYTES)
    return load_scene_dict(data, p.parent, rng, allow_outside, source=str(p), name=p.stem, validate=validate)


def load_scene_dict(
    data: Any,
    base_dir: str | Path = ".",
    rng: np.random.Generator | int | None = None,
    allow_outside: bool = False,
    *,
    source: str = "<scene>",
    name: str = "scene",
    validate: bool = True,
) -> Scene:
    """Build a :class:`Scene` from an already-parsed scene document (see :func:`load_scene_file`)."""
    from ..registry import as_rng

    ctx = SceneContext(source, Path(base_dir), allow_outside, as_rng(rng))
    if data is None:
        raise ctx.err("", "the scene file is empty")
    top = ctx.keys(data, TOP_KEYS, "", required=("format",))
    fmt = top["format"]
    if fmt != SCENE_FORMAT_VERSION:
        raise ctx.err("format", f"expected {SCENE_FORMAT_VERSION!r}, got {show(fmt)}")
    up = ctx.string(top.get("up_axis", "-y"), "up_axis", tuple(UP_AXES))
    ctx.A = np.eye(4)
    ctx.A[:3, :3] = UP_AXES[up]
    scene_name = ctx.string(top.get("name", name), "name")

    # everything except the object list is resolved once, in document order
    for k in ("rig", "bounds", "film_gain", "lights"):
        if k in top:
            top[k] = resolve_random(top[k], ctx, k)
    # named textures / materials are resolved lazily: unused ones cost nothing
    tex = top.get("textures", {}) or {}
    if not isinstance(tex, Mapping):
        raise ctx.err("textures", f"expected a mapping of name: texture spec, got {show(tex)}")
    ctx.texture_specs = {str(k): resolve_random(v, ctx, f"textures.{k}") for k, v in tex.items()}
    mats = top.get("materials", {}) or {}
    if not isinstance(mats, Mapping):
        raise ctx.err("materials", f"expected a mapping of name: material spec, got {show(mats)}")
    ctx.material_specs = {str(k): resolve_random(v, ctx, f"materials.{k}") for k, v in mats.items()}

    rig = ctx.keys(top.get("rig", {}) or {}, RIG_KEYS, "rig")
    radius = ctx.num(rig.get("radius_m", 0.6), "rig.radius_m", lo=0)
    clearance = ctx.num(rig.get("clearance_m", 0.3), "rig.clearance_m", lo=0)
    if "camera_centres" in rig:
        cc = rig["camera_centres"]
        if not isinstance(cc, list) or not cc:
            raise ctx.err("rig.camera_centres", f"expected a list of [x, y, z] (rig frame), got {show(cc)}")
        centres = np.stack([ctx.vec(c, 3, f"rig.camera_centres[{i}]") for i, c in enumerate(cc)])
    else:
        centres = default_rig_centres(radius)
    rig_m = ctx.to_world(ctx.transform(rig.get("transform"), "rig.transform"))
    if not np.allclose(rig_m[:3, :3].T @ rig_m[:3, :3], np.eye(3), atol=1e-9):
        raise ctx.err("rig.transform", "the rig transform must be rigid (no scale)")

    objs_raw = top.get("objects", []) or []
    if not isinstance(objs_raw, list):
        raise ctx.err("objects", f"expected a list of objects, got {show(objs_raw)}")
    reserved = set()
    for o in objs_raw:
        if (
            isinstance(o, Mapping)
            and isinstance(o.get("instance_id"), int)
            and not isinstance(o.get("instance_id"), bool)
        ):
            reserved.add(int(o["instance_id"]))
    lights_raw = top.get("lights", []) or []
    if not isinstance(lights_raw, list):
        raise ctx.err("lights", f"expected a list of lights, got {show(lights_raw)}")
    for li in lights_raw:
        if isinstance(li, Mapping) and isinstance(li.get("instance_id"), int):
            reserved.add(int(li["instance_id"]))
    _check_counts(objs_raw, lights_raw, ctx)
    ids = InstanceIds(reserved)
    objects: list[SceneObject] = []
    names: set[str] = set()
    for i, o in enumerate(objs_raw):
        where = f"objects[{i}]"
        if not isinstance(o, Mapping):
            raise ctx.err(where, f"expected a mapping, got {show(o)}")
        base_name = o.get("name")
        if base_name is None:
            raise ctx.err(where, "missing required key 'name' (a non-empty string)")
        if not isinstance(base_name, str) or not base_name:
            raise ctx.err(f"{where}.name", f"expected a non-empty string, got {show(base_name)}")
        where = f"objects[{i}] ({base_name})"
        repeat = resolve_random(o.get("repeat", 1), ctx, f"{where}.repeat")
        n_rep = int(ctx.num(repeat, f"{where}.repeat", lo=0, hi=MAX_SCENE_OBJECTS, integer=True))
        if len(objects) + n_rep > MAX_SCENE_OBJECTS:
            raise ctx.err(
                f"{where}.repeat",
                f"{len(objects)} objects before and {n_rep} more: a scene holds at most {MAX_SCENE_OBJECTS} objects",
            )
        if n_rep > 1 and "instance_id" in o:
            raise ctx.err(where, "'instance_id' cannot be combined with 'repeat' > 1")
        for r in range(n_rep):
            body = resolve_random({k: v for k, v in o.items() if k != "repeat"}, ctx, where)
            if "probability" in body:
                prob = ctx.num(body["probability"], f"{where}.probability", lo=0, hi=1)
                if ctx.rng.random() >= prob:
                    continue
            nm = base_name if n_rep == 1 else f"{base_name}_{r}"
            if nm in names:
                raise ctx.err(where, f"duplicate object name {nm!r}")
            names.add(nm)
            build_object(body, ctx, where, nm, ids, objects)

    lights: list = []
    n_area = [0]
    for i, li in enumerate(lights_raw):
        build_light(li, ctx, f"lights[{i}]", ids, objects, lights, n_area)
    if len({o.name for o in objects}) != len(objects):
        dup = sorted({o.name for o in objects if sum(p.name == o.name for p in objects) > 1})
        raise ctx.err("lights", f"area light name(s) {dup} clash with object names")

    film_gain = ctx.num(top.get("film_gain", 1.0), "film_gain", positive=True)
    if "bounds" in top:
        bd = top["bounds"]
        if not isinstance(bd, list) or len(bd) != 2:
            raise ctx.err("bounds", f"expected [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {show(bd)}")
        lo, hi = ctx.vec(bd[0], 3, "bounds[0]"), ctx.vec(bd[1], 3, "bounds[1]")
        if np.any(lo >= hi):
            raise ctx.err("bounds", "each minimum must be smaller than the maximum")
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cw = corners @ ctx.A[:3, :3].T
        bounds = np.stack([cw.min(axis=0), cw.max(axis=0)])
    else:
        bounds = np.array([[-1e4] * 3, [1e4] * 3])
    do_validate = ctx.boolean(top.get("validate", True), "validate") and validate
    scene = Scene(
        name=scene_name,
        objects=objects,
        lights=lights,
        rig_to_world=rig_m,
        bounds=bounds,
        film_gain=film_gain,
        metadata={
            "source": source,
            "rig_radius_m": radius,
            "clearance_m": clearance,
            "camera_centres": centres.tolist(),
            "up_axis": up,
            "description": top.get("description", ""),
        },
    )
    if do_validate:
        try:
            validate_scene(scene, centres, clearance)
        except SceneError as e:
            raise SceneError(f"{source}: {e}") from None
    return scene


def _most_repeats(spec: Any) -> int:
    """The largest count a `repeat` value can give without drawing it: an integer, the upper end of
    `{randint: [lo, hi]}` or the largest integer of `{choice: [...]}`; 1 for anything else (read and
    refused, if wrong, where the object is built)."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        return max(spec, 0)
    if isinstance(spec, Mapping) and len(spec) == 1:
        ((kind, arg),) = spec.items()
        if kind in RANDOM_KEYS and isinstance(arg, list) and arg:
            options = arg[1:2] if kind == "randint" and len(arg) == 2 else arg if kind == "choice" else []
            counts = [_most_repeats(a) for a in options]
            return max(counts) if counts else 1
    return 1


def _check_counts(objs_raw: list, lights_raw: list, ctx: SceneContext) -> None:
    """Refuse a scene that declares more objects than a scene can hold (every object and area light takes one
    of MAX_SCENE_OBJECTS instance ids) before any object is built: counted from the list lengths and the
    largest value each `repeat` can take."""
    declared = len(lights_raw)
    for i, o in enumerate(objs_raw):
        declared += _most_repeats(o.get("repeat", 1)) if isinstance(o, Mapping) else 1
        if declared > MAX_SCENE_OBJECTS:
            where = f"objects[{i}].repeat" if isinstance(o, Mapping) and "repeat" in o else "objects"
            raise ctx.err(
                where,
                f"the scene declares more than {MAX_SCENE_OBJECTS} objects and lights (a scene holds at most "
                f"{MAX_SCENE_OBJECTS}, one instance id each); split it or lower the repeat counts",
            )
