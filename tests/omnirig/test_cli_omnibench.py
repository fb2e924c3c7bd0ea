"""The omnibench CLI: score -> JSON/CSV, the compare gate's exit codes, --record, report, regions, bad inputs."""

import json

import numpy as np
import pytest

from benchmark.compare import Tolerance, compare_results
from benchmark.results import Results
from benchmark.synthetic import small_rig_config, write_box_wall_dataset
from omnirig.cli.omnibench import main
from rigsim.dataset import OmniMVSDataset, write_invdepth_tiff
from rigsim.erp import ErpGrid

GRID = ErpGrid(80, 320, 90.0)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    ds = OmniMVSDataset.open(write_box_wall_dataset(root / "ds", small_rig_config(32), GRID, frames=2))
    rng = np.random.default_rng(7)
    for name, noise in (("good", 0.01), ("bad", 0.04)):
        for f in (1, 2):
            gt = ds.read_gt_invdepth(f, GRID.width)
            pred = np.where(gt > 0, gt * (1 + noise * rng.standard_normal(gt.shape)), 0).astype(np.float32)
            write_invdepth_tiff(root / name / f"{f:05d}.tiff", pred)
    args = ["--dataset", str(ds.root), "--grid", "gt", "--quiet", "--cache-dir", str(root / "cache")]
    for name in ("good", "bad"):
        assert main(["score", *args, "--pred", str(root / name), "--out", str(root / f"{name}.json")]) == 0
    return root


def test_score_writes_json_and_csv(workspace):
    res = Results.read(workspace / "good.json")
    assert res.protocol == "full" and res.frames["scored"] == [1, 2]
    assert set(res.regions) >= {"cams_seeing", "visibility", "thin", "semantic", "depth_edge", "latitude"}
    for name in ("summary", "per_frame", "regions"):
        assert (workspace / f"good.{name}.csv").read_text().count("\n") > 1
    doc = json.loads((workspace / "good.json").read_text())
    assert doc["schema"] == "omnibench-results/1" and doc["software"]["omnibench"]


def test_compare_gate_exit_codes(workspace, capsys):
    good, bad = str(workspace / "good.json"), str(workspace / "bad.json")
    assert main(["compare", good, good]) == 0
    assert main(["compare", bad, good]) == 1  # noisier predictions regress
    out = capsys.readouterr().out
    assert "REGRESSED" in out and "summary" in out
    # Within a generous tolerance the same comparison passes.
    assert main(["compare", bad, good, "--tolerance", "100", "--no-regions"]) == 0
    # The good one against the bad baseline is an improvement.
    assert main(["compare", good, bad, "--no-regions"]) == 0


def test_compare_tolerances_are_directional(workspace):
    good, bad = Results.read(workspace / "good.json"), Results.read(workspace / "bad.json")
    cmp = compare_results(bad, good, Tolerance(per_metric={}), gate_regions=False)
    by = {d.metric: d for d in cmp.deltas if d.where == "summary"}
    assert by["MAE"].regressed and by["d1"].baseline >= by["d1"].new
    delta = by["MAE"].new - by["MAE"].baseline
    ok = compare_results(bad, good, Tolerance(abs_tol=1e9, per_metric={"MAE": delta * 0.5}), gate_regions=False)
    assert [d.metric for d in ok.regressions] == ["MAE"]
    rel = Tolerance(abs_tol=0.01, rel_tol=0.1)
    assert rel.allowed("MAE", 2.0) == pytest.approx(0.2) and rel.allowed("MAE", 0.0) == pytest.approx(0.01)


def test_record_writes_the_baseline(workspace, tmp_path):
    base = tmp_path / "baseline.json"
    assert main(["compare", str(workspace / "bad.json"), str(base), "--record"]) == 0
    assert base.read_bytes() == (workspace / "bad.json").read_bytes()
    assert main(["compare", str(workspace / "good.json"), str(base), "--record"]) == 0
    assert base.read_bytes() == (workspace / "good.json").read_bytes()
    assert main(["compare", str(workspace / "good.json"), str(tmp_path / "missing.json")]) == 2


def test_malformed_inputs_exit_2_with_the_file_named(workspace, tmp_path, capsys):
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    assert main(["compare", str(broken), str(workspace / "good.json")]) == 2
    assert "broken.json: not valid JSON" in capsys.readouterr().err
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"schema": "something-else/9"}))
    assert main(["compare", str(wrong), str(workspace / "good.json")]) == 2
    assert "field 'schema'" in capsys.readouterr().err
    legacy = tmp_path / "legacy.json"
    assert (
        main(
            [
                "score",
                "--dataset",
                str(workspace / "ds"),
                "--pred",
                str(workspace / "good"),
                "--grid",
                "gt",
                "--protocol",
                "legacy",
                "--quiet",
                "--no-cache",
                "--out",
                str(legacy),
            ]
        )
        == 0
    )
    assert main(["compare", str(legacy), str(workspace / "good.json")]) == 2
    assert "protocol differs" in capsys.readouterr().err
    assert (
        main(
            [
                "score",
                "--dataset",
                str(tmp_path),
                "--pred",
                str(workspace / "good"),
                "--quiet",
                "--no-cache",
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "no config.yaml" in capsys.readouterr().err
    assert (
        main(
            [
                "score",
                "--dataset",
                str(workspace / "ds"),
                "--pred",
                str(workspace / "good"),
                "--quiet",
                "--no-cache",
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )  # 80x320 predictions on the default 160x640 grid
    assert "evaluation grid" in capsys.readouterr().err


def test_report_is_self_contained_html(workspace, tmp_path):
    assert main(["report", str(workspace / "bad.json"), "--out", str(tmp_path / "rep"), "--num-frames", "1"]) == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.count("data:image/png;base64,") >= 3
    assert 'src="http' not in page and "src='http" not in page  # nothing fetched from elsewhere
    for text in ("cams_seeing", "<h2>Summary</h2>", "<h2>Frames</h2>", "GT inverse depth (1/m)", "&gt;1", "cam1"):
        assert text in page


def test_report_refuses_to_overwrite_index_html(workspace, tmp_path, user_error):
    """As --help and the README promise: an existing index.html in --out is refused (nothing written), and
    replaced with --force only."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "index.html").write_text("mine")
    user_error(main, ["report", workspace / "bad.json", "--out", out, "--num-frames", "1"], names=("index.html",))
    assert (out / "index.html").read_text() == "mine"
    assert main(["report", str(workspace / "bad.json"), "--out", str(out), "--num-frames", "1", "--force"]) == 0
    assert (out / "index.html").read_text().startswith("<!DOCTYPE html>")


def test_report_refuses_frames_that_were_not_scored(workspace, tmp_path, user_error):
    msg = user_error(main, ["report", workspace / "bad.json", "--out", tmp_path / "rep", "--frames", "5"])
    assert "--frames" in msg and "[5]" in msg and "scored: 1, 2" in msg
    assert not (tmp_path / "rep").exists()


def test_score_refuses_a_bad_out_name_before_scoring(workspace, tmp_path, user_error, monkeypatch):
    import benchmark.evaluate as ev

    def must_not_score(*a, **k):
        raise AssertionError("scored before checking --out")

    monkeypatch.setattr(ev, "score_predictions", must_not_score)
    args = ["score", "--dataset", workspace / "ds", "--pred", workspace / "good", "--grid", "gt", "--quiet"]
    user_error(main, [*args, "--out", tmp_path / "results"], names=("results", ".json"))
    (tmp_path / "folder").mkdir()
    user_error(main, [*args, "--out", tmp_path / "folder"], names=("folder", "is a folder"))


def test_regions_command_writes_maps(workspace, tmp_path):
    out = tmp_path / "maps"
    assert (
        main(
            [
                "regions",
                "--dataset",
                str(workspace / "ds"),
                "--frames",
                "1",
                "--grid",
                "gt",
                "--out",
                str(out),
                "--no-cache",
            ]
        )
        == 0
    )
    with np.load(out / "00001_regions.npz") as z:
        assert z["depth_edge"].shape == (GRID.height, GRID.width)
    doc = json.loads((out / "regions.json").read_text())
    assert doc["cams_seeing"]["source"] == "rigsim" and (out / "00001_thin.png").is_file()


def test_the_one_colouriser():
    from matplotlib import colormaps

    from rigsim.colour import ErrorScale, InvDepthScale, colourise_invdepth

    inv = np.array([[0.0, 0.25, 0.5, 1.0, np.nan, np.inf]], np.float32)
    valid = np.array([[True, True, True, True, True, False]])
    rgb = colourise_invdepth(inv, valid, vmax=0.5)
    magma = (colormaps["magma"](np.array([0.0, 0.5, 1.0, 1.0]))[:, :3] * 255).astype(np.uint8)
    assert rgb.dtype == np.uint8 and rgb.shape == (1, 6, 3)
    assert np.array_equal(rgb[0, :4], magma)  # 0 .. vmax on magma, saturating above
    assert not rgb[0, 4:].any()  # NaN and invalid: black
    # the default top of the scale: the 99th percentile of the valid finite values
    vals = np.linspace(0, 1, 101, dtype=np.float32)[None]
    assert InvDepthScale.fit(vals).vmax == pytest.approx(np.percentile(vals, 99))
    assert InvDepthScale.fit(np.full((2, 2), np.nan)).vmax == 1.0
    # report figures: grey where there is no value; the error scale saturates at its top
    grey = InvDepthScale(1.0).rgb_float(np.array([[np.nan]]))
    assert np.allclose(grey, 0.75)
    err = ErrorScale(5.0).rgb(np.array([[0.0, 5.0, 50.0]]))
    assert np.array_equal(err[0, 1], err[0, 2]) and not np.array_equal(err[0, 0], err[0, 1])
