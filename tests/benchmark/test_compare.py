"""omnibench compare: tolerance validation, the mean and significant gates, paired bootstrap intervals."""

import dataclasses
import math

import numpy as np
import pytest

from benchmark import compare
from benchmark.compare import Bootstrap, CompareError, Tolerance, compare_results, format_comparison
from benchmark.evaluate import score_predictions
from benchmark.regions import RegionConfig
from benchmark.results import ResultsError
from benchmark.synthetic import small_rig_config
from rigsim.dataset import OmniMVSDataset
from rigsim.erp import ErpGrid
from rigsim.invdepth import gt_index_and_valid

GRID = ErpGrid.parse("24x96@90")
FRAMES = tuple(range(1, 21))  # 20 test frames, as in the issue
TOP = "+60..+90 deg"  # the latitude band of the synthetic regression


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """20 frames with GT everywhere. Baseline: index noise (sigma 2), and in the top latitude band an error of
    about 14 indices (beyond every threshold, so that a change of 2 crosses none). Regression: |index error|
    + 2 in that band in 4 frames. Pure noise of the same size: +2 in 12 frames and -2 in 8 (random order), the
    same mean change as the regression (4 x 2 / 20) but no real one."""
    root = tmp_path_factory.mktemp("compare")
    from small_dataset import write_small_dataset

    lon = np.linspace(0, 2 * np.pi, GRID.width, endpoint=False)
    write_small_dataset(
        root / "ds", small_rig_config(16, 1.65), tuple(FRAMES),
        rigsim={"gt_erp": {"height": GRID.height, "width": GRID.width, "phi_max_deg": 90.0}},
        gt_invdepth_per_m=lambda f: np.broadcast_to(0.2 + 0.1 * np.cos(lon + f), GRID.shape).astype(np.float32),
    )  # fmt: skip
    ds = OmniMVSDataset.open(root / "ds")
    rng = np.random.default_rng(0)
    top = np.zeros(GRID.shape, bool)
    top[: GRID.height // 6] = True  # row 0 looks up: the rows of elevation 60..90 deg
    signs = rng.permutation([1.0] * 12 + [-1.0] * 8)
    base, regression, noise, blind = {}, {}, {}, {}
    for f, sign in zip(FRAMES, signs):
        gi, _ = gt_index_and_valid(ds.read_gt_invdepth(f, GRID.width), ds.index, erp_height=GRID.height)
        p = gi + rng.normal(0, 2.0, gi.shape)
        p[top] = gi[top] + 14.0 + rng.normal(0, 0.5, top.sum())
        base[f] = p.astype(np.float32)
        regression[f] = np.where(top, p + 2.0, p).astype(np.float32) if f <= 4 else base[f]
        noise[f] = np.where(top, p + 2.0 * sign, p).astype(np.float32)
        blind[f] = np.full(gi.shape, np.nan, np.float32)  # a run that covers nothing
    kw = dict(pred_kind="index", grid="gt", progress=False, cache=False, regions=RegionConfig(sets="latitude"))
    return {
        name: score_predictions(ds.root, p, **kw)
        for name, p in (("base", base), ("regression", regression), ("noise", noise), ("nan", blind))
    }


def regressed_where(cmp):
    return {(d.where, d.metric) for d in cmp.regressions}


def test_regression_in_one_region_of_four_frames_is_significant(scored):
    cmp = compare_results(
        scored["regression"],
        scored["base"],
        gate="significant",
        min_region_pixels=0,
        bootstrap=Bootstrap(resamples=1000, seed=1),
    )
    where = {w for w, _ in regressed_where(cmp)}
    assert any(w.startswith("latitude=") for w in where), format_comparison(cmp, show_all=True)
    # nothing regressed outside the changed band
    assert all(w in ("summary",) or TOP in w for w in where), where
    d = next(d for d in cmp.deltas if d.where == f"latitude={TOP}" and d.metric == "MAE")
    assert d.regressed and d.significant and d.ci[0] > 0 and d.ci[0] <= d.delta <= d.ci[1]


def test_pure_noise_fires_the_mean_gate_but_not_the_significant_gate(scored):
    mean = compare_results(scored["noise"], scored["base"], gate="mean", min_region_pixels=0)
    sig = compare_results(
        scored["noise"],
        scored["base"],
        gate="significant",
        min_region_pixels=0,
        bootstrap=Bootstrap(resamples=1000, seed=1),
    )
    reg = compare_results(scored["regression"], scored["base"], gate="mean", min_region_pixels=0)

    def band_mae(c):
        return next(d.delta for d in c.deltas if d.where == f"latitude={TOP}" and d.metric == "MAE")

    assert band_mae(mean) == pytest.approx(band_mae(reg), rel=0.05)  # the same size of change
    assert (f"latitude={TOP}", "MAE") in regressed_where(mean)  # today's rule fires on it
    assert not sig.regressions, format_comparison(sig, show_all=True)
    # the same numbers, the same verdict of the mean rule; only the intervals differ
    for a, b in zip(mean.deltas, sig.deltas):
        assert (a.where, a.metric, a.delta) == (b.where, b.metric, b.delta)
        assert a.worse_beyond_tolerance == b.worse_beyond_tolerance


def test_bootstrap_is_seeded_and_paired(scored):
    a = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=300, seed=5))
    b = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=300, seed=5))
    c = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=300, seed=6))
    assert [d.ci for d in a.deltas] == [d.ci for d in b.deltas]
    assert [d.ci for d in a.deltas] != [d.ci for d in c.deltas]
    # a file against itself: every paired change is exactly 0, so is every interval
    same = compare_results(scored["base"], scored["base"], bootstrap=Bootstrap(resamples=200))
    assert all(d.ci == (0.0, 0.0) for d in same.deltas if d.ci is not None)
    assert not same.regressions
    none = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=0))
    assert all(d.ci is None for d in none.deltas)


def test_summary_interval_is_the_bootstrap_of_the_frame_mean_change(scored):
    new, base = scored["regression"], scored["base"]
    cmp = compare_results(new, base, bootstrap=Bootstrap(resamples=4000, seed=2, confidence=0.9))
    d = next(d for d in cmp.deltas if d.where == "summary" and d.metric == "MAE")
    per = np.array([n["metrics"]["MAE"] - b["metrics"]["MAE"] for n, b in zip(new.per_frame, base.per_frame)])
    assert d.delta == pytest.approx(per.mean(), abs=1e-9)
    # by hand: the same draws, the same quantiles
    rng = np.random.default_rng(2)
    means = per[rng.integers(0, per.size, (4000, per.size))].mean(axis=1)
    assert d.ci == pytest.approx(tuple(np.quantile(means, [0.05, 0.95])), rel=1e-9)


@pytest.mark.parametrize(
    "kwargs, option",
    [
        (dict(abs_tol=math.nan), "--tolerance"),
        (dict(abs_tol=-0.1), "--tolerance"),
        (dict(abs_tol=math.inf), "--tolerance"),
        (dict(rel_tol=math.nan), "--rel-tolerance"),
        (dict(rel_tol=-1.0), "--rel-tolerance"),
        (dict(per_metric={"coverage": math.nan}), "--metric-tolerance coverage"),
        (dict(per_metric={"MAE": -0.01}), "--metric-tolerance MAE"),
        (dict(per_metric={"MAEE": 0.01}), "unknown metric 'MAEE'"),
    ],
)
def test_tolerances_are_validated(kwargs, option):
    with pytest.raises(CompareError) as err:
        Tolerance(**kwargs)
    assert option in str(err.value)


def test_gate_and_bootstrap_options_are_validated(scored):
    with pytest.raises(CompareError, match="--gate"):
        compare_results(scored["base"], scored["base"], gate="median")
    with pytest.raises(CompareError, match="--resamples"):
        Bootstrap(resamples=-1)
    with pytest.raises(CompareError, match="--confidence"):
        Bootstrap(confidence=1.5)


def test_seed_must_be_a_non_negative_integer():
    with pytest.raises(CompareError, match="--seed"):
        Bootstrap(seed=-1)
    with pytest.raises(CompareError, match="--seed"):
        Bootstrap(seed=2**63)


def test_copied_per_frame_rows_cannot_hide_a_change(scored):
    """Issue 28: per-frame rows copied from the baseline made every bootstrap change 0, so `--gate significant`
    passed a real drop of the summary. A file whose numbers are not those of its rows is refused, by field."""
    forged = dataclasses.replace(
        scored["regression"],
        per_frame=scored["base"].per_frame,
        per_frame_regions=scored["base"].per_frame_regions,
    )
    with pytest.raises(ResultsError, match=r"forged\.json: field 'summary\.legacy\.MAE'"):
        compare_results(forged, scored["base"], gate="significant", names=("forged.json", "base.json"))
    # only a region number edited (coverage of one band down 12 points): refused too
    regions = {k: dict(v) for k, v in scored["base"].regions.items()}
    labels = [dict(lab, metrics=dict(lab["metrics"])) for lab in regions["latitude"]["labels"]]
    labels[0]["metrics"]["coverage"] -= 12.0
    regions["latitude"] = dict(regions["latitude"], labels=labels)
    edited = dataclasses.replace(scored["base"], regions=regions)
    with pytest.raises(ResultsError, match=r"regions\.latitude\.labels\[0\]\.metrics\.coverage"):
        compare_results(edited, scored["base"], gate="significant", names=("edited.json", "base.json"))
    # the real files pass the check
    compare_results(scored["regression"], scored["base"], gate="significant", bootstrap=Bootstrap(resamples=50))


def test_a_run_that_covers_nothing_is_a_regression_not_incomparable(scored):
    cmp = compare_results(scored["nan"], scored["base"], gate="significant", bootstrap=Bootstrap(resamples=100))
    assert not cmp.passed
    summary = {d.metric: d for d in cmp.deltas if d.where == "summary"}
    assert summary["MAE"].regressed and summary["coverage"].regressed
    assert summary["coverage"].new == 0.0


def test_bootstrap_memory_is_bounded(scored, monkeypatch):
    """The kept resampled changes are resamples x numbers x 8 bytes; beyond the budget the request is refused
    with the number of resamples that fit, and the draws are made in chunks (the same seed, the same chunks,
    the same intervals)."""
    monkeypatch.setattr(compare, "BOOTSTRAP_MEMORY_BYTES", 1 << 20)
    with pytest.raises(CompareError, match=r"--resamples 100000: .* at most \d+ resamples fit"):
        compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=100_000))
    monkeypatch.setattr(compare, "BOOTSTRAP_MEMORY_BYTES", 1 << 30)
    monkeypatch.setattr(compare, "CHUNK_ELEMENTS", 1000)  # 50 resamples of 20 frames per chunk
    a = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=777, seed=3))
    b = compare_results(scored["noise"], scored["base"], bootstrap=Bootstrap(resamples=777, seed=3))
    assert [d.ci for d in a.deltas] == [d.ci for d in b.deltas]
    assert sum(d.ci is not None for d in a.deltas) > 10


@pytest.mark.slow
def test_a_million_resamples_stay_within_memory(scored, tmp_path):
    """Asserted by the harness: `omnibench compare --resamples 1000000` (the allowed maximum; it reached 11.2 GB)
    in a fresh process limited to 3 GiB of address space."""
    from _hostile import run_cli_bounded

    new, base = tmp_path / "new.json", tmp_path / "base.json"
    scored["noise"].write(new)
    scored["base"].write(base)
    argv = ["compare", new, base, "--gate", "significant", "--resamples", "1000000", "--min-region-pixels", "0"]
    rc, out, err = run_cli_bounded("omnirig.cli.omnibench", argv, memory_bytes=3 * 1024**3, timeout_s=600)
    assert rc in (0, 1), err[-2000:]
    assert "1000000 resamples" in out
