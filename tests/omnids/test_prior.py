"""omnids.prior: the blind prior is the per-pixel median of the training GT, is cached by content, is checked
when read back, and never opens a camera image."""

from __future__ import annotations

import json
import statistics

import numpy as np
import pytest
from _training_support import make_toy_dataset

from omnicore.errors import UserError
from omnids.prior import build_prior, median_prior
from omnids.run import run_predict
from rigsim import ERP_PRESETS, ErpGrid, OmniMVSDataset, read_invdepth_tiff
from rigsim.dataset import DatasetWriter, write_split_file

LEGACY = ERP_PRESETS["legacy"]


def _gt_dataset(root, gts: dict[int, np.ndarray], grid: ErpGrid = LEGACY, train=None, min_depth_m: float = 1.65):
    """A GT-only dataset (benchmark.synthetic) with a train split (default: every frame)."""
    from benchmark.synthetic import write_gt_only_dataset

    write_gt_only_dataset(root, grid, gts, min_depth_m=min_depth_m)
    write_split_file(root, {"train": sorted(train or gts), "test": sorted(set(gts) - set(train or gts))})
    return root


def _gts(rng, frames=(1, 2, 3), grid: ErpGrid = LEGACY) -> dict[int, np.ndarray]:
    """Random GT inverse depth (1/m) per frame; sky (0, invalid) in a band and at random pixels."""
    out = {}
    for f in frames:
        g = rng.uniform(0.02, 0.5, grid.shape).astype(np.float32)
        g[rng.random(grid.shape) < 0.2] = 0.0  # sky here and there (holes of the spec 6.3 closing too)
        out[f] = g
    out[frames[0]][:, :40] = 0.0  # only the other frames are valid in these columns
    for f in frames:
        out[f][:10, :20] = 0.0  # no frame is valid here: the global median fills it
    return out


def test_prior_is_the_per_pixel_median_of_the_valid_training_gt(tmp_path):
    rng = np.random.default_rng(1)
    root = _gt_dataset(tmp_path / "train", _gts(rng, (1, 2, 3, 4)))
    prior = build_prior([root], cache=False, progress=False)
    ds = OmniMVSDataset.open(root)
    maps = {f: ds.gt_index(f) for f in (1, 2, 3, 4)}  # the dataset reader: spec 6.3 index and validity
    all_valid = [float(v) for g, ok in maps.values() for v in g[ok]]
    for r, c in [(50, 100), (80, 5), (159, 639), (0, 300), (120, 20), (5, 5), (9, 19)]:
        vals = [float(g[r, c]) for g, ok in maps.values() if ok[r, c]]
        want = statistics.median(vals) if vals else statistics.median(all_valid)
        assert prior.inv_index[r, c] == pytest.approx(want, rel=1e-6), (r, c, vals)
    never = ~np.any([ok for _, ok in maps.values()], axis=0)
    assert never[:10, :20].all() and prior.filled_px == int(never.sum())
    assert prior.fill_inv_index == pytest.approx(statistics.median(all_valid), rel=1e-6)
    assert prior.inv_index.dtype == np.float32 and prior.inv_index.shape == LEGACY.shape


def test_median_prior_refuses_training_frames_without_valid_gt():
    with pytest.raises(UserError, match="no valid GT"):
        median_prior(np.zeros((2, 4, 4), np.float32), np.zeros((2, 4, 4), bool))


def test_prior_resamples_gt_of_another_grid_onto_the_prediction_grid(tmp_path):
    """GT on a coarse full-sphere grid: resampled by rigsim.erp.resample (nearest) as the training data is."""
    from rigsim.erp import resample
    from rigsim.invdepth import gt_index_and_valid

    grid = ErpGrid(40, 160, 90.0)
    gt = {1: np.full(grid.shape, 0.25, np.float32), 2: np.full(grid.shape, 0.5, np.float32)}
    gt[1][:, :80] = 0.1
    root = _gt_dataset(tmp_path / "coarse", gt, grid)
    prior = build_prior([root], cache=False, progress=False)
    ds = OmniMVSDataset.open(root)
    index = ds.index
    want = [gt_index_and_valid(resample(gt[f], grid, LEGACY, "nearest"), index) for f in (1, 2)]
    both = want[0][1] & want[1][1]
    np.testing.assert_allclose(prior.inv_index[both], ((want[0][0] + want[1][0]) / 2)[both], rtol=1e-6)


def test_prior_cache_is_content_addressed_and_checked(tmp_path, caplog):
    rng = np.random.default_rng(2)
    root = _gt_dataset(tmp_path / "train", _gts(rng))
    cache = tmp_path / "cache"
    first = build_prior([root], cache_dir=cache, progress=False)
    files = list(cache.glob("*.npz"))
    assert [p.name for p in files] == [f"{first.key}.npz"] and not first.from_cache
    again = build_prior([root], cache_dir=cache, progress=False)
    assert again.from_cache and np.array_equal(again.inv_index, first.inv_index) and again.key == first.key

    # a cache file with a doctored map under the right name is not believed: rebuilt and rewritten
    with np.load(files[0], allow_pickle=False) as z:
        meta = np.array(z["meta"])
    np.savez(files[0], inv_index=np.zeros(LEGACY.shape, np.float32), meta=meta)
    rebuilt = build_prior([root], cache_dir=cache, progress=False)
    assert not rebuilt.from_cache and np.array_equal(rebuilt.inv_index, first.inv_index)
    assert "SHA-256" in caplog.text
    files[0].write_bytes(b"not a zip")
    assert not build_prior([root], cache_dir=cache, progress=False).from_cache
    assert build_prior([root], cache_dir=cache, progress=False).from_cache  # the rewritten file is good again

    # other GT bytes: another key, another file
    ds = OmniMVSDataset.open(root)
    gt = ds.read_gt_invdepth(2)
    DatasetWriter(root, ds.config).write_gt(2, np.where(gt > 0, gt * 0.5, 0).astype(np.float32))
    changed = build_prior([root], cache_dir=cache, progress=False)
    assert changed.key != first.key and not changed.from_cache and len(list(cache.glob("*.npz"))) == 2
    assert not np.array_equal(changed.inv_index, first.inv_index)


def test_prior_never_reads_a_camera_image(tmp_path, monkeypatch):
    """Same prediction bytes with every image of both datasets garbled or deleted (and the target's GT gone)."""
    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3, 4), seed=0)
    make_toy_dataset(tmp_path / "test", frames=(7, 8, 9), seed=1)
    kw = dict(method="prior", train=[str(tmp_path / "train")], frames="7-9", progress=False)
    run_predict(str(tmp_path / "test"), str(tmp_path / "p1"), prior_cache_dir=str(tmp_path / "c1"), **kw)
    for i, png in enumerate(
        sorted((tmp_path / "train").rglob("cam*/*.png")) + sorted((tmp_path / "test").rglob("cam*/*.png"))
    ):
        if i % 2:
            png.unlink()
        else:
            png.write_bytes(b"garbage, not a PNG")
    for tif in (tmp_path / "test").rglob("*.tiff"):
        tif.unlink()

    def no_images(*args, **kwargs):
        raise AssertionError("the prior read a camera image")

    monkeypatch.setattr(OmniMVSDataset, "read_image", no_images)
    run_predict(str(tmp_path / "test"), str(tmp_path / "p2"), prior_cache_dir=str(tmp_path / "c2"), **kw)
    for f in (7, 8, 9):
        a = (tmp_path / "p1" / f"{f:05d}.tiff").read_bytes()
        assert a == (tmp_path / "p2" / f"{f:05d}.tiff").read_bytes()
    assert (tmp_path / "p1" / "00007.tiff").read_bytes() == (tmp_path / "p1" / "00009.tiff").read_bytes()


def test_prior_prediction_record_and_score(tmp_path):
    from benchmark.evaluate import score_predictions

    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3), seed=0)
    make_toy_dataset(tmp_path / "test", frames=(5, 6), seed=1)
    summary = run_predict(
        str(tmp_path / "test"),
        str(tmp_path / "pred"),
        method="prior",
        train=[str(tmp_path / "train")],
        frames="5-6",
        prior_cache_dir=str(tmp_path / "cache"),
        progress=False,
    )
    assert summary.frames == [5, 6]
    doc = json.loads((tmp_path / "pred" / "prediction.json").read_text())
    assert doc["method"] == "prior" and doc["reads_images"] is False and "median GT inverse index" in doc["description"]
    assert doc["prior"]["train"][0]["frames"] == [1, 2] and doc["prior"]["train"][0]["split"] == "train"
    assert len(doc["prior"]["train"][0]["gt_sha256"]) == 2 and doc["frames"] == [5, 6]
    res = score_predictions(tmp_path / "test", tmp_path / "pred", frames="5-6", protocol="legacy", progress=False)
    assert res.legacy["MAE"] > 0 and res.frames["scored"] == [5, 6]


def test_prior_on_a_dataset_of_another_index_scale_keeps_the_inverse_depth(tmp_path):
    gt = {1: np.full(LEGACY.shape, 0.2, np.float32), 2: np.full(LEGACY.shape, 0.3, np.float32)}
    train = _gt_dataset(tmp_path / "train", gt)
    target = _gt_dataset(tmp_path / "target", {9: gt[1]}, min_depth_m=0.5)
    run_predict(str(target), str(tmp_path / "pred"), method="prior", train=[str(train)], frames="9", progress=False)
    inv = read_invdepth_tiff(tmp_path / "pred" / "00009.tiff")
    np.testing.assert_allclose(inv, 0.25, rtol=1e-5)  # median of 0.2 and 0.3 1/m, whatever the index scale


def test_prior_option_errors(tmp_path, user_error):
    from omnirig.cli.omnids import main

    make_toy_dataset(tmp_path / "test", frames=(1, 2), seed=0)
    _gt_dataset(tmp_path / "nosplit", {1: np.full(LEGACY.shape, 0.2, np.float32)})
    (tmp_path / "nosplit" / "splits.yaml").unlink()
    base = ["predict", "--data", tmp_path / "test", "--method", "prior"]
    user_error(main, [*base, "--out", tmp_path / "o1"], names=("--train",))
    user_error(main, [*base, "--out", tmp_path / "o2", "--train", tmp_path / "nosplit"], names=("nosplit", "'train'"))
    user_error(
        main,
        [
            "predict",
            "--data",
            tmp_path / "test",
            "--method",
            "sweep",
            "--train",
            tmp_path / "test",
            "--out",
            tmp_path / "o3",
        ],
        names=("--train",),
    )


def test_paper_protocol_prior_method(tmp_path, bench_script):
    """bench/paper_protocol.py: a `prior:DIR[,DIR]` method is the blind prior of those datasets' train split."""
    pp = bench_script("paper_protocol")
    make_toy_dataset(tmp_path / "a", frames=(1, 2, 3), seed=0)
    make_toy_dataset(tmp_path / "b", frames=(1, 2), seed=2)
    make_toy_dataset(tmp_path / "held", frames=(4, 5), seed=1)
    pp._predict(f"prior:{tmp_path / 'a'},{tmp_path / 'b'}", str(tmp_path / "held"), tmp_path / "pred", "4-5")
    pred = json.loads((tmp_path / "pred" / "prediction.json").read_text())
    assert pred["method"] == "prior" and [s["frames"] for s in pred["prior"]["train"]] == [[1, 2], [1]]


@pytest.mark.slow
def test_paper_protocol_has_a_prior_row(tmp_path, bench_script):
    """bench/paper_protocol.py end to end: the prior's row in the tables, in every block."""
    pp = bench_script("paper_protocol")
    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3), seed=0)
    make_toy_dataset(tmp_path / "held", frames=(4, 5), seed=1)
    out = tmp_path / "protocol"
    argv = ["--family", f"toy={tmp_path / 'held'}", "--out", str(out), "--frames", "4-5"]
    assert pp.main([*argv, "--method", f"blind prior=prior:{tmp_path / 'train'}", "--method", "midpoint=midpoint"]) == 0
    record = json.loads((out / "protocol.json").read_text())
    assert record["table"]["blind prior"]["toy"]["legacy"]["MAE"] > 0
    assert "| blind prior |" in (out / "tables.md").read_text()
    pred = json.loads((out / "pred" / "blind_prior" / "toy" / "prediction.json").read_text())
    assert pred["method"] == "prior" and pred["prior"]["train"][0]["frames"] == [1, 2]
