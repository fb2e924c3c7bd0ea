"""Report building blocks: the one colouriser's colour-bar PNGs, omnids predict's previews on one scale, and the
reports of several methods on one dataset (their shared frame figures, the batch the demo runs)."""

import io

import numpy as np
import pytest
from PIL import Image

from benchmark import report as report_module
from benchmark.evaluate import score_predictions
from benchmark.results import Results
from benchmark.synthetic import small_rig_config, write_box_wall_dataset
from rigsim import ErpGrid, load_rig
from rigsim.colour import InvDepthScale, with_colourbar_png
from rigsim.dataset import OmniMVSDataset, write_invdepth_tiff


def _png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_colour_bar_png_keeps_the_image_and_adds_its_scale_below():
    rgb = InvDepthScale(1.0).rgb(np.tile(np.linspace(0, 1, 320, dtype=np.float32), (80, 1)))
    img = _png(with_colourbar_png(rgb, InvDepthScale(1.0), "inverse depth (1/m)"))
    assert img.shape[1] == 320 and img.shape[0] > 80 + 40  # the image at its own width, the bar below it
    assert np.abs(img[:80].astype(int) - rgb.astype(int)).max() <= 2  # the image itself is unchanged


def test_predict_previews_share_a_scale_when_asked(tmp_path):
    from omnids.predict import write_prediction

    index = load_rig("omnimvs-urban").index
    erp = ErpGrid(40, 160, 45.0)
    near = np.full(erp.shape, 150.0, np.float32)
    far = np.full(erp.shape, 20.0, np.float32)
    far[:, :80] = 150.0  # the same value as `near` in the left half
    valid = np.ones(erp.shape, bool)
    top = float(index.index_to_invdepth(np.float32(150.0)))
    for name, top_per_m in (("own", None), ("shared", top)):
        out = tmp_path / name
        out.mkdir()
        write_prediction(out, 1, near, valid, index, erp, top_per_m)
        write_prediction(out, 2, far, valid, index, erp, top_per_m)
    own1, own2 = (
        _png((tmp_path / "own" / "00001.png").read_bytes()),
        _png((tmp_path / "own" / "00002.png").read_bytes()),
    )
    sh1, sh2 = (
        _png((tmp_path / "shared" / "00001.png").read_bytes()),
        _png((tmp_path / "shared" / "00002.png").read_bytes()),
    )
    # one shared top: the same inverse depth has the same colour in both frames
    assert np.array_equal(sh1[10, 20], sh2[10, 20])
    # each frame's own 99th percentile: here frame 2's top is also 150, frame 1's too; the far half differs
    assert not np.array_equal(sh2[10, 20], sh2[10, 140]) and own1.shape == own2.shape == sh1.shape


# --------------------------------------------------------------------------------------------------
# The omnibench report pages: what several reports of one dataset share, and the batch the demo runs
# --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_methods(tmp_path_factory):
    """A 2-frame box-wall dataset and the results files of two noisy 'methods' on it (full protocol, regions)."""
    root = tmp_path_factory.mktemp("pages")
    grid = ErpGrid(80, 320, 90.0)
    ds = OmniMVSDataset.open(write_box_wall_dataset(root / "ds", small_rig_config(32), grid, frames=2))
    rng = np.random.default_rng(3)
    files = {}
    for name, noise in (("good", 0.01), ("bad", 0.05)):
        for f in (1, 2):
            gt = ds.read_gt_invdepth(f, grid.width)
            pred = np.where(gt > 0, gt * (1 + noise * rng.standard_normal(gt.shape)), 0).astype(np.float32)
            write_invdepth_tiff(root / name / f"{f:05d}.tiff", pred)
        res = score_predictions(ds.root, root / name, grid="gt", progress=False, cache_dir=str(root / "cache"))
        files[name] = root / f"{name}.json"
        res.write(files[name])
    return files


def test_reports_of_one_dataset_draw_its_frame_figures_once_and_stay_the_same(two_methods, tmp_path, monkeypatch):
    """The demo's batch (build_reports, one FrameFigures for the methods of a dataset) writes the pages that
    separate build_report calls write, byte for byte, and draws each shown frame's GT-only figures once."""
    for name, path in two_methods.items():
        report_module.build_report(Results.read(path), tmp_path / "alone" / name, num_frames=2)
    draws = []
    original = report_module.FrameFigures._draw
    monkeypatch.setattr(
        report_module.FrameFigures,
        "_draw",
        staticmethod(lambda view, ds: draws.append(view.frame) or original(view, ds)),
    )
    pages = report_module.build_reports([(p, tmp_path / "batch" / n) for n, p in two_methods.items()], num_frames=2)
    assert sorted(draws) == [1, 2]  # two pages x two frames, each frame's GT, regions and fisheyes drawn once
    for name, page in zip(two_methods, pages):
        alone = (tmp_path / "alone" / name / "index.html").read_bytes()
        assert page.read_bytes() == alone and alone.count(b"data:image/png;base64,") > 10
