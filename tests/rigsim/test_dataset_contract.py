"""The one dataset contract: the typed `rigsim:` section, the one GT-grid accessor, the one extras reader
and writer (rigsim.extras), and every package going through them."""

from __future__ import annotations

import numpy as np
import pytest

from benchmark.geometry import EvalGeometry
from benchmark.synthetic import small_rig_config, write_box_wall_dataset
from omnicore.typed import to_plain
from rigsim import DatasetError, DatasetWriter, OmniMVSDataset, UnsafePathError, gt_index_and_valid
from rigsim import extras as ex
from rigsim.config import ConfigError
from rigsim.erp import ERP_PRESETS, ErpGrid, resample
from rigsim.section import RigsimSection, parse_rigsim_section, resolve_gt_grid

GRID = ErpGrid(32, 64, 90.0)


@pytest.fixture(scope="module")
def box_dataset(tmp_path_factory) -> OmniMVSDataset:
    root = tmp_path_factory.mktemp("contract") / "box"
    return OmniMVSDataset.open(write_box_wall_dataset(root, small_rig_config(16), GRID, frames=2, images=False))


def test_the_rigsim_section_is_typed_and_round_trips(box_dataset):
    section = box_dataset.config.rigsim_section
    assert isinstance(section, RigsimSection) and section.gt_erp == GRID
    assert section.extras == ("instance_erp", "semantic_erp", "visibility_erp", "backface_erp", "thin_erp")
    assert section.thin_width_px == 5 and section.num_cameras == 4 and section.sky_invdepth == 0.0
    plain = {k: v for k, v in to_plain(section).items() if v is not None}
    assert plain == box_dataset.config.rigsim
    assert parse_rigsim_section(None) == RigsimSection()


@pytest.mark.parametrize(
    "bad, key",
    [
        ({"gt_erp": {"height": 32, "width": 64}}, "rigsim.gt_erp"),
        ({"thin_width_px": 0}, "rigsim.thin_width_px"),
        ({"extras": "visibility_erp"}, "rigsim.extras"),
        ({"seed": 1.5}, "rigsim.seed"),
    ],
)
def test_a_bad_section_names_its_key(bad, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_rigsim_section(bad, "x/config.yaml", error=ConfigError)


def test_one_gt_grid_rule():
    full, legacy = ERP_PRESETS["full"], ERP_PRESETS["legacy"]
    assert resolve_gt_grid(full, (320, 640), "c") == (full, False)
    with pytest.raises(Exception, match="says 320x640, but the GT files are 160x640"):
        resolve_gt_grid(full, (160, 640), "c")
    assert resolve_gt_grid(None, (80, 320), "c", same_shape=ErpGrid(80, 320, 45.0)) == (ErpGrid(80, 320, 45.0), False)
    assert resolve_gt_grid(None, (160, 640), "c") == (legacy, False)
    assert resolve_gt_grid(None, (320, 640), "c") == (ErpGrid(320, 640, 90.0), True)


def test_benchmark_and_network_read_the_same_gt_grid(box_dataset):
    assert box_dataset.recorded_gt_grid() == GRID
    geo = EvalGeometry.resolve(box_dataset, ErpGrid(16, 64, 45.0), GRID.shape)
    assert geo.gt_grid == box_dataset.gt_grid(GRID.shape)[0] == GRID and not geo.gt_grid_assumed
    assert EvalGeometry.resolve(box_dataset, "gt", GRID.shape).eval_grid == GRID
    with pytest.raises(DatasetError, match="rigsim.gt_erp"):
        EvalGeometry.resolve(box_dataset, "gt", (16, 64))


def test_network_gt_on_another_grid_is_the_one_resampler(box_dataset):
    from omnids.data import OmniFrames

    dst = ErpGrid(8, 32, 45.0)
    frames = OmniFrames(box_dataset.root, frames=[1, 2], erp=dst)
    g, valid = frames.gt_on_grid(1, GRID.width)
    want_g, want_valid = gt_index_and_valid(
        resample(box_dataset.read_gt_invdepth(1, GRID.width), GRID, dst, "nearest"), box_dataset.index
    )
    np.testing.assert_array_equal(g, want_g)
    np.testing.assert_array_equal(valid, want_valid)


KINDS = [
    ("instance_erp", np.uint16, None),
    ("semantic_erp", np.uint16, None),
    ("visibility_erp", np.uint8, None),
    ("backface_erp", np.uint16, None),
    ("thin_erp", np.uint8, None),
    ("normal_erp", np.float32, 3),
    ("range_cam%d", np.float32, None),
    ("instance_cam%d", np.uint16, None),
]


@pytest.mark.parametrize("kind, dtype, channels", KINDS, ids=[k[0] for k in KINDS])
def test_extras_write_read_round_trip(tmp_path, kind, dtype, channels):
    rng = np.random.default_rng(3)
    shape = (6, 10) + ((channels,) if channels else ())
    if np.issubdtype(dtype, np.integer):
        img = rng.integers(0, np.iinfo(dtype).max, shape, dtype=dtype)
    else:
        img = rng.standard_normal(shape).astype(dtype)
    cam = 1 if "%d" in kind else None
    path = ex.write_extra(tmp_path, kind, 7, img, cam_index=cam)
    assert path == tmp_path / ex.extra_relpath(kind, 7, cam) and ex.has_extra(tmp_path, kind, cam)
    back = ex.read_extra(tmp_path, kind, 7, cam_index=cam, shape=(6, 10))
    assert back.dtype == dtype
    np.testing.assert_array_equal(back, img)
    with pytest.raises(DatasetError, match="expected"):
        ex.read_extra(tmp_path, kind, 7, cam_index=cam, shape=(5, 10))
    assert ex.encode_extra(kind, img) == path.read_bytes()  # same bytes for the same pixels


def test_extras_refuse_wrong_dtype_and_unknown_kinds(tmp_path):
    with pytest.raises(ValueError, match="uint16"):
        ex.encode_extra("instance_erp", np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="unknown extra"):
        ex.write_extra(tmp_path, "depth_erp", 1, np.zeros((2, 2), np.uint8))
    assert not ex.has_extra(tmp_path, "thin_erp")


def test_region_sets_read_extras_through_the_contract(box_dataset):
    from benchmark.regions import RegionComputer

    geo = EvalGeometry.resolve(box_dataset, ErpGrid(16, 64, 45.0), GRID.shape)
    rc = RegionComputer(box_dataset, geo)
    assert rc.source["semantic"] == rc.source["cams_seeing"] == rc.source["thin"] == "rigsim"
    vis = rc._extra("visibility", 1)
    np.testing.assert_array_equal(vis, ex.read_extra(box_dataset.root, "visibility_erp", 1))


def test_dataset_paths_stay_inside_the_folder(tmp_path):
    cfg = small_rig_config(16)
    root = tmp_path / "ds"
    DatasetWriter(root, cfg).write_config()
    (root / "cam1").symlink_to(tmp_path, target_is_directory=True)
    ds = OmniMVSDataset.open(root)
    with pytest.raises(UnsafePathError, match="outside the dataset folder"):
        ds.image_path(0, 1)
    assert ds.image_path(1, 1) == root / "cam2" / "00001.png"
