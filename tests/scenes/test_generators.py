"""Tests of the built-in scene generators and the registry (scenes/)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scene_cache import built

import scenes
from omnicore.typed import to_plain
from scenes.geometry import weld
from scenes.validate import default_rig_centres, min_distance_to_points

ROOT = Path(__file__).resolve().parents[2]
GENERATORS = ("things", "house", "urban", "stress", "analytic")
SEEDS = range(10)
#: urban and house take 1-2 s per build: the default suite checks seeds 0-3, the slow one 4-9 too
FAST_SEEDS = range(4)


def seeds_for(name: str, slow: bool = False) -> range:
    if name in ("urban", "house"):
        return range(4, 10) if slow else FAST_SEEDS
    return range(0) if slow else SEEDS


# built(name, seed, weather): each default scene once per session, shared with the render tests


# ----------------------------------------------------------------------------- registry
def test_list_generators():
    gens = scenes.list_generators()
    assert set(GENERATORS) <= set(gens)
    for name, info in gens.items():
        assert info.name == name and info.description and "\n" not in info.description
        assert dataclasses.is_dataclass(info.params_type)
        params = {p.name: p for p in info.params()}
        assert {"rig_radius_m", "clearance_m"} <= set(params)
        assert params["rig_radius_m"].default == 0.6 and params["clearance_m"].default == 0.3
        for p in params.values():
            assert p.help, f"{name}.{p.name} has no help text"
            assert p.type
        assert info.defaults() == to_plain(info.params_type())
    assert {p.name: p for p in gens["urban"].params()}["weather"].choices == ("sunny", "cloudy", "sunset")


def test_unknown_generator_and_params():
    with pytest.raises(scenes.SceneError, match=r"unknown scene generator 'thing'.*did you mean 'things'"):
        scenes.build_scene("thing", None, 0)
    with pytest.raises(scenes.SceneError, match=r"generator 'things': unknown parameter 'n_object_max'.*n_objects_max"):
        scenes.build_scene("things", {"n_object_max": 3}, 0)
    with pytest.raises(scenes.SceneError, match=r"generator 'things': parameter 'n_objects_max': expected an integer"):
        scenes.build_scene("things", {"n_objects_max": "many"}, 0)
    with pytest.raises(scenes.SceneError, match=r"parameter 'weather': expected one of"):
        scenes.build_scene("urban", {"weather": "rainy"}, 0)
    with pytest.raises(scenes.SceneError, match=r"parameter 'thin_fraction': must be <= 1"):
        scenes.build_scene("things", {"thin_fraction": 2.0}, 0)
    with pytest.raises(scenes.SceneError, match=r"parameter .poles.: expected true or false"):
        scenes.build_scene("stress", {"poles": 1}, 0)
    with pytest.raises(scenes.SceneError, match=r"n_objects_min must be <= n_objects_max"):
        scenes.build_scene("things", {"n_objects_min": 5, "n_objects_max": 2}, 0)
    with pytest.raises(scenes.SceneError, match=r"parameter .mirror_size_m.: expected a list of 2 numbers"):
        scenes.build_scene("stress", {"mirror_size_m": [1, 2, 3]}, 0)
    # ints are accepted for floats, params dataclass instances too
    p = scenes.make_params("things", {"enclosure_distance_max_m": 10})
    assert p.enclosure_distance_max_m == 10.0 and isinstance(p.enclosure_distance_max_m, float)
    assert scenes.make_params("things", p) == p


@pytest.mark.parametrize("name", GENERATORS)
def test_params_are_frozen_typed_configs_that_round_trip(name):
    """Every parameter class is a frozen GeneratorParams dataclass built by omnicore.typed; to_plain inverts it."""
    from omnicore.typed import from_mapping

    info = scenes.list_generators()[name]
    cls = info.params_type
    assert issubclass(cls, scenes.GeneratorParams) and cls.__dataclass_params__.frozen
    assert {"texture_res", "rig_radius_m", "clearance_m"} <= {f.name for f in dataclasses.fields(cls)}
    default = cls()
    assert from_mapping(cls, to_plain(default)) == default
    changed = scenes.make_params(name, {"clearance_m": 0.25, "texture_res": 128})
    assert from_mapping(cls, to_plain(changed)) == changed != default
    assert scenes.make_params(name, to_plain(changed)) == changed
    with pytest.raises(dataclasses.FrozenInstanceError):
        default.clearance_m = 0.1
    # the shared range checks run however an instance is made, not only through make_params
    with pytest.raises(scenes.SceneError, match=rf"generator '{name}': parameter 'clearance_m': must be >= 0"):
        cls(clearance_m=-1.0)
    with pytest.raises(scenes.SceneError, match=rf"generator '{name}': parameter 'texture_res': must be <="):
        scenes.make_params(name, {"texture_res": 100000})


# ----------------------------------------------------------------------------- every generator, seeds 0..9
def _check_builds(name: str, seeds: range) -> None:
    hashes = []
    for seed in seeds:
        s = built(name, seed)
        assert s.objects, f"{name} seed {seed}: empty scene"
        # build_scene validated already; re-check the geometry clearance independently
        centres = default_rig_centres(0.6)
        for o in s.objects:
            d = min_distance_to_points(o.world_vertices(), o.mesh.faces, centres, cutoff=0.3)
            assert d.min() >= 0.3, f"{name} seed {seed}: {o.name} within {d.min():.3f} m of a camera"
        assert s.memory_bytes() < 200 * 2**20
        assert s.metadata["generator"] == name and s.metadata["params"]["rig_radius_m"] == 0.6
        hashes.append(s.content_hash())
    if name == "analytic":
        # exact geometry, independent of the seed; only the checker colours vary
        assert len({built(name, k).geometry_hash() for k in seeds}) == 1
    assert len(set(hashes)) == len(hashes), f"{name}: two seeds gave the same scene"


@pytest.mark.parametrize("name", GENERATORS)
def test_generator_builds_valid_for_seeds(name):
    _check_builds(name, seeds_for(name))


@pytest.mark.slow
@pytest.mark.parametrize("name", ("urban", "house"))
def test_generator_builds_valid_for_more_seeds(name):
    _check_builds(name, seeds_for(name, slow=True))


@pytest.mark.parametrize("name", GENERATORS)
def test_same_seed_same_hash(name):
    for seed in (0, seeds_for(name)[-1]):  # seeds the other tests build too (urban and house: 0-3)
        again = scenes.build_scene(name, None, np.random.default_rng(seed), validate=False)
        assert again.content_hash() == built(name, seed).content_hash()
        # identical bytes, not only the rounded hash
        for a, b in zip(again.objects, built(name, seed).objects):
            assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.to_world, b.to_world)


def test_hash_stable_across_processes():
    # an int seed is np.random.default_rng(seed) (scenes.registry.as_rng); validation changes no byte of the scene
    code = "import scenes; print(scenes.build_scene('things', None, 3, validate=False).content_hash())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == built("things", 3).content_hash()


def _check_weathers(seeds: range) -> None:
    for seed in seeds:
        parts = {w: built("urban", seed, w).hash_parts() for w in ("sunny", "cloudy", "sunset")}
        assert parts["sunny"]["geometry"] == parts["cloudy"]["geometry"] == parts["sunset"]["geometry"]
        assert parts["sunny"]["materials"] == parts["cloudy"]["materials"] == parts["sunset"]["materials"]
        assert len({p["lights"] for p in parts.values()}) == 3
        gains = [built("urban", seed, w).film_gain for w in ("sunny", "cloudy", "sunset")]
        assert len(set(gains)) == 3


@pytest.mark.slow
def test_urban_weathers_share_geometry_for_more_seeds():
    _check_weathers(range(2, 10))


def test_urban_weathers_share_geometry():
    _check_weathers(range(2))
    assert built("urban", 0).metadata["params"]["weather"] == "sunny"
    assert scenes.make_params("urban", {"weather": "sunny"}) == scenes.make_params("urban", None)
    sunset_sun = [li for li in built("urban", 0, "sunset").lights if li.kind == "sunsky"][0]
    sunny_sun = [li for li in built("urban", 0, "sunny").lights if li.kind == "sunsky"][0]
    assert -sunset_sun.sun_direction[1] < -sunny_sun.sun_direction[1]  # lower sun at sunset
    assert not [li for li in built("urban", 0, "cloudy").lights if li.kind in ("sun", "sunsky")]


# ----------------------------------------------------------------------------- mesh invariants
@pytest.mark.parametrize("name", GENERATORS)
def test_mesh_invariants(name):
    for seed in (0, 1, 2):
        s = built(name, seed)
        ids = [o.instance_id for o in s.objects]
        assert len(set(ids)) == len(ids) and min(ids) >= 1 and max(ids) <= 65535
        assert len({o.name for o in s.objects}) == len(s.objects)
        lo, hi = s.bounds
        for o in s.objects:
            v = np.asarray(o.mesh.vertices)
            assert np.all(np.isfinite(v)) and o.mesh.faces.max() < len(v)
            assert o.semantic_class in scenes.SEMANTIC_CLASSES
            assert isinstance(o.tags, frozenset)
            wb = o.world_bounds()
            assert np.all(wb[0] >= lo - 1e-6) and np.all(wb[1] <= hi + 1e-6)
            w = weld(o.mesh)
            assert w.is_winding_consistent, f"{name}/{seed}/{o.name}"
            if o.watertight:
                assert w.is_watertight, f"{name}/{seed}/{o.name}"
                inward = "enclosure" in o.tags
                assert (w.volume < 0) == inward, f"{name}/{seed}/{o.name}"
            if o.material.texture is not None:
                assert o.uv is not None and o.uv.shape == (len(v), 2) and o.uv.dtype == np.float32
                img = o.material.texture.image
                assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
            if o.normals is not None:
                assert o.normals.shape == (len(v), 3)
                assert np.allclose(np.linalg.norm(o.normals, axis=1), 1, atol=1e-3)
            if o.material.kind == "dielectric":
                assert o.watertight, "glass needs a closed mesh"


def test_thin_and_textureless_content():
    things = [built("things", k) for k in SEEDS]
    assert any(o.semantic_class == "thin" and "thin" in o.tags for s in things for o in s.objects)
    assert any("textureless" in o.tags for s in things for o in s.objects)
    assert all(any(o.semantic_class == "enclosure" for o in s.objects) for s in things)
    assert all(40 <= sum(o.semantic_class != "enclosure" for o in s.objects) <= 100 for s in things)
    near_m = []
    for s in things:
        enclosure = s.object("enclosure")
        for o in s.objects:
            if o is enclosure:
                continue
            # the near side of every object lies beyond distance_min_m (1.65 m, the rig's min depth)
            near_m.append(min_distance_to_points(o.world_vertices(), o.mesh.faces, np.zeros((1, 3)))[0])
            assert near_m[-1] >= 1.65 - 1e-6, f"{o.name}: {near_m[-1]:.3f} m"
            # and inside the enclosure (its winding number about the object's centre is -1: inward shell)
            w = scenes.validate.winding_number(enclosure.world_vertices(), enclosure.mesh.faces, o.to_world[:3, 3])
            assert w < -0.5, f"{o.name} outside the enclosure"
    # spread over the inverse-depth range: uniform in 1/d between 1/1.65 and 1/wall, so about half the objects
    # lie within 3.3 m and a fair share beyond 6 m
    near_m = np.asarray(near_m)
    assert 0.35 < np.mean(near_m < 3.3) < 0.75 and np.mean(near_m > 6.0) > 0.1
    # the enclosure's shape and distance vary per frame
    assert len({s.metadata["enclosure"] for s in things}) == 3
    assert len({round(min(s.metadata["enclosure_half_m"]), 3) for s in things}) == len(things)


def test_house_content():
    for seed in FAST_SEEDS:
        s = built("house", seed)
        classes = {o.semantic_class for o in s.objects}
        assert {"wall", "floor", "ceiling", "light", "furniture", "window", "glass", "door"} <= classes
        # several rooms, each with its own floor, connected by door openings with casings
        assert s.metadata["n_rooms"] >= 2
        assert len([o for o in s.objects if o.semantic_class == "floor"]) == s.metadata["n_rooms"]
        assert any(o.name.startswith("wall_inner") for o in s.objects)
        assert s.object("door_casings").semantic_class == "door"
        assert all(o.material.kind == "thindielectric" for o in s.objects if o.semantic_class == "glass")
        assert [li.kind for li in s.lights] == ["sunsky"]
        floor = s.object("floor").world_bounds()
        h = s.metadata["rig_height_m"]
        assert floor[0][1] == pytest.approx(h)  # floor top at y = +rig height (Y down)
        assert 1.2 <= h <= 1.8 and h <= s.metadata["room_size_m"][1] - 1.2 + 1e-9  # below the ceiling gap
        assert s.area_lights()


def test_urban_content():
    seen: set[str] = set()
    for seed in (0, 1, 2):
        s = built("urban", seed)
        classes = {o.semantic_class for o in s.objects}
        seen |= classes
        assert {"building", "road", "sidewalk", "road_marking", "pole", "window", "glass", "door"} <= classes
        road = s.object("road").world_bounds()
        assert road[0][1] == pytest.approx(s.metadata["rig_height_m"])  # asphalt top at y = +rig height
        assert [li.kind for li in s.lights] == ["sunsky"]
        assert s.object("curb_left").semantic_class == "sidewalk"
        # framed windows: glass panes (thin dielectric) in front of an interior, frames around them
        glass = [o for o in s.objects if o.name.endswith("_glass") and o.name.startswith("building")]
        assert glass and all(o.material.kind == "thindielectric" and "glass" in o.tags for o in glass)
        assert any(o.name.endswith("_frame") for o in s.objects)
        assert any(o.name.endswith("_interior") for o in s.objects)
        facades = [o.material for o in s.objects if o.semantic_class == "building" and o.name.count("_") == 1]
        assert facades and all(m.kind == "principled" for m in facades)
        cloudy = built("urban", seed, "cloudy")
        env = [li for li in cloudy.lights if li.kind == "environment"][0]
        assert env.image is not None and env.image.shape[1] == 2 * env.image.shape[0]
        up = env.image[0].mean()  # row 0 looks straight up: the overcast zenith is 3x the horizon
        horizon = env.image[env.image.shape[0] // 2 - 1].mean()
        assert 2.5 < up / horizon < 3.1
    assert {"vegetation", "vehicle", "sign"} <= seen  # trees, cars and signs appear (not in every street)
    # car windows are glass (the GT stops at the pane, docs/scenes.md), the body and wheels vehicle
    cars = [o for k in (0, 1, 2) for o in built("urban", k).objects if o.name.startswith("car_")]
    assert cars and all((o.semantic_class == "glass") == o.name.endswith("_glass") for o in cars)
    assert all(o.semantic_class == "vehicle" for o in cars if not o.name.endswith("_glass"))
    # the rig's pose in the street varies: heading, height, position across and along it
    meta = [built("urban", k).metadata for k in FAST_SEEDS]
    assert len({round(m["rig_heading_deg"]) for m in meta}) == len(meta)
    assert len({round(m["rig_street_position_m"][1], 2) for m in meta}) == len(meta)


# ----------------------------------------------------------------------------- stress and analytic
FIXED_STRESS = {"layout": "fixed", "faces_object_distance_m": 0.0}


def test_stress_features_and_sweeps():
    s = scenes.build_scene("stress", FIXED_STRESS, 0)
    names = {o.name for o in s.objects}
    assert {"room", "pole_0", "faces_cube", "fence", "near_occluder", "mirror", "glass_pane"} <= names
    pole = s.object("pole_0")
    c = pole.to_world[:3, 3]
    assert np.hypot(c[0], c[2]) == pytest.approx(2.0)
    assert c[0] == pytest.approx(c[2])  # on the bisector of cameras 0 (front) and 1 (right)
    assert np.ptp(pole.mesh.vertices[:, 0]) == pytest.approx(0.02, rel=0.01)
    # the cube inside the baseline keeps the clearance to every camera; it encloses the rig origin, which the
    # scene says (not scoreable on the ERP ground truth)
    cube = s.object("faces_cube")
    d = min_distance_to_points(cube.world_vertices(), cube.mesh.faces, default_rig_centres())
    assert d.min() >= 0.3 and np.allclose(cube.to_world[:3, 3], 0)
    assert "around_origin" in cube.tags
    assert cube.material.texture.image.shape[:2] == (512, 768)  # 2x3 atlas of six textures
    assert s.object("mirror").material.kind == "conductor" and "mirror" in s.object("mirror").tags
    assert s.object("glass_pane").material.kind == "dielectric"
    occ = s.object("near_occluder")
    d = min_distance_to_points(occ.world_vertices(), occ.mesh.faces, default_rig_centres())
    assert d[3] == pytest.approx(0.45, abs=1e-6) and d[3] < d[[0, 1, 2]].min()
    # sweeping parameters
    for dist in (1.0, 3.0, 6.0):
        for thick in (0.005, 0.05):
            t = scenes.build_scene(
                "stress",
                {
                    "layout": "fixed",
                    "pole_distance_m": dist,
                    "pole_diameter_m": thick,
                    "pole_pairs": "0,1,2,3",
                    "fence": False,
                    "mirror": False,
                    "glass": False,
                    "near_occluder": False,
                },
                1,
            )
            assert len([o for o in t.objects if o.semantic_class == "pole"]) == 4
    out = scenes.build_scene(
        "stress", {"layout": "fixed", "faces_object_distance_m": 1.2, "faces_object_azimuth_deg": 45.0}, 1
    )
    assert np.linalg.norm(out.object("faces_cube").to_world[:3, 3]) == pytest.approx(1.2)
    assert "around_origin" not in out.object("faces_cube").tags
    with pytest.raises(scenes.SceneError, match="'near_occluder'.*camera 3"):
        scenes.build_scene("stress", {"layout": "fixed", "occluder_distance_m": 0.1}, 1)
    with pytest.raises(scenes.SceneError, match="no cube fits"):
        scenes.build_scene("stress", {**FIXED_STRESS, "rig_radius_m": 0.3, "clearance_m": 0.3}, 1)


def test_stress_default_layout_is_drawn_per_frame_within_its_ranges():
    from scenes.generators.stress import RANDOM_RANGES

    frames = [built("stress", k) for k in SEEDS]
    assert len({f.geometry_hash() for f in frames}) == len(frames)
    for f in frames:
        lay = f.metadata["layout"]
        for key in ("room_half_size_m", "room_height_m", "floor_distance_m", "pole_azimuth_offset_deg"):
            lo, hi = RANDOM_RANGES[key]
            assert lo <= lay[key] <= hi, key
        assert lay["faces_object_distance_m"] <= RANDOM_RANGES["faces_object_distance_m"][1]
        cube = f.object("faces_cube")
        assert "around_origin" not in cube.tags and np.linalg.norm(cube.to_world[:3, 3]) >= 2.0
        # every feature stays inside the room
        R = lay["room_half_size_m"]
        for o in f.objects:
            if o.name != "room":
                assert np.abs(o.world_bounds()[:, [0, 2]]).max() <= R + 1e-6, o.name
    # the fixed layout is the same scene for every seed (only the textures differ)
    fixed = {scenes.build_scene("stress", {"layout": "fixed", "texture_res": 16}, k).geometry_hash() for k in (0, 1)}
    assert len(fixed) == 1


@pytest.mark.parametrize("name", ("things", "house", "urban"))
def test_geometry_differs_per_frame(name):
    """What a blind per-pixel prior could memorise changes with the seed: the geometry itself."""
    assert len({built(name, k).geometry_hash() for k in seeds_for(name)}) == len(seeds_for(name))


def test_validation_checks_the_rig_origin():
    """The ERP ground truth is taken at the rig origin: a closed object around it (inside the baseline, clear
    of every camera) is refused unless it is tagged around_origin."""
    import dataclasses as dc

    s = scenes.build_scene("stress", {**FIXED_STRESS, "texture_res": 16}, 0)
    assert not scenes.find_problems(s)
    i = [o.name for o in s.objects].index("faces_cube")
    s.objects[i] = dc.replace(s.objects[i], tags=frozenset({"self_occlusion"}))
    probs = scenes.find_problems(s)
    assert any("rig origin" in p and "inside this closed object" in p for p in probs), probs
    assert any("rig origin" in p and "within" in p for p in probs), probs


def test_analytic_exact_distances():
    s = built("analytic", 0)
    sph = s.object("sphere")
    r = np.linalg.norm(sph.world_vertices(), axis=1)
    assert np.allclose(r, 5.0)
    assert sph.analytic["type"] == "sphere" and sph.analytic["flip_normals"]
    assert np.allclose(np.asarray(sph.analytic["matrix"]), np.diag([5, 5, 5, 1]))
    box = scenes.build_scene("analytic", {"shape": "box", "box_half_extents_m": [3, 2, 4]}, 0).object("box")
    assert np.allclose(box.world_bounds(), [[-3, -2, -4], [3, 2, 4]])
    planes = scenes.build_scene("analytic", {"shape": "planes", "floor_distance_m": 1.25, "wall_distance_m": 2.5}, 0)
    fl, wa = planes.object("floor_plane").world_mesh(), planes.object("wall_plane").world_mesh()
    assert np.allclose(fl.vertices[:, 1], 1.25) and np.allclose(fl.face_normals, [0, -1, 0])
    assert np.allclose(wa.vertices[:, 2], 2.5) and np.allclose(wa.face_normals, [0, 0, -1])
    sp = scenes.build_scene("analytic", {"shape": "spheres"}, 0).object("object_sphere")
    assert np.allclose(np.linalg.norm(sp.world_vertices() - [0, 0, 3], axis=1), 1.0)


def test_things_leaves_out_only_the_objects_that_would_leave_the_scene(monkeypatch):
    """Frame 19 of `rigsim render --seed 2` (its scene stream: the first child of SeedSequence([2, 19])) drew
    a cone whose bounding sphere, placed along a direction that meets the floor obliquely, reached 1.8 m past
    the wall: the scene was invalid and the frame failed. Such an object is left out now, without a random
    draw, so a scene that was valid keeps its bytes (checked against the generator without the rule)."""
    from scenes.generators import things

    def frame_19():
        return np.random.default_rng(np.random.SeedSequence([2, 19]).spawn(2)[0])

    s = scenes.build_scene("things", {"rig_radius_m": 0.6}, frame_19())  # validated
    assert "cone_36" not in {o.name for o in s.objects} and len(s.objects) > 60
    kept = {seed: built("things", seed).content_hash() for seed in seeds_for("things")[:3]}  # 1-2 s a build
    monkeypatch.setattr(things, "_inside", lambda mesh, to_world, bounds: True)
    with pytest.raises(scenes.SceneError, match="cone_36.*leave the scene bounds"):
        scenes.build_scene("things", {"rig_radius_m": 0.6}, frame_19())
    for seed, h in kept.items():
        assert scenes.build_scene("things", None, np.random.default_rng(seed)).content_hash() == h
