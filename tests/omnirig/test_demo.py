"""The demo pipeline end to end in a reduced form: render two tiny frames, run both methods, score, report."""

from __future__ import annotations

import json

import pytest
import torch

from omnids import factory
from omnids.checkpoint import save_checkpoint
from omnids.config import load_config
from omnirig.demo import DemoConfig, ReportPages, StageClock, main, run_demo


@pytest.mark.render
def test_demo_reduced_end_to_end(tmp_path):
    """The default-suite variant: one frame, the sweep and the blind prior (trained on one frame of the main
    scene rendered with seed + 1), through render, predict, score and both pages."""
    from rigsim import OmniMVSDataset

    out = tmp_path / "demo"
    report = run_demo(
        DemoConfig(
            out=str(out),
            frames=1,
            stress_frames=0,
            scale=0.125,
            spp=1,
            methods=("sweep", "prior"),
            prior_frames=1,
            progress=False,
            report_frames=1,
        )
    )
    html = report.read_text()
    assert (
        "sweep: |index error|" in html and "things frame 1" in html and 'href="reports/things/sweep/index.html"' in html
    )
    assert 'href="reports/things/prior/index.html"' in html and "prior: |index error|" in html
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["methods"] == ["sweep", "prior"]
    assert summary["results"]["things"]["sweep"]["legacy"]["MAE"] > 0
    assert summary["results"]["things"]["prior"]["legacy"]["MAE"] > 0
    stages = summary["stages"]  # CPU-seconds per stage (docs/performance.md's make-demo table)
    assert {"render things (1 frames)", "render prior-train (1 frames)", "predict sweep", "demo page"} <= set(stages)
    assert all(v["cpu_s"] >= 0 and v["wall_s"] >= 0 for v in stages.values())
    assert stages["render things (1 frames)"]["cpu_s"] > 0
    assert (out / "reports" / "things" / "sweep" / "index.html").is_file()
    train = OmniMVSDataset.open(out / "data" / "prior-train")
    assert train.splits() == {"train": [1], "test": []}
    assert train.config.rigsim_section.seed == 1  # other worlds than the scored frame (seed 0)
    pred = json.loads((out / "pred" / "things" / "prior" / "prediction.json").read_text())
    assert pred["method"] == "prior" and pred["reads_images"] is False
    assert [s["root"] for s in pred["prior"]["train"]] == [str((out / "data" / "prior-train").resolve())]


def test_stage_clock_adds_cpu_and_wall_per_stage():
    clock = StageClock()
    clock.stage("start")
    sum(i * i for i in range(300_000))  # CPU work in this process
    clock.stage("work")
    clock.stage("start")
    assert list(clock.seconds) == ["start", "work"]
    assert clock.seconds["work"]["cpu_s"] > 0 and clock.seconds["work"]["wall_s"] > 0
    assert clock.seconds["start"]["cpu_s"] > 0  # the process's start-up counts in the first stage
    assert "total" in clock.table().splitlines()[-1]


@pytest.mark.slow
@pytest.mark.render
def test_demo_pipeline_end_to_end(tmp_path):
    from rigsim import load_rig

    # a tiny OmniDS for the 96x100 images of a 1/8-scale urban rig (random weights: the pipeline is tested)
    cfg = load_config(
        "tiny", ["model.input.image_scale=1.0", "model.context.use_dino=false", "model.context.deformable=false"]
    )
    torch.manual_seed(0)
    model = factory.build_model(cfg, load_rig("omnimvs-urban").scaled(0.125))
    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(ckpt, model)

    out = tmp_path / "demo"
    report = run_demo(
        DemoConfig(
            out=str(out),
            frames=1,
            stress_frames=1,
            scale=0.125,
            spp=2,
            checkpoint=str(ckpt),
            progress=False,
            report_frames=1,
        )
    )
    assert report == out / "index.html" and report.stat().st_size > 10_000
    html = report.read_text()
    assert "things" in html and "stress" in html and "sweep" in html and "omnids" in html and "prior" in html
    assert "sweep: |index error|" in html and "omnids: |index error|" in html  # captions as text, not in a figure
    summary = json.loads((out / "summary.json").read_text())

    # the report's numbers are exactly what `omnibench score` gives on the same files
    from benchmark.evaluate import score_predictions

    for scene in ("things", "stress"):
        for method in ("sweep", "omnids", "prior"):
            res = score_predictions(
                out / "data" / scene,
                out / "pred" / scene / method,
                frames="test",
                protocol="full",
                progress=False,
                cache=False,
            )
            assert summary["results"][scene][method]["legacy"] == res.legacy
            assert (out / "reports" / scene / method / "index.html").is_file()


def test_demo_options_are_checked(user_error, tmp_path):
    user_error(main, ["--out", tmp_path / "demo", "--methods", "sweep,nonsense"], names=("--methods", "nonsense"))
    user_error(main, ["--out", tmp_path / "demo", "--scale", "0"], names=("--scale",))
    user_error(main, ["--out", tmp_path / "demo", "--num-frames", "0"], names=("--num-frames",))
    user_error(main, ["--out", tmp_path / "demo", "--prior-frames", "0"], names=("--prior-frames",))


def _scored_box_wall(root):
    """Results files of two noisy predictions on a 2-frame box-wall dataset (full protocol, regions)."""
    import numpy as np

    from benchmark.evaluate import score_predictions
    from benchmark.synthetic import small_rig_config, write_box_wall_dataset
    from rigsim import ErpGrid
    from rigsim.dataset import OmniMVSDataset, write_invdepth_tiff

    grid = ErpGrid(80, 320, 90.0)
    ds = OmniMVSDataset.open(write_box_wall_dataset(root / "ds", small_rig_config(32), grid, frames=2))
    rng = np.random.default_rng(5)
    files = []
    for name, noise in (("a", 0.01), ("b", 0.05)):
        for f in (1, 2):
            gt = ds.read_gt_invdepth(f, grid.width)
            write_invdepth_tiff(
                root / name / f"{f:05d}.tiff", (gt * (1 + noise * rng.standard_normal(gt.shape))).astype(np.float32)
            )
        score_predictions(ds.root, root / name, grid="gt", progress=False, cache=False).write(root / f"{name}.json")
        files.append(root / f"{name}.json")
    return files


def test_report_pages_in_two_processes_are_the_pages_of_one(tmp_path):
    """With 2 processes the first batch is drawn by a spawned worker while this process goes on, and the last is
    split (its later half to the worker, its first half here); the pages are the same bytes as drawn in one
    process, and the worker has ended when `finish` returns (its CPU time is then counted by the stage clock)."""
    import resource

    a, b = _scored_box_wall(tmp_path)
    outputs = {}
    for processes in (1, 2):
        out = tmp_path / str(processes)
        pages = ReportPages(processes, batches=2, num_frames=1)
        assert pages.workers == processes - 1
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        pages.start()
        pages.add([(a, out / "a")], last=False)
        pages.add([(b, out / "b"), (a, out / "a2")], last=True)
        pages.finish()
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if processes == 2:
            assert after.ru_utime + after.ru_stime > before.ru_utime + before.ru_stime  # the worker was reaped
        outputs[processes] = [(out / n / "index.html").read_bytes() for n in ("a", "b", "a2")]
    assert outputs[1] == outputs[2] and outputs[1][0] != outputs[1][1] and outputs[1][0] == outputs[1][2]
    assert ReportPages(4, batches=1, num_frames=1).workers == 0  # one dataset: drawn here, no worker started
