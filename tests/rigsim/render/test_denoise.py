"""Denoising (`RenderSettings.denoise = 'oidn'`): deterministic, leaves the invalid pixels and the ground truth
alone, renders the same samples as without it, and does not move edges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rigsim import load_rig
from rigsim.erp import ErpGrid
from rigsim.render.denoise import oidn_denoise
from rigsim.render.frame import RenderSettings, RigRenderer, encode_frame, spp_passes
from rigsim.render.groundtruth import GroundTruthSettings

pytestmark = pytest.mark.render

GT = GroundTruthSettings(ErpGrid(40, 80, 90.0))


def _noisy_step(seed: int = 0, shape=(48, 64)) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A two-colour step image with multiplicative noise, its clean version, albedo and normals."""
    rng = np.random.default_rng(seed)
    clean = np.full((*shape, 3), 0.2, np.float32)
    clean[:, shape[1] // 2 :] = 0.7
    noisy = (clean * rng.gamma(4.0, 0.25, clean.shape)).astype(np.float32)
    normal = np.zeros_like(clean)
    normal[..., 2] = 1.0
    return noisy, clean, clean.copy(), normal


def test_oidn_is_deterministic_for_any_thread_count_and_removes_noise():
    noisy, clean, albedo, normal = _noisy_step()
    runs = [oidn_denoise(noisy, albedo, normal, threads=n) for n in (1, 2, 1)]
    assert all(np.array_equal(runs[0], r) for r in runs[1:])
    err_before = np.sqrt(np.mean((noisy - clean) ** 2))
    err_after = np.sqrt(np.mean((runs[0] - clean) ** 2))
    assert err_after < 0.25 * err_before, (err_before, err_after)


def test_invalid_pixels_are_given_back_unchanged():
    noisy, _, albedo, normal = _noisy_step(1)
    invalid = np.zeros(noisy.shape[:2], bool)
    invalid[:, :5] = True
    out = oidn_denoise(noisy, albedo, normal, invalid)
    assert np.array_equal(out[invalid], noisy[invalid])
    assert not np.array_equal(out[~invalid], noisy[~invalid])
    with pytest.raises(ValueError, match="must be"):
        oidn_denoise(noisy, albedo[:, :10], normal)


@pytest.fixture(scope="module")
def analytic_scene():
    import scenes

    return scenes.build_scene(
        "analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2}, np.random.default_rng(0)
    )


@pytest.fixture(scope="module")
def rig():
    return load_rig("omnimvs-urban").scaled(0.0625).rig  # 4 x 48 x 50


def test_denoising_renders_the_same_samples_and_leaves_the_ground_truth_byte_identical(analytic_scene, rig):
    """The radiance is the plain path tracer's, bit for bit (so `--denoise none` frames are unchanged by the
    option); the feature buffers of the separate AOV pass are bit for bit those of Mitsuba's `aov` integrator
    wrapped around the path tracer (the same film samples); every GT file is the same with and without
    denoising, the images differ."""
    from rigsim.presets import load_rig as load_cfg
    from rigsim.render.denoise import AOV_SPEC
    from rigsim.render.translate import scene_to_mitsuba
    from rigsim.render.variant import mitsuba

    mi = mitsuba()
    cfg = load_cfg("omnimvs-urban").scaled(0.0625)
    plain = RigRenderer(rig, RenderSettings(spp=3, max_depth=3, denoise="none", gt=GT))  # passes of 2 + 1 spp
    denoised = RigRenderer(rig, dataclasses.replace(plain.settings, denoise="oidn"))
    ms = scene_to_mitsuba(analytic_scene)
    films = denoised.render_film(ms, 3)
    for a, b in zip(plain.render_film(ms, 3), films):
        assert b.shape[-1] == 9 and np.array_equal(a, b[..., :3])
    path = {"type": "path", "max_depth": 3, "rr_depth": 5, "hide_emitters": False}
    nested = mi.load_dict({"type": "aov", "aovs": AOV_SPEC, "integrator": path})
    film = None
    for n, seed in spp_passes(3, 3):
        part = np.asarray(mi.render(ms.scene, sensor=plain.rig_sensor.sensor, integrator=nested, spp=n, seed=seed))
        part = part.astype(np.float32) * np.float32(n / 3)
        film = part if film is None else film + part
    for a, b in zip(plain.rig_sensor.crop_all(film), films):
        assert np.array_equal(a[..., :3], b[..., :3]) and np.array_equal(a[..., 3:], b[..., 3:])
    files_plain = encode_frame(plain.render(analytic_scene, 3), cfg, 1)
    files_denoised = encode_frame(denoised.render(analytic_scene, 3), cfg, 1)
    assert files_plain.keys() == files_denoised.keys()
    images = {cfg.img_fmt % (k + 1, 1) for k in range(rig.num_cameras)}
    for rel in files_plain:
        if rel in images:
            assert files_plain[rel] != files_denoised[rel], rel
        else:
            assert files_plain[rel] == files_denoised[rel], f"{rel}: GT changed with denoising"


# --------------------------------------------------------------------------------------------------
# edges: the analytic scene's solid sphere, its silhouette against the enclosing sphere
# --------------------------------------------------------------------------------------------------
SUPERSAMPLE = 8
TILE_PX = 8


def _sphere_coverage(rig, k: int, centre_rig: np.ndarray, radius_m: float) -> np.ndarray:
    """(H, W) share of each pixel's square whose contract rays (SUPERSAMPLE^2 per pixel) hit the sphere: the
    GT depth edge at sub-pixel resolution (the sphere is in front of everything else it overlaps)."""
    cam, pose = rig.cameras[k], rig.poses[k]
    h, w = cam.image_size
    offs = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    rows, cols = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    hits = np.zeros((h, w))
    for dy in offs:
        for dx in offs:
            rays, _ = cam.pixel_to_ray(np.stack([cols + dx, rows + dy], -1))
            d = pose.dirs_cam_to_rig(rays)
            d = d / np.linalg.norm(d, axis=-1, keepdims=True)
            oc = pose.centre_m - centre_rig
            b = np.einsum("...i,i->...", d, oc)
            disc = b * b - (oc @ oc - radius_m**2)
            hits += np.isfinite(disc) & (disc >= 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0)
    return hits / SUPERSAMPLE**2


def edge_shifts_px(image_linear: np.ndarray, coverage: np.ndarray, invalid: np.ndarray) -> np.ndarray:
    """Signed displacement (pixels, + = the object grew) of the image's edge from the GT edge, per TILE_PX tile
    holding at least 3 px of edge: sum over the edge band of (c_image - c_gt) / edge length, where c_image =
    (L - L_outside) / (L_inside - L_outside) with the levels taken from the nearby fully inside / outside
    pixels and the edge length = sum of |grad c_gt| (a unit step has a unit integral across the edge). Pixels
    within 5 px of `invalid` or of the image border are left out."""
    from scipy import ndimage

    lum = image_linear.mean(axis=-1)
    near_invalid = ndimage.binary_dilation(np.pad(invalid, 1, constant_values=True), np.ones((11, 11), bool))[
        1:-1, 1:-1
    ]
    inside, outside = (coverage >= 1.0) & ~near_invalid, (coverage <= 0.0) & ~near_invalid
    partial = ~inside & ~outside
    band = ndimage.binary_dilation(partial, np.ones((3, 3), bool))
    win = np.ones((9, 9))

    def local_mean(mask):
        s = ndimage.convolve(np.where(mask, lum, 0.0), win, mode="constant")
        n = ndimage.convolve(mask.astype(float), win, mode="constant")
        return np.where(n > 0, s / np.maximum(n, 1), np.nan)

    lin, lout = local_mean(inside), local_mean(outside)
    c_img = (lum - lout) / (lin - lout)
    gy, gx = np.gradient(coverage)
    grad = np.hypot(gx, gy)
    usable = band & ~near_invalid & np.isfinite(c_img) & (np.abs(lin - lout) > 0.05)
    shifts = []
    h, w = coverage.shape
    for y in range(0, h, TILE_PX):
        for x in range(0, w, TILE_PX):
            t = (slice(y, y + TILE_PX), slice(x, x + TILE_PX))
            m = usable[t]
            length = grad[t][m].sum()
            if length >= 3.0 and m.sum() >= 0.8 * band[t].sum():
                shifts.append((c_img[t][m] - coverage[t][m]).sum() / length)
    return np.array(shifts)


def _outer_ring(invalid: np.ndarray, fraction: float = 0.85) -> np.ndarray:
    """True beyond `fraction` of the fisheye radius (the radius of the valid disc): at the periphery the renderer
    interpolates the contract's rays between pixel centres over a strongly distorted image, which shifts a
    sub-pixel edge (measured: up to 0.5 px in the converged render, denoised or not), not the denoiser."""
    valid = ~invalid
    rows, cols = np.nonzero(valid)
    yy, xx = np.mgrid[: invalid.shape[0], : invalid.shape[1]]
    return np.hypot(yy - rows.mean(), xx - cols.mean()) >= fraction * np.sqrt(valid.sum() / np.pi)


def test_denoising_does_not_move_edges(analytic_scene):
    """On the analytic scene (the solid sphere made a uniform emitter, so that the image is an exact mix of
    two levels at its silhouette, and the exposure lowered so that nothing clips) every tile of the denoised
    images' sphere edge (inside 85 % of the fisheye radius) lies within 0.5 px of the GT depth edge (measured: at
    most 0.11 px; the converged 256 spp render: 0.13 px); the GT fisheye range map agrees with the
    coverage at the pixel centres (the sphere's instance id and its range); a 1 px dilation is detected (the measure can fail)."""
    from scenes import Material
    from scenes.textures import srgb_to_linear

    rig = load_rig("omnimvs-urban").scaled(0.125).rig  # 4 x 96 x 100
    objs = list(analytic_scene.objects)
    k_obj = next(i for i, o in enumerate(objs) if o.name == "object_sphere")
    objs[k_obj] = dataclasses.replace(objs[k_obj], material=Material("glow", kind="emissive", emission=(1.0, 1.0, 1.0)))
    scene = dataclasses.replace(analytic_scene, objects=objs, film_gain=0.5)
    m = np.asarray(objs[k_obj].to_world) @ np.asarray(objs[k_obj].analytic["matrix"])
    world_to_rig = np.linalg.inv(scene.rig_to_world)
    centre = (world_to_rig @ m[:, 3])[:3]
    radius = float(np.linalg.norm((world_to_rig[:3, :3] @ m[:3, :3])[:, 0]))
    renderer = RigRenderer(rig, RenderSettings(spp=16, gt=GroundTruthSettings(ErpGrid(20, 40, 90.0))))
    result = renderer.render(scene, 11)
    all_shifts, dilated_shifts, cams = [], [], 0
    for k in range(rig.num_cameras):
        cov = _sphere_coverage(rig, k, centre, radius)
        if (cov > 0).sum() < 30:
            continue
        cams += 1
        sure = (cov == 0) | (cov == 1)
        hit_gt = (result.fisheye.instance[k] == objs[k_obj].instance_id) & (result.fisheye.range_m[k] > 0)
        assert (hit_gt[sure] == (cov[sure] == 1)).mean() > 0.999
        lin = srgb_to_linear(result.images[k])
        assert lin[~rig.cameras[k].invalid_mask()].max() < 0.98, (
            "the exposure clips: the edge measure needs unclipped levels"
        )
        ring = _outer_ring(rig.cameras[k].invalid_mask())
        all_shifts.append(edge_shifts_px(lin, cov, ring))
        from scipy import ndimage

        grown = np.stack([ndimage.grey_dilation(lin[..., c], size=(3, 3)) for c in range(3)], -1)
        dilated_shifts.append(edge_shifts_px(grown, cov, ring))
    shifts, grown = np.concatenate(all_shifts), np.concatenate(dilated_shifts)
    assert cams >= 1 and len(shifts) >= 6
    assert np.abs(shifts).max() <= 0.5, f"edge moved by up to {np.abs(shifts).max():.2f} px (tiles: {shifts.round(2)})"
    assert np.median(grown) > 0.6, "a 1 px dilation should read as ~1 px"
