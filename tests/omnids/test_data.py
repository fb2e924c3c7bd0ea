"""omnids.data: normalisation as spec 7.3, GT through the benchmark's own cleaning, deterministic augmentation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _training_support import make_toy_dataset

from omnicore.errors import UserError
from omnids.data import OmniFrames, PhotometricAugment, collate_frames, normalize_image, to_grey
from omnids.engine import StepSampler
from rigsim import DatasetError, ErpGrid, gt_index_and_valid


def test_normalize_matches_spec_7_3_bit_for_bit(sunny_config_path):
    """The reference's operations on a real 768x800 image with its circular FOV mask, to the last bit."""
    from rigsim import read_config

    invalid = read_config(sunny_config_path).cameras[0].camera.invalid_mask()
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, invalid.shape, dtype=np.uint8)
    out = normalize_image(img, invalid, use_rgb=False)
    # the reference's operations with the reference numpy's float32 summation (rigsim.refmath, tested on its
    # own against a literal transcription): same bits under any installed numpy
    from rigsim.refmath import ref_nanmean_f32, ref_nanstd_f32

    ref = img.astype(np.float32)
    ref[invalid] = np.nan
    ref = (ref - ref_nanmean_f32(ref)) / ref_nanstd_f32(ref)
    ref[invalid] = 0
    np.testing.assert_array_equal(out[0], ref)
    assert out.shape == (1, *invalid.shape)
    invalid = np.zeros((20, 30), bool)
    invalid[:5] = True
    img = img[:20, :30]
    rgb = normalize_image(np.stack([img, img // 2, 255 - img], -1), invalid, use_rgb=True)
    assert rgb.shape == (3, 20, 30)
    np.testing.assert_allclose(rgb[1][~invalid].std(), 1.0, atol=1e-5)  # per channel
    assert normalize_image(img, invalid, use_rgb=True).shape == (3, 20, 30)  # grey replicated


def test_grey_is_the_truncated_mean():
    rgb = np.array([[[1, 1, 2], [255, 254, 254]]], np.uint8)
    np.testing.assert_array_equal(to_grey(rgb), [[1, 254]])


def test_framesmake_toy_dataset(tmp_path):
    make_toy_dataset(tmp_path / "toy")
    ds = OmniFrames(tmp_path / "toy", "train", erp=ErpGrid(160, 640, 45.0))
    assert len(ds) == 2
    s = ds[0]
    assert s.images.shape == (4, 1, 96, 100) and s.images.dtype == torch.float32
    assert s.invalid.shape == (4, 96, 100) and s.invalid.dtype == torch.bool
    g, v = gt_index_and_valid(ds.ds.read_gt_invdepth(1), ds.index, erp_height=160)
    np.testing.assert_array_equal(s.gt_index.numpy(), g)
    np.testing.assert_array_equal(s.gt_valid.numpy(), v)
    assert (s.images[s.invalid[:, None].expand_as(s.images)] == 0).all()
    batch = collate_frames([ds[0], ds[1]])
    assert batch["images"].shape == (2, 4, 1, 96, 100) and batch["gt_index"].shape == (2, 160, 640)


def test_augmentation_is_deterministic_and_per_camera(tmp_path):
    make_toy_dataset(tmp_path / "toy")
    aug = PhotometricAugment(enabled=True)
    a = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    b = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    torch.testing.assert_close(a[0].images, b[0].images)
    plain = OmniFrames(tmp_path / "toy", "train")
    assert not torch.allclose(a[0].images, plain[0].images)
    a.set_epoch(1)
    assert not torch.allclose(a[0].images, b[0].images)  # a new draw each epoch
    torch.testing.assert_close(a[0].gt_index, plain[0].gt_index)  # geometry untouched


def test_augmentation_with_corruptions_is_deterministic_and_keeps_the_masks(tmp_path):
    """train.augment_corruptions: the benchmark's per-camera corruptions join the augmentation, drawn from
    the same per-sample Generator (same seed and draw, same bytes), masked pixels stay 0 after normalising."""
    make_toy_dataset(tmp_path / "toy")
    names = ("jpeg", "exposure_mismatch")
    aug = PhotometricAugment(enabled=True, corruptions=names, corruption_prob=1.0, corruption_max_severity=2)
    a = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    b = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    basic = OmniFrames(tmp_path / "toy", "train", augment=PhotometricAugment(enabled=True), seed=5)
    torch.testing.assert_close(a[0].images, b[0].images)
    assert not torch.allclose(a[0].images, basic[0].images)
    s = a[0]
    assert (s.images[s.invalid[:, None].expand_as(s.images)] == 0).all()
    with pytest.raises(ValueError, match="camera_black"):
        PhotometricAugment(enabled=True, corruptions=("camera_black",), corruption_prob=0.5)


def test_train_config_checks_the_corruption_names():
    from omnids.engine import TrainConfig

    cfg = TrainConfig(augment_corruptions=("jpeg",), augment_corruption_prob=0.3, augment_corruption_max_severity=2)
    aug = cfg.photometric_augment(True)
    assert aug.corruptions == ("jpeg",) and aug.corruption_prob == 0.3 and aug.enabled
    with pytest.raises(UserError, match="augment_corruptions"):
        TrainConfig(augment_corruptions=("snow",))
    with pytest.raises(UserError, match="augment_corruption_prob"):
        TrainConfig(augment_corruption_prob=1.5)


def test_missing_gt(tmp_path):
    make_toy_dataset(tmp_path / "toy")
    (tmp_path / "toy/omnidepth_gt_640/00003.tiff").unlink()
    with pytest.raises(DatasetError, match="00003.tiff"):
        OmniFrames(tmp_path / "toy", "test")[0]
    s = OmniFrames(tmp_path / "toy", "test", require_gt=False)[0]
    assert not s.gt_valid.any()


def test_step_sampler_dataset_weights():
    sampler = StepSampler([3, 5], [3.0, 1.0], batch_size=4, steps=1000, seed=0)
    keys = [k for batch in sampler for k in batch]
    share_first = np.mean([d == 0 for d, _, _ in keys])
    assert abs(share_first - 0.75) < 0.03
    assert all(0 <= i < (3, 5)[d] for d, i, _ in keys)
    with pytest.raises(ValueError, match="weights"):
        StepSampler([3, 5], [1.0], 1, 10, 0)


def test_gt_on_a_grid_of_other_height_is_resampled_not_cropped(tmp_path):
    """An 80x640 +-45 deg grid is not the central 80 rows of a 160-row GT: it is sampled by direction."""
    from rigsim import write_invdepth_tiff

    make_toy_dataset(tmp_path / "toy")
    gt = np.repeat(np.linspace(0.05, 0.5, 160, dtype=np.float32)[:, None], 640, 1)  # varies with latitude
    write_invdepth_tiff(tmp_path / "toy/omnidepth_gt_640/00001.tiff", gt)
    import yaml

    p = tmp_path / "toy/config.yaml"
    doc = yaml.safe_load(p.read_text())
    doc["rigsim"] = {"gt_erp": {"height": 160, "width": 640, "phi_max_deg": 45.0}}
    p.write_text(yaml.safe_dump(doc))
    ds = OmniFrames(tmp_path / "toy", "train", erp=ErpGrid(80, 640, 45.0))
    g, valid = ds.gt_on_grid(1, 640)
    src = ErpGrid(160, 640, 45.0)
    pix, _ = src.dir_to_pixel(ErpGrid(80, 640, 45.0).directions())
    expected = gt[np.rint(pix[..., 1]).astype(int), 0]
    np.testing.assert_allclose(ds.index.index_to_invdepth(g[valid]), expected[valid], rtol=1e-5)
    assert g[0, 0] < g[-1, 0] and abs(float(ds.index.index_to_invdepth(g[0, 0])) - 0.05) < 0.01  # the full range


def test_image_scale_resamples_images_and_masks(tmp_path):
    cfg = make_toy_dataset(tmp_path / "toy")
    ds = OmniFrames(tmp_path / "toy", "train", image_scale=0.5)
    s = ds[0]
    assert s.images.shape == (4, 1, 48, 50) and s.invalid.shape == (4, 48, 50)
    expected = cfg.cameras[0].camera.scaled(0.5).invalid_mask()
    assert (s.invalid[0].numpy() >= expected).all()  # at least the scaled calibration's mask
    assert abs(s.invalid[0].float().mean().item() - expected.mean()) < 0.02


def test_intensities_for_an_imagenet_dino_stream(tmp_path):
    """with_intensities: (N, 1 or 3, H, W) values in [0, 1] of the image the network input was made from
    (colour kept where the data has it); without augmentation the network input is unchanged."""
    make_toy_dataset(tmp_path / "toy")
    plain = OmniFrames(tmp_path / "toy", "train")
    both = OmniFrames(tmp_path / "toy", "train", with_intensities=True)
    s, p = both[0], plain[0]
    raw = both.ds.read_image(0, s.frame)
    channels = 3 if raw.ndim == 3 else 1
    assert s.intensities.shape == (4, channels, 96, 100) and s.intensities.dtype == torch.float32
    assert float(s.intensities.min()) >= 0.0 and float(s.intensities.max()) <= 1.0
    expect = raw.transpose(2, 0, 1) if raw.ndim == 3 else raw[None]
    np.testing.assert_allclose(s.intensities[0].numpy(), expect / 255.0, atol=1e-6)
    torch.testing.assert_close(s.images, p.images, atol=1e-5, rtol=0)
    assert p.intensities is None and "intensities" not in collate_frames([p])
    assert collate_frames([s, both[1]])["intensities"].shape == (2, 4, channels, 96, 100)


def test_model_config_asks_for_intensities_only_for_an_imagenet_dino_stream():
    from omnids.config import load_config

    assert load_config("tiny").model.dino_reads_intensities == load_config("tiny").model.needs_dino
    assert not load_config("tiny", ["model.dino.input_norm=spec"]).model.dino_reads_intensities


@pytest.mark.parametrize("kw", [{}, {"with_intensities": True}, {"image_scale": 0.5}])
def test_frame_cache_decodes_once_and_changes_no_sample(tmp_path, kw):
    """cache_mb: each frame's images are read once, later draws (augmented or not) are the same samples as
    without the cache; a cache too small for a frame keeps nothing and still gives the same samples."""
    make_toy_dataset(tmp_path / "toy")
    aug = PhotometricAugment(enabled=True)
    plain = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=3, **kw)
    cached = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=3, cache_mb=16, **kw)
    tiny = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=3, cache_mb=1e-4, **kw)
    reads = []
    read_image = cached.ds.read_image
    cached.ds.read_image = lambda k, frame: reads.append((k, frame)) or read_image(k, frame)
    for draw in [(0, 0), (0, 1), (0, 0), (1, 5)]:
        for i in range(len(plain)):
            a, b, c = plain.get(i, draw), cached.get(i, draw), tiny.get(i, draw)
            for x, y in ((a, b), (a, c)):
                assert torch.equal(x.images, y.images) and torch.equal(x.gt_index, y.gt_index)
                assert torch.equal(x.gt_valid, y.gt_valid)
                assert (x.intensities is None) == (y.intensities is None)
                assert x.intensities is None or torch.equal(x.intensities, y.intensities)
    assert sorted(reads) == sorted((k, f) for f in plain.frames for k in range(4))  # once per camera and frame
    assert 0 < cached._cache_bytes <= 16 * 2**20 and tiny._cache_bytes == 0
    cached.get(0, (0, 0)).gt_index.add_(1)  # a sample is the caller's to change: the cache is not
    assert torch.equal(cached.get(0, (0, 0)).gt_index, plain.get(0, (0, 0)).gt_index)


@pytest.mark.parametrize("kw", [{"use_rgb": True}, {"use_rgb": False}, {"use_rgb": True, "with_intensities": True},
                                {"use_rgb": False, "with_intensities": True}])  # fmt: skip
def test_a_grey_png_among_rgb_ones_is_converted_as_the_reference_does(tmp_path, kw):
    """Issue 28: a grey camera image in an RGB dataset is read (spec 7.1) and replicated to R = G = B, so the
    network input is the spec's (7.3: a grey image normalised, then replicated; grey models: unchanged) and the
    intensities have one shape (this tracebacked in np.stack); the other cameras are untouched."""
    from rigsim.dataset import read_png, write_png

    make_toy_dataset(tmp_path / "d", frames=(1, 2))
    before = OmniFrames(tmp_path / "d", [1], **kw).get(0)
    path = tmp_path / "d" / "cam2" / "00001.png"
    grey = read_png(path)[..., 0].copy()
    write_png(path, grey)
    after = OmniFrames(tmp_path / "d", [1], **kw).get(0)
    assert after.images.shape == before.images.shape
    for k in (0, 2, 3):
        assert torch.equal(after.images[k], before.images[k])
        if after.intensities is not None:
            assert torch.equal(after.intensities[k], before.intensities[k])
    invalid = OmniFrames(tmp_path / "d", [1], **kw).invalid[1]
    expected = normalize_image(grey, invalid, kw["use_rgb"])  # the reference's grey path, straight
    assert torch.equal(after.images[1], torch.from_numpy(expected))
    if after.intensities is not None:
        assert after.intensities.shape == before.intensities.shape
        assert torch.equal(after.intensities[1], torch.from_numpy(np.repeat(grey[None] / np.float32(255), 3, 0)))
