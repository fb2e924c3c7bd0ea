"""The omnids workflows behind the CLI, as importable functions: train, distill, predict, evaluate, latency.

Configs: a run is configured by an OmniDS model config (a preset `paper`, `small`, `tiny` or a YAML file,
omnids.config) plus a `train:` section (omnids.engine.TrainConfig). Dotted overrides starting with
`train.` go to the training config, all others to the model config (e.g. `model.update.iters=4`).
The resolved configs are stored in every checkpoint and in the run's run.json.
"""

from __future__ import annotations

import dataclasses
import logging
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from rigsim import ErpGrid, OmniMVSDataset, RigConfig

from . import factory
from .checkpoint import load_checkpoint
from .config import (
    OmniDSConfig,
    OmniDSConfigError,
    apply_overrides,
    config_from_dict,
    config_to_dict,
    load_config,
)
from .data import OmniFrames, PhotometricAugment
from .engine import TrainConfig, TrainResult, train

log = logging.getLogger("omnids")

TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    # The paper trains 30 epochs on OmniThings (9216 frames); batch and learning rate follow RAFT-Stereo /
    # RomniStereo practice (AdamW, one-cycle). See docs/training.md.
    "paper": {"steps": 30 * 9216 // 4, "batch_size": 4, "lr": 2e-4, "ckpt_every": 2000, "val_every": 10000,
              "num_workers": 4},
    "small": {"steps": 20000, "batch_size": 2, "lr": 2e-4, "ckpt_every": 500, "val_every": 2000},
    "tiny": {"steps": 2000, "batch_size": 2, "lr": 1e-3, "ckpt_every": 100, "val_every": 250},
}


def split_overrides(overrides: list[str]) -> tuple[list[str], list[str]]:
    train_o = [o[len("train."):] for o in overrides if o.startswith("train.")]
    model_o = [o for o in overrides if not o.startswith("train.")]
    return model_o, train_o


def train_config_from(data: dict[str, Any], overrides: list[str], source: str) -> TrainConfig:
    from .config import parse_override

    d = dict(data)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for text in overrides:
        path, value = parse_override(text)
        if len(path) != 1 or path[0] not in known:
            raise OmniDSConfigError(f"override 'train.{text}': unknown key; known: {sorted(known)}")
        d[path[0]] = value
    unknown = sorted(set(d) - known)
    if unknown:
        raise OmniDSConfigError(f"{source}: unknown train key(s) {unknown}; known: {sorted(known)}")
    try:
        return TrainConfig(**d)
    except (TypeError, ValueError) as exc:
        raise OmniDSConfigError(f"{source}: train: {exc}") from None


def load_run_config(config: str, overrides: list[str]) -> tuple[OmniDSConfig, TrainConfig]:
    """A preset name or a YAML file with model/loss sections and an optional train section."""
    model_o, train_o = split_overrides(overrides)
    if config in TRAIN_PRESETS:
        return load_config(config, model_o), train_config_from(TRAIN_PRESETS[config], train_o, f"preset {config}")
    p = Path(config)
    if not p.is_file():
        raise OmniDSConfigError(f"config {config!r}: not a preset ({sorted(TRAIN_PRESETS)}) nor a file")
    data = yaml.safe_load(p.read_text()) or {}
    if not isinstance(data, dict):
        raise OmniDSConfigError(f"{p}: expected a mapping at the top level")
    train_data = data.pop("train", {}) or {}
    base = data.pop("base", None)  # optional: start from a preset's training defaults
    if base is not None and base not in TRAIN_PRESETS:
        raise OmniDSConfigError(f"{p}: field 'base': expected one of {sorted(TRAIN_PRESETS)}, got {base!r}")
    data.setdefault("preset", p.stem)
    model_cfg = config_from_dict(apply_overrides(data, model_o), str(p))
    train_cfg = train_config_from({**TRAIN_PRESETS.get(base or "", {}), **train_data}, train_o, str(p))
    return model_cfg, train_cfg


def rig_of(datasets: list[OmniFrames]) -> RigConfig:
    """The one rig shared by every dataset of a run (a batch, and the model's sweep grids, need one rig)."""
    first = datasets[0].ds
    for d in datasets[1:]:
        if d.ds.config.rig != first.config.rig:
            raise ValueError(f"{d.ds.root}: its rig differs from {first.root}'s; one run trains on one rig "
                             "(the sweep grids are built for it)")
        if not np.array_equal(d.invalid, datasets[0].invalid):
            raise ValueError(f"{d.ds.root}: its invalid masks differ from {first.root}'s; a batch needs one set of "
                             "masks (delete stale mask%d.png files or train on one dataset)")
    return first.config


def environment() -> dict[str, Any]:
    import rigsim

    return {"python": platform.python_version(), "torch": str(torch.__version__), "numpy": str(np.__version__),
            "omnirig": rigsim.__version__, "cuda": torch.cuda.is_available()}


def _frames_for(model_cfg: OmniDSConfig, root: str, split: str, augment: bool, seed: int,
                require_gt: bool = True) -> OmniFrames:
    m = model_cfg.model
    return OmniFrames(root, split, erp=ErpGrid.parse(m.erp.grid), use_rgb=m.input.use_rgb,
                      augment=PhotometricAugment(enabled=augment), seed=seed, require_gt=require_gt,
                      image_scale=m.input.image_scale)


def make_validator(model_cfg: OmniDSConfig, root: str, split: str, iters: int | None, max_frames: int = 0):
    """Validation = predict the split and score it with the benchmark's own function (legacy protocol)."""
    from benchmark.evaluate import score_predictions

    from .predict import model_predictor

    data = _frames_for(model_cfg, root, split, augment=False, seed=0)
    if max_frames:
        data.frames = data.frames[:max_frames]

    def validate(model: torch.nn.Module) -> dict[str, Any]:
        device = next(model.parameters()).device
        predict = model_predictor(model, device, iters, data.index.num_invdepth)
        preds = {data.frames[i]: predict(data.get(i, 0))[0] for i in range(len(data))}
        # scored on the reference grid; a coarser model output is resampled on the sphere (benchmark policy)
        res = score_predictions(data.ds, preds, frames=sorted(preds), protocol="legacy", pred_kind="index",
                                grid="legacy", resize="bilinear", pred_grid=model_cfg.model.erp.grid, progress=False)
        model.train()
        return dict(res.legacy)

    return validate


def run_train(config: str, data: list[str], out: str, overrides: list[str] = (), weights: list[float] | None = None,
              split: str = "train", val: str | None = None, val_split: str = "test", val_frames: int = 0,
              resume: bool = False, init: str | None = None, dino_weights: str | None = None,
              augment: bool = True, progress: bool = True) -> TrainResult:
    """`omnids train`: supervised training (paper: OmniThings, 30 epochs), or fine-tuning with --init."""
    from .tasks import SupervisedTask

    overrides = list(overrides)
    if dino_weights:
        overrides.append(f"model.dino.weights={dino_weights}")
    model_cfg, train_cfg = load_run_config(config, overrides)
    torch.manual_seed(train_cfg.seed)
    if init:
        # fine-tuning: the checkpoint's model config decides the data (scale, grid, channels), not --config
        model, ckpt = load_checkpoint(init, OmniMVSDataset.open(data[0]).config)
        model_o, _ = split_overrides(overrides)
        if model_o:
            raise OmniDSConfigError(f"--init {init}: the model config comes from the checkpoint; model overrides "
                                    f"{model_o} are not allowed (only train.* ones)")
        model_cfg = config_from_dict(ckpt["config"], f"{init} config")
    datasets = [_frames_for(model_cfg, d, split, augment, train_cfg.seed) for d in data]
    rig_config = rig_of(datasets)
    if not init:
        model = factory.build_model(model_cfg, rig_config)
    task = SupervisedTask(model, gamma=model_cfg.loss.gamma, reference_iters=model_cfg.loss.gamma_reference_iters)
    record = {
        "task": "train", "model_config": config_to_dict(model_cfg), "train_config": asdict(train_cfg),
        "data": [{"root": str(Path(d).resolve()), "split": split} for d in data], "weights": weights or [1.0] * len(data),
        "init": init, "provenance": model.provenance, "environment": environment(),
    }
    _warn_random_dino(model.provenance)
    validate = make_validator(model_cfg, val, val_split, None, val_frames) if val else None
    return train(task, datasets, weights or [1.0] * len(data), train_cfg, out, record, resume=resume,
                 validate=validate, progress=progress)


def run_distill(teacher: str, data: list[str], out: str, overrides: list[str] = (), split: str = "train",
                resume: bool = False, progress: bool = True) -> TrainResult:
    """`omnids distill`: train the MobileNetV2 student on the frozen teacher's features (paper 3.6:
    AdamW lr 5e-4, wd 1e-5, 1 epoch on OmniThings, lambda_cnn 1, lambda_dino 10)."""
    from .tasks import DistillTask

    first = OmniMVSDataset.open(data[0])
    teacher_model, ckpt = load_checkpoint(teacher, first.config)
    model_cfg = config_from_dict(ckpt["config"], f"{teacher} config")
    model_o, train_o = split_overrides(list(overrides))
    if model_o:
        model_cfg = config_from_dict(apply_overrides(config_to_dict(model_cfg), model_o), "overrides")
    n_frames = sum(len(OmniMVSDataset.open(d).frames(split)) for d in data)
    train_cfg = train_config_from({"steps": max(1, n_frames), "batch_size": 1, "lr": 5e-4, "weight_decay": 1e-5,
                                   "ckpt_every": 200}, train_o, "distill defaults")
    datasets = [_frames_for(model_cfg, d, split, False, train_cfg.seed) for d in data]
    rig_config = rig_of(datasets)
    torch.manual_seed(train_cfg.seed)
    student = factory.build_student_encoder(model_cfg, rig_config)
    task = DistillTask(teacher_model, student, rig_config, model_cfg.loss.distill_lambda_cnn,
                       model_cfg.loss.distill_lambda_dino)
    record = {"task": "distill", "teacher": str(teacher), "model_config": config_to_dict(model_cfg),
              "train_config": asdict(train_cfg), "data": [str(Path(d).resolve()) for d in data],
              "provenance": teacher_model.provenance, "environment": environment()}
    return train(task, datasets, [1.0] * len(data), train_cfg, out, record, resume=resume, progress=progress)


def _warn_random_dino(provenance: dict[str, str]) -> None:
    w = provenance.get("dino_weights", "")
    if "random" in w:
        log.warning("THE DINOv3 STREAM IS RANDOMLY INITIALISED (no --dino-weights): results are not those of the "
                    "paper's pretrained model. This is recorded in every checkpoint and prediction.")


def default_checkpoint() -> Path | None:
    """The CPU-trained model shipped with the package (see docs/results.md), if present."""
    p = Path(__file__).parent / "weights" / "omnids-cpu.pt"
    return p if p.is_file() else None


def run_predict(data: str, out: str, method: str = "omnids", checkpoint: str | None = None, frames: str | None = None,
                iters: int | None = None, device: str = "cpu", point_clouds: bool = False,
                image_scale: float | None = None, progress: bool = True, sweep_overrides: dict | None = None):
    """`omnids predict`: write predictions of `method` ('omnids' or 'sweep') for `frames` of `data`."""
    from .predict import model_predictor, predict_frames, sweep_predictor
    from .sweep import SweepConfig

    ds = OmniMVSDataset.open(data)
    frames_sel = frames if frames is not None else ("test" if "test" in ds.splits() else None)
    if method == "sweep":
        scale = image_scale or 1.0
        # RomniStereo's inner grid (80x320, +-45 deg), resampled to the reference grid when written
        erp = ErpGrid.parse((sweep_overrides or {}).pop("grid", "80x320@45"))
        frames_ds = OmniFrames(data, frames_sel, erp=erp, require_gt=False, image_scale=scale)
        scfg = SweepConfig(**(sweep_overrides or {}))
        predictor = sweep_predictor(frames_ds.rig, erp, frames_ds.index, scfg, device)
        record = {"method": "sweep", "sweep_config": asdict(scfg), "image_scale": scale}
    elif method == "omnids":
        ckpt_path = checkpoint or default_checkpoint()
        if ckpt_path is None:
            raise FileNotFoundError("no --checkpoint given and no shipped model found (omnids/weights/omnids-cpu.pt); "
                                    "train one with `omnids train` or use --method sweep")
        if checkpoint is None:
            log.warning("using the shipped CPU-trained model %s (see docs/results.md)", ckpt_path)
        rig_config = ds.config
        model, ckpt = load_checkpoint(ckpt_path, rig_config) if image_scale is None else _load_rescaled(
            ckpt_path, rig_config, image_scale)
        m = config_from_dict(model.config, "checkpoint config").model
        frames_ds = OmniFrames(data, frames_sel, erp=ErpGrid.parse(m.erp.grid), use_rgb=m.input.use_rgb,
                               require_gt=False, image_scale=m.input.image_scale)
        predictor = model_predictor(model, device, iters, frames_ds.index.num_invdepth)
        record = {"method": "omnids", "checkpoint": str(ckpt_path), "provenance": model.provenance,
                  "model_config": model.config, "iters": iters or m.update.iters}
        _warn_random_dino(model.provenance)
    else:
        raise ValueError(f"unknown method {method!r}: expected 'omnids' or 'sweep'")
    record["environment"] = environment()
    return predict_frames(predictor, frames_ds, out, record, point_clouds=point_clouds, progress=progress)


def _load_rescaled(ckpt_path, rig_config: RigConfig, image_scale: float):
    """Load a checkpoint with another input.image_scale (e.g. for a rig whose size does not divide)."""
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    cfg = config_from_dict(ckpt["config"], "checkpoint config")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, input=dataclasses.replace(
        cfg.model.input, image_scale=float(image_scale))))
    import tempfile

    # The geometry buffers are not persistent (rebuilt for the rig and scale), so the weights load as they are.
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rescaled.pt"
        torch.save({**ckpt, "config": config_to_dict(cfg)}, path)
        return load_checkpoint(path, rig_config)


def measure_latency(model: torch.nn.Module, rig_config: RigConfig, model_cfg: OmniDSConfig, device: str = "cpu",
                    runs: int = 10, burn_in: int = 3, iters: int | None = None) -> dict[str, float]:
    """Batch-1 forward latency in ms (inference path: only the last iteration upsampled), after `burn_in`
    untimed runs, with device synchronisation around each timed run."""
    dev = torch.device(device)
    model = model.to(dev).eval()
    rc = factory.scaled_rig_config(model_cfg, rig_config)
    h, w = rc.cameras[0].camera.image_size
    c = 3 if model_cfg.model.input.use_rgb else 1
    gen = torch.Generator().manual_seed(0)
    images = torch.randn(1, len(rc.cameras), c, h, w, generator=gen).to(dev)
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in rc.cameras])).to(dev)

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    times = []
    with torch.no_grad():
        for i in range(burn_in + runs):
            sync()
            t0 = time.perf_counter()
            model(images, masks, iters=iters, all_iterations=False)
            sync()
            if i >= burn_in:
                times.append((time.perf_counter() - t0) * 1000)
    return {"mean_ms": float(np.mean(times)), "median_ms": float(np.median(times)), "min_ms": float(np.min(times)),
            "runs": runs, "burn_in": burn_in, "device": str(dev)}


def run_eval(data: str, out: str, protocol: str = "full", **predict_kwargs) -> dict[str, Any]:
    """`omnids eval`: predict, then score with omnibench into out/results.json."""
    from benchmark.evaluate import score_predictions

    out_p = Path(out)
    summary = run_predict(data, str(out_p / "predictions"), **predict_kwargs)
    res = score_predictions(data, out_p / "predictions", frames=summary.frames, protocol=protocol,
                            progress=predict_kwargs.get("progress", True))
    res.write(out_p / "results.json")
    return {"legacy": res.legacy, "results": str(out_p / "results.json")}
