"""The main job end to end (`make demo`, `omnids demo`, `python -m omnirig.demo`): render a small dataset
with rigsim, run the methods (the classical sweep, the shipped OmniDS model and the blind prior), score them
with omnibench (full protocol, regions) and write one HTML report that compares them.

The blind prior (`omnids.prior`) is the per-pixel median GT of `prior_frames` training frames of the main
scene rendered with seed + 1 (other worlds than the scored ones, with the cheapest images, 1 sample per pixel
and direct light only: the prior reads their GT only, never an image); it is the row every method has to beat.

Layout of the output folder:
    data/<scene>/          the rendered OmniMVS-layout datasets (resumable: a rerun skips done frames)
    data/prior-train/      the prior's training frames (the main scene, seed + 1, all in the train split)
    pred/<scene>/<method>/ predictions (omnids.predict format)
    results/<scene>/<method>.json   omnibench results;  reports/<scene>/<method>/index.html  per-method reports
    index.html             the demo report (omnirig/templates/demo.html.j2);  summary.json  its numbers (the
                           same as the results files) and the resolved config
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnicore.cli import add_deprecated_alias
from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes
from omnicore.typed import from_mapping, to_plain

from .cli import workflow_main

log = logging.getLogger("omnirig.demo")

HEADLINE = (">1", ">3", ">5", "MAE", "RMS")
METHODS = ("sweep", "omnids", "prior")
PRIOR_TRAIN = "prior-train"
"""The folder under data/ of the prior's training frames."""


class DemoError(UserError, ValueError):
    """A demo setting that cannot be used; names the option."""


@dataclass(frozen=True)
class DemoConfig:
    """Settings of the demo (saved in summary.json). out: output folder; frames: frames of the main scene;
    scene: its generator; stress_frames: frames of the stress generator (0: none); scale: image scale of the
    urban rig; spp: samples per pixel; methods: of METHODS; checkpoint: OmniDS checkpoint (None: the
    shipped model); seed; jobs: processes for rendering and for the per-method report pages (None: one render
    process, whose threads use every core, and one report process per usable core, at most one per dataset);
    rig: rig preset; progress: progress bars; report_frames: frames shown per dataset; stress_params: parameters of the stress generator; prior_frames: training
    frames of the blind prior (the main scene rendered with seed + 1)."""

    out: str = "runs/demo"
    frames: int = 4
    scene: str = "things"
    stress_frames: int = 2
    scale: float = 0.25
    spp: int = 8
    methods: tuple[str, ...] = METHODS
    checkpoint: str | None = None
    seed: int = 0
    jobs: int | None = None
    rig: str = "omnimvs-urban"
    progress: bool = True
    report_frames: int = 2
    # The stress cube sits outside the baseline: at the rig centre (the generator's default) it hides the whole
    # sphere from the rig origin at ~0.3 m, closer than the index range, so no GT pixel would be scored.
    stress_params: dict[str, float] = field(default_factory=lambda: {"faces_object_distance_m": 2.0})
    prior_frames: int = 2

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise DemoError(f"--num-frames: expected an integer >= 1, got {self.frames}")
        if self.stress_frames < 0:
            raise DemoError(f"--stress-frames: expected an integer >= 0, got {self.stress_frames}")
        if not 0 < self.scale <= 1:
            raise DemoError(f"--scale: expected a number in (0, 1], got {self.scale}")
        for option, value, least in (
            ("--spp", self.spp, 1),
            ("--jobs", self.jobs, 1),
            ("--report-frames", self.report_frames, 0),
        ):
            if value is not None and value < least:
                raise DemoError(f"{option}: expected an integer >= {least}, got {value}")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise DemoError(f"--methods: expected a comma list of {', '.join(METHODS)}, got {','.join(self.methods)}")
        if self.prior_frames < 0 or ("prior" in self.methods and self.prior_frames < 1):
            raise DemoError(
                f"--prior-frames: expected an integer >= 1 when --methods has prior (0 only without it), got "
                f"{self.prior_frames}"
            )


def _render(
    cfg: DemoConfig,
    scene: str,
    frames: int,
    out: Path,
    params: dict[str, Any] | None = None,
    train: bool = False,
) -> Path:
    """Render frames 1..`frames` of `scene`: the scored test frames, or (`train`) the prior's training frames
    (seed + 1, 1 sample per pixel, direct light only, no per-camera GT maps: only their ERP GT is read, and it
    is exact whatever the images' samples)."""
    from rigsim.erp import ERP_PRESETS
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, render_dataset
    from rigsim.render.groundtruth import GroundTruthSettings

    job = DatasetJob(
        out=out,
        rig_source=cfg.rig,
        scene=SceneSource(generator=scene, params=dict(params or {})),
        frames=tuple(range(1, frames + 1)),
        seed=cfg.seed + 1 if train else cfg.seed,
        scale=cfg.scale,
        # the prior's training frames: the cheapest images (1 sample, direct light) and no per-camera maps; the
        # ERP GT is exact either way
        settings=RenderSettings(spp=1, max_depth=1, gt=GroundTruthSettings(ERP_PRESETS["full"], fisheye_maps=False))
        if train
        else RenderSettings(spp=cfg.spp),
        test_frames=() if train else tuple(range(1, frames + 1)),
        jobs=cfg.jobs or 1,
        progress=cfg.progress,
    )
    summary = render_dataset(job, log=log.info)
    if not summary.ok:
        raise RuntimeError(f"{out}: rendering failed for frames {[f.frame for f in summary.failed]}")
    return out


# ==================================================================================================
# The comparison page
# ==================================================================================================
def frame_section(data_root: Path, frame: int, preds: dict[str, Path], results: dict[str, Any]) -> dict[str, Any]:
    """One frame: the fisheyes; GT and every method's inverse depth (1/m) on one colour scale fitted to the GT
    (its 99th percentile); every method's |index error| (percent of N, saturating at the >5 threshold), each
    panel at the page width with its caption (the frame's MAE as scored). The same quantities and scales as
    the omnibench report."""
    import numpy as np

    from benchmark.pages import (
        ERROR_DISPLAY_MAX_PCT,
        ERROR_LABEL,
        INVDEPTH_LABEL,
        camera_images,
        colourbar_uri,
        erp_panel,
        fmt_num,
    )
    from rigsim import OmniMVSDataset, read_invdepth_tiff
    from rigsim.colour import ErrorScale, InvDepthScale

    ds = OmniMVSDataset.open(data_root)
    g, valid = ds.gt_index(frame)
    idx = ds.index
    gt_inv = idx.index_to_invdepth(g)
    scale = InvDepthScale.fit(gt_inv, valid)  # one scale per figure, from the GT
    err_scale = ErrorScale(ERROR_DISPLAY_MAX_PCT)
    inv_bar = colourbar_uri(scale, INVDEPTH_LABEL)
    err_bar = colourbar_uri(err_scale, ERROR_LABEL)
    panels = [erp_panel("GT inverse depth (1/m); grey: not scored", scale.rgb_float(gt_inv, valid), inv_bar)]
    for method, folder in preds.items():
        p = read_invdepth_tiff(folder / f"{frame:05d}.tiff")
        row = next((r for r in results[method].per_frame if r["frame"] == frame), None)
        mae = None if row is None else row["metrics"].get("MAE")
        panels.append(
            erp_panel(f"{method}: predicted inverse depth (1/m); grey: no estimate", scale.rgb_float(p), inv_bar)
        )
        with np.errstate(invalid="ignore"):
            err = 100 * np.abs(idx.invdepth_to_index(p) - g) / idx.num_invdepth
        panels.append(
            erp_panel(
                f"{method}: |index error| (% of N), frame MAE {fmt_num(mae)}",
                err_scale.rgb_float(err, valid & np.isfinite(p)),
                err_bar,
            )
        )
    return {"title": f"frame {frame}", "cams": camera_images(ds, frame), "panels": panels}


HEADLINE_COLUMNS = (*HEADLINE, "coverage", "AbsRel")
"""The headline table's metrics: the five legacy numbers (frame mean), then coverage % and AbsRel (full protocol)."""


def headline_tables(loaded: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Per dataset: a row per method, the best value of every metric column marked, and the sentence saying
    which method is best on which metrics (computed from the numbers)."""
    from benchmark.pages import best_cells, lower_is_better, winner_sentence

    tables = []
    for scene, by in loaded.items():
        values = {
            m: [
                *((res.legacy or {}).get(k) for k in HEADLINE),
                *((res.summary.get("frame_mean") or {}).get(k) for k in ("coverage", "AbsRel")),
            ]
            for m, res in by.items()
        }
        columns = [best_cells([values[m][j] for m in by], lower_is_better(k)) for j, k in enumerate(HEADLINE_COLUMNS)]
        rows = [
            {"cells": [scene, m, *(col[i] for col in columns)], "href": f"reports/{scene}/{m}/index.html"}
            for i, m in enumerate(by)
        ]
        per_metric = {k: {m: values[m][j] for m in by} for j, k in enumerate(HEADLINE_COLUMNS)}
        sentence = winner_sentence(per_metric, f"On {scene}", "metrics", {k: lower_is_better(k) for k in per_metric})
        tables.append({"name": scene, "rows": rows, "conclusion": sentence})
    return tables


def region_tables(by: dict[str, Any]) -> list[dict[str, Any]]:
    """Per region set of one dataset: labels x (MAE, >3) per method, the best method of each row marked in both
    groups, and one sentence on where each method has the lower MAE."""
    from benchmark.pages import best_cells, fmt_num, winner_sentence

    methods = list(by)
    first = next(iter(by.values()))
    tables = []
    for set_name, reg in first.regions.items():
        per = {m: {lab["label"]: lab for lab in by[m].regions.get(set_name, {}).get("labels", [])} for m in methods}
        trs, mae_rows = [], {}
        for lab in reg["labels"]:
            name = str(lab["label"])
            cells: list[Any] = [name, fmt_num(100 * lab["share"])]
            for key in ("MAE", ">3"):
                vals = [(per[m].get(lab["label"]) or {}).get("metrics", {}).get(key) for m in methods]
                cells += best_cells(vals)
                if key == "MAE":
                    mae_rows[name] = dict(zip(methods, vals))
            trs.append(cells)
        tables.append(
            {
                "name": set_name,
                "description": reg.get("description", ""),
                "header": ["label", "share %", *(f"MAE {m}" for m in methods), *(f">3 {m}" for m in methods)],
                "rows": trs,
                "conclusion": winner_sentence(mae_rows, "MAE", "labels"),
            }
        )
    return tables


def write_demo_report(
    out: Path,
    results: dict[str, dict[str, Path]],
    preds: dict[str, dict[str, Path]],
    data: dict[str, Path],
    notes: list[str],
    report_frames: int,
) -> Path:
    """The comparison page: headline tables, per-region tables (methods side by side), per-frame figures; every
    table marks the best value of each row and says in one computed sentence where each method wins."""
    from benchmark.pages import BEST_IN_BOLD_NOTE, LOWER_IS_BETTER_NOTE, render_page
    from benchmark.results import Results

    loaded = {s: {m: Results.read(p) for m, p in by.items()} for s, by in results.items()}
    scenes = []
    for scene, by in loaded.items():
        first = next(iter(by.values()))
        frames = sorted(first.frames.get("scored", []))[:report_frames]
        scenes.append(
            {
                "name": scene,
                "regions": region_tables(by),
                "frames": [frame_section(data[scene], f, preds[scene], by) for f in frames],
            }
        )
    page = render_page(
        "demo.html.j2",
        "omnirig",
        notes=notes,
        headline_header=["dataset", "method", *HEADLINE, "coverage %", "AbsRel", ""],
        headlines=headline_tables(loaded),
        scenes=scenes,
        lower_is_better=f"{LOWER_IS_BETTER_NOTE} {BEST_IN_BOLD_NOTE}",
    )
    path = out / "index.html"
    atomic_write_bytes(path, page.encode())
    return path


# ==================================================================================================
# The workflow
# ==================================================================================================
class StageClock:
    """CPU-seconds per stage of the demo: this process's user+system time (`time.process_time`) plus that of
    its finished child processes (`resource.getrusage(RUSAGE_CHILDREN)`, the render workers), and wall seconds;
    `stage(name)` adds the time since the previous call to `name` (summary.json's "stages"). The first stage
    counts the CPU time from the process's start (interpreter and imports); its wall seconds from the clock's
    creation."""

    def __init__(self) -> None:
        self.seconds: dict[str, dict[str, float]] = {}
        self._last = (0.0, time.perf_counter())

    @staticmethod
    def _now() -> tuple[float, float]:
        import resource

        ch = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.process_time() + ch.ru_utime + ch.ru_stime, time.perf_counter()

    def stage(self, name: str) -> None:
        now = self._now()
        acc = self.seconds.setdefault(name, {"cpu_s": 0.0, "wall_s": 0.0})
        acc["cpu_s"] += now[0] - self._last[0]
        acc["wall_s"] += now[1] - self._last[1]
        self._last = now

    def table(self) -> str:
        """The stages as a text table (CPU-s, wall s, share of the CPU total)."""
        total = sum(v["cpu_s"] for v in self.seconds.values()) or 1.0
        lines = [f"{'stage':28} {'CPU-s':>7} {'wall s':>7} {'CPU %':>6}"]
        for name, v in self.seconds.items():
            lines.append(f"{name:28} {v['cpu_s']:7.1f} {v['wall_s']:7.1f} {100 * v['cpu_s'] / total:6.1f}")
        lines.append(f"{'total':28} {total:7.1f} {sum(v['wall_s'] for v in self.seconds.values()):7.1f}")
        return "\n".join(lines)


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform says, else the machine's count)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _import_report_module() -> None:
    """A report worker's warm-up task: the page modules (matplotlib, Jinja2) imported while the demo predicts."""
    import benchmark.report  # noqa: F401


class ReportPages:
    """The per-method report pages, built one batch per dataset (`benchmark.report.build_reports`: the pages of
    one dataset's methods draw its frames' GT-only figures once).

    A page is single-threaded matplotlib, so the pages use more cores only as more processes: with
    `processes` > 1, every batch but the last goes to a spawned worker as soon as its dataset is scored (it is
    drawn while the next dataset is predicted), and `finish` splits the last one, nothing being left to predict:
    its later half to the workers, its first half drawn in this process; with 1, every batch is drawn here by
    `finish`. `finish` waits for the workers and ends them, so that their CPU time is
    counted (RUSAGE_CHILDREN) in the stage that calls it."""

    def __init__(self, processes: int, batches: int, num_frames: int) -> None:
        self.num_frames = num_frames
        self.workers = max(0, min(processes, batches) - 1)
        self._pool = None
        self._futures: list[Any] = []
        self._here: list[list[tuple[Path, Path]]] = []

    def start(self) -> None:
        """Start the workers now (spawn and imports take about 1.5 CPU-s each), not at the first batch."""
        if self.workers and self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # spawn, not fork: this process holds Dr.Jit's and torch's threads by now
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
            self._futures = [self._pool.submit(_import_report_module) for _ in range(self.workers)]

    def add(self, batch: list[tuple[Path, Path]], last: bool) -> None:
        """Queue one dataset's pages [(results file, report folder)]; `last`: no other dataset follows."""
        from benchmark.report import build_reports

        if self._pool is not None and not last:
            self._futures.append(self._pool.submit(build_reports, batch, self.num_frames))
        else:
            self._here.append(batch)

    def finish(self) -> None:
        """Draw the batches kept here, then wait for the workers' (their errors are raised here) and end them."""
        from benchmark.report import build_reports

        try:
            for batch in self._here:
                if self._pool is not None and len(batch) > 1:
                    keep = (len(batch) + 1) // 2  # the pages drawn here share their frame figures
                    self._futures.append(self._pool.submit(build_reports, batch[keep:], self.num_frames))
                    batch = batch[:keep]
                build_reports(batch, self.num_frames)
            for future in self._futures:
                future.result()
        finally:
            self.close()

    def close(self) -> None:
        """End the workers (what they have not started is dropped); nothing happens when none runs."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool, self._futures, self._here = None, [], []


def run_demo(cfg: DemoConfig) -> Path:
    """Render, predict, score, report (see the module docstring); returns the path of the demo page."""
    clock = StageClock()
    from benchmark.evaluate import score_predictions
    from omnids.run import default_checkpoint, run_predict

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    clock.stage("start-up and imports")
    notes: list[str] = []
    scenes = {cfg.scene: cfg.frames}
    if cfg.stress_frames:
        scenes["stress"] = cfg.stress_frames
    data = {}
    for s, n in scenes.items():
        data[s] = _render(cfg, s, n, out / "data" / s, cfg.stress_params if s == "stress" else None)
        clock.stage(f"render {s} ({n} frames)")
    methods = list(cfg.methods)
    if "omnids" in methods and cfg.checkpoint is None and default_checkpoint() is None:
        methods.remove("omnids")
        notes.append("no OmniDS checkpoint given and none shipped: only the baselines were run")
    prior_train = None
    if "prior" in methods:
        prior_train = _render(cfg, cfg.scene, cfg.prior_frames, out / "data" / PRIOR_TRAIN, train=True)
        clock.stage(f"render prior-train ({cfg.prior_frames} frames)")
    preds: dict[str, dict[str, Path]] = {s: {} for s in scenes}
    results: dict[str, dict[str, Path]] = {s: {} for s in scenes}
    summary: dict[str, Any] = {"config": to_plain(cfg), "results": {}}
    processes = cfg.jobs or usable_cores()
    pages = ReportPages(processes, len(data), cfg.report_frames)
    summary["report_processes"] = min(processes, len(data))
    pages.start()
    try:
        for k, (scene, root) in enumerate(data.items()):
            for method in methods:
                pdir = out / "pred" / scene / method
                log.info("demo: %s on %s", method, scene)
                run_predict(
                    str(root),
                    str(pdir),
                    method=method,
                    checkpoint=cfg.checkpoint,
                    frames="test",
                    progress=cfg.progress,
                    train=[str(prior_train)] if method == "prior" else (),
                    prior_cache_dir=str(out / "cache" / "prior"),
                )
                clock.stage(f"predict {method}")
                res = score_predictions(
                    root, pdir, frames="test", protocol="full", progress=cfg.progress, cache_dir=str(out / "cache")
                )
                rpath = out / "results" / scene / f"{method}.json"
                res.write(rpath)
                clock.stage("score (full protocol, regions)")
                preds[scene][method] = pdir
                results[scene][method] = rpath
                summary["results"].setdefault(scene, {})[method] = {"legacy": res.legacy, "file": str(rpath)}
            pages.add([(results[scene][m], out / "reports" / scene / m) for m in methods], last=k == len(data) - 1)
        pages.finish()
    finally:
        pages.close()  # after an error: the workers end with the demo
    clock.stage("per-method reports")
    if any(
        "random" in str(json.loads((p / "prediction.json").read_text()).get("provenance", {}))
        for by in preds.values()
        for p in by.values()
    ):
        notes.append("the OmniDS model uses a randomly initialised DINOv3 stream (no pretrained weights here)")
    report = write_demo_report(out, results, preds, data, notes, cfg.report_frames)
    clock.stage("demo page")
    summary["seconds"] = time.perf_counter() - t0
    summary["stages"] = clock.seconds
    log.info("demo: CPU-seconds per stage\n%s", clock.table())
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=2, default=str).encode())
    return report


def headline_table(summary: dict[str, Any]) -> str:
    lines = [f"{'dataset':10} {'method':8} " + " ".join(f"{k:>7}" for k in HEADLINE)]
    for scene, by in summary["results"].items():
        for method, r in by.items():
            leg = r["legacy"] or {}
            lines.append(
                f"{scene:10} {method:8} "
                + " ".join(f"{leg[k]:7.2f}" if leg.get(k) is not None else f"{'-':>7}" for k in HEADLINE)
            )
    return "\n".join(lines)


# ==================================================================================================
# CLI (`python -m omnirig.demo`, scripts/demo.sh; `omnids demo` calls configure_parser and run)
# ==================================================================================================
def configure_parser(p: argparse.ArgumentParser) -> None:
    """The demo's options on `p` (shared by `omnids demo` and `python -m omnirig.demo`)."""
    d = DemoConfig()
    p.description = (
        "Render a small dataset, run the methods (network, classical sweep, blind prior) on it, benchmark them "
        "with omnibench and write an HTML report, everything below --out."
    )
    p.add_argument("--out", default=d.out, help=f"output folder; everything is written below it (default: {d.out})")
    p.add_argument(
        "--num-frames",
        dest="frames",
        metavar="N",
        type=int,
        default=d.frames,
        help=f"how many frames of the main scene (default: {d.frames})",
    )
    add_deprecated_alias(p, "--frames", "--num-frames")  # a count, where every other --frames is a list
    p.add_argument("--scene", default=d.scene, help=f"main scene generator (default: {d.scene})")
    p.add_argument(
        "--stress-frames",
        type=int,
        default=d.stress_frames,
        help=f"extra frames of the stress generator, 0 for none (default: {d.stress_frames})",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=d.scale,
        help=f"image scale of the urban rig, e.g. 0.25 for 192x200 images from 768x800 (default: {d.scale}, "
        "a CPU-sized demo)",
    )
    p.add_argument("--spp", type=int, default=d.spp, help=f"render samples per pixel (default: {d.spp})")
    p.add_argument(
        "--methods",
        default=",".join(d.methods),
        help=f"comma list of {', '.join(METHODS)} (default: {','.join(d.methods)})",
    )
    p.add_argument("--checkpoint", help="OmniDS checkpoint (default: the shipped CPU model)")
    p.add_argument(
        "--prior-frames",
        type=int,
        default=d.prior_frames,
        help="training frames of the blind prior: the main scene rendered with seed + 1, GT only "
        f"(default: {d.prior_frames})",
    )
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of the scenes and the renderer (default: {d.seed})")
    p.add_argument(
        "--jobs",
        type=int,
        default=d.jobs,
        help="processes for rendering and for the per-method report pages (default: 1 render process, whose "
        "threads use every core, and one report process per usable core, at most one per dataset)",
    )
    p.add_argument(
        "--report-frames",
        type=int,
        default=d.report_frames,
        help=f"frames shown per dataset on the page (default: {d.report_frames})",
    )
    p.add_argument("--no-progress", dest="quiet", action="store_true", help="no progress bars")
    add_deprecated_alias(p, "--quiet", "--no-progress")


def config_from_args(args: argparse.Namespace) -> DemoConfig:
    data = {
        "out": args.out,
        "frames": args.frames,
        "scene": args.scene,
        "stress_frames": args.stress_frames,
        "scale": args.scale,
        "spp": args.spp,
        "methods": [m.strip() for m in args.methods.split(",") if m.strip()],
        "checkpoint": args.checkpoint,
        "seed": args.seed,
        "jobs": args.jobs,
        "report_frames": args.report_frames,
        "prior_frames": args.prior_frames,
        "progress": not getattr(args, "quiet", False),
    }
    return from_mapping(DemoConfig, data, source="demo options", error=DemoError)


def run(args: argparse.Namespace) -> int:
    """Run the demo from parsed options; prints the headline table and the report path."""
    report = run_demo(config_from_args(args))
    print(headline_table(json.loads((report.parent / "summary.json").read_text())))
    print(f"report: {report}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return workflow_main("python -m omnirig.demo", configure_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
