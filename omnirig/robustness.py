"""`omnibench robustness`: how a depth method degrades under the faults real rigs have (issue 19).

For every selected corruption and severity the runner builds a corrupted copy of the dataset, runs the
method (and the baseline method) on it, scores it with the benchmark and reports the numbers against
the clean run. The corruptions are `benchmark.corruptions`; prediction is `omnids.run.run_predict` (as
`omnids predict`); scoring is `benchmark.evaluate.score_predictions` (as `omnibench score`, full
protocol: the legacy numbers, coverage, solid-angle weighting, metric depth and regions).

Layout of --out (everything the runner writes is below it):

    config.json                     the resolved run configuration
    data/<corruption>/s<k>/         corrupted OmniMVS-layout datasets: the clean config.yaml, masks,
                                    splits.yaml and GT files copied byte for byte, the corrupted images;
                                    robustness_cell.json (written last) marks a finished folder
    render/calibration_drift/s<k>/  the drifted rig rendered by rigsim (same scene seeds and frames)
    pred/<method>/<cell>/           predictions (omnids.predict format); cell = clean or <corruption>/s<k>
    scores/<method>/<cell>.json     omnibench results (+ CSV tables); <cell>.cell.json (written last)
                                    marks a finished prediction + score
    robustness.json / .csv          every metric per method, corruption and severity; mCE
    robustness_regions.csv          region metrics per cell
    robustness.html, img/*.png      the report with its degradation curves

A rerun with the same settings skips every finished cell (its marker verifies against the settings
fingerprint) and rebuilds every other one, including one interrupted half way; changed settings rebuild
the cells they affect. Every file is written atomically (temporary name, then rename).

Calibration drift is rendered, not warped: the dataset's `rigsim:` section says how its frames were made
(scene generator and parameters, seed, render settings); the runner renders the same frames with the
drifted rig (`benchmark.corruptions.drift_rig_config`) through `rigsim.render.generate.render_dataset`,
locally or on Ray (`--executor ray`, the executor `rigsim render` uses), and gives the method the
nominal config.yaml and the clean GT.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from benchmark.corruptions import (
    CORRUPTION_NAMES,
    CORRUPTIONS,
    RENDERED,
    SEVERITIES,
    CorruptionError,
    apply_corruption,
    drift_rig_config,
    parse_corruptions,
)
from benchmark.degradation import (
    cell_metric,
    cell_metrics,
    corruption_errors,
    regions_csv,
    regions_mean,
    relative_degradation,
    summary_csv,
)
from benchmark.metrics import LEGACY_METRICS
from omnicore.cli import add_deprecated_alias
from omnicore.errors import UnsafePathError, UserError, show
from omnicore.files import atomic_write_bytes, resolves_inside
from omnicore.typed import from_mapping, to_plain
from rigsim.config import write_config
from rigsim.dataset import DatasetWriter, OmniMVSDataset, parse_frame_spec
from rigsim.extras import record_relpath

from . import steps
from .cli import workflow_main
from .figures import curves_figure, labelled_strip

log = logging.getLogger("omnirig.robustness")

FORMAT = "omnirig-robustness/1"
CELL_VERSION = 1  # bump when the bytes of a corrupted dataset would change for the same settings
CELL_MARKER = "robustness_cell.json"
CURVE_METRICS: tuple[str, ...] = ("MAE", ">3")
METHODS = ("sweep", "omnids")


class RobustnessError(UserError, ValueError):
    """Unusable robustness-run input (a dataset the drift cannot be rendered for, bad options, ...)."""


@dataclass(frozen=True)
class RobustnessConfig:
    """One robustness run (see `--help`). Saved as config.json with every output."""

    dataset: str
    out: str
    method: Literal["sweep", "omnids"] = "sweep"
    baseline: Literal["sweep", "omnids", "none"] = "sweep"
    checkpoint: str | None = None
    corruptions: tuple[str, ...] = CORRUPTION_NAMES
    severities: tuple[int, ...] = SEVERITIES
    frames: tuple[int, ...] = ()
    seed: int = 0
    sweep_window: int | None = None
    sweep_aggregation: Literal["none", "box", "sgm"] | None = None
    sweep_grid: str | None = None
    executor: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    render_jobs: int = 1
    device: str = "cpu"
    sheets: bool = False
    report_only: bool = False
    progress: bool = True
    prior_train: tuple[str, ...] = ()  # training datasets of the blind prior (omnids.prior); () = no prior row

    @property
    def methods(self) -> tuple[str, ...]:
        """The method, the baseline, and the blind prior (reads no image: its row is the error of guessing)."""
        own = (self.method,) if self.baseline in ("none", self.method) else (self.method, self.baseline)
        return (*own, "prior") if self.prior_train else own

    def sweep_overrides(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.sweep_window is not None:
            out["window"] = self.sweep_window
        if self.sweep_aggregation is not None:
            out["aggregation"] = self.sweep_aggregation
        if self.sweep_grid is not None:
            out["grid"] = self.sweep_grid
        return out


# ==================================================================================================
# Fingerprints and markers
# ==================================================================================================
def dataset_fingerprint(ds: OmniMVSDataset, frames: list[int]) -> str:
    """What the clean inputs are: config.yaml bytes and every selected image and GT file's bytes."""
    files = {"config.yaml": steps.file_fingerprint(ds.root / "config.yaml")}
    for f in frames:
        for k in range(ds.num_cameras):
            p = ds.image_path(k, f)
            files[str(p.relative_to(ds.root))] = steps.file_fingerprint(p)
    return steps.fingerprint(files)


def _inside(out: Path, path: Path) -> Path:
    """`path`, refused unless it is below `out` (nothing is written outside --out)."""
    if not resolves_inside(out, path):
        raise UnsafePathError(f"{path}: would be written outside --out {out}")
    return path


# ==================================================================================================
# Building the corrupted datasets
# ==================================================================================================
def _copy_file(src: Path, dst: Path) -> None:
    atomic_write_bytes(dst, src.read_bytes())


def _gt_files(ds: OmniMVSDataset, frame: int) -> list[Path]:
    widths = {640}  # the OmniMVS GT file name (omnidepth_gt_640) and the recorded grid's, when it differs
    recorded = ds.recorded_gt_grid()
    if recorded is not None:
        widths.add(recorded.width)
    return [ds.gt_path(frame, w) for w in sorted(widths) if ds.gt_path(frame, w).is_file()]


def _copy_dataset_files(ds: OmniMVSDataset, dst: Path, frames: list[int]) -> None:
    """config.yaml, the masks, splits.yaml and the GT of `frames`, byte for byte."""
    _copy_file(ds.root / "config.yaml", dst / "config.yaml")
    for k in range(ds.num_cameras):
        if ds.mask_path(k).is_file():
            _copy_file(ds.mask_path(k), dst / ds.config.cameras[k].invalid_mask)
    if (ds.root / "splits.yaml").is_file():
        _copy_file(ds.root / "splits.yaml", dst / "splits.yaml")
    for f in frames:
        for p in _gt_files(ds, f):
            _copy_file(p, dst / p.relative_to(ds.root))


def old_frame(ds: OmniMVSDataset, frame: int) -> int:
    """The frame a frozen camera is stuck at: the nearest earlier frame of the dataset with images, else the
    nearest later one."""
    have = [f for f in ds.config.frame_list() if f != frame and ds.image_path(0, f).is_file()]
    if not have:
        raise RobustnessError(
            f"{ds.root}: camera_frozen needs a second frame with images besides frame {frame} "
            "(the old frame the camera is stuck at); leave camera_frozen out with --corruptions"
        )
    earlier = [f for f in have if f < frame]
    return max(earlier) if earlier else min(have)


def build_image_cell(ds: OmniMVSDataset, dst: Path, name: str, severity: int, frames: list[int], seed: int) -> None:
    """A corrupted copy of `frames` of `ds` in `dst` (no marker; see `ensure_cell`)."""
    writer = DatasetWriter(dst, ds.config)
    _copy_dataset_files(ds, dst, frames)
    invalid = [ds.invalid_mask(k) for k in range(ds.num_cameras)]
    for f in frames:
        images = ds.read_images(f)
        old = ds.read_images(old_frame(ds, f)) if name == "camera_frozen" else None
        for k, img in enumerate(apply_corruption(name, images, invalid, ds.rig, severity, seed, f, old_images=old)):
            writer.write_image(k, f, img)


def _render_settings(record: dict[str, Any], source: str):
    """RenderSettings of the image pass as `rigsim render` recorded it in config.yaml (rigsim.render), rebuilt by
    the settings' typed builder; the GT pass is not needed (the clean GT is used) and runs on a small grid
    without fisheye maps."""
    import dataclasses

    from rigsim.erp import ErpGrid
    from rigsim.render.frame import render_settings_from_plain
    from rigsim.render.groundtruth import GroundTruthSettings

    try:
        settings = render_settings_from_plain(record, source=source, prefix="rigsim.render")
    except ValueError as exc:  # RenderSettingsError: names the file and the dotted key
        raise RobustnessError(f"{exc}; expected the section `rigsim render` writes") from None
    return dataclasses.replace(settings, gt=GroundTruthSettings(ErpGrid(16, 64, 90.0), fisheye_maps=False))


def drift_job(
    ds: OmniMVSDataset, render_dir: Path, severity: int, frames: list[int], seed: int, jobs: int, progress: bool
):
    """The `rigsim render` job of the drifted rig: the clean dataset's scene source, seed, frames and image
    settings, the rig of `drift_rig_config` written next to render_dir (<render_dir>.rig.yaml). Severity 0
    renders the nominal rig (the clean images again: how the tests check that nothing else changed)."""
    import copy

    from rigsim.render.generate import DatasetJob, SceneSource

    src = ds.root / "config.yaml"
    rs = ds.config.rigsim or {}
    scene, render, base_seed = rs.get("scene"), rs.get("render"), rs.get("seed")
    if not isinstance(scene, dict) or not isinstance(render, dict) or not isinstance(base_seed, int):
        raise RobustnessError(
            f"{src}: field 'rigsim' (scene, seed, render): calibration_drift re-renders the frames "
            "and needs a dataset made by `rigsim render`; leave it out with --corruptions"
        )
    if scene.get("generator"):
        source = SceneSource(generator=str(scene["generator"]), params=dict(scene.get("params") or {}))
    else:
        path = Path(str(scene.get("scene_file", "")))
        if not path.is_file():
            raise RobustnessError(
                f"{src}: field 'rigsim.scene.scene_file': {path} is not a file here; run from the "
                "folder the dataset was rendered from"
            )
        source = SceneSource(scene_file=str(path))
    nominal = replace(copy.deepcopy(ds.config), rigsim={})
    rig = nominal if severity == 0 else drift_rig_config(nominal, severity, seed)
    rig_file = render_dir.parent / f"{render_dir.name}.rig.yaml"
    write_config(rig, rig_file)
    return DatasetJob(
        out=render_dir,
        rig_source=str(rig_file),
        scene=source,
        frames=tuple(frames),
        seed=base_seed,
        scale=1.0,
        settings=_render_settings(render, str(src)),
        jobs=jobs,
        progress=progress,
    )


def _executor(cfg: RobustnessConfig):
    from rigsim.render.ray_executor import RayOptions, make_executor

    return make_executor(cfg.executor, RayOptions(address=cfg.ray_address))


def check_same_scene(clean_root: Path, render_dir: Path, frame: int) -> None:
    """The drifted render must show the clean frame's scene: the scene content hashes of the two frame
    records must agree (they differ when the scene generators changed since the clean dataset was rendered)."""
    a = steps.read_json(clean_root / record_relpath(frame))
    b = steps.read_json(render_dir / record_relpath(frame))
    ha = ((a or {}).get("scene") or {}).get("content_hash")
    hb = ((b or {}).get("scene") or {}).get("content_hash")
    if ha is None:
        log.warning(
            "%s: no frame record with a scene hash; cannot check that the drift render shows the same scene",
            clean_root / record_relpath(frame),
        )
    elif ha != hb:
        raise RobustnessError(
            f"{clean_root / record_relpath(frame)}: field 'scene.content_hash': the drifted render "
            f"of frame {frame} built another scene ({hb}, expected {ha}); the scene generators changed "
            "since the dataset was rendered: render it again with this version"
        )


def build_drift_cell(
    ds: OmniMVSDataset, dst: Path, render_dir: Path, severity: int, frames: list[int], cfg: RobustnessConfig
) -> None:
    """Render the drifted rig (resumable: rigsim skips verified frames) and assemble the dataset the method
    sees: nominal config.yaml, clean masks and GT, the drifted images."""
    from rigsim.render.generate import render_dataset

    job = drift_job(ds, render_dir, severity, frames, cfg.seed, cfg.render_jobs, cfg.progress)
    summary = render_dataset(job, log=log.info, executor=_executor(cfg))
    if summary.interrupted:
        raise KeyboardInterrupt
    if not summary.ok:
        raise RuntimeError(
            f"{render_dir}: rendering the drifted rig failed: " + "; ".join(f.message for f in summary.failed)
        )
    rendered = OmniMVSDataset.open(render_dir)
    for f in frames:
        check_same_scene(ds.root, render_dir, f)
    _copy_dataset_files(ds, dst, frames)
    for f in frames:
        for k in range(ds.num_cameras):
            _copy_file(rendered.image_path(k, f), dst / ds.image_path(k, f).relative_to(ds.root))


def cell_id(name: str, severity: int) -> str:
    return f"{name}/s{severity}"


def remove_cell_temporaries(dst: Path) -> list[Path]:
    """Delete the temporary files (`.NAME.*.tmp` of omnicore.files.atomic_write_bytes) that a run killed while
    it built this cell left behind (SIGKILL, power loss: Ctrl-C and SIGTERM remove their own). Only the cell's
    folder, which only this runner writes, and only before the cell is rebuilt."""
    if not dst.is_dir():
        return []
    stale = [p for p in dst.rglob(".*.tmp") if p.is_file() and not p.is_symlink()]
    for p in stale:
        p.unlink(missing_ok=True)
    if stale:
        log.info("%s: removed %d temporary file(s) left by an interrupted run", dst, len(stale))
    return stale


def ensure_cell(
    ds: OmniMVSDataset, out: Path, name: str, severity: int, frames: list[int], cfg: RobustnessConfig, clean_fp: str
) -> Path | None:
    """The corrupted dataset of one (corruption, severity), built unless its marker verifies. The marker
    records the SHA-256 of what was built (config and images), which the prediction cells depend on."""
    dst = _inside(out, out / "data" / name / f"s{severity}")
    fp = steps.fingerprint(
        {
            "v": CELL_VERSION,
            "clean": clean_fp,
            "corruption": name,
            "severity": severity,
            "frames": frames,
            "seed": cfg.seed,
        }
    )
    if steps.done_marker(dst / CELL_MARKER, fp):
        return dst
    if cfg.report_only:
        return None
    t0 = time.perf_counter()
    remove_cell_temporaries(dst)
    if name in RENDERED:
        build_drift_cell(ds, dst, _inside(out, out / "render" / name / f"s{severity}"), severity, frames, cfg)
    else:
        build_image_cell(ds, dst, name, severity, frames, cfg.seed)
    content = dataset_fingerprint(OmniMVSDataset.open(dst), frames)
    steps.mark_done(
        dst / CELL_MARKER,
        fp,
        {
            "format": FORMAT,
            "content_sha256": content,
            "corruption": name,
            "severity": severity,
            "frames": frames,
            "seed": cfg.seed,
            "clean_dataset": str(ds.root),
            "seconds": time.perf_counter() - t0,
        },
    )
    return dst


# ==================================================================================================
# Predicting and scoring one cell
# ==================================================================================================
def _frames_arg(frames: list[int]) -> str:
    return ",".join(str(f) for f in frames)


def method_fingerprint(cfg: RobustnessConfig, method: str) -> dict[str, Any]:
    if method == "sweep":
        return {"method": "sweep", "sweep": cfg.sweep_overrides()}
    if method == "prior":
        from omnids.prior import prior_fingerprint

        return {"method": "prior", "prior_key": prior_fingerprint(cfg.prior_train)}
    from omnids.run import default_checkpoint

    ckpt = Path(cfg.checkpoint) if cfg.checkpoint else default_checkpoint()
    if ckpt is None or not ckpt.is_file():
        raise RobustnessError(
            f"--checkpoint {cfg.checkpoint or '(the shipped model)'}: expected an OmniDS checkpoint "
            "file (train one with `omnids train`, or use --method sweep)"
        )
    return {"method": "omnids", "checkpoint_sha256": steps.file_fingerprint(ckpt), "checkpoint": str(ckpt)}


def ensure_scored(
    out: Path,
    data_root: Path,
    clean: OmniMVSDataset,
    frames: list[int],
    method: str,
    cell: str,
    cfg: RobustnessConfig,
    data_fp: str,
    mfp: dict[str, Any],
) -> dict[str, Any] | None:
    """Predict `frames` of `data_root` with `method`, score them against the clean GT; skipped when the
    cell's marker verifies."""
    from benchmark.evaluate import score_predictions
    from omnids.run import run_predict

    pred = _inside(out, out / "pred" / method / cell)
    result = _inside(out, out / "scores" / method / f"{cell}.json")
    marker_path = result.with_suffix(".cell.json")
    fp = steps.fingerprint({"data": data_fp, "method": mfp, "frames": frames, "device": cfg.device})
    marker = steps.done_marker(marker_path, fp)
    if marker is not None and isinstance(marker.get("metrics"), dict):
        return marker["metrics"]
    if cfg.report_only:
        return None
    t0 = time.perf_counter()
    run_predict(
        str(data_root),
        str(pred),
        method=method,
        checkpoint=cfg.checkpoint,
        frames=_frames_arg(frames),
        device=cfg.device,
        progress=False,
        sweep_overrides=cfg.sweep_overrides() if method == "sweep" else None,
        train=list(cfg.prior_train) if method == "prior" else (),
        prior_cache_dir=str(out / "cache" / "prior"),
    )
    t1 = time.perf_counter()
    # Scored against the clean dataset: the GT is the same bytes, and the clean folder has rigsim's region extras.
    res = score_predictions(
        clean, pred, frames=frames, protocol="full", progress=False, cache_dir=str(out / "cache" / "regions")
    )
    res.write(result)
    metrics = cell_metrics(res)
    steps.mark_done(
        marker_path,
        fp,
        {
            "format": FORMAT,
            "method": method,
            "cell": cell,
            "metrics": metrics,
            "seconds_predict": t1 - t0,
            "seconds_score": time.perf_counter() - t1,
        },
    )
    return metrics


# ==================================================================================================
# Aggregation (the metrics themselves are benchmark.degradation's)
# ==================================================================================================
PRIOR_REUSES_CLEAN = (
    "the clean run: the blind prior reads no camera image, so it is predicted and scored once on the clean "
    "dataset and every cell repeats those numbers"
)


def summarise(cfg: RobustnessConfig, clean: dict[str, dict], cells: dict[str, dict[str, dict[int, dict]]]) -> dict:
    """The robustness.json document."""
    methods = {}
    for method in cfg.methods:
        by = cells[method]
        methods[method] = {
            "clean": clean[method],
            "cells": {
                name: {
                    str(s): {**m, "relative_degradation": relative_degradation(m, clean[method])}
                    for s, m in sorted(sev.items())
                }
                for name, sev in by.items()
            },
        }
        methods[method]["regions_mean"] = regions_mean(clean[method], by)
        if method == "prior":
            methods[method]["cells_from"] = PRIOR_REUSES_CLEAN
        if cfg.baseline != "none":
            b = cfg.baseline
            methods[method]["corruption_error"] = {
                k: corruption_errors(by, cells[b], clean[method], clean[b], k) for k in LEGACY_METRICS
            }
    return {
        "format": FORMAT,
        "config": to_plain(cfg),
        "baseline": cfg.baseline,
        "methods": methods,
        "corruptions": {
            n: {
                "group": CORRUPTIONS[n].group,
                "description": CORRUPTIONS[n].description,
                "levels": CORRUPTIONS[n].levels,
            }
            for n in cfg.corruptions
            if n in cells[cfg.method]
        },
    }


# ==================================================================================================
# The HTML page and the contact sheets (figures: omnirig.figures)
# ==================================================================================================
def best_mae_cells(doc: dict[str, Any]) -> tuple[dict[str, list[str]], str]:
    """The method(s) with the lowest MAE of every row of the per-corruption table ('clean', 'NAME/SEVERITY'), and
    the sentence (computed from the numbers) saying which method wins how many of those rows."""
    from benchmark.pages import best_index, winner_sentence

    methods = list(doc["methods"])
    rows: dict[str, dict[str, float | None]] = {
        "clean": {m: cell_metric(doc["methods"][m]["clean"], "MAE") for m in methods}
    }
    for name in doc["corruptions"]:
        for sev in doc["methods"][methods[0]]["cells"].get(name, {}):
            rows[f"{name}/{sev}"] = {
                m: cell_metric(doc["methods"][m]["cells"].get(name, {}).get(sev), "MAE") for m in methods
            }
    best = {key: [methods[i] for i in best_index([by[m] for m in methods])] for key, by in rows.items()}
    return best, winner_sentence(rows, "MAE", "rows (clean and corruption/severity)")


def render_html(doc: dict[str, Any], figures: dict[str, bytes]) -> str:
    from benchmark.pages import BEST_IN_BOLD_NOTE, LOWER_IS_BETTER_NOTE, png_uri, render_page

    best_mae, finding = best_mae_cells(doc)
    return render_page(
        "robustness.html.j2",
        "omnirig",
        doc=doc,
        figures={k: png_uri(v) for k, v in figures.items()},
        legacy=LEGACY_METRICS,
        curve_metrics=CURVE_METRICS,
        metric=cell_metric,
        best_mae=best_mae,
        finding=finding,
        lower_is_better=f"{LOWER_IS_BETTER_NOTE} {BEST_IN_BOLD_NOTE}",
    )


def contact_sheet(
    ds: OmniMVSDataset,
    frame: int,
    name: str,
    seed: int,
    out_path: Path,
    render_root: Path | None,
    camera: int | None = None,
    width_px: int = 128,
) -> None:
    """clean + severities 1-5 of one corruption on one camera of `frame`, side by side (PNG)."""
    from benchmark.corruptions import failing_camera
    from rigsim.dataset import read_png

    k = (
        camera
        if camera is not None
        else (failing_camera(seed, name, ds.num_cameras) if name in ("camera_black", "camera_frozen") else 0)
    )
    images = ds.read_images(frame)
    invalid = [ds.invalid_mask(i) for i in range(ds.num_cameras)]
    panels, labels = [images[k]], ["clean"]
    for s in SEVERITIES:
        if name in RENDERED:  # the severities that were rendered
            p = None if render_root is None else render_root / f"s{s}" / (ds.config.img_fmt % (k + 1, frame))
            if p is None or not p.is_file():
                continue
            panels.append(read_png(p))
        else:
            old = ds.read_images(old_frame(ds, frame)) if name == "camera_frozen" else None
            panels.append(apply_corruption(name, images, invalid, ds.rig, s, seed, frame, old_images=old)[k])
        labels.append(f"severity {s}")
    if len(panels) == 1:
        return
    atomic_write_bytes(out_path, labelled_strip(panels, labels, width_px))


# ==================================================================================================
# The run
# ==================================================================================================
def run_robustness(cfg: RobustnessConfig) -> dict[str, Any]:
    """Build, predict, score and report (see the module docstring); returns the robustness.json document."""
    from tqdm import tqdm

    out = Path(cfg.out)
    ds = OmniMVSDataset.open(cfg.dataset)
    if out.resolve() == ds.root.resolve() or ds.root.resolve() in out.resolve().parents:
        raise RobustnessError(f"--out {out}: must not be inside the dataset {ds.root} (the dataset is never written)")
    frames = list(cfg.frames) or ds.frames("test" if "test" in ds.splits() else None)
    missing = [f for f in frames if not ds.image_path(0, f).is_file() or not ds.has_gt(f)]
    if missing:
        raise RobustnessError(
            f"{ds.root}: --frames: no images or GT for frame(s) {missing[:10]}; expected frames the dataset holds"
        )
    out.mkdir(parents=True, exist_ok=True)
    if not cfg.report_only:
        steps.write_json(out / "config.json", to_plain(cfg))
    clean_fp = dataset_fingerprint(ds, frames)
    mfps = {m: method_fingerprint(cfg, m) for m in cfg.methods}
    pending = [(n, s) for n in cfg.corruptions for s in cfg.severities]
    clean: dict[str, dict] = {}
    cells: dict[str, dict[str, dict[int, dict]]] = {m: {} for m in cfg.methods}
    bar = tqdm(
        total=len(pending) * len(cfg.methods) + len(cfg.methods),
        unit="cell",
        desc="robustness",
        disable=not cfg.progress,
        dynamic_ncols=True,
        file=sys.stderr,
    )
    try:
        for m in cfg.methods:
            clean[m] = ensure_scored(out, ds.root, ds, frames, m, "clean", cfg, clean_fp, mfps[m])
            bar.update(1)
        if any(v is None for v in clean.values()):
            raise RobustnessError(f"{out}: --report-only: the clean run is not finished; run without --report-only")
        missing = []
        for name, sev in pending:
            bar.set_postfix_str(cell_id(name, sev))
            root = ensure_cell(ds, out, name, sev, frames, cfg, clean_fp)
            data_fp = None if root is None else steps.read_json(root / CELL_MARKER)["content_sha256"]
            got = {
                m: clean[m]  # the prior reads no image: its clean numbers are every cell's (PRIOR_REUSES_CLEAN)
                if m == "prior"
                else None
                if root is None
                else ensure_scored(out, root, ds, frames, m, cell_id(name, sev), cfg, data_fp, mfps[m])
                for m in cfg.methods
            }
            bar.update(len(cfg.methods))
            if any(v is None for v in got.values()):  # only with --report-only
                missing.append(cell_id(name, sev))
                continue
            for m, v in got.items():
                cells[m].setdefault(name, {})[sev] = v
    finally:
        bar.close()
    doc = summarise(cfg, clean, cells)
    doc["unfinished_cells"] = missing
    write_report(out, doc)
    if cfg.sheets:
        for name in cfg.corruptions:
            contact_sheet(ds, frames[0], name, cfg.seed, out / "img" / f"sheet_{name}.png", out / "render" / name)
    return doc


def write_report(out: Path, doc: dict[str, Any]) -> None:
    figures = {}
    for metric in CURVE_METRICS:
        figures[f"curves_{metric}"] = curves_figure(doc, metric)
        figures[f"relative_{metric}"] = curves_figure(doc, metric, relative=True)
    for key, png in figures.items():
        safe = key.replace(">", "gt")
        atomic_write_bytes(out / "img" / f"{safe}.png", png)
    steps.write_json(out / "robustness.json", doc)
    atomic_write_bytes(out / "robustness.csv", summary_csv(doc).encode())
    atomic_write_bytes(out / "robustness_regions.csv", regions_csv(doc).encode())
    atomic_write_bytes(out / "robustness.html", render_html(doc, figures).encode())


# ==================================================================================================
# CLI
# ==================================================================================================
EPILOG = (
    """\
corruptions (5 severities each; docs/robustness.md shows them):
  """
    + "\n  ".join(f"{n:23s} {c.description}" for n, c in CORRUPTIONS.items())
    + """

examples:
  omnibench robustness --data runs/urban --method sweep --out runs/rob_urban
  omnibench robustness --data runs/urban --method omnids --corruptions gaussian_noise,calibration_drift \\
      --severities 1,3,5 --out runs/rob_urban
A rerun of the same command skips the finished (corruption, severity) cells.
"""
)


def _severities(text: str) -> tuple[int, ...]:
    try:
        sev = tuple(sorted(set(parse_frame_spec(text))))
    except ValueError:
        sev = ()
    if not sev or any(s not in SEVERITIES for s in sev):
        raise CorruptionError(f"--severities {text!r}: expected severities in 1-5, e.g. 1-5 or 1,3,5")
    return sev


def configure_parser(p: argparse.ArgumentParser) -> None:
    """The options of `omnibench robustness` (also `python -m omnirig.robustness`)."""
    p.description = (
        "Corrupt a dataset's images (noise, blur, JPEG, light, dirt, flare, exposure and white-balance "
        "mismatch, a black or frozen camera) and its calibration (drift, re-rendered), run a depth "
        "method on every corruption and severity, score it, and report how much it degrades."
    )
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument(
        "--data",
        dest="dataset",
        metavar="DIR",
        required=True,
        help="clean OmniMVS-layout dataset folder (never written)",
    )
    add_deprecated_alias(p, "--dataset", "--data")
    p.add_argument("--out", required=True, help="output folder (resumable; everything is written below it)")
    p.add_argument("--method", default="sweep", choices=METHODS, help="method to test (default: sweep)")
    p.add_argument("--checkpoint", help="OmniDS checkpoint for --method/--baseline omnids (default: the shipped model)")
    p.add_argument(
        "--baseline",
        default="sweep",
        choices=(*METHODS, "none"),
        help="method the mean corruption error is normalised by (default: sweep); 'none' skips it",
    )
    p.add_argument("--corruptions", default="all", help="'all' or a comma list of names (see below) (default: all)")
    p.add_argument("--severities", default="1-5", help="severities, e.g. 1-5 or 1,3,5 (default: 1-5)")
    p.add_argument(
        "--frames", help="split name or frame range (default: test if the dataset has a test split, else all)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every corruption (default: 0)")
    p.add_argument("--sweep-window", type=int, help="sweep ZNCC window (odd) (default: the sweep's default)")
    p.add_argument("--sweep-aggregation", choices=("none", "box", "sgm"), help="sweep cost aggregation (default: sgm)")
    p.add_argument(
        "--sweep-grid",
        help="ERP grid the sweep works on, HxW@PHI (resampled to the evaluation grid) (default: 80x320@45)",
    )
    p.add_argument(
        "--executor",
        default="local",
        choices=("local", "ray"),
        help="where the calibration-drift frames render: here, or as Ray tasks (default: local)",
    )
    p.add_argument("--ray-address", help="Ray cluster address for --executor ray (as rigsim render --ray-address)")
    p.add_argument(
        "--jobs",
        dest="render_jobs",
        metavar="N",
        type=int,
        default=1,
        help="local render processes for the drift (default: 1)",
    )
    add_deprecated_alias(p, "--render-jobs", "--jobs")
    p.add_argument("--device", default="cpu", help="torch device of the methods (default: cpu)")
    p.add_argument("--sheets", action="store_true", help="also write a contact sheet per corruption (img/sheet_*.png)")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="compute nothing: report the cells already finished in --out (e.g. while a run goes on)",
    )
    p.add_argument(
        "--prior-train",
        help="comma list of training datasets of the blind prior (per-pixel median GT, reads no image; its row "
        "is the error of guessing), or 'none' (default: the dataset itself when its train split is non-empty and "
        "holds none of --frames)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _prior_train(args: argparse.Namespace, ds: OmniMVSDataset, frames: tuple[int, ...]) -> list[str]:
    if args.prior_train is not None:
        given = [d.strip() for d in args.prior_train.split(",") if d.strip()]
        return [] if given == ["none"] else given
    train = set(ds.splits().get("train", ()))
    return [str(args.dataset)] if train and not train & set(frames) else []


def config_from_args(args: argparse.Namespace) -> RobustnessConfig:
    ds = OmniMVSDataset.open(args.dataset)
    frames = tuple(ds.frames(args.frames if args.frames else ("test" if "test" in ds.splits() else None)))
    data = {
        "dataset": str(args.dataset),
        "out": str(args.out),
        "method": args.method,
        "baseline": args.baseline,
        "checkpoint": args.checkpoint,
        "corruptions": parse_corruptions(args.corruptions),
        "severities": list(_severities(args.severities)),
        "frames": list(frames),
        "seed": args.seed,
        "sweep_window": args.sweep_window,
        "sweep_aggregation": args.sweep_aggregation,
        "sweep_grid": args.sweep_grid,
        "executor": args.executor,
        "ray_address": args.ray_address,
        "render_jobs": args.render_jobs,
        "device": args.device,
        "sheets": args.sheets,
        "report_only": args.report_only,
        "progress": not args.no_progress,
        "prior_train": _prior_train(args, ds, frames),
    }
    if args.sweep_window is not None and (args.sweep_window < 1 or args.sweep_window % 2 == 0):
        raise RobustnessError(f"--sweep-window {args.sweep_window}: expected a positive odd number of pixels")
    if args.sweep_grid is not None:
        from rigsim.erp import ErpGrid

        try:
            ErpGrid.parse(args.sweep_grid)
        except ValueError as exc:
            raise RobustnessError(
                f"--sweep-grid {args.sweep_grid!r}: expected HxW@PHI, e.g. 40x160@45 ({exc})"
            ) from None
    if args.render_jobs < 1:
        raise RobustnessError(f"--jobs {args.render_jobs}: expected at least 1")
    return from_mapping(RobustnessConfig, data, source="command line")


def check_options(args: argparse.Namespace) -> None:
    """--out, --seed and --device, refused with one line before the dataset is opened or anything written."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RobustnessError(f"--out {out}: is a file; give a folder (everything is written below it)")
    if not 0 <= args.seed < 2**63:
        raise RobustnessError(f"--seed: expected an integer in [0, 2**63), got {args.seed}")
    check_device(args.device)


def check_device(name: str) -> None:
    """A torch device this machine has: 'cpu', or 'cuda' / 'cuda:N' where a CUDA GPU N is usable."""
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError):
        raise RobustnessError(f"--device {show(name)}: expected cpu, cuda or cuda:N") from None
    if dev.type == "cpu":
        return
    if dev.type != "cuda":
        raise RobustnessError(f"--device {show(name)}: expected cpu, cuda or cuda:N (the methods run on these)")
    if not torch.cuda.is_available():
        raise RobustnessError(f"--device {show(name)}: no usable CUDA GPU on this machine; use --device cpu")
    if dev.index is not None and dev.index >= torch.cuda.device_count():
        raise RobustnessError(
            f"--device {show(name)}: this machine has {torch.cuda.device_count()} CUDA GPU(s), numbered from 0"
        )


def run(args: argparse.Namespace) -> int:
    """Run a parsed `robustness` command (0 when done). Bad input raises a UserError and Ctrl-C a
    KeyboardInterrupt: the calling CLI (`omnibench`, or `workflow_main`) turns them into exit 2 / 130;
    finished cells are kept and a rerun resumes."""
    check_options(args)
    cfg = config_from_args(args)
    doc = run_robustness(cfg)
    print(headline(doc))
    print(f"report: {Path(cfg.out) / 'robustness.html'}")
    return 0


def headline(doc: dict[str, Any]) -> str:
    lines = []
    for method, md in doc["methods"].items():
        c = cell_metric(md["clean"], "MAE")
        line = f"{method}: clean MAE {c:.2f}" if c is not None else f"{method}: clean MAE –"
        ce = (md.get("corruption_error") or {}).get("MAE")
        if ce and ce["mce"] is not None:
            line += f", mCE (MAE, vs {doc['baseline']}) {ce['mce']:.3f}"
            if ce["relative_mce"] is not None:
                line += f", relative mCE {ce['relative_mce']:.3f}"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return workflow_main("omnibench robustness", configure_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
