"""Ground truth on analytic scenes with known answers (spheres, planes, an occluder, a thin pole)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

import scenes
from rigsim import ERP_PRESETS, ErpGrid, load_rig
from rigsim.render.groundtruth import (
    GroundTruthSettings,
    RigRays,
    erp_ground_truth,
    fisheye_ground_truth,
    narrow_regions,
)
from scenes import geometry as g

pytestmark = pytest.mark.render

RIG = load_rig("omnimvs-urban").scaled(0.125).rig  # the sunny rig at 96 x 100


@pytest.fixture(scope="module")
def mi():
    from rigsim.render.variant import mitsuba

    return mitsuba()


def _ground_truth(scene, erp: ErpGrid = ERP_PRESETS["full"], rig=RIG, fisheye=False, **kw):
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    settings = GroundTruthSettings(erp, **kw)
    caster = RayCaster(scene_to_mitsuba(scene))
    rays = RigRays.build(rig, erp, fisheye=fisheye)
    erp_gt = erp_ground_truth(caster, rig, rays, settings)
    return (erp_gt, fisheye_ground_truth(caster, rays), rays) if fisheye else erp_gt


def _grey(name="grey"):
    return scenes.Material(name, albedo=(0.5, 0.5, 0.5))


def _sphere_object(name, centre, radius, instance_id, inward=False, tags=(), semantic="object"):
    mesh = g.sphere(radius, 2)
    if inward:
        mesh = g.flip(mesh)
    return scenes.SceneObject(
        name,
        mesh,
        _grey(name),
        instance_id,
        semantic,
        to_world=g.translation(centre),
        tags=frozenset(tags),
        analytic={"type": "sphere", "matrix": g.scaling(radius).tolist(), "flip_normals": inward},
    )


def _enclosure(radius=20.0):
    return _sphere_object("enclosure", (0, 0, 0), radius, 1, inward=True, tags=("enclosure",), semantic="enclosure")


def _scene(*objects):
    return scenes.Scene("test", objects=list(objects), lights=[scenes.EnvironmentLight((1.0, 1.0, 1.0))])


def test_sphere_centred_on_the_rig_gives_inverse_radius_everywhere(mi):
    r = 7.3
    scene = scenes.build_scene("analytic", {"shape": "sphere", "sphere_radius_m": r}, np.random.default_rng(0))
    gt = _ground_truth(scene)
    rel = np.abs(gt.invdepth.astype(np.float64) * r - 1.0)
    assert gt.invdepth.dtype == np.float32 and gt.hit.all()
    assert rel.max() < 1e-6, f"max relative error {rel.max():.3g}"
    dirs = ERP_PRESETS["full"].directions()
    np.testing.assert_allclose(gt.normal, -dirs, atol=1e-5)  # inward sphere, normal facing the origin
    assert np.all(gt.instance == scene.objects[0].instance_id)
    assert np.all(gt.semantic == scenes.SEMANTIC_CLASSES["enclosure"])
    assert not gt.backface.any()
    assert not gt.thin.any()
    # every direction is seen by at least two of the four 220-degree fisheyes (none occludes another)
    assert gt.visible_count().min() >= 2


def test_planes_give_distance_over_cosine(mi):
    d_floor, d_wall = 1.5, 3.0
    scene = scenes.build_scene(
        "analytic",
        {"shape": "planes", "floor_distance_m": d_floor, "wall_distance_m": d_wall},
        np.random.default_rng(0),
    )
    floor_id, wall_id = (scene.object(n).instance_id for n in ("floor_plane", "wall_plane"))
    erp = ERP_PRESETS["full"]
    gt = _ground_truth(scene, erp)
    dirs = erp.directions()
    for inst, axis, dist in ((floor_id, 1, d_floor), (wall_id, 2, d_wall)):
        sel = gt.instance == inst
        assert sel.sum() > 1000
        expected_range = dist / dirs[..., axis][sel]  # d / cos(angle to the plane's normal)
        rel = np.abs(1.0 / gt.invdepth[sel].astype(np.float64) / expected_range - 1.0)
        assert rel.max() < 1e-6, f"instance {inst}: max relative error {rel.max():.3g}"
        normal = np.zeros(3)
        normal[axis] = -1.0  # facing the rig
        np.testing.assert_allclose(gt.normal[sel], np.broadcast_to(normal, (sel.sum(), 3)), atol=1e-6)
    assert np.all(gt.invdepth[~gt.hit] == 0)  # sky is written as 0 (spec 5.4)
    assert np.all(gt.instance[~gt.hit] == 0)


def _occluder_setup():
    """An ERP pixel (30 deg right of front) seen by cameras 1 and 2, and an occluder half way along camera 1's
    line of sight to its point, ~0.15 m from the origin's ray and ~0.4 m from camera 2's."""
    erp = ERP_PRESETS["full"]
    nominal = np.array([np.sin(np.radians(30.0)), 0.0, np.cos(np.radians(30.0))])
    col, row = np.round(erp.dir_to_pixel(nominal)[0])
    target_dir = erp.pixel_to_dir(np.array([col, row]))
    radius = 20.0
    x = radius * target_dir  # point on the enclosure
    c1 = RIG.poses[0].centre_m
    mid = 0.5 * (c1 + x)
    return target_dir, mid, 0.05


def _segment_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from point p (3,) to the segments a (3,) -> b (n, 3)."""
    ab = b - a
    t = np.clip(((p - a) @ ab.T) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def test_occluder_between_one_camera_and_the_target_flips_exactly_that_bit(mi):
    target_dir, occ_centre, occ_r = _occluder_setup()
    erp = ERP_PRESETS["full"]
    base = _ground_truth(_scene(_enclosure()))
    occluded = _ground_truth(_scene(_enclosure(), _sphere_object("occluder", occ_centre, occ_r, 2, tags=("occluder",))))
    col, row = (int(round(v)) for v in erp.dir_to_pixel(target_dir)[0])
    assert base.visibility[row, col] & 0b11 == 0b11  # cameras 1 and 2 see the target
    assert occluded.instance[row, col] == 1  # the origin still sees the enclosure there
    assert occluded.visibility[row, col] == base.visibility[row, col] & ~np.uint8(1)  # only camera 1 lost it
    # Everywhere else: camera k loses a point exactly when the occluder sphere cuts the segment from camera k
    # to the point (analytic check; tangent cases within 2 mm are left out).
    same = (occluded.instance == base.instance) & base.hit
    points = erp.directions()[same] / base.invdepth[same, None].astype(np.float64)
    for k in range(RIG.num_cameras):
        was, now = ((base.visibility[same] >> k) & 1) == 1, ((occluded.visibility[same] >> k) & 1) == 1
        dist = _segment_distance(RIG.poses[k].centre_m, points, occ_centre)
        clear = np.abs(dist - occ_r) > 2e-3
        np.testing.assert_array_equal((was & ~now)[clear], (was & (dist < occ_r))[clear])
        assert not (now & ~was).any()


def test_thin_pole_is_flagged_thin_and_a_thick_pillar_is_not(mi):
    def column(name, radius, azimuth_deg, iid, tags=()):
        c = 3.0 * np.array([np.sin(np.radians(azimuth_deg)), 0.0, np.cos(np.radians(azimuth_deg))])
        return scenes.SceneObject(
            name,
            g.cylinder(radius, 10.0, 24),
            _grey(name),
            iid,
            "pole",
            to_world=g.translation(c),
            tags=frozenset(tags),
        )

    pole = column("pole", 0.02, 30.0, 2)  # ~0.8 deg wide at 3 m: ~1.4 ERP pixels of 0.5625 deg
    pillar = column("pillar", 0.5, -60.0, 3)  # ~19 deg wide: ~34 pixels
    tagged = column("tagged", 0.5, 150.0, 4, tags=("thin",))
    gt = _ground_truth(_scene(_enclosure(), pole, pillar, tagged), thin_width_px=4)
    for obj, want_thin in ((pole, True), (pillar, False), (tagged, True)):
        px = gt.instance == obj.instance_id
        assert px.sum() > 20
        frac = (gt.thin[px] == 255).mean()
        assert (frac == 1.0) if want_thin else (frac < 0.02), f"{obj.name}: thin fraction {frac:.3f}"
    assert not gt.thin[gt.instance == 1].any()  # the enclosure is not thin


def test_narrow_regions_match_the_brute_force_definition():
    rng = np.random.default_rng(0)
    for k in (2, 3, 4, 5):
        labels = ndimage.zoom(rng.integers(0, 4, (6, 10)), 3, order=0)[:17, :29]
        got = narrow_regions(labels, k)
        h, w = labels.shape
        want = np.ones_like(got)
        a = -(k // 2)
        for r in range(h):
            for c in range(w):
                rows = np.clip(np.arange(r + a, r + a + k), 0, h - 1)  # rows replicate at the border
                cols = np.arange(c + a, c + a + k) % w  # columns wrap around
                win = labels[np.ix_(rows, cols)]
                if np.all(win == win[0, 0]):
                    # this uniform square covers the pixels it contains (their rows, clipped; columns wrapped)
                    rr = np.arange(r + a, r + a + k)
                    rr = rr[(rr >= 0) & (rr < h)]
                    want[np.ix_(rr, cols)] = False
        assert np.array_equal(got, want), f"k={k}"


def test_fisheye_range_maps_reproject_to_the_erp_ground_truth(mi):
    """Every ERP point seen by camera k lies at the fisheye range of camera k's pixel it projects to."""
    scene = scenes.build_scene(
        "analytic", {"shape": "box", "box_half_extents_m": (4.0, 2.0, 6.0)}, np.random.default_rng(0)
    )
    box_with_ball = _scene(*scene.objects, _sphere_object("ball", (1.0, 0.5, 2.5), 0.8, 9))
    erp = ERP_PRESETS["full"]
    gt, fish, rays = _ground_truth(box_with_ball, erp, fisheye=True)
    dirs = erp.directions()
    points = dirs / np.where(gt.invdepth > 0, gt.invdepth, np.inf)[..., None]
    checked = 0
    for k, cam in enumerate(RIG.cameras):
        seen = ((gt.visibility >> k) & 1).astype(bool)
        pix, _ = RIG.project(points[seen], k)
        rng_map, inst_map = fish.range_m[k], fish.instance[k]
        # bilinear interpolation of the fisheye range where the 4 neighbours belong to the same object
        c0 = np.floor(pix[:, 0]).astype(int)
        r0 = np.floor(pix[:, 1]).astype(int)
        inside = (c0 >= 0) & (r0 >= 0) & (c0 + 1 < cam.width) & (r0 + 1 < cam.height)
        c0, r0, p, inst = c0[inside], r0[inside], pix[inside], gt.instance[seen][inside]
        quad = [(r0, c0), (r0, c0 + 1), (r0 + 1, c0), (r0 + 1, c0 + 1)]
        same = np.all([inst_map[q] == inst for q in quad], axis=0)
        fx, fy = p[:, 0] - c0, p[:, 1] - r0
        w = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
        interp = sum(wi * rng_map[q] for wi, q in zip(w, quad))
        dist = np.linalg.norm(points[seen][inside] - RIG.poses[k].centre_m, axis=1)
        rel = np.abs(interp[same] / dist[same] - 1.0)
        assert same.sum() > 0.8 * len(same)
        # Range along rays is smooth on the walls and the ball, so bilinear interpolation is second order in
        # the pixel pitch (~2.3 deg at 96 x 100): measured median 3e-4, 99th percentile 7e-3 (wall creases).
        # A wrong camera centre or rotation gives errors of several percent.
        assert np.median(rel) < 1e-3 and np.percentile(rel, 99) < 1.5e-2, f"cam{k + 1}: {np.percentile(rel, 99):.3g}"
        checked += same.sum()
    assert checked > 10000


def test_fisheye_instance_and_range_of_the_enclosure(mi):
    r = 5.0
    gt, fish, rays = _ground_truth(_scene(_enclosure(r)), ErpGrid(40, 80, 90.0), fisheye=True)
    for k in range(RIG.num_cameras):
        assert fish.range_m[k].dtype == np.float32 and fish.instance[k].dtype == np.uint16
        assert np.all(fish.instance[k] == 1)
        # from camera centre c, the ray c + t d hits |x| = r at t = -c.d + sqrt((c.d)^2 - |c|^2 + r^2)
        c = rays.cam_origins[k]
        cd = rays.cam_dirs[k] @ c
        t = -cd + np.sqrt(cd**2 - c @ c + r * r)
        np.testing.assert_allclose(fish.range_m[k], t, rtol=1e-6)


def test_backface_bit_for_an_open_sheet_seen_from_both_sides(mi):
    # An open 2 m x 2 m sheet in the plane z = -0.3, between the origin (z = 0) and camera 3 (z = -0.6, looking
    # back): the origin sees one side; camera 3 sees the other side near the sheet's edges (within 110 deg of
    # its axis). Cameras 1, 2, 4 (z >= 0) are on the origin's side.
    sheet = scenes.SceneObject(
        "sheet",
        g.rectangle(2.0, 2.0),
        _grey("sheet"),
        2,
        "wall",
        to_world=g.translation((0.0, 0.0, -0.3)),
        tags=frozenset(),
    )
    gt = _ground_truth(_scene(_enclosure(), sheet), ErpGrid(80, 160, 90.0))
    sel = gt.instance == 2
    assert sel.sum() > 50
    assert np.all(((gt.backface[sel] >> 2) & 1) == ((gt.visibility[sel] >> 2) & 1))
    assert ((gt.backface[sel] >> 2) & 1).any()
    for k in (0, 1, 3):
        assert not ((gt.backface[sel] >> k) & 1).any(), f"camera {k + 1} is on the origin's side"
    assert ((gt.visibility[sel] >> 1) & 1).any() and ((gt.visibility[sel] >> 3) & 1).any()


def test_near_vertical_rays_with_mixed_sign_components_all_hit(mi):
    """Regression: Embree's coherent mode lost ~40% of such rays (ERP pole rows) when a second shape was present."""
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    scene = _scene(_enclosure(5.0), _sphere_object("ball", (0.0, 0.0, 3.0), 1.0, 2))
    rng = np.random.default_rng(0)
    n = 20000
    dirs = np.zeros((n, 3))
    dirs[:, 1] = rng.choice([-1.0, 1.0], n)
    dirs[:, 0] = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-30, -3, n)
    dirs[:, 2] = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-30, -3, n)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = RayCaster(scene_to_mitsuba(scene)).cast(np.zeros(3), dirs)
    assert hits.hit.all()
    np.testing.assert_allclose(hits.range_m, 5.0, rtol=1e-6)


def test_an_empty_scene_is_all_sky_with_zero_inverse_depth(mi):
    """No objects at all: every ERP pixel and every fisheye pixel sees the sky (the contract's 0)."""
    gt, fish, _ = _ground_truth(_scene(), fisheye=True)
    assert gt.invdepth.dtype == np.float32 and np.all(gt.invdepth == 0.0)
    assert not gt.hit.any() and not gt.instance.any() and not gt.semantic.any()
    assert not gt.visibility.any() and not gt.backface.any() and not gt.thin.any()
    for range_m, instance in zip(fish.range_m, fish.instance):
        assert np.all(range_m == 0.0) and not instance.any()


def test_a_sunsky_scene_translates_with_its_sun_above_the_horizon(mi):
    """The sunsky emitter's local frame (+Z up) is turned onto the scene's up (-Y): the radiance
    towards the sun is the sun disc's, straight up is dimmer sky and below the horizon is black."""
    from rigsim.render.translate import scene_to_mitsuba

    sdir = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    scene = scenes.Scene("sky", lights=[scenes.SunSkyLight(tuple(sdir), turbidity=3.0)])
    emitter = scene_to_mitsuba(scene).scene.environment()

    def radiance(d):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*(float(v) for v in -np.asarray(d, np.float64) / np.linalg.norm(d)))
        return float(np.asarray(emitter.eval(si)).ravel()[0])

    sun, zenith, below = radiance(sdir), radiance([0, -1, 0]), radiance([0.2, 1.0, 0.1])
    assert sun > 100 * zenith > 0
    assert below == 0.0


def test_a_thin_pole_on_an_erp_column_and_a_camera_bisector_has_no_edge_leaks(mi):
    """Regression: Embree's float32 triangle test let rays through a shared mesh edge reach the pole's back face
    or the wall behind it (26 and 8 of the column's 160 pixels). A 16-sided 2 cm pole at 2 m on the bisector
    of cameras 1 and 2 (azimuth 45 deg, exactly ERP column 400 of 640) has a vertical edge, nearest the
    origin, exactly on that column: every pixel of the column between the pole's ends must hit that edge, at
    range 1.99 m / cos(latitude)."""
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    erp = ERP_PRESETS["legacy"]
    az = np.radians(45.0)
    assert np.allclose(RIG.centres_m()[0] + RIG.centres_m()[1], 0.6 * np.array([1.0, 0.0, 1.0]))  # the bisector
    pole = scenes.SceneObject(
        "pole",
        g.cylinder(0.01, 6.0, 16),
        _grey("pole"),
        2,
        "pole",
        to_world=g.translation(2.0 * np.array([np.sin(az), 0, np.cos(az)])),
    )
    assert np.isclose(np.linalg.norm(pole.world_vertices()[:, [0, 2]], axis=1).min(), 1.99)  # an edge faces the origin
    dirs = erp.directions()
    col = int(np.argmin(np.abs(np.arctan2(dirs[80, :, 0], dirs[80, :, 2]) - az)))
    assert np.allclose(np.arctan2(dirs[:, col, 0], dirs[:, col, 2]), az, atol=1e-12)  # exactly on the column
    caster = RayCaster(scene_to_mitsuba(_scene(_enclosure(), pole), use_analytic=False))
    hits = caster.cast(np.zeros(3), dirs[:, col])
    assert np.all(hits.object_index == 1)  # the pole (object 1) in every row (+-45 deg: within its 3 m ends)
    cos_lat = np.sqrt(dirs[:, col, 0] ** 2 + dirs[:, col, 2] ** 2)
    np.testing.assert_allclose(hits.range_m * cos_lat, 1.99, rtol=1e-6)
    assert np.all(np.einsum("ij,ij->i", hits.normal, dirs[:, col]) < 0)  # its front side, not the back face
    gt = _ground_truth(_scene(_enclosure(), pole), erp)
    assert np.all(gt.instance[:, col] == 2)
