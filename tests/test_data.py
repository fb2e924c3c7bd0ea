"""omnids.data: normalisation as spec 7.3, GT through the benchmark's own cleaning, deterministic augmentation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rigsim import DatasetWriter, ErpGrid, gt_index_and_valid, load_rig
from omnids.data import OmniFrames, PhotometricAugment, collate_frames, mixed_sampler, normalize_image, to_grey


def _dataset(root, frames=(1, 2, 3), seed=0):
    cfg = load_rig("omnimvs-urban").scaled(0.125)
    cfg.dataset.update(img_fmt="cam%d/%05d.png", start=frames[0], end=frames[-1])
    w = DatasetWriter(root, cfg)
    w.write_config()
    w.write_masks()
    w.write_splits({"train": list(frames[:-1]), "test": [frames[-1]]})
    rng = np.random.default_rng(seed)
    for f in frames:
        for k in range(4):
            w.write_image(k, f, rng.integers(0, 256, (96, 100, 3), dtype=np.uint8))
        w.write_gt(f, rng.uniform(0.01, 0.6, (320, 640)).astype(np.float32))
    return cfg


def test_normalize_matches_spec_7_3():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (20, 30), dtype=np.uint8)
    invalid = np.zeros((20, 30), bool)
    invalid[:5] = True
    out = normalize_image(img, invalid, use_rgb=False)
    ref = img.astype(np.float32).copy()
    ref[invalid] = np.nan
    ref = (ref - np.nanmean(ref)) / np.nanstd(ref)
    ref[invalid] = 0
    np.testing.assert_allclose(out[0], ref, atol=1e-5)
    assert out.shape == (1, 20, 30)
    rgb = normalize_image(np.stack([img, img // 2, 255 - img], -1), invalid, use_rgb=True)
    assert rgb.shape == (3, 20, 30)
    np.testing.assert_allclose(rgb[1][~invalid].std(), 1.0, atol=1e-5)  # per channel
    assert normalize_image(img, invalid, use_rgb=True).shape == (3, 20, 30)  # grey replicated


def test_grey_is_the_truncated_mean():
    rgb = np.array([[[1, 1, 2], [255, 254, 254]]], np.uint8)
    np.testing.assert_array_equal(to_grey(rgb), [[1, 254]])


def test_frames_dataset(tmp_path):
    _dataset(tmp_path / "toy")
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
    _dataset(tmp_path / "toy")
    aug = PhotometricAugment(enabled=True)
    a = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    b = OmniFrames(tmp_path / "toy", "train", augment=aug, seed=5)
    torch.testing.assert_close(a[0].images, b[0].images)
    plain = OmniFrames(tmp_path / "toy", "train")
    assert not torch.allclose(a[0].images, plain[0].images)
    a.set_epoch(1)
    assert not torch.allclose(a[0].images, b[0].images)  # a new draw each epoch
    torch.testing.assert_close(a[0].gt_index, plain[0].gt_index)  # geometry untouched


def test_missing_gt(tmp_path):
    _dataset(tmp_path / "toy")
    (tmp_path / "toy/omnidepth_gt_640/00003.tiff").unlink()
    with pytest.raises(FileNotFoundError, match="00003.tiff"):
        OmniFrames(tmp_path / "toy", "test")[0]
    s = OmniFrames(tmp_path / "toy", "test", require_gt=False)[0]
    assert not s.gt_valid.any()


def test_mixed_sampler_weights(tmp_path):
    _dataset(tmp_path / "a", frames=(1, 2, 3))
    _dataset(tmp_path / "b", frames=(1, 2, 3, 4, 5), seed=1)
    da, db = OmniFrames(tmp_path / "a", "all"), OmniFrames(tmp_path / "b", "all")
    concat, sampler = mixed_sampler([da, db], [3.0, 1.0], 4000, torch.Generator().manual_seed(0))
    picks = np.array(list(sampler))
    share_a = (picks < len(da)).mean()
    assert abs(share_a - 0.75) < 0.03
    with pytest.raises(ValueError, match="weights"):
        mixed_sampler([da, db], [1.0], 10, torch.Generator())


def test_image_scale_resamples_images_and_masks(tmp_path):
    cfg = _dataset(tmp_path / "toy")
    ds = OmniFrames(tmp_path / "toy", "train", image_scale=0.5)
    s = ds[0]
    assert s.images.shape == (4, 1, 48, 50) and s.invalid.shape == (4, 48, 50)
    expected = cfg.cameras[0].camera.scaled(0.5).invalid_mask()
    assert (s.invalid[0].numpy() >= expected).all()  # at least the scaled calibration's mask
    assert abs(s.invalid[0].float().mean().item() - expected.mean()) < 0.02
