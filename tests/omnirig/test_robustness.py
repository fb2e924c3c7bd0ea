"""omnirig.robustness end to end on the tiny rendered set of tests/conftest.py: corrupted datasets with
byte-identical GT, the drift rendered with the nominal config given to the method, scores, reports,
resume; plus the mean corruption error by hand and the bad-input contract."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from benchmark.corruptions import DRIFT_ROTATION_DEG, drift_magnitudes
from omnirig import robustness as rb
from rigsim import OmniMVSDataset, read_config

SWEEP = ["--sweep-window", "3", "--sweep-aggregation", "box", "--sweep-grid", "20x80@45"]


@pytest.fixture
def tiny(tiny_things_dataset) -> Path:
    """The session's tiny rendered `things` set (tests/conftest.py: 1 frame of the urban rig at 1/16 scale,
    rendered by rigsim)."""
    return tiny_things_dataset


def _state(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.mark.render
def test_end_to_end_resume_and_gt_untouched(tiny, tmp_path):
    out = tmp_path / "rob"
    clean_before = _state(tiny)
    argv = [
        "--dataset",
        str(tiny),
        "--out",
        str(out),
        "--method",
        "sweep",
        "--baseline",
        "none",
        "--corruptions",
        "gaussian_noise,calibration_drift",
        "--severities",
        "1,2",
        "--frames",
        "1",
        "--no-progress",
        *SWEEP,
    ]
    assert rb.main(argv) == 0
    assert _state(tiny) == clean_before, "the clean dataset must not be written"

    doc = json.loads((out / "robustness.json").read_text())
    md = doc["methods"]["sweep"]
    assert md["clean"]["legacy"]["MAE"] > 0 and md["clean"]["frames_scored"] == 1
    for name in ("gaussian_noise", "calibration_drift"):
        for s in ("1", "2"):
            cell = md["cells"][name][s]
            assert cell["frames_scored"] == 1 and np.isfinite(cell["legacy"]["MAE"])
            assert cell["regions"], "full protocol with regions"
            rel = cell["relative_degradation"]["MAE"]
            assert rel == pytest.approx(
                (cell["legacy"]["MAE"] - md["clean"]["legacy"]["MAE"]) / md["clean"]["legacy"]["MAE"]
            )
    # scores equal omnibench's own scoring of the same predictions
    from benchmark.evaluate import score_predictions

    res = score_predictions(
        tiny, out / "pred" / "sweep" / "gaussian_noise" / "s2", frames=[1], protocol="full", progress=False
    )
    assert res.legacy == md["cells"]["gaussian_noise"]["2"]["legacy"]

    clean = OmniMVSDataset.open(tiny)
    for name in ("gaussian_noise", "calibration_drift"):
        for s in (1, 2):
            cell = out / "data" / name / f"s{s}"
            # the method is given the nominal calibration, the clean masks and byte-identical GT
            assert (cell / "config.yaml").read_bytes() == (tiny / "config.yaml").read_bytes()
            assert (cell / "mask1.png").read_bytes() == (tiny / "mask1.png").read_bytes()
            gt = clean.gt_path(1)
            assert (cell / gt.relative_to(tiny)).read_bytes() == gt.read_bytes()
            img = OmniMVSDataset.open(cell).read_image(0, 1)
            assert not np.array_equal(img, clean.read_image(0, 1))
    # the drift was rendered with the perturbed rig, within the documented angles
    for s in (1, 2):
        drifted = read_config(out / "render" / "calibration_drift" / f"s{s}" / "config.yaml")
        ang, _ = drift_magnitudes(clean.rig, [e.pose for e in drifted.cameras])
        assert np.all(ang > 0) and np.all(ang <= DRIFT_ROTATION_DEG[s - 1] + 1e-6)
    csv_rows = (out / "robustness.csv").read_text().strip().splitlines()
    assert len(csv_rows) == 1 + 1 + 4
    assert (out / "robustness_regions.csv").read_text().count("\n") > 5
    html = (out / "robustness.html").read_text()
    assert "calibration_drift" in html and "data:image/png;base64," in html
    assert json.loads((out / "config.json").read_text())["corruptions"] == ["gaussian_noise", "calibration_drift"]

    # a rerun skips every finished cell
    before = _state(out)
    assert rb.main(argv) == 0
    after = _state(out)
    kept = [k for k in before if "/pred/" in f"/{k}" or k.startswith(("data/", "scores/", "render/"))]
    assert kept and all(after[k] == before[k] for k in kept)

    # interrupted cells: a dataset cell without its marker (a half-written image) is rebuilt; a prediction
    # cell without its marker is predicted and scored again; everything else is kept
    cell = out / "data" / "gaussian_noise" / "s2"
    image = cell / clean.image_path(0, 1).relative_to(tiny)
    good = image.read_bytes()
    (cell / rb.CELL_MARKER).unlink()
    image.write_bytes(b"half written")
    (out / "scores" / "sweep" / "gaussian_noise" / "s1.cell.json").unlink()
    assert rb.main(argv) == 0
    again = _state(out)
    assert image.read_bytes() == good, "same seed, same bytes"
    assert again["pred/sweep/gaussian_noise/s1/00001.tiff"] != after["pred/sweep/gaussian_noise/s1/00001.tiff"]
    for k in (
        "pred/sweep/gaussian_noise/s2/00001.tiff",
        "pred/sweep/calibration_drift/s1/00001.tiff",
        "data/calibration_drift/s2/" + rb.CELL_MARKER,
    ):
        assert again[k] == after[k], k
    assert json.loads((out / "robustness.json").read_text())["methods"]["sweep"] == md

    # --report-only computes nothing: a cell not run yet is listed as unfinished and left out
    plus = [a if a != "gaussian_noise,calibration_drift" else "gaussian_noise,jpeg" for a in argv]
    assert rb.main([*plus, "--report-only"]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["unfinished_cells"] == ["jpeg/s1", "jpeg/s2"] and list(doc["corruptions"]) == ["gaussian_noise"]
    assert not (out / "data" / "jpeg").exists()
    assert json.loads((out / "config.json").read_text())["report_only"] is False


@pytest.mark.render
def test_nominal_rig_render_reproduces_the_clean_images(tiny, tmp_path):
    """The drift render rebuilds scene, seeds and image settings from config.yaml: with the nominal rig
    (severity 0) it gives the clean images byte for byte, so the drift cells differ only by the drift."""
    from rigsim.render.generate import render_dataset

    ds = OmniMVSDataset.open(tiny)
    job = rb.drift_job(ds, tmp_path / "s0", 0, [1], seed=0, jobs=1, progress=False)
    assert render_dataset(job, log=lambda *_: None).ok
    for k in range(ds.num_cameras):
        assert (tmp_path / "s0" / ds.image_path(k, 1).relative_to(tiny)).read_bytes() == ds.image_path(
            k, 1
        ).read_bytes()
    rb.check_same_scene(tiny, tmp_path / "s0", 1)


@pytest.mark.render
@pytest.mark.parametrize(
    "args,names",
    [
        (["--corruptions", "jpeg,frost"], ["--corruptions", "frost"]),
        (["--severities", "0-7"], ["--severities", "1-5"]),
        (["--sweep-window", "4"], ["--sweep-window", "odd"]),
    ],
)
def test_bad_options(tiny, tmp_path, user_error, args, names):
    user_error(rb.main, ["--data", tiny, "--out", tmp_path / "o", *args], names=names)


def test_not_a_dataset(tmp_path, user_error):
    (tmp_path / "d").mkdir()
    user_error(rb.main, ["--data", tmp_path / "d", "--out", tmp_path / "o"], names=["config.yaml"])


@pytest.mark.render
def test_drift_needs_a_rendered_dataset(tiny, tmp_path, user_error):
    """A dataset without the rigsim: section (e.g. an official one) cannot be re-rendered: exit 2 naming it."""
    import shutil

    ds = tmp_path / "plain"
    shutil.copytree(tiny, ds, ignore=shutil.ignore_patterns("rigsim_gt"))
    cfg = dataclasses.replace(read_config(ds / "config.yaml"), rigsim={})
    from rigsim.config import write_config

    write_config(cfg, ds / "config.yaml")
    user_error(
        rb.main,
        [
            "--dataset",
            ds,
            "--out",
            tmp_path / "o",
            "--corruptions",
            "calibration_drift",
            "--severities",
            "1",
            "--frames",
            "1",
            "--baseline",
            "none",
            "--no-progress",
            *SWEEP,
        ],
        names=["rigsim"],
        may_write=["o"],
    )


def test_the_prior_row_says_its_cells_repeat_the_clean_run():
    """Fast variant of the next test: robustness.json says where the prior's cell numbers come from."""
    cfg = rb.RobustnessConfig(
        dataset="d", out="o", baseline="none", corruptions=("gaussian_noise",), severities=(2,), prior_train=("t",)
    )
    clean = {m: {"legacy": {"MAE": v}} for m, v in (("sweep", 2.0), ("prior", 5.0))}
    cells = {
        "sweep": {"gaussian_noise": {2: {"legacy": {"MAE": 3.0}}}},
        "prior": {"gaussian_noise": {2: clean["prior"]}},
    }
    doc = rb.summarise(cfg, clean, cells)
    assert (
        doc["methods"]["prior"]["cells_from"] == rb.PRIOR_REUSES_CLEAN and "cells_from" not in doc["methods"]["sweep"]
    )


@pytest.mark.slow  # a sweep and a prior run, predicted and scored (about 20 CPU-seconds)
def test_the_blind_prior_row_is_flat(tmp_path):
    """With a train split beside the scored frames, the blind prior (trained on it) is a row of every table; it
    reads no image, so no image corruption moves its numbers: the error of guessing, for reference."""
    from _training_support import make_toy_dataset

    make_toy_dataset(tmp_path / "d", frames=(1, 2, 3), seed=4)
    out = tmp_path / "rob"
    argv = ["--dataset", str(tmp_path / "d"), "--out", str(out), "--method", "sweep", "--baseline", "none"]
    argv += ["--corruptions", "gaussian_noise", "--severities", "2", "--no-progress", *SWEEP]
    assert rb.main(argv) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert list(doc["methods"]) == ["sweep", "prior"] and doc["config"]["prior_train"] == [str(tmp_path / "d")]
    prior = doc["methods"]["prior"]
    assert prior["cells"]["gaussian_noise"]["2"]["legacy"] == prior["clean"]["legacy"]
    assert "clean" in prior["cells_from"] and not (out / "pred" / "prior" / "gaussian_noise").exists()  # predicted once
    assert prior["clean"]["legacy"]["MAE"] > 0
    assert "prior MAE" in (out / "robustness.html").read_text()
    assert "prior," in (out / "robustness.csv").read_text()
    import argparse

    parser = argparse.ArgumentParser()
    rb.configure_parser(parser)
    assert rb.config_from_args(parser.parse_args([*argv, "--prior-train", "none"])).methods == ("sweep",)
