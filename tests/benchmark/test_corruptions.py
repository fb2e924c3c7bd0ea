"""benchmark.corruptions: shape/dtype, determinism, monotone strength with severity, masks respected."""

from __future__ import annotations

import numpy as np
import pytest

from benchmark.corruptions import (
    CORRUPTION_NAMES,
    CORRUPTIONS,
    DRIFT_ROTATION_DEG,
    DRIFT_SHIFT_M,
    RENDERED,
    SEVERITIES,
    CorruptionError,
    apply_corruption,
    corruption_rng,
    drift_magnitudes,
    drift_poses,
    drift_rig_config,
    failing_camera,
    linear_to_srgb,
    parse_corruptions,
    psnr,
    srgb_to_linear,
)
from omnicore.errors import UserError
from rigsim import equidistant_ring

IMAGE_NAMES = [n for n in CORRUPTION_NAMES if n not in RENDERED]


def _textured(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A smooth-plus-edges RGB test image (mid-grey levels, so that noise, gain and clipping all show)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    base = 0.45 + 0.2 * np.sin(xx / 5.0) * np.cos(yy / 7.0)
    checks = ((xx // 8 + yy // 8) % 2) * 0.15
    img = np.stack([base + checks, base * 0.9 + checks, base * 0.8 + checks], -1)
    img += rng.normal(0, 0.01, img.shape)
    return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def frame():
    """A 4-camera ring at 96 x 100 px with its fisheye invalid masks, and the images of two frames."""
    cfg = equidistant_ring(image_size=(96, 100))
    rng = np.random.default_rng(5)
    invalid = [e.camera.invalid_mask() for e in cfg.cameras]
    images = [_textured(rng, 96, 100) for _ in cfg.cameras]
    old = [np.roll(_textured(rng, 96, 100), 17, axis=1)[..., ::-1].copy() for _ in cfg.cameras]
    return cfg, images, invalid, old


def _apply(name, frame, severity, seed=0, f=3, images=None):
    cfg, imgs, invalid, old = frame
    return apply_corruption(
        name, imgs if images is None else images, invalid, cfg.rig, severity, seed, f, old_images=old
    )


@pytest.mark.parametrize("name", IMAGE_NAMES)
def test_shape_dtype_determinism_masks(name, frame):
    cfg, images, invalid, _ = frame
    before = [im.copy() for im in images]
    a = _apply(name, frame, 3)
    b = _apply(name, frame, 3)
    assert len(a) == len(images)
    for x, y, im, m in zip(a, b, images, invalid):
        assert x.shape == im.shape and x.dtype == np.uint8
        assert np.array_equal(x, y), "same seed, same bytes"
        assert np.array_equal(x[m], im[m]), "invalid pixels must stay as they are"
        assert m.any() and (~m).any()
    assert all(np.array_equal(x, y) for x, y in zip(images, before)), "inputs must not be modified"
    assert any(not np.array_equal(x, im) for x, im in zip(a, images)), "the corruption must change something"


@pytest.mark.parametrize("name", IMAGE_NAMES)
def test_psnr_decreases_with_severity(name, frame):
    cfg, images, invalid, _ = frame
    valid = [~m for m in invalid]
    values = [psnr(_apply(name, frame, s), images, valid) for s in SEVERITIES]
    assert all(a > b for a, b in zip(values, values[1:])), f"{name}: PSNR by severity {values}"


DETERMINISTIC = ("defocus_blur", "jpeg", "over_exposure", "vignetting")


@pytest.mark.parametrize("name", [n for n in IMAGE_NAMES if n not in DETERMINISTIC])
def test_seed_changes_random_corruptions(name, frame):
    """Every random corruption depends on the seed (the DETERMINISTIC ones are fixed operations)."""
    a, b = _apply(name, frame, 4, seed=0), _apply(name, frame, 4, seed=1)
    assert any(not np.array_equal(x, y) for x, y in zip(a, b))


def test_grey_images(frame):
    cfg, images, invalid, old = frame
    grey = [im.mean(axis=2).astype(np.uint8) for im in images]
    old_grey = [im.mean(axis=2).astype(np.uint8) for im in old]
    for name in IMAGE_NAMES:
        out = apply_corruption(name, grey, invalid, cfg.rig, 2, 0, 1, old_images=old_grey)
        assert all(o.shape == g.shape and o.dtype == np.uint8 for o, g in zip(out, grey)), name


def test_rng_key_is_the_five_numbers():
    a = corruption_rng(0, "gaussian_noise", 1, 2, 3).random(4)
    assert np.array_equal(a, corruption_rng(0, "gaussian_noise", 1, 2, 3).random(4))
    for other in [
        (1, "gaussian_noise", 1, 2, 3),
        (0, "shot_noise", 1, 2, 3),
        (0, "gaussian_noise", 2, 2, 3),
        (0, "gaussian_noise", 1, 1, 3),
        (0, "gaussian_noise", 1, 2, 0),
    ]:
        assert not np.array_equal(a, corruption_rng(*other).random(4)), other


def test_noise_statistics(frame):
    """Gaussian noise has the documented sigma (measured where nothing clips)."""
    cfg, _, invalid, _ = frame
    flat = [np.full((96, 100, 3), 128, np.uint8) for _ in range(4)]
    out = apply_corruption("gaussian_noise", flat, invalid, cfg.rig, 1, 0, 1)
    d = np.concatenate([(o.astype(float) - 128)[~m].ravel() for o, m in zip(out, invalid)]) / 255
    assert abs(d.std() - 0.04) < 0.002 and abs(d.mean()) < 0.002


def test_exposure_in_linear_light():
    x = np.linspace(0, 1, 101, dtype=np.float32)
    assert np.allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-5)
    assert srgb_to_linear(np.float32([0.5]))[0] == pytest.approx(0.21404, abs=1e-4)


def test_one_camera_faults(frame):
    """camera_black / camera_frozen touch only the failing camera, the same one at every severity; at
    severity 5 its whole valid image is black / the old frame's."""
    cfg, images, invalid, old = frame
    for name in ("camera_black", "camera_frozen"):
        k = failing_camera(0, name, 4)
        for s in SEVERITIES:
            out = _apply(name, frame, s)
            for j in range(4):
                same = np.array_equal(out[j], images[j])
                assert same == (j != k), (name, s, j)
        top = _apply(name, frame, 5)[k]
        want = np.zeros_like(images[k]) if name == "camera_black" else old[k]
        v = ~invalid[k]
        assert np.array_equal(top[v], want[v])
    with pytest.raises(ValueError, match="old_images"):
        apply_corruption("camera_frozen", images, invalid, cfg.rig, 1, 0, 1)


def test_drift_angles_grow_with_severity_and_stay_a_few_degrees():
    cfg = equidistant_ring(image_size=(96, 100))
    prev_ang = prev_shift = None
    for s in SEVERITIES:
        ang, shift = drift_magnitudes(cfg.rig, drift_poses(cfg.rig, s, seed=0))
        assert np.all(ang <= DRIFT_ROTATION_DEG[s - 1] + 1e-9) and np.all(ang >= 0.5 * DRIFT_ROTATION_DEG[s - 1] - 1e-9)
        assert np.all(shift <= DRIFT_SHIFT_M[s - 1] + 1e-12) and np.all(shift >= 0.5 * DRIFT_SHIFT_M[s - 1] - 1e-12)
        if prev_ang is not None:
            assert np.all(ang > prev_ang) and np.all(shift > prev_shift)
        prev_ang, prev_shift = ang, shift
    assert max(DRIFT_ROTATION_DEG) <= 5 and max(DRIFT_SHIFT_M) <= 0.05
    # seeded per camera: cameras drift differently, another seed drifts differently
    a = drift_poses(cfg.rig, 3, 0)
    assert len({tuple(np.round(p.rotvec, 9)) for p in a}) == 4
    assert not np.allclose(drift_poses(cfg.rig, 3, 1)[0].rotvec, a[0].rotvec)


def test_drift_config_keeps_everything_but_the_poses():
    cfg = equidistant_ring(image_size=(96, 100))
    d = drift_rig_config(cfg, 2, seed=0)
    assert d.min_depth_m == cfg.min_depth_m and d.dataset == cfg.dataset
    for a, b in zip(cfg.cameras, d.cameras):
        assert a.camera == b.camera and a.invalid_mask == b.invalid_mask and a.pose != b.pose
    assert cfg.cameras[0].pose == equidistant_ring(image_size=(96, 100)).cameras[0].pose, "input not modified"


def test_registry_and_errors(frame):
    assert set(CORRUPTIONS) == {
        "gaussian_noise",
        "shot_noise",
        "motion_blur",
        "defocus_blur",
        "jpeg",
        "low_light",
        "over_exposure",
        "lens_soiling",
        "sun_flare",
        "vignetting",
        "exposure_mismatch",
        "white_balance_mismatch",
        "camera_black",
        "camera_frozen",
        "calibration_drift",
    }
    assert parse_corruptions("all") == list(CORRUPTION_NAMES)
    assert parse_corruptions("jpeg, motion_blur,jpeg") == ["jpeg", "motion_blur"]
    with pytest.raises(CorruptionError, match="frost"):
        parse_corruptions("jpeg,frost")
    assert issubclass(CorruptionError, UserError)
    with pytest.raises(CorruptionError, match="1-5"):
        _apply("jpeg", frame, 6)
    with pytest.raises(CorruptionError, match="rendered"):
        _apply("calibration_drift", frame, 1)


def test_every_corruption_carries_its_function():
    """The registry is the one place a corruption is added: stored-image corruptions name exactly one function,
    rendered ones none."""
    from benchmark.corruptions import CORRUPTIONS

    for name, info in CORRUPTIONS.items():
        fns = [f for f in (info.per_camera, info.per_frame) if f is not None]
        assert len(fns) == (0 if info.group == "render" else 1), name


@pytest.mark.parametrize(
    "name", ["exposure_mismatch", "white_balance_mismatch", "gaussian_noise", "defocus_blur", "jpeg"]
)
@pytest.mark.parametrize("shape", [(40, 48), (40, 48, 3)])
def test_corrupt_camera_image_keeps_shape_range_and_invalid_pixels(name, shape):
    """The training augmentation's door into the corruptions: float in [0, 1] in, the same shape out,
    invalid pixels untouched, the same bytes from the same Generator, and a real change elsewhere."""
    from benchmark.corruptions import corrupt_camera_image

    rng = np.random.default_rng(0)
    x = rng.uniform(0.2, 0.8, size=shape).astype(np.float32)
    invalid = np.zeros(shape[:2], bool)
    invalid[:5] = True
    y = corrupt_camera_image(name, x, invalid, 2, np.random.default_rng(3))
    assert y.shape == x.shape and y.dtype == np.float32 and 0 <= y.min() and y.max() <= 1
    np.testing.assert_array_equal(y[invalid], x[invalid])
    assert np.abs(y - x)[~invalid].mean() > 1e-3
    np.testing.assert_array_equal(y, corrupt_camera_image(name, x, invalid, 2, np.random.default_rng(3)))


def test_corrupt_camera_image_refuses_frame_faults_and_bad_severities():
    from benchmark.corruptions import PER_CAMERA_NAMES, corrupt_camera_image

    x, invalid = np.zeros((8, 8), np.float32), np.zeros((8, 8), bool)
    assert "camera_black" not in PER_CAMERA_NAMES and "jpeg" in PER_CAMERA_NAMES
    with pytest.raises(CorruptionError, match="per-camera"):
        corrupt_camera_image("camera_black", x, invalid, 1, np.random.default_rng(0))
    with pytest.raises(CorruptionError):
        corrupt_camera_image("jpeg", x, invalid, 6, np.random.default_rng(0))
