"""OmniMVS layout: write/read round trip, the two-page TIFF, masks, splits, bad files."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import tifffile
import yaml
from _hostile import huge_header_tiff

from rigsim import (
    DatasetError,
    DatasetWriter,
    OmniMVSDataset,
    load_rig,
    read_invdepth_tiff,
    write_invdepth_tiff,
)
from rigsim.dataset import OFFICIAL_SPLITS, encode_invdepth_tiff, parse_frame_spec, read_png


def _write_small(root, frames=(1, 2, 3), gt_rows=320):
    from small_dataset import write_small_dataset

    rng = np.random.default_rng(0)
    images, gts = {}, {}

    def image(f, k):
        images[f, k] = rng.integers(0, 256, (192, 200, 3), dtype=np.uint8)
        return images[f, k]

    def gt(f):
        gts[f] = rng.uniform(0.01, 0.6, (gt_rows, 640)).astype(np.float32)
        return gts[f]

    cfg = write_small_dataset(
        root, load_rig("omnimvs-urban").scaled(0.25), frames, gt_invdepth_per_m=gt, image=image, masks=True,
        splits={"train": list(frames[:-1]), "test": [frames[-1]]}, dataset={"img_fmt": "cam%d/%05d.png"},
    )  # fmt: skip
    return cfg, images, gts


def test_dataset_roundtrip(tmp_path):
    root = tmp_path / "mydata"
    cfg, images, gts = _write_small(root)
    ds = OmniMVSDataset.open(root)
    assert ds.frames("train") == [1, 2] and ds.frames("test") == [3] and ds.frames() == [1, 2, 3]
    assert ds.frames("2-3") == [2, 3]
    for (f, k), img in images.items():
        np.testing.assert_array_equal(ds.read_image(k, f), img)
    grey = ds.read_image(0, 1, grey=True)
    np.testing.assert_array_equal(grey, np.floor(images[1, 0].astype(np.float64).sum(2) / 3).astype(np.uint8))
    for f, gt in gts.items():
        np.testing.assert_array_equal(ds.read_gt_invdepth(f), gt)
    g, valid = ds.gt_index(1)
    assert g.shape == (160, 640) and valid.all()
    for k in range(4):
        np.testing.assert_array_equal(ds.invalid_mask(k), cfg.cameras[k].camera.invalid_mask())


def test_layout_is_exactly_the_spec(tmp_path):
    root = tmp_path / "d"
    _write_small(root, frames=(1,))
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    assert files == [
        "cam1/00001.png",
        "cam2/00001.png",
        "cam3/00001.png",
        "cam4/00001.png",
        "config.yaml",
        "mask1.png",
        "mask2.png",
        "mask3.png",
        "mask4.png",
        "omnidepth_gt_640/00001.tiff",
        "splits.yaml",
    ]


def test_tiff_is_two_pages_with_the_right_dtypes(tmp_path):
    inv = np.random.default_rng(1).uniform(0, 1, (160, 640)).astype(np.float32)
    p = tmp_path / "00001.tiff"
    write_invdepth_tiff(p, inv)
    with tifffile.TiffFile(p) as tif:
        assert len(tif.pages) == 2
        p0, p1 = tif.pages
        assert p0.dtype == np.uint8 and p0.shape == (80, 320, 3) and p0.photometric == tifffile.PHOTOMETRIC.RGB
        assert p0.compression == tifffile.COMPRESSION.NONE
        assert p1.dtype == np.float32 and p1.shape == (160, 640)
        assert p1.photometric == tifffile.PHOTOMETRIC.MINISBLACK
        assert p1.compression in (tifffile.COMPRESSION.ADOBE_DEFLATE, tifffile.COMPRESSION.DEFLATE)
        assert p1.predictor == 1
    np.testing.assert_array_equal(read_invdepth_tiff(p), inv)


def test_mask_png_format(tmp_path):
    root = tmp_path / "d"
    cfg, *_ = _write_small(root, frames=(1,))
    m = read_png(root / "mask1.png")
    assert m.dtype == np.uint8 and m.ndim == 2 and set(np.unique(m)) == {0, 255}
    np.testing.assert_array_equal(m == 255, cfg.cameras[0].camera.invalid_mask())


def test_sunny_masks_computed_as_the_loaders(sunny_config_path, tmp_path):
    """Masks of the full-resolution Sunny rig have the spec 3.7 counts."""
    from rigsim import read_config

    cfg = read_config(sunny_config_path)
    w = DatasetWriter(tmp_path, cfg)
    paths = w.write_masks()
    counts = [int((read_png(p) == 255).sum()) for p in paths]
    assert counts == [201_591, 141_482, 189_043, 196_475]


def test_single_page_and_wrong_size_gt_are_rejected(tmp_path):
    root = tmp_path / "d"
    _write_small(root, frames=(1,))
    ds = OmniMVSDataset.open(root)
    gt_path = ds.gt_path(1)
    tifffile.imwrite(gt_path, np.zeros((160, 640), np.float32))
    with pytest.raises(DatasetError, match="two-page TIFF"):
        ds.read_gt_invdepth(1)
    gt_path.write_bytes(encode_invdepth_tiff(np.zeros((160, 320), np.float32)))
    with pytest.raises(DatasetError, match="expected 640"):
        ds.read_gt_invdepth(1)
    gt_path.write_bytes(encode_invdepth_tiff(np.zeros((100, 640), np.float32)))
    with pytest.raises(DatasetError, match="fewer than 160"):
        ds.gt_index(1)
    gt_path.write_bytes(b"not a tiff")
    with pytest.raises(DatasetError, match="cannot read TIFF"):
        ds.read_gt_invdepth(1)


def test_image_size_mismatch_and_missing_files(tmp_path):
    root = tmp_path / "d"
    cfg, *_ = _write_small(root, frames=(1,))
    import cv2

    cv2.imwrite(str(root / "cam2/00001.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DatasetError, match=r"cam2/00001.png: image is 10x10"):
        ds = OmniMVSDataset.open(root)
        ds.read_image(1, 1)
    with pytest.raises(DatasetError, match="missing"):
        OmniMVSDataset.open(root).read_image(0, 7)
    with pytest.raises(DatasetError, match="no config.yaml"):
        OmniMVSDataset.open(tmp_path)


def test_official_split_names(tmp_path):
    assert len(OFFICIAL_SPLITS["omnithings"]["train"]) == 9216 and len(OFFICIAL_SPLITS["omnithings"]["test"]) == 1024
    assert OFFICIAL_SPLITS["sunny"]["test"] == list(range(701, 1001))
    assert len(OFFICIAL_SPLITS["omnihouse"]["test"]) == 512
    # Official data (no splits.yaml, no rigsim: section) named like an official dataset: the official split.
    root = tmp_path / "sunny"
    _write_small(root, frames=(1,))
    (root / "splits.yaml").unlink()
    raw = (root / "config.yaml").read_text()
    cfg_plain = yaml.safe_load(raw)
    cfg_plain.pop("rigsim", None)
    (root / "config.yaml").write_text(yaml.safe_dump(cfg_plain))
    official = OmniMVSDataset.open(root)
    assert official.is_official and official.frames("test") == list(range(701, 1001))
    # The loaders join the lower-cased name to the root: a folder named 'Sunny' is never found by them,
    # so it does not get the official split either (it keeps its own splits.yaml).
    other = tmp_path / "Sunny"
    _write_small(other, frames=(1, 2))
    assert OmniMVSDataset.open(other).frames("test") == [2]


def test_reads_the_real_sunny_sample(reference_dir):
    ds = OmniMVSDataset.open(reference_dir / "sunny_single")
    assert ds.frames() == [1]
    imgs = ds.read_images(1)
    assert all(i.shape == (768, 800, 3) and i.dtype == np.uint8 for i in imgs)
    assert ds.invalid_mask(0).sum() == 201_591  # no mask file: computed from the calibration
    itbt = OmniMVSDataset.open(reference_dir / "itbt_sample")
    assert itbt.frames() == [1, 2, 3] and itbt.read_image(2, 3).shape == (1532, 1600)


def test_frame_spec():
    assert parse_frame_spec("1,3,5-7") == [1, 3, 5, 6, 7]
    with pytest.raises(ValueError):
        parse_frame_spec("9-2")


@pytest.mark.parametrize("name", sorted(OFFICIAL_SPLITS))
def test_rigsim_data_named_like_an_official_dataset_keeps_its_split(tmp_path, caplog, name):
    """Issue 26: `rigsim render --test-frames 1 --out runs/sunny` must not get the official test frames 701-1000;
    the override is said out loud, naming the rule."""
    root = tmp_path / name
    _write_small(root, frames=(1, 2))
    with caplog.at_level(logging.WARNING, logger="rigsim.dataset"):
        ds = OmniMVSDataset.open(root)
        assert not ds.is_official
        assert ds.frames("test") == [2] and ds.frames("train") == [1]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, warnings  # once per dataset, however often the splits are asked
    assert f"named {name!r}" in warnings[0] and "official split applies only to official data" in warnings[0]


def test_rigsim_section_alone_marks_rigsim_data(tmp_path, caplog):
    """A rigsim-written folder whose splits.yaml was deleted is still not official data: all its frames, with
    the warning."""
    root = tmp_path / "omnihouse"
    _write_small(root, frames=(1, 2))
    (root / "splits.yaml").unlink()
    with open(root / "config.yaml", "a") as f:
        f.write("rigsim:\n  format: rigsim-dataset/1\n")
    ds = OmniMVSDataset.open(root)
    with caplog.at_level(logging.WARNING, logger="rigsim.dataset"):
        assert ds.splits() == {"all": [1, 2]}
    assert "rigsim: section" in caplog.text


def test_tiff_header_declaring_a_huge_map_is_refused_before_reading(tmp_path):
    """The declared shape is checked from the header: a 100000x100000 float32 page (37 GiB) is never read."""
    p = huge_header_tiff(tmp_path / "00001.tiff")
    assert p.stat().st_size < 10_000
    with pytest.raises(DatasetError, match="100000x100000"):
        read_invdepth_tiff(p)
    small = tmp_path / "00002.tiff"
    small.write_bytes(encode_invdepth_tiff(np.ones((8, 16), np.float32)))
    with pytest.raises(DatasetError, match="expected 640 columns"):
        read_invdepth_tiff(small, expected_shape=(None, 640))
    assert read_invdepth_tiff(small, expected_shape=(8, 16)).shape == (8, 16)


@pytest.mark.parametrize("fraction", [0.5, 0.9, 0.05])
def test_truncated_tiff_is_one_line_error(tmp_path, fraction, capsys):
    data = encode_invdepth_tiff(np.random.default_rng(0).uniform(0.01, 1, (64, 128)).astype(np.float32))
    p = tmp_path / "00001.tiff"
    p.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(DatasetError, match="00001.tiff"):
        read_invdepth_tiff(p)
    assert capsys.readouterr().err == ""  # tifffile's own complaints are not printed besides the error
