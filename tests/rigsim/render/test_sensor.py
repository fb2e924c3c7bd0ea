"""The rig sensor traces exactly the contract's rays; film layout; pixel filters; environment orientation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special, stats

from rigsim import DoubleSphereCamera, EquidistantCamera, KannalaBrandtCamera, Rig, equidistant_ring, load_rig
from rigsim.render.sensor import FilmLayout, PixelFilter, make_rig_sensor, warp_jitter

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def mi():
    from rigsim.render.variant import mitsuba

    m = mitsuba()
    if m.variant().startswith("scalar"):
        pytest.skip("vectorised sensor tests need a JIT variant (rigsim doctor)")
    return m


def _ring(cameras) -> Rig:
    poses = equidistant_ring(num_cameras=len(cameras)).rig.poses
    return Rig(tuple(cameras), poses)


def _rigs() -> dict[str, Rig]:
    size = (40, 48)
    pp = (23.5, 19.5)
    return {
        "ocam": load_rig("omnimvs-urban").scaled(0.0625).rig,  # 48 x 50
        "equidistant": equidistant_ring(image_size=size, num_cameras=3).rig,
        "kannala_brandt": _ring([KannalaBrandtCamera(size, 200.0, (11.0, 11.0), pp, (0.02, -0.01, 0.001, 0.0))] * 4),
        "double_sphere": _ring([DoubleSphereCamera(size, 190.0, (10.0, 10.0), pp, xi=-0.1, alpha=0.55)] * 2),
        "mixed_sizes": _ring(
            [EquidistantCamera((30, 36), 200.0, 9.0, (17.5, 14.5)), EquidistantCamera(size, 220.0, 10.0, pp)]
        ),
    }


def _trace(mi, sensor, film_xy: np.ndarray):
    """Rays the sensor produces for normalised film positions (n, 2) -> (origins (n, 3), dirs (n, 3), weight)."""
    n = len(film_xy)
    ray, weight = sensor.sample_ray(
        mi.Float(np.zeros(n, np.float32)),
        mi.Float(np.zeros(n, np.float32)),
        mi.Point2f(np.ascontiguousarray(film_xy.T, np.float32)),
        mi.Point2f(np.full((2, n), 0.5, np.float32)),
    )
    return np.asarray(ray.o).T.astype(np.float64), np.asarray(ray.d).T.astype(np.float64), np.asarray(weight)[0]


@pytest.mark.parametrize("model", list(_rigs()))
def test_traced_rays_equal_contract_rays_at_pixel_centres(mi, model):
    rig = _rigs()[model]
    rs = make_rig_sensor(rig)
    for k, cam in enumerate(rig.cameras):
        origin, dirs, _ = rig.pixel_rays_rig(k)
        defined = np.all(np.isfinite(dirs), axis=-1)
        film = rs.layout.film_position(k, cam.pixel_grid()).reshape(-1, 2)
        o, d, w = _trace(mi, rs.sensor, film)
        want = dirs.reshape(-1, 3)[defined.ravel()]
        got = d[defined.ravel()]
        got /= np.linalg.norm(got, axis=1, keepdims=True)
        # angle from the chord (arccos of a dot product near 1 would resolve only ~5e-4 rad)
        angle = 2 * np.arcsin(np.clip(np.linalg.norm(want - got, axis=1) / 2, 0.0, 1.0))
        assert angle.max() < 2e-6, f"{model} cam{k + 1}: max angle {angle.max():.3g} rad from the contract ray"
        np.testing.assert_allclose(o, np.broadcast_to(origin, o.shape), atol=1e-6)
        assert np.all(w[defined.ravel()] == 1.0)
        assert np.all(w[~defined.ravel()] == 0.0)


def test_centre_pixel_looks_along_the_optical_axis(mi):
    # Mitsuba's own sensor tests check this; with the contract's rays it holds for the principal point.
    rig = equidistant_ring(image_size=(41, 41)).rig
    rs = make_rig_sensor(rig)
    for k, pose in enumerate(rig.poses):
        _, d, _ = _trace(mi, rs.sensor, rs.layout.film_position(k, np.array([[20.0, 20.0]])))
        np.testing.assert_allclose(d[0], pose.rotation @ [0, 0, 1], atol=1e-6)


def test_film_layout_tiles_do_not_overlap_and_crop_back():
    layout = FilmLayout(((30, 36), (40, 48), (40, 48)), gap_px=1, margin_px=3)
    assert layout.film_width == 36 + 48 + 48 + 2
    assert layout.film_height == 40
    film = np.arange(layout.film_height * layout.film_width).reshape(layout.film_height, layout.film_width)
    crops = [layout.crop(film, k) for k in range(3)]
    assert [c.shape for c in crops] == [(30, 36), (40, 48), (40, 48)]
    assert len(np.intersect1d(crops[0], crops[1])) == 0
    for k, b in enumerate(layout.boundaries):
        # every boundary lies inside the gap column before camera k+1
        assert layout.film_x0[k] + layout.sizes[k][1] <= b < layout.film_x0[k + 1]
    pos = layout.film_position(1, np.array([[0.0, 0.0], [47.0, 39.0]]))
    np.testing.assert_allclose(pos * [layout.film_width, layout.film_height], [[37.5, 0.5], [84.5, 39.5]])


def _pixel_offsets(mi, rs, rig, k, jitter: np.ndarray, pixel=(20, 16)) -> np.ndarray:
    """Film positions pixel + jitter -> traced rays -> back to camera pixels through the contract's inverse
    (ray_to_pixel) -> offsets from the pixel centre, (n, 2). Pixel p covers film [x0 + p, x0 + p + 1), i.e.
    contract coordinates p + jitter - 0.5."""
    contract = np.asarray(pixel, np.float64) + jitter - 0.5
    _, d, _ = _trace(mi, rs.sensor, rs.layout.film_position(k, contract))
    pix, _ = rig.cameras[k].ray_to_pixel(d @ rig.poses[k].rotation)  # rig -> camera frame: R^T d
    return pix - np.asarray(pixel, np.float64)


def test_box_filter_keeps_samples_inside_their_pixel(mi):
    rig = equidistant_ring(image_size=(40, 48)).rig
    rs = make_rig_sensor(rig, PixelFilter("box"))
    jitter = np.random.default_rng(0).random((4000, 2))
    off = _pixel_offsets(mi, rs, rig, 1, jitter)
    # Between pixel centres the traced ray interpolates the contract's rays bilinearly: its error grows with
    # the pixel's angular size, ~3e-3 px on this coarse 48 px wide 220 deg lens, 6e-4 px at 768 x 800.
    np.testing.assert_allclose(off, jitter - 0.5, atol=5e-3)


def test_gaussian_filter_importance_sampling_matches_the_truncated_gaussian(mi):
    sigma = 0.5
    rig = equidistant_ring(image_size=(40, 48)).rig
    rs = make_rig_sensor(rig, PixelFilter("gaussian", sigma))
    jitter = np.random.default_rng(1).random((20000, 2))
    off = _pixel_offsets(mi, rs, rig, 2, jitter)
    r = 3 * sigma
    assert np.abs(off).max() <= r + 1e-2
    truncated = stats.truncnorm(-r / sigma, r / sigma, scale=sigma)
    for axis in range(2):
        res = stats.kstest(off[:, axis], truncated.cdf)
        assert res.pvalue > 1e-3, f"axis {axis}: offsets do not follow the truncated Gaussian (p={res.pvalue:.2g})"


def test_warp_jitter_is_periodic_and_agrees_between_numpy_and_drjit(mi):
    import drjit as dr

    f = PixelFilter("gaussian", 0.4)
    j = np.linspace(0.0, 1.0, 1001)
    h_np = warp_jitter(j, f, select=np.where, erfinv=special.erfinv)
    assert abs(h_np[0]) < 1e-9 and abs(h_np[-1]) < 1e-9  # h(0) = h(1) = 0: floor() ambiguity is harmless
    # continuous across the joints of its five pieces (at j = m/2, m, 1 - m, 1 - m/2; m = tail mass)
    from rigsim.render.sensor import _gaussian_constants

    m = _gaussian_constants(0.4)[3]
    for joint in (m / 2, m, 1 - m, 1 - m / 2):
        left, right = warp_jitter(np.array([joint - 1e-10, joint + 1e-10]), f, select=np.where, erfinv=special.erfinv)
        assert abs(left - right) < 1e-6, f"jump of {abs(left - right):.3g} px at j = {joint:.4f}"
    h_dr = np.asarray(warp_jitter(mi.Float(j.astype(np.float32)), f, select=dr.select, erfinv=dr.erfinv))
    np.testing.assert_allclose(h_dr, h_np, atol=2e-5)
    assert np.all(warp_jitter(j, PixelFilter("box"), select=np.where, erfinv=special.erfinv) == 0)


def test_pixel_filter_validation_and_parse():
    assert PixelFilter.parse("gaussian:0.3") == PixelFilter("gaussian", 0.3)
    assert PixelFilter.parse("box").radius_px == 0.5
    with pytest.raises(ValueError, match="sigma_px"):
        PixelFilter("gaussian", 0.05)
    with pytest.raises(ValueError, match="pixel filter"):
        PixelFilter.parse("lanczos")


def _env_scene(image: np.ndarray):
    import scenes

    return scenes.Scene("env", objects=[], lights=[scenes.EnvironmentLight((1.0, 1.0, 1.0), image=image)])


def test_environment_map_orientation_matches_the_scene_erp_convention(mi):
    """A sky whose radiance is 0.25 + 0.5 * (d + 1) / 2 per channel seen through the rig: each pixel's
    colour gives back the direction of its contract ray (checks sensor rays and envmap orientation)."""
    from rigsim.render.translate import scene_to_mitsuba
    from scenes.textures import erp_directions

    dirs = erp_directions(256)
    image = (0.25 + 0.25 * (dirs + 1.0)).astype(np.float32)
    rig = equidistant_ring(image_size=(40, 48)).rig
    rs = make_rig_sensor(rig)
    ms = scene_to_mitsuba(_env_scene(image))
    integrator = mi.load_dict({"type": "path", "max_depth": 2})
    film = np.asarray(mi.render(ms.scene, sensor=rs.sensor, integrator=integrator, spp=8, seed=0))
    for k in range(rig.num_cameras):
        img = rs.layout.crop(film, k)
        _, d, _ = rig.pixel_rays_rig(k)
        expected = 0.25 + 0.25 * (d + 1.0)
        err = np.abs(img - expected)
        assert np.median(err) < 0.01 and err.max() < 0.06, f"cam{k + 1}: env colours off by {err.max():.3f}"


def test_same_frame_identical_for_any_thread_count(mi):
    """spp = 7 is rendered as 4 + 2 + 1 power-of-two passes (frame.spp_passes): a single 7-spp pass gave
    1-ulp differences between 1 and 2 Dr.Jit threads at block boundaries."""
    import drjit as dr

    import scenes
    from rigsim.render.frame import RenderSettings, RigRenderer, spp_passes
    from rigsim.render.translate import scene_to_mitsuba

    assert [n for n, _ in spp_passes(7, 1)] == [4, 2, 1]
    assert spp_passes(16, 3) == [(16, 3)]
    scene = scenes.build_scene(
        "analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2}, np.random.default_rng(0)
    )
    rig = load_rig("omnimvs-urban").scaled(0.0625).rig
    renderer = RigRenderer(rig, RenderSettings(spp=7, max_depth=4, pixel_filter=PixelFilter("gaussian", 0.5)))
    ms = scene_to_mitsuba(scene)
    out = []
    threads = dr.thread_count()
    try:
        for n in (1, 2, 1, 2):
            dr.set_thread_count(n)
            out.append(np.stack(renderer.render_radiance(ms, 5)))
    finally:
        dr.set_thread_count(threads)
    for other in out[1:]:
        assert np.array_equal(out[0], other)
    assert out[0].std() > 0


def test_gap_keeps_round_off_at_tile_boundaries_inside_the_gap():
    # positions just left / right of a boundary choose the neighbouring cameras, never a camera's interior
    layout = FilmLayout(((10, 12), (10, 12)), gap_px=1, margin_px=2)
    b = layout.boundaries[0]
    assert layout.film_x0[0] + 12 <= b <= layout.film_x0[1]
    assert math.isclose(b, 12.5)
