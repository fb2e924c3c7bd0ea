"""`rigsim study`: compare candidate rigs on the same scenes.

Every rig renders the same scene seeds and frame numbers (the same world: the scene content hashes in
the per-frame records are checked equal), the methods (the classical sweep, OmniDS where a checkpoint
for the rig exists) predict, `benchmark.evaluate` scores (legacy and full protocol, regions and
latitude bands), and one report compares the rigs: what the cameras see (coverage from the GT
visibility bitmasks), how well they triangulate (best-pair triangulation angle and the inverse-depth
sensitivity per ERP direction, from the rig poses and the GT range), the index resolution that
geometry predicts against distance, the measured metrics and the rig cost.

Layout of --out:
    study_config.yaml          the resolved configuration (rerun with the same options to resume)
    rigs/<label>/config.yaml   derived rigs (rings, changed lenses) as OmniMVS configs
    data/<label>/              one rendered dataset per rig (resumes per frame, like `rigsim render`)
    data/prior-train/          the blind prior's training frames (method prior: seed + 1, the first rig, GT only)
    pred/<label>/<method>/     predictions (`omnids predict` format)
    results/<label>/<method>.<protocol>.json   `omnibench score` results
    figures/*.png              the report's figures
    index.html, study.json     the comparison report and its numbers

Rig specifications (`--rig`), optionally prefixed by `LABEL=`:
    omnimvs-urban | itbt | path/to/config.yaml     a preset or any OmniMVS config
    SPEC:fov=190                                   the same rig with every lens cut to 190 deg max_fov
    ring:n=6[,radius=0.6][,fov=220]                equidistant ring of n fisheyes (rigsim.equidistant_ring)
    back-to-back[:fov=220][,separation=0.3]        two fisheyes facing front and back, stacked vertically
                                                   (the front one above), `separation` m apart
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import logging
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from omnicore.cli import add_deprecated_alias
from omnicore.errors import UserError, show
from omnicore.files import atomic_write_bytes, json_default
from omnicore.typed import from_mapping, safe_load_yaml, to_plain, yaml_error_line
from rigsim.config import RigConfig, write_config
from rigsim.dataset import OmniMVSDataset
from rigsim.rigdesign import (
    back_to_back,
    frame_geometry,
    geometry_stats,
    gt_grid,
    pixel_angle_rad,
    resolution_vs_distance,
    rig_cost,
)

from . import steps
from .cli import workflow_main
from .figures import geometry_figure, metrics_figure, resolution_figure

log = logging.getLogger("omnirig.study")

METHODS = ("sweep", "omnids", "prior")
PRIOR_TRAIN = "prior-train"  # data/<this>: the blind prior's training frames (seed + 1, the first rig)
PROTOCOLS = ("legacy", "full")
HEADLINE = (">1", ">3", ">5", "MAE", "RMS")
FULL_KEYS = ("coverage", "MAE", ">3", "MAE_sa", "MAE_strict", "AbsRel")
REGION_SETS = ("cams_seeing", "visibility", "latitude", "distance")
DISTANCES_M = tuple(float(d) for d in np.geomspace(2.0, 100.0, 24))
SHIPPED_RIG = ("omnimvs-urban", 0.25)  # the rig and scale the shipped OmniDS model was trained for


class StudyError(UserError, ValueError):
    """A study that cannot run as asked (bad rig specification, option, or inconsistent folder)."""


# ==================================================================================================
# Configuration
# ==================================================================================================
@dataclass(frozen=True)
class StudyConfig:
    """Everything that determines a study's outputs (saved as study_config.yaml).

    rigs: rig specifications (module docstring); scene: a scene generator; params: its KEY=VALUE
    parameters (VALUE is YAML); frames: '1-4' or '1,3,5'; methods: of 'sweep', 'omnids', 'prior' (the blind
    prior of omnids.prior: the per-pixel median GT of prior_frames frames of the scene rendered with seed + 1 by
    the first rig; the GT seen from the rig origin is the same for every rig of one world);
    checkpoints: OmniDS checkpoints, 'PATH' for every rig or 'LABEL=PATH' for one; scale: image scale of
    every rig; spp: samples per pixel; denoise: 'oidn' or 'none', as `rigsim render --denoise` (the
    study's datasets then match a dataset rendered with that setting); seed: base scene seed; executor / address: where frames render;
    jobs: local render processes; gt_erp: the GT grid of the geometry analysis.
    """

    rigs: tuple[str, ...]
    scene: str
    out: str
    frames: str = "1-2"
    params: tuple[str, ...] = ()
    methods: tuple[str, ...] = METHODS
    checkpoints: tuple[str, ...] = ()
    scale: float = 0.25
    spp: int = 16
    denoise: Literal["oidn", "none"] = "oidn"
    seed: int = 0
    executor: Literal["local", "ray"] = "local"
    address: str | None = None
    jobs: int = 1
    gt_erp: str = "full"
    progress: bool = True
    prior_frames: int = 2

    def __post_init__(self) -> None:
        if len(self.rigs) < 1:
            raise StudyError("--rig: expected at least one rig")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise StudyError(f"--methods: expected a comma list of {list(METHODS)}, got {list(self.methods)}")
        if not 0 < self.scale <= 1:
            raise StudyError(f"--scale: expected a factor in (0, 1], got {self.scale}")
        if not 0 <= self.seed < 2**63 - 1:  # the prior's frames use seed + 1
            raise StudyError(f"--seed: expected an integer in [0, 2**63 - 1), got {self.seed}")
        if self.jobs < 1:
            raise StudyError(f"--jobs: expected a number of render processes >= 1, got {self.jobs}")
        if "prior" in self.methods and self.prior_frames < 1:
            raise StudyError(f"--prior-frames: expected an integer >= 1 with method prior, got {self.prior_frames}")
        if self.executor == "local" and self.address is not None:
            raise StudyError("--ray-address: applies to --executor ray only")


@dataclass
class RigSpec:
    label: str
    spec: str
    source: str  # what DatasetJob.rig_source gets: a preset name or a config.yaml path
    config: RigConfig  # at full resolution (the study's scale is applied by the render job)
    derived: bool = False  # built here (ring, back-to-back, changed lenses): its config.yaml is written under --out


_LABEL_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def _spec_options(text: str, spec: str, allowed: dict[str, type]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in allowed:
            raise StudyError(f"--rig {spec!r}: option {item!r}: expected KEY=VALUE with KEY one of {sorted(allowed)}")
        kind = {int: "an integer", float: "a number"}[allowed[key]]
        try:
            out[key] = allowed[key](value)
        except ValueError:
            raise StudyError(f"--rig {spec!r}: option {key!r}: expected {kind}, got {show(value)}") from None
        if not math.isfinite(out[key]):
            raise StudyError(f"--rig {spec!r}: option {key!r}: expected a finite number, got {show(value)}")
    return out


def _check_derived_geometry(cfg: RigConfig, spec: str) -> None:
    """A ring or back-to-back rig whose cameras nearly coincide (no baseline) or lie outside the nearest sweep
    sphere (`min_depth_m`) gives meaningless numbers: refused with the bounds."""
    from rigsim.presets import MIN_RING_RADIUS_M

    dist_m = [float(np.linalg.norm(p.translation_m)) for p in cfg.rig.poses]
    if min(dist_m) < MIN_RING_RADIUS_M:
        raise StudyError(
            f"--rig {spec!r}: the cameras are {min(dist_m):g} m from the rig centre; expected at least "
            f"{MIN_RING_RADIUS_M} m (radius, or separation / 2), else nothing triangulates"
        )
    if max(dist_m) >= cfg.min_depth_m:
        raise StudyError(
            f"--rig {spec!r}: the cameras are {max(dist_m):g} m from the rig centre; expected less than the min "
            f"depth {cfg.min_depth_m} m (radius, or separation / 2: the cameras must lie inside the nearest sweep "
            "sphere)"
        )


def _with_fov(cfg: RigConfig, fov_deg: float, spec: str) -> RigConfig:
    """Every camera of `cfg` with max_fov cut (or widened) to `fov_deg`: the lens's own model, another stop."""
    if not 0 < fov_deg < 360:
        raise StudyError(f"--rig {spec!r}: fov: expected degrees in (0, 360), got {fov_deg}")
    cameras = tuple(
        dataclasses.replace(
            e,
            camera=dataclasses.replace(e.camera, max_fov_deg=float(fov_deg)),
            ocam_compat=None,
            poly_count=None,
            inv_poly_count=None,
        )
        for e in copy.deepcopy(cfg.cameras)
    )
    return dataclasses.replace(copy.deepcopy(cfg), cameras=cameras)


def _path_label(base: str) -> str:
    """The default label of a preset or config path: the preset name, the folder's name, or the file's stem
    (its folder's name for a file called config.yaml)."""
    from rigsim import PRESET_NAMES

    p = Path(base)
    if base in PRESET_NAMES:
        return base
    if p.is_dir() or p.name == "config.yaml":
        return (p if p.is_dir() else p.parent).resolve().name or "rig"
    return p.stem


def parse_rig_spec(text: str, out: Path) -> RigSpec:
    """A `--rig` specification (module docstring) -> its label, render source and full-resolution config."""
    from rigsim import equidistant_ring, load_rig

    label, sep, spec = text.partition("=")
    if not sep or ":" in label or "/" in label:
        label, spec = "", text
    base, _, opts = spec.partition(":")
    if base == "ring":
        o = _spec_options(opts, text, {"n": int, "radius": float, "fov": float})
        if "n" not in o:
            raise StudyError(f"--rig {text!r}: ring: expected n=NUMBER_OF_CAMERAS")
        try:
            cfg = equidistant_ring(radius_m=o.get("radius", 0.6), num_cameras=o["n"], fov_deg=o.get("fov", 220.0))
        except ValueError as exc:
            raise StudyError(f"--rig {text!r}: {exc}") from None
        default = (
            f"ring{o['n']}"
            + (f"-r{o['radius']:g}" if "radius" in o else "")
            + (f"-fov{o['fov']:g}" if "fov" in o else "")
        )
        derived = True
    elif base == "back-to-back":
        o = _spec_options(opts, text, {"fov": float, "separation": float})
        try:
            cfg = back_to_back(o.get("fov", 220.0), o.get("separation", 0.3))
        except ValueError as exc:
            raise StudyError(f"--rig {text!r}: {exc}") from None
        default = (
            "b2b"
            + (f"-fov{o['fov']:g}" if "fov" in o else "")
            + (f"-s{o['separation']:g}" if "separation" in o else "")
        )
        derived = True
    else:
        o = _spec_options(opts, text, {"fov": float})
        try:
            cfg = load_rig(base)
        except ValueError as exc:
            raise StudyError(f"--rig {text!r}: {exc}") from None
        default = _path_label(base)
        if "fov" in o:
            cfg = _with_fov(cfg, o["fov"], text)
            default += f"-fov{o['fov']:g}"
        derived = "fov" in o
    if derived and base in ("ring", "back-to-back"):
        _check_derived_geometry(cfg, text)
    label = label or default
    if not _LABEL_RE.match(label):
        raise StudyError(f"--rig {text!r}: label {label!r}: expected letters, digits and _.+- only")
    source = str(out / "rigs" / label / "config.yaml") if derived else base
    return RigSpec(label, text, source, cfg, derived)


def write_rig_config(rig: RigSpec) -> None:
    """Write a derived rig's config.yaml where its `source` says (presets and given configs are read as they are)."""
    if rig.derived:
        Path(rig.source).parent.mkdir(parents=True, exist_ok=True)
        write_config(rig.config, rig.source)


def _parse_params(items: tuple[str, ...]) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise StudyError(f"-p {item!r}: expected KEY=VALUE")
        try:
            params[key.strip()] = safe_load_yaml(value)  # the one loader: alias bombs refused
        except yaml.YAMLError as exc:
            raise StudyError(f"-p {show(item)}: VALUE is not valid YAML: {yaml_error_line(exc)}") from None
    return params


# ==================================================================================================
# The steps
# ==================================================================================================
def _executor(cfg: StudyConfig):
    from rigsim.render.ray_executor import RayOptions, make_executor

    return make_executor(cfg.executor, RayOptions(address=cfg.address))


def _render_settings(cfg: StudyConfig, prior_train: bool):
    """The render settings of the study's datasets (the blind prior's training frames: 1 sample, direct light);
    H1's typed RenderSettings refuse a bad --spp with a one-line error."""
    from rigsim.erp import ErpGrid
    from rigsim.render.frame import RenderSettings
    from rigsim.render.groundtruth import GroundTruthSettings

    gt = GroundTruthSettings(ErpGrid.parse(cfg.gt_erp), fisheye_maps=False)
    if prior_train:
        return RenderSettings(spp=1, max_depth=1, gt=gt)
    try:
        return RenderSettings(spp=cfg.spp, gt=gt, denoise=cfg.denoise)
    except UserError as exc:
        raise StudyError(f"--spp {cfg.spp}: {exc}") from None


def render_rig(
    cfg: StudyConfig, rig: RigSpec, scene, frames: tuple[int, ...], executor, prior_train: bool = False
) -> Path:
    """Render (or resume) one rig's dataset with `rigsim render`'s machinery; `prior_train`: the blind prior's
    training frames instead (data/prior-train: seed + 1, all in the train split, 1 sample and direct light
    only, since the prior reads their GT and never an image)."""
    from rigsim.render.generate import DatasetJob, render_dataset

    out = Path(cfg.out) / "data" / (PRIOR_TRAIN if prior_train else rig.label)
    settings = _render_settings(cfg, prior_train)
    job = DatasetJob(
        out=out,
        rig_source=rig.source,
        scene=scene,
        frames=frames,
        seed=cfg.seed + 1 if prior_train else cfg.seed,
        scale=cfg.scale,
        settings=settings,
        test_frames=() if prior_train else frames,
        jobs=cfg.jobs,
        progress=cfg.progress,
    )
    summary = render_dataset(job, log=log.info, executor=executor)
    if summary.interrupted:
        raise KeyboardInterrupt
    if not summary.ok:
        raise StudyError(f"{out}: rendering failed: " + "; ".join(f.message for f in summary.failed))
    log.info(
        "%s: %d frame(s) rendered, %d already done (%.1f s)",
        rig.label,
        len(summary.rendered),
        len(summary.skipped),
        summary.seconds,
    )
    return out


def scene_hashes(root: Path, frames: tuple[int, ...]) -> dict[int, str]:
    from rigsim.extras import read_frame_record

    return {f: read_frame_record(root, f)["scene"]["content_hash"] for f in frames}


def _checkpoint_for(cfg: StudyConfig, rig: RigSpec) -> tuple[str | None, str]:
    """(checkpoint path or None, why) for OmniDS on this rig."""
    given = {}
    for item in cfg.checkpoints:
        label, sep, path = item.partition("=")
        given[label if sep else "*"] = path if sep else item
    if rig.label in given:
        return given[rig.label], f"checkpoint given for {rig.label}"
    if "*" in given:
        return given["*"], "checkpoint given for every rig"
    from omnids.run import default_checkpoint
    from rigsim import load_rig
    from rigsim.render.generate import rig_fingerprint

    shipped = default_checkpoint()
    name, scale = SHIPPED_RIG
    if shipped is not None and rig_fingerprint(rig.config.scaled(cfg.scale)) == rig_fingerprint(
        load_rig(name).scaled(scale)
    ):
        return str(shipped), f"the shipped model ({name} at {scale:g} scale)"
    return None, (
        f"OmniDS not run on {rig.label}: the shipped model is trained for the {name} rig at {scale:g} "
        f"scale only; give --checkpoint {rig.label}=PATH for this rig"
    )


def predict(
    cfg: StudyConfig, rig: RigSpec, method: str, data: Path, checkpoint: str | None, prior_train: Path | None = None
) -> Path:
    """Run `omnids predict`'s function for one rig and method, unless done with the same inputs."""
    from omnids.run import run_predict
    from rigsim.extras import record_relpath

    pdir = Path(cfg.out) / "pred" / rig.label / method
    frames = tuple(sorted(_frames(cfg)))
    train = [str(prior_train)] if method == "prior" and prior_train is not None else []
    key = steps.fingerprint(
        {
            "method": method,
            "checkpoint": steps.file_fingerprint(checkpoint) if checkpoint else None,
            "records": [steps.file_fingerprint(data / record_relpath(f)) for f in frames],
            "prior_train": [
                steps.file_fingerprint(prior_train / record_relpath(f)) for f in range(1, cfg.prior_frames + 1)
            ]
            if train
            else None,
        }
    )
    stamp = pdir / "study_stamp.json"
    if steps.done_marker(stamp, key, pdir / "prediction.json", *(pdir / f"{f:05d}.tiff" for f in frames)):
        log.info("%s %s: predictions up to date", rig.label, method)
        return pdir
    run_predict(
        str(data),
        str(pdir),
        method=method,
        checkpoint=checkpoint,
        frames="test",
        progress=cfg.progress,
        train=train,
        prior_cache_dir=str(Path(cfg.out) / "cache" / "prior"),
    )
    steps.mark_done(stamp, key, {"method": method, "checkpoint": checkpoint})
    return pdir


def score(cfg: StudyConfig, rig: RigSpec, method: str, data: Path, pdir: Path, protocol: str):
    """`omnibench score` (benchmark.evaluate) with its defaults; results written under results/."""
    from benchmark.evaluate import score_predictions
    from benchmark.results import Results

    path = Path(cfg.out) / "results" / rig.label / f"{method}.{protocol}.json"
    key = steps.fingerprint(
        {
            "pred": steps.file_fingerprint(pdir / "study_stamp.json"),
            "protocol": protocol,
            "config": steps.file_fingerprint(data / "config.yaml"),
        }
    )
    stamp = path.with_suffix(".stamp.json")
    if steps.done_marker(stamp, key, path):
        return Results.read(path)
    res = score_predictions(
        data, pdir, frames="test", protocol=protocol, progress=cfg.progress, cache_dir=str(Path(cfg.out) / "cache")
    )
    res.write(path)
    steps.mark_done(stamp, key, {"protocol": protocol})
    return res


def _frames(cfg: StudyConfig) -> list[int]:
    from rigsim.dataset import parse_frame_spec

    try:
        frames = list(parse_frame_spec(cfg.frames))
    except ValueError as exc:
        raise StudyError(f"--frames {cfg.frames!r}: {exc}") from None
    if not frames or min(frames) < 1:
        raise StudyError(f"--frames {cfg.frames!r}: expected 1-based frame numbers, e.g. 1-4")
    return frames


def _method_numbers(legacy_res, full_res) -> dict[str, Any]:
    regions = {}
    for name, reg in full_res.regions.items():
        regions[name] = [
            {"label": lab["label"], "share": lab["share"], "count": lab["count"], "metrics": lab["metrics"]}
            for lab in reg["labels"]
        ]
    return {
        "legacy": legacy_res.summary.get("legacy"),
        "full": {
            "legacy": full_res.summary.get("legacy"),
            "frame_mean": full_res.summary.get("frame_mean"),
            "pooled": full_res.summary.get("pooled"),
        },
        "regions": regions,
        "frames_scored": full_res.frames.get("scored"),
    }


# ==================================================================================================
# The study
# ==================================================================================================
@dataclass
class StudyResult:
    out: Path
    report: Path
    summary: dict[str, Any] = field(default_factory=dict)


def run_study(cfg: StudyConfig) -> StudyResult:
    """Render, predict, score and report (module docstring). Rerunning resumes every step."""
    from tqdm import tqdm

    from rigsim.render.generate import SceneSource

    t0 = time.perf_counter()
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: is a file; give a folder (everything is written under it)")
    frames = tuple(_frames(cfg))
    _render_settings(cfg, prior_train=False)  # --spp, --gt-erp checked before anything is written
    rigs = [parse_rig_spec(s, out) for s in cfg.rigs]
    labels = [r.label for r in rigs]
    if len(set(labels)) != len(labels):
        raise StudyError(f"--rig: two rigs have the same label ({labels}); name them LABEL=SPEC")
    from scenes import list_generators

    if cfg.scene not in list_generators():
        raise StudyError(f"--scene {cfg.scene!r}: unknown generator; available: {', '.join(list_generators())}")
    params = _parse_params(cfg.params)
    # One world for every rig: the generators keep their clearance from `rig_radius_m`, which render sets
    # to each rig's own radius unless given; give them all the largest.
    gen = list_generators()[cfg.scene]
    if "rig_radius_m" not in params and any(p.name == "rig_radius_m" for p in gen.params()):
        params["rig_radius_m"] = round(max(r.config.rig.radius_m() for r in rigs), 6)
    scene = SceneSource(generator=cfg.scene, params=params)
    min_depths = {r.label: r.config.min_depth_m for r in rigs}
    notes: list[str] = []
    if len(set(min_depths.values())) > 1:
        notes.append(
            f"the rigs have different min depths {min_depths}: index errors (% of N) are on different "
            "scales; compare AbsRel and the metric-depth family instead"
        )
    executor = _executor(cfg)
    # Everything is checked: now write.
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "study_config.yaml", yaml.safe_dump(to_plain(cfg), sort_keys=False).encode())
    for rig in rigs:
        write_rig_config(rig)
    data: dict[str, Path] = {}
    for rig in rigs:
        data[rig.label] = render_rig(cfg, rig, scene, frames, executor)
    prior_train = None
    if "prior" in cfg.methods:
        prior_train = render_rig(cfg, rigs[0], scene, tuple(range(1, cfg.prior_frames + 1)), executor, True)
    hashes = {r.label: scene_hashes(data[r.label], frames) for r in rigs}
    ref = hashes[labels[0]]
    for label, h in hashes.items():
        if h != ref:
            bad = [f for f in frames if h[f] != ref[f]]
            raise RuntimeError(
                f"rig {label} saw another world than {labels[0]} in frames {bad} (scene content hashes "
                "differ): the scene generator depends on the rig"
            )
    summary: dict[str, Any] = {
        "format": "omnirig-study/1",
        "config": to_plain(cfg),
        "scene": scene.to_dict(0.0),
        "frames": list(frames),
        "rigs": {},
        "notes": notes,
    }
    fig_dir = out / "figures"
    images: dict[str, Any] = {"geometry": {}}
    curves = {}
    for rig in tqdm(rigs, desc="geometry", unit="rig", disable=not cfg.progress):
        scaled = rig.config.scaled(cfg.scale)
        px = pixel_angle_rad(scaled)
        root = data[rig.label]
        geos = [frame_geometry(root, f, px) for f in frames]
        stats = geometry_stats(geos, gt_grid(OmniMVSDataset.open(root)).solid_angle_sr(), scaled.rig.num_cameras)
        curves[rig.label] = resolution_vs_distance(scaled, DISTANCES_M, px)
        images["geometry"][rig.label] = geometry_figure(
            rig.label, geos[0], scaled.rig.num_cameras, fig_dir / f"geometry_{rig.label}.png"
        )
        summary["rigs"][rig.label] = {
            "spec": rig.spec,
            "source": rig.source,
            "dataset": str(root),
            "cost": rig_cost(scaled),
            "pixel_angle_deg": np.degrees(px).tolist(),
            "scene_hashes": {str(k): v for k, v in hashes[rig.label].items()},
            "geometry": stats,
            "resolution_vs_distance": curves[rig.label],
            "methods": {},
            "skipped": {},
        }
    images["resolution"] = resolution_figure(curves, fig_dir / "resolution.png")
    for rig in rigs:
        entry = summary["rigs"][rig.label]
        for method in cfg.methods:
            ckpt, why = (None, "")
            if method == "omnids":
                ckpt, why = _checkpoint_for(cfg, rig)
                if ckpt is None:
                    entry["skipped"][method] = why
                    notes.append(why)
                    continue
            try:
                pdir = predict(cfg, rig, method, data[rig.label], ckpt, prior_train)
            except UserError as exc:
                # e.g. a checkpoint whose camera arrangement does not fit this rig: the other rigs go on
                log.warning("%s on %s failed: %s", method, rig.label, exc)
                msg = f"{method} failed on {rig.label} ({rig.spec}): {' '.join(str(exc).split())}"
                entry["skipped"][method] = msg
                notes.append(msg)
                continue
            res = {p: score(cfg, rig, method, data[rig.label], pdir, p) for p in PROTOCOLS}
            entry["methods"][method] = {
                **_method_numbers(res["legacy"], res["full"]),
                "predictions": str(pdir),
                "checkpoint": ckpt,
                "checkpoint_why": why or None,
                "results": {p: str(out / "results" / rig.label / f"{method}.{p}.json") for p in PROTOCOLS},
            }
    bars = [
        {"scene": cfg.scene, "rig": label, "method": m, **(v["legacy"] or {})}
        for label, e in summary["rigs"].items()
        for m, v in e["methods"].items()
    ]
    images["metrics"] = metrics_figure(bars, fig_dir / "metrics.png")
    summary["seconds"] = time.perf_counter() - t0
    atomic_write_bytes(out / "study.json", json.dumps(summary, indent=1, default=json_default).encode())
    report = write_report(out, summary, images)
    return StudyResult(out, report, summary)


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def region_tables(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Per region set: labels as rows, (rig, method) as columns, MAE and >3 of the full protocol; the best MAE
    and >3 of every row marked, and one sentence (computed from the numbers) on which column wins where."""
    from benchmark.pages import best_index, winner_sentence

    cols = [(label, m) for label, e in summary["rigs"].items() for m in e["methods"]]
    tables = []
    for name in REGION_SETS:
        labels: list[str] = []
        cells: dict[tuple[str, str, str], dict[str, Any]] = {}
        for label, m in cols:
            for row in summary["rigs"][label]["methods"][m]["regions"].get(name, []):
                if row["label"] not in labels:
                    labels.append(row["label"])
                cells[(row["label"], label, m)] = row
        if not labels:
            continue
        rows, mae_rows = [], {}
        for lab in labels:
            vals = []
            mets = [((cells.get((lab, label, m)) or {}).get("metrics") or {}) for label, m in cols]
            best_mae = set(best_index([met.get("MAE") for met in mets]))
            best_gt3 = set(best_index([met.get(">3") for met in mets]))
            for i, (label, m) in enumerate(cols):
                r = cells.get((lab, label, m))
                vals.append(
                    {
                        "share": _fmt(100 * r["share"], 1) if r else "–",
                        "MAE": _fmt(mets[i].get("MAE")),
                        "gt3": _fmt(mets[i].get(">3")),
                        "best_MAE": i in best_mae,
                        "best_gt3": i in best_gt3,
                    }
                )
            rows.append({"label": lab, "cells": vals})
            mae_rows[str(lab)] = {f"{a} / {b}": met.get("MAE") for (a, b), met in zip(cols, mets)}
        tables.append(
            {
                "name": name,
                "columns": [f"{a} / {b}" for a, b in cols],
                "rows": rows,
                "conclusion": winner_sentence(mae_rows, "MAE", "labels"),
            }
        )
    return tables


def write_report(out: Path, summary: dict[str, Any], images: dict[str, Any]) -> Path:
    """index.html from templates/study.html.j2 on the suite's one base template (benchmark.pages)."""
    from benchmark.pages import BEST_IN_BOLD_NOTE, LOWER_IS_BETTER_NOTE, best_index, lower_is_better, render_page

    runs = [(f"{label} / {m}", v) for label, r in summary["rigs"].items() for m, v in r["methods"].items()]
    legacy_best = {
        k: [runs[i][0] for i in best_index([(v.get("legacy") or {}).get(k) for _, v in runs], lower_is_better(k))]
        for k in HEADLINE
    }
    page = render_page(
        "study.html.j2",
        "omnirig",
        s=summary,
        images=images,
        tables=region_tables(summary),
        headline=HEADLINE,
        full_keys=FULL_KEYS,
        legacy_best=legacy_best,
        lower_is_better=f"{LOWER_IS_BETTER_NOTE} {BEST_IN_BOLD_NOTE}",
    )
    path = out / "index.html"
    atomic_write_bytes(path, page.encode())
    return path


# ==================================================================================================
# CLI
# ==================================================================================================
EPILOG = """\
rig specifications (optionally LABEL=SPEC):
  omnimvs-urban, itbt, path/to/config.yaml   a preset or any OmniMVS config
  omnimvs-urban:fov=190                      the same rig with every lens cut to a 190 deg field of view
  ring:n=6[,radius=0.6][,fov=220]            an equidistant ring of n fisheyes
  back-to-back[:fov=220][,separation=0.3]    two fisheyes facing front and back, stacked vertically

example:
  rigsim study --rig omnimvs-urban --rig urban190=omnimvs-urban:fov=190 --rig ring:n=3 --rig ring:n=6 \\
      --rig back-to-back --scene things --frames 1-2 --scale 0.25 --out runs/study-things

Rerunning the same command resumes: finished frames, predictions and scores are kept.
"""


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Render the same scene frames with every candidate rig, run the depth methods, score them "
        "with omnibench and write one comparison report (index.html, study.json) with per rig: what "
        "the cameras see, how well they triangulate, the predicted index resolution against "
        "distance, the measured metrics and the rig cost."
    )
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument(
        "--rig", action="append", required=True, metavar="SPEC", help="a candidate rig (repeat for each; see below)"
    )
    p.add_argument("--scene", required=True, metavar="NAME", help="scene generator (list them with `rigsim scenes`)")
    p.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="generator parameter, repeatable; VALUE is YAML",
    )
    p.add_argument("--frames", default="1-2", help="frame numbers, 1-based: '1-4' or '1,3' (default: %(default)s)")
    p.add_argument("--out", required=True, help="study folder (everything is written under it)")
    p.add_argument(
        "--methods",
        default="sweep,omnids,prior",
        help="comma list of sweep, omnids, prior (the blind prior: per-pixel median GT of --prior-frames frames "
        "rendered with seed + 1; it reads no image) (default: %(default)s)",
    )
    p.add_argument(
        "--prior-frames",
        type=int,
        default=2,
        help="training frames of the blind prior, rendered by the first rig (default: %(default)s)",
    )
    p.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="[LABEL=]PATH",
        help="OmniDS checkpoint for every rig (PATH) or one rig (LABEL=PATH); without one, OmniDS runs "
        "only on the rig of the shipped model (omnimvs-urban at 0.25 scale)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=0.25,
        help="image scale of every rig, e.g. 0.25 for 192x200 from 768x800 (default: %(default)s, the scale the "
        "shipped OmniDS model runs at)",
    )
    p.add_argument("--spp", type=int, default=16, help="samples per pixel (default: %(default)s)")
    p.add_argument(
        "--denoise",
        choices=("oidn", "none"),
        default="oidn",
        help="as `rigsim render --denoise`: 'oidn' denoises every image with Open Image Denoise, 'none' keeps the "
        "path tracer's noisy radiance; use the setting of the datasets you compare with (default: %(default)s)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="base scene seed; frame k uses SeedSequence([seed, k]) (default: 0)"
    )
    p.add_argument("--jobs", type=int, default=1, help="local render processes (default: %(default)s)")
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="render frames here or as Ray tasks, as `rigsim render --executor` (default: %(default)s)",
    )
    p.add_argument(
        "--ray-address",
        dest="address",
        default=None,
        help="Ray cluster address (with --executor ray), as rigsim render --ray-address",
    )
    add_deprecated_alias(p, "--address", "--ray-address")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    data = {
        "rigs": list(args.rig),
        "scene": args.scene,
        "out": str(args.out),
        "frames": args.frames,
        "params": list(args.param),
        "methods": [m.strip() for m in args.methods.split(",") if m.strip()],
        "checkpoints": list(args.checkpoint),
        "scale": args.scale,
        "spp": args.spp,
        "denoise": args.denoise,
        "seed": args.seed,
        "executor": args.executor,
        "address": args.address,
        "jobs": args.jobs,
        "progress": not args.no_progress,
        "prior_frames": args.prior_frames,
    }
    return from_mapping(StudyConfig, data, source="rigsim study options", error=StudyError)


def print_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"{'rig':16} {'cams':>4} {'Mpx':>6} {'stereo%':>7} {'angle°':>7} {'idx/px':>6} {'method':8} "
        + " ".join(f"{k:>6}" for k in HEADLINE)
    ]
    for label, e in summary["rigs"].items():
        g = e["geometry"]
        head = (
            f"{label:16} {e['cost']['cameras']:>4} {e['cost']['pixels'] / 1e6:>6.3f} "
            f"{100 * g['stereo_share']:>7.1f} {_fmt(g['best_angle_deg']['median'], 1):>7} "
            f"{_fmt(g['index_per_px']['median']):>6}"
        )
        methods = e["methods"] or {"–": {"legacy": None}}
        for m, v in methods.items():
            leg = v["legacy"] or {}
            lines.append(f"{head} {m:8} " + " ".join(f"{_fmt(leg.get(k)):>6}" for k in HEADLINE))
            head = " " * len(head)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run a parsed `rigsim study` (0 when done). Bad input raises a UserError and Ctrl-C a KeyboardInterrupt:
    the calling CLI (`rigsim`, or `workflow_main`) turns them into exit 2 / 130; a rerun resumes."""
    res = run_study(config_from_args(args))
    print(print_summary(res.summary))
    for note in res.summary["notes"]:
        print(f"note: {note}")
    print(f"wrote {res.report} and {res.out / 'study.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return workflow_main("rigsim study", configure_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
