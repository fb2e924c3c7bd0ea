"""Lights of a scene file: sun, sun and sky, environment, point and area lights."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from omnicore.errors import show

from .. import geometry as g
from ..model import (
    EnvironmentLight,
    PointLight,
    SceneError,
    SceneObject,
    SunLight,
    SunSkyLight,
)
from ..textures import sky_image
from .context import SceneContext
from .objects import InstanceIds
from .schema import (
    LIGHT_KEYS,
    SKY_KEYS,
)


def _sun_direction(d: dict, ctx: SceneContext, where: str) -> np.ndarray:
    """The direction towards the sun of a sun / sunsky light: 'direction' (file frame) or
    'elevation_deg' / 'azimuth_deg' (always the project frame, azimuth from +Z towards +X)."""
    if "direction" in d:
        if "elevation_deg" in d or "azimuth_deg" in d:
            raise ctx.err(where, "give either 'direction' or 'elevation_deg'/'azimuth_deg', not both")
        direction = ctx.A[:3, :3] @ ctx.vec(d["direction"], 3, f"{where}.direction")
        if np.linalg.norm(direction) < 1e-9:
            raise ctx.err(f"{where}.direction", "must not be the zero vector")
        return direction
    el = np.radians(ctx.num(d.get("elevation_deg", 45.0), f"{where}.elevation_deg", lo=-90, hi=90))
    az = np.radians(ctx.num(d.get("azimuth_deg", 0.0), f"{where}.azimuth_deg"))
    return np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])


def build_light(
    d: Any, ctx: SceneContext, where: str, ids: InstanceIds, objects: list[SceneObject], lights: list, n_area: list[int]
) -> None:
    if not isinstance(d, Mapping):
        raise ctx.err(where, f"expected a mapping, got {show(d)}")
    typ = ctx.string(d.get("type"), f"{where}.type", tuple(LIGHT_KEYS)) if "type" in d else None
    if typ is None:
        raise ctx.err(where, f"missing required key 'type' (one of {', '.join(LIGHT_KEYS)})")
    d = ctx.keys(d, LIGHT_KEYS[typ], where)
    R = ctx.A[:3, :3]
    if typ == "sun":
        direction = _sun_direction(d, ctx, where)
        irr = ctx.rgb(d.get("irradiance", np.pi), f"{where}.irradiance")
        ang = ctx.num(d.get("angular_diameter_deg", 0.53), f"{where}.angular_diameter_deg", lo=0, hi=90)
        lights.append(SunLight(tuple(direction), irr, ang))
    elif typ == "environment":
        rad = ctx.rgb(d.get("radiance", 1.0), f"{where}.radiance")
        img = None
        if "sky" in d:
            s = ctx.keys(d["sky"], SKY_KEYS, f"{where}.sky")
            kw: dict[str, Any] = {}
            for k in ("zenith", "horizon", "ground", "glow"):
                if k in s:
                    kw[k] = ctx.rgb(s[k], f"{where}.sky.{k}")
            if "sun_direction" in s:
                kw["sun_direction"] = R @ ctx.vec(s["sun_direction"], 3, f"{where}.sky.sun_direction")
            if "glow_exponent" in s:
                kw["glow_exponent"] = ctx.num(s["glow_exponent"], f"{where}.sky.glow_exponent", positive=True)
            res = int(ctx.num(s.get("resolution", 64), f"{where}.sky.resolution", lo=4, hi=2048, integer=True))
            img = sky_image(res, **kw)
        lights.append(EnvironmentLight(rad, img, name="sky" if img is not None else "constant"))
    elif typ == "sunsky":
        direction = _sun_direction(d, ctx, where)
        kw = {
            "turbidity": ctx.num(d.get("turbidity", 3.0), f"{where}.turbidity", lo=1, hi=10),
            "sun_scale": ctx.num(d.get("sun_scale", 1.0), f"{where}.sun_scale", lo=0),
            "sky_scale": ctx.num(d.get("sky_scale", 1.0), f"{where}.sky_scale", lo=0),
        }
        if "ground_albedo" in d:
            kw["ground_albedo"] = ctx.rgb(d["ground_albedo"], f"{where}.ground_albedo")
        try:
            lights.append(SunSkyLight(tuple(direction), **kw))
        except SceneError as e:
            raise ctx.err(where, str(e)) from None
    elif typ == "point":
        pos = R @ ctx.vec(d.get("position", [0, 0, 0]), 3, f"{where}.position")
        lights.append(PointLight(tuple(pos), ctx.rgb(d.get("intensity", 1.0), f"{where}.intensity")))
    else:  # area: an emissive rectangle object
        if "probability" in d and ctx.rng.random() >= ctx.num(d["probability"], f"{where}.probability", lo=0, hi=1):
            return
        name = ctx.string(d.get("name", f"area_light_{n_area[0]}"), f"{where}.name")
        n_area[0] += 1
        w, h = ctx.vec(d.get("size", [1.0, 1.0]), 2, f"{where}.size", positive=True)
        rad = ctx.rgb(d.get("radiance", 1.0), f"{where}.radiance")
        if max(rad) <= 0:
            raise ctx.err(f"{where}.radiance", "must be > 0")
        # the rectangle emits along its local +Y (down) before the transform: a ceiling light
        # needs only a translation
        m = ctx.to_world(ctx.transform(d.get("transform"), f"{where}.transform")) @ g.rotation_x(-np.pi / 2)
        two = ctx.boolean(d.get("two_sided", False), f"{where}.two_sided")
        iid = ids.take(d.get("instance_id"), ctx, f"{where}.instance_id")
        objects.append(g.make_area_light(name, w, h, m, rad, iid, two))
