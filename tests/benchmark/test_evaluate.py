"""benchmark.evaluate.score_predictions on tiny OmniMVS folders built in tmp_path: inputs, policies, exactness."""

import json
import math

import numpy as np
import pytest

from benchmark import ScoreConfig, ScoreError, score_predictions
from benchmark.predictions import PredictionError
from benchmark.regions import RegionConfig
from benchmark.results import Results
from benchmark.synthetic import small_rig_config
from rigsim.dataset import (
    DatasetError,
    DatasetWriter,
    OmniMVSDataset,
    read_invdepth_tiff,
    write_invdepth_tiff,
)
from rigsim.erp import ErpGrid
from rigsim.invdepth import gt_index_and_valid

GRID = "16x64@45"
NO_REGIONS = dict(regions=RegionConfig(sets="none"), progress=False, cache=False)


def analytic_gt(grid: ErpGrid, shift: float = 0.0) -> np.ndarray:
    """A wall 4 m in front (cos-shaped range profile), sky (0) behind, a tiny positive sky band on top."""
    d = grid.directions()
    front = d[..., 2] > 0.2
    inv = np.where(front, d[..., 2] / (4.0 + shift), 0.0).astype(np.float32)
    inv[0, :] = 1e-10
    return inv


def make_dataset(root, frames=(1, 2, 3), grid=GRID, min_depth=1.65, recorded=False):
    from small_dataset import write_small_dataset

    g = ErpGrid.parse(grid)
    rs = {"gt_erp": {"height": g.height, "width": g.width, "phi_max_deg": g.phi_max_deg}} if recorded else {}
    gt = lambda f: analytic_gt(g, shift=0.1 * f)  # noqa: E731
    write_small_dataset(root, small_rig_config(16, min_depth), frames, gt_invdepth_per_m=gt, rigsim=rs)
    return OmniMVSDataset.open(root)


def noisy_index(ds, frames, rng, grid=GRID, sigma=2.0):
    g = ErpGrid.parse(grid)
    out = {}
    for f in frames:
        gi, _ = gt_index_and_valid(ds.read_gt_invdepth(f, g.width), ds.index, erp_height=g.height)
        out[f] = (gi + rng.normal(0, sigma, gi.shape)).astype(np.float32)
    return out


def test_legacy_bit_exact_through_the_pipeline(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    preds = noisy_index(ds, (1, 2, 3), np.random.default_rng(0))
    preds[2][3:5, 10:20] = np.nan
    res = score_predictions(ds.root, preds, protocol="legacy", pred_kind="index", grid=GRID, **NO_REGIONS)
    rows = []
    for f in (1, 2, 3):  # spec 6.3 + 6.4 transcribed, then the float64 (frames, 5) mean of spec 6.5
        gi, valid = gt_index_and_valid(ds.read_gt_invdepth(f, 64), ds.index, erp_height=16)
        p, g, v = preds[f].flatten(), gi.flatten(), valid.flatten() & ~np.isnan(preds[f].flatten())
        e = np.abs(p[v] - g[v]) / 192 * 100
        n = float(v.sum())
        rows.append(
            [
                np.sum(e > 1) / n * 100,
                np.sum(e > 3) / n * 100,
                np.sum(e > 5) / n * 100,
                np.nanmean(e),
                np.sqrt(np.nanmean(e**2)),
            ]
        )
    expected = np.asarray(rows, np.float64).mean(axis=0)
    assert [res.legacy[k] for k in (">1", ">3", ">5", "MAE", "RMS")] == expected.tolist()
    assert "frame_mean" not in res.summary and not res.regions


def test_folder_formats_and_memory_agree(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    preds = noisy_index(ds, (1, 2, 3), np.random.default_rng(1))
    for sub in ("idx", "inv"):
        (tmp_path / sub).mkdir()
    for f, p in preds.items():
        np.save(tmp_path / "idx" / f"{f:05d}.npy", p)
        inv = ds.index.index_to_invdepth(p.astype(np.float64)).astype(np.float32)
        write_invdepth_tiff(tmp_path / "tiff" / f"{f:05d}.tiff", inv)
        np.save(tmp_path / "inv" / f"{f:05d}.npy", inv)
    kw = dict(grid=GRID, **NO_REGIONS)
    mem = score_predictions(ds.root, preds, pred_kind="index", **kw)
    idx = score_predictions(ds.root, tmp_path / "idx", pred_kind="index", **kw)
    tif = score_predictions(ds.root, tmp_path / "tiff", **kw)
    inv = score_predictions(ds.root, tmp_path / "inv", pred_kind="invdepth", **kw)
    assert idx.legacy == mem.legacy  # same float32 arrays
    assert tif.legacy == inv.legacy  # same inverse depths, two containers
    for k, v in mem.legacy.items():  # float32 index -> inverse depth -> index round trip
        assert tif.legacy[k] == pytest.approx(v, rel=1e-3, abs=1e-3)
    assert tif.frames["scored"] == [1, 2, 3] and tif.summary["frame_mean"]["coverage"] == 100.0


def test_perfect_and_shifted_predictions(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    perfect = noisy_index(ds, (1, 2, 3), np.random.default_rng(0), sigma=0.0)
    res = score_predictions(ds.root, perfect, pred_kind="index", grid=GRID, **NO_REGIONS)
    assert res.legacy == {">1": 0.0, ">3": 0.0, ">5": 0.0, "MAE": 0.0, "RMS": 0.0}
    assert res.summary["frame_mean"]["coverage"] == 100.0
    # The index is float32 (as the reference): ranges rebuilt from it agree to float32 precision.
    assert res.summary["pooled"]["AbsRel"] < 1e-6 and res.summary["pooled"]["d1"] == 100.0
    shifted = {f: p + 5.0 for f, p in perfect.items()}  # e = 2.604 % of N
    res = score_predictions(ds.root, shifted, pred_kind="index", grid=GRID, **NO_REGIONS)
    assert res.legacy["MAE"] == pytest.approx(100 * 5 / 192, rel=1e-5)
    assert res.legacy[">3"] == 0.0 and res.legacy[">1"] == 100.0


def test_missing_frames_policies(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    preds = noisy_index(ds, (1, 3), np.random.default_rng(2))
    kw = dict(pred_kind="index", grid=GRID, **NO_REGIONS)
    with pytest.raises(ScoreError, match="no prediction for 1 of 3 frames"):
        score_predictions(ds.root, preds, frames=[1, 2, 3], **kw)
    skip = score_predictions(ds.root, preds, frames=[1, 2, 3], missing="skip", **kw)
    assert skip.frames["skipped"] == [2] and skip.frames["scored"] == [1, 3]
    empty = score_predictions(ds.root, preds, frames=[1, 2, 3], missing="empty", **kw)
    assert empty.legacy == skip.legacy  # the empty frame has no legacy numbers: left out of the mean
    row = next(r for r in empty.per_frame if r["frame"] == 2)
    assert row["status"] == "missing_scored_empty" and row["metrics"]["coverage"] == 0.0
    assert row["metrics"]["MAE_strict"] == 100.0 and row["metrics"]["MAE"] is None
    assert empty.summary["pooled"]["coverage"] < 100.0 and any("without prediction" in w for w in empty.warnings)
    # With no frames given, the predictions decide.
    assert score_predictions(ds.root, preds, **kw).frames["requested"] == [1, 3]


def test_nonfinite_predictions_are_not_covered(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1,))
    p = noisy_index(ds, (1,), np.random.default_rng(3))
    p[1][5, :] = np.inf
    p[1][6, :] = np.nan
    res = score_predictions(ds.root, p, pred_kind="index", grid=GRID, **NO_REGIONS)
    row = res.per_frame[0]
    assert row["prediction"]["posinf"] == 64 and row["prediction"]["nan"] == 64
    assert np.isfinite(res.legacy["MAE"])
    assert row["metrics"]["coverage"] < 100.0 and any("infinite" in w for w in res.warnings)


def test_size_mismatch_policy(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1,))
    full = noisy_index(ds, (1,), np.random.default_rng(0), sigma=0.0)[1]
    half = full[::2, ::2].copy()
    with pytest.raises(PredictionError, match="prediction is 8x32, the evaluation grid is 16x64"):
        score_predictions(ds.root, {1: half}, pred_kind="index", grid=GRID, **NO_REGIONS)
    res = score_predictions(ds.root, {1: half}, pred_kind="index", grid=GRID, resize="bilinear", **NO_REGIONS)
    assert res.per_frame[0]["prediction"]["resized"] and any("resampled" in w for w in res.warnings)
    assert res.legacy["MAE"] < 2.0  # a smooth wall survives 2x resampling


def test_malformed_predictions_give_clear_errors(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1,))
    kw = dict(grid=GRID, **NO_REGIONS)
    bad = tmp_path / "bad"
    bad.mkdir()
    np.save(bad / "00001.npy", np.zeros((2, 16, 64), np.float32))
    with pytest.raises(PredictionError, match=r"00001.npy: expected a 2-D"):
        score_predictions(ds.root, bad, **kw)
    np.save(bad / "00001.npy", np.zeros((16, 64), np.int32))
    with pytest.raises(PredictionError, match="floating-point"):
        score_predictions(ds.root, bad, **kw)
    write_invdepth_tiff(bad / "00001.tiff", np.zeros((16, 64), np.float32))
    with pytest.raises(PredictionError, match="both 00001.npy and 00001.tiff"):
        score_predictions(ds.root, bad, **kw)
    (bad / "00001.npy").unlink()
    import tifffile

    tifffile.imwrite(bad / "00001.tiff", np.zeros((16, 64), np.float32))  # single page: not the GT container
    with pytest.raises(PredictionError, match="two-page TIFF"):
        score_predictions(ds.root, bad, **kw)
    with pytest.raises(PredictionError, match="does not exist"):
        score_predictions(ds.root, tmp_path / "nowhere", **kw)
    with pytest.raises(ScoreError, match="--protocol: expected one of"):
        ScoreConfig(protocol="paper")


def test_frames_from_split_and_missing_gt(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1, 2, 3))
    DatasetWriter(ds.root, ds.config).write_splits({"train": [1], "test": [2, 3]})
    preds = noisy_index(ds, (1, 2, 3), np.random.default_rng(0))
    res = score_predictions(ds.root, preds, frames="test", pred_kind="index", grid=GRID, **NO_REGIONS)
    assert res.frames["scored"] == [2, 3]
    res = score_predictions(ds.root, preds, frames="2-3", pred_kind="index", grid=GRID, **NO_REGIONS)
    assert res.frames["scored"] == [2, 3]
    with pytest.raises(DatasetError, match="00009.tiff: ground truth for frame 9 is missing"):
        score_predictions(ds.root, {**preds, 9: preds[1]}, pred_kind="index", grid=GRID, **NO_REGIONS)


def test_taller_gt_is_cropped_like_the_reference(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1,), grid="32x64@90", recorded=True)
    gi, valid = gt_index_and_valid(ds.read_gt_invdepth(1, 64), ds.index, erp_height=16)
    res = score_predictions(ds.root, {1: gi}, pred_kind="index", grid=GRID, **NO_REGIONS)
    geo = res.geometry
    assert geo["crop_start_row"] == 8 and not geo["gt_grid_assumed"]
    # The kept rows are where the 32-row full-sphere GT puts them, not +-45 deg.
    assert geo["latitude_range_deg"][1] == pytest.approx(90 * 7.5 / 15.5)
    assert res.legacy["MAE"] == 0.0 and res.summary["pooled"]["valid"] == valid.sum()


def test_results_are_deterministic_and_round_trip(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1, 2))
    preds = noisy_index(ds, (1, 2), np.random.default_rng(4))
    a = score_predictions(ds.root, preds, pred_kind="index", grid=GRID, **NO_REGIONS)
    b = score_predictions(ds.root, preds, pred_kind="index", grid=GRID, **dict(NO_REGIONS, workers=1))
    assert a.to_json() == b.to_json()
    paths = a.write(tmp_path / "out" / "res.json")
    assert [p.name for p in paths] == [
        "res.json",
        "res.summary.csv",
        "res.per_frame.csv",
        "res.regions.csv",
        "res.frame_regions.csv",
    ]
    back = Results.read(paths[0])
    assert back.to_json() == a.to_json()
    header = paths[2].read_text().splitlines()[0].split(",")
    assert header[:4] == ["frame", "status", ">1", ">3"]


# ==================================================================================================
# Per-frame x per-region rows; scoring from files equals scoring in memory for every region set
# ==================================================================================================
BOX_GRID = ErpGrid.parse("32x128@90")


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """A box-and-wall dataset with every rigsim extra (3 frames) and noisy index predictions with holes,
    in memory and as files (.npy index and .tiff inverse depth)."""
    from benchmark.synthetic import write_box_wall_dataset

    root = tmp_path_factory.mktemp("box")
    write_box_wall_dataset(root / "ds", small_rig_config(32), BOX_GRID, frames=3, images=False)
    ds = OmniMVSDataset.open(root / "ds")
    rng = np.random.default_rng(11)
    preds = {}
    for f in ds.frames(None):
        gi, _ = gt_index_and_valid(ds.read_gt_invdepth(f, BOX_GRID.width), ds.index, erp_height=BOX_GRID.height)
        p = (gi + rng.normal(0, 3, gi.shape)).astype(np.float32)
        p[rng.random(p.shape) < 0.05] = np.nan
        preds[f] = p
        (root / "npy").mkdir(exist_ok=True)
        np.save(root / "npy" / f"{f:05d}.npy", p)
        write_invdepth_tiff(root / "tiff" / f"{f:05d}.tiff", ds.index.index_to_invdepth(p).astype(np.float32))
    tiff_mem = {f: read_invdepth_tiff(root / "tiff" / f"{f:05d}.tiff") for f in preds}
    return ds, preds, root, tiff_mem


def test_pooled_and_frame_means_are_derived_from_the_rows(box):
    ds, preds, _, _ = box
    res = score_predictions(ds.root, preds, pred_kind="index", grid="gt", progress=False, cache=False)
    rows = res.per_frame_regions
    assert rows and {r["frame"] for r in rows} == set(preds)
    # Summary pooled numbers from the per-frame statistics, by hand.
    st = {k: sum(r["stats"][k] for r in res.per_frame) for k in res.per_frame[0]["stats"]}
    pooled = res.summary["pooled"]
    assert pooled["valid"] == st["n_valid"] and pooled["count"] == st["n_scored"]
    assert pooled["MAE"] == pytest.approx(st["sum_err"] / st["n_scored"], rel=1e-12)
    assert pooled["RMS"] == pytest.approx(math.sqrt(st["sum_err2"] / st["n_scored"]), rel=1e-12)
    assert pooled[">3"] == pytest.approx(100 * st["n_gt3"] / st["n_scored"], rel=1e-12)
    assert pooled["coverage_sa"] == pytest.approx(100 * st["w_scored"] / st["w_valid"], rel=1e-12)
    assert res.summary["frame_mean"]["coverage"] == pytest.approx(
        np.mean([r["metrics"]["coverage"] for r in res.per_frame]), rel=1e-12
    )
    for set_name, rs in res.regions.items():
        for lab in rs["labels"]:
            mine = [r for r in rows if r["region_set"] == set_name and r["label"] == lab["label"]]
            assert len(mine) == 3  # one row per frame
            n = sum(r["stats"]["n_scored"] for r in mine)
            assert lab["count"] == sum(r["metrics"]["valid"] for r in mine)
            if n:
                # pooled MAE re-derived from the rows' own metric values and pixel counts
                assert lab["metrics"]["MAE"] == pytest.approx(
                    sum(r["metrics"]["MAE"] * r["metrics"]["count"] for r in mine if r["metrics"]["count"]) / n,
                    rel=1e-9,
                )
                assert lab["metrics"]["RMS"] == pytest.approx(
                    math.sqrt(
                        sum(r["metrics"]["RMS"] ** 2 * r["metrics"]["count"] for r in mine if r["metrics"]["count"]) / n
                    ),
                    rel=1e-9,
                )
                maes = [r["metrics"]["MAE"] for r in mine if r["metrics"]["MAE"] is not None]
                assert lab["frame_mean"]["MAE"] == pytest.approx(np.mean(maes), rel=1e-12)
            assert lab["frames"] == sum(r["metrics"]["valid"] > 0 for r in mine)
        # each frame's labels partition that frame's valid pixels
        for f_row in res.per_frame:
            part = [r for r in rows if r["region_set"] == set_name and r["frame"] == f_row["frame"]]
            assert sum(r["metrics"]["valid"] for r in part) == f_row["metrics"]["valid"], set_name
    # the CSV has one line per row (plus the header), every metric a column
    text = res.frame_regions_csv().splitlines()
    assert len(text) == len(rows) + 1 and text[0].split(",")[:5] == ["frame", "region_set", "label", "valid", "count"]
    assert (
        Results.from_dict(json.loads(res.to_json())).per_frame_regions == json.loads(res.to_json())["per_frame_regions"]
    )


def _region_set_names():
    from benchmark.regions import REGION_DESCRIPTIONS

    return sorted(REGION_DESCRIPTIONS)


@pytest.mark.parametrize("sets", ["all", *_region_set_names()])
def test_scoring_from_files_equals_scoring_in_memory(box, sets):
    ds, preds, root, tiff_mem = box
    kw = dict(grid="gt", progress=False, cache=False, regions=RegionConfig(sets=sets))
    pairs = [
        (
            score_predictions(ds.root, preds, pred_kind="index", **kw),
            score_predictions(ds.root, root / "npy", pred_kind="index", **kw),
        ),
        (
            score_predictions(ds.root, tiff_mem, pred_kind="invdepth", **kw),
            score_predictions(ds.root, root / "tiff", **kw),
        ),
    ]
    for mem, files in pairs:
        a, b = mem.to_dict(), files.to_dict()
        assert a["predictions"]["source"] == "memory" and b["predictions"]["source"] != "memory"
        a.pop("predictions"), b.pop("predictions")
        assert a == b
        if sets != "all" and sets not in mem.regions_unavailable:
            assert set(mem.regions) == {sets}


def test_negative_huge_all_nan_predictions_and_unscored_frames_are_warned_about(tmp_path):
    ds = make_dataset(tmp_path / "ds", frames=(1, 2, 3))
    gi = {f: gt_index_and_valid(ds.read_gt_invdepth(f, 64), ds.index, erp_height=16) for f in (1, 2)}
    inv = {f: ds.index.index_to_invdepth(g.astype(np.float64)).astype(np.float32) for f, (g, _) in gi.items()}
    where = np.flatnonzero(gi[1][1])  # valid GT pixels of frame 1
    inv[1].flat[where[:10]] = -0.5  # negative inverse depth: farther than infinity
    inv[1].flat[where[10:17]] = 3e38  # finite, but its float32 index overflows
    inv[2][:] = np.nan  # nothing predicted
    res = score_predictions(ds.root, inv, grid=GRID, **NO_REGIONS)  # frames 1-2 of 1-3 predicted
    row1 = res.per_frame[0]["prediction"]
    assert row1["below_zero"] == 10 and row1["huge"] == 7 and row1["posinf"] == 0
    m1 = res.per_frame[0]["metrics"]
    assert m1["count"] == int(gi[1][1].sum())  # the huge pixels are scored, not dropped
    assert math.isfinite(m1["MAE"]) and m1["MAE"] > 1e5  # with an enormous (clamped) error
    assert res.frames["scored"] == [1] and res.frames["without_scored_pixels"] == [2]
    text = " | ".join(res.warnings)
    for expected in (
        "10 prediction pixel(s) in 1 frame(s) are negative",
        "7 finite prediction pixel(s) were too large",
        "1 frame(s) have a prediction without a single scored pixel",
        "the dataset lists 1 more",
    ):
        assert expected in text, text
    json.loads(res.to_json())  # finite numbers only
    png = tmp_path / "png"
    png.mkdir()
    (png / "00001.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(PredictionError, match="00001.png: a PNG without"):
        score_predictions(ds.root, png, grid=GRID, **NO_REGIONS)


def test_gt_only_dataset_helper_records_its_grid(tmp_path):
    """benchmark.synthetic.write_gt_only_dataset: frames, values and the recorded GT grid read back."""
    import numpy as np

    from benchmark.synthetic import write_gt_only_dataset
    from rigsim.dataset import OmniMVSDataset
    from rigsim.erp import ErpGrid

    grid = ErpGrid.parse("16x64@90")
    gt = {3: np.full(grid.shape, 0.25, np.float32), 4: np.full(grid.shape, 0.5, np.float32)}
    ds = OmniMVSDataset.open(write_gt_only_dataset(tmp_path / "ds", grid, gt))
    assert ds.frames(None) == [3, 4] and ds.recorded_gt_grid() == grid
    np.testing.assert_array_equal(ds.read_gt_invdepth(4, grid.width), gt[4])


def test_score_config_is_typed_and_round_trips():
    """ScoreConfig is built by omnicore.typed: typed.to_plain is its inverse, a results file's settings read
    back to the same config, and an unknown or mistyped key is refused with its name."""
    from omnicore.typed import from_mapping, to_plain

    cfg = ScoreConfig(
        protocol="legacy",
        grid="full",
        pred_kind="index",
        missing="skip",
        resize="nearest",
        pred_grid="80x320@45",
        max_range_m=250.0,
        regions=RegionConfig(sets=("thin", "latitude"), thin_width_px=6, distance_edges_m=(0.0, 10.0, math.inf)),
        min_valid_gt_fraction=0.05,
        cache=False,
        cache_dir="somewhere",
        workers=1,
        progress=False,
    )
    assert from_mapping(ScoreConfig, to_plain(cfg)) == cfg
    assert ScoreConfig.from_dict(to_plain(cfg)) == cfg and ScoreConfig.from_dict(to_plain(cfg)).pred_erp.width == 320
    settings = json.loads(json.dumps(cfg.to_dict(), allow_nan=False))  # as a results file holds them
    assert "workers" not in settings and settings["regions"]["distance_edges_m"][-1] == "inf"
    assert ScoreConfig.from_dict(settings, cache_dir="somewhere", workers=1, progress=False) == cfg
    assert ScoreConfig.from_dict({}) == ScoreConfig()
    with pytest.raises(ScoreError, match=r"r.json: unknown config key\(s\) \['protocl'\]"):
        ScoreConfig.from_dict({**settings, "protocl": "full"}, source="r.json")
    with pytest.raises(ScoreError, match=r"unknown config key\(s\) \['edge_band'\] under 'regions'"):
        ScoreConfig.from_dict({**settings, "regions": {**settings["regions"], "edge_band": 2}})
    with pytest.raises(ScoreError, match="'workers': expected an integer"):
        ScoreConfig.from_dict({"workers": 1.5})
    with pytest.raises(ScoreError, match="min_valid_gt_fraction"):
        ScoreConfig(min_valid_gt_fraction=1.5)


def test_frames_with_almost_no_valid_gt_are_named(tmp_path):
    """A frame with valid GT on fewer than 1 % of its ERP pixels: a warning naming it, frames.low_valid_gt,
    and the per-frame valid share; the threshold is a recorded setting."""
    ds = make_dataset(tmp_path / "ds", frames=(1, 2, 3), recorded=True)
    g = ErpGrid.parse(GRID)
    sparse = np.zeros(g.shape, np.float32)
    sparse[7:9, 30:34] = 0.25  # 8 of 1024 pixels (0.78 %)
    DatasetWriter(ds.root, ds.config).write_gt(2, sparse)
    preds = {f: np.full(g.shape, 0.25, np.float32) for f in (1, 2, 3)}
    res = score_predictions(ds.root, preds, frames=[1, 2, 3], grid=GRID, **NO_REGIONS)
    assert res.frames["low_valid_gt"] == [2]
    row = res.per_frame[1]["gt"]
    assert row == {"valid_px": 8, "grid_px": 1024, "valid_fraction": 8 / 1024}
    assert res.per_frame[0]["gt"]["valid_fraction"] > 0.3
    text = " | ".join(res.warnings)
    assert "1 frame(s) have valid GT on fewer than 1 % of their ERP pixels: 2 (0.78 %)" in text, text
    assert res.settings["min_valid_gt_fraction"] == 0.01
    stricter = score_predictions(ds.root, preds, frames=[1, 2, 3], grid=GRID, min_valid_gt_fraction=0.0, **NO_REGIONS)
    assert stricter.frames["low_valid_gt"] == [] and not any("valid GT on fewer" in w for w in stricter.warnings)
    legacy = score_predictions(ds.root, preds, frames=[1, 2, 3], grid=GRID, protocol="legacy", **NO_REGIONS)
    assert legacy.frames["low_valid_gt"] == [2]
