"""The omnids workflows behind the CLI, as importable functions: train, distill, predict, evaluate, latency.

Configs: a run is configured by a run config, a training preset (omnids/presets/train/NAME.yaml) or a
YAML file of the same form:

    description: text                    # optional
    model_preset: tiny                   # optional: the model preset the model/loss sections start from
    base: tiny                           # optional: the training preset whose train section this one extends
    requires_init: false                 # optional: the recipe fine-tunes a checkpoint given with --init
    variants: {NAME: [model overrides]}  # optional: named model variants (`omnids train --variant NAME`)
    preset: NAME                         # informational; model: ..., loss: ...  (omnids.config sections)
    train: {steps: ..., ...}             # omnids.engine.TrainConfig, typed through omnicore.typed

Dotted overrides starting with `train.` go to the training config, all others to the model config (e.g.
`model.update.iters=4`); `train.steps=N` replaces a recipe's `epochs`. The resolved configs are stored in
every checkpoint, in the run's run.json and in RUN/config.yaml (which `--config` accepts as it is).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from omnicore import typed
from omnicore.files import sha256_file
from rigsim import ErpGrid, OmniMVSDataset, RigConfig
from rigsim.dataset import DatasetError

from . import factory
from .checkpoint import CheckpointError, load_checkpoint
from .config import (
    PRESET_NAMES,
    OmniDSConfig,
    OmniDSConfigError,
    apply_overrides,
    config_from_dict,
    config_to_dict,
    load_config,
    read_yaml_mapping,
)
from .data import OmniFrames, PhotometricAugment
from .engine import TrainConfig, TrainResult, check_run_folder, train, train_config_from_mapping
from .input_size import RECORD_KEY, InputSize, checkpoint_input, requested_input_size, training_input_record

log = logging.getLogger("omnids")

TRAIN_PRESET_DIR = "presets/train"


def train_preset_names() -> list[str]:
    """The training presets shipped in omnids/presets/train/ (tiny, small, paper, paper-things, ...)."""
    folder = resources.files("omnids") / TRAIN_PRESET_DIR
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


@dataclass(frozen=True)
class Recipe:
    """The keys of a run config beside the model config sections and `train` (see the module doc)."""

    description: str = ""
    model_preset: str | None = None
    base: str | None = None
    requires_init: bool = False
    variants: dict[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class RunConfig:
    """A resolved run config: the model config, the training config and the recipe they came from."""

    model: OmniDSConfig
    train: TrainConfig
    recipe: Recipe
    source: str


RECIPE_KEYS = tuple(f.name for f in dataclasses.fields(Recipe))


def _read_run_document(config: str) -> tuple[dict[str, Any], str, str]:
    """(mapping, source, name) of a training preset name or a YAML file."""
    if config in train_preset_names():
        ref = resources.files("omnids") / TRAIN_PRESET_DIR / f"{config}.yaml"
        text, source, name = ref.read_text(), f"omnids/{TRAIN_PRESET_DIR}/{config}.yaml", config
    else:
        p = Path(config)
        if not p.is_file():
            raise OmniDSConfigError(f"--config {config!r}: not a training preset ({train_preset_names()}) nor a file")
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise OmniDSConfigError(f"{p}: not UTF-8 text ({e.reason} at byte {e.start})") from None
        source, name = str(p), p.stem
    return read_yaml_mapping(text, source), source, name


def _train_section(data: dict[str, Any], source: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The plain train section of a run document, on top of its `base` preset's (recursively)."""
    base = data.get("base")
    own = data.get("train") or {}
    if not isinstance(own, dict):
        raise OmniDSConfigError(f"{source}: config key 'train': expected a mapping, got {own!r}")
    if base is None:
        return dict(own)
    if base not in train_preset_names() or base in seen:
        raise OmniDSConfigError(
            f"{source}: config key 'base': expected one of {train_preset_names()} (no cycles), got {base!r}"
        )
    parent, parent_source, _ = _read_run_document(base)
    return typed.deep_merge(_train_section(parent, parent_source, (*seen, base)), own)


def load_run_config(config: str, overrides: list[str] = (), variant: str | None = None) -> RunConfig:
    """A training preset name or a YAML run config (module doc), then `variant` and dotted overrides."""
    model_o, train_o = split_overrides(list(overrides))
    data, source, name = _read_run_document(config)
    recipe = typed.from_mapping(
        Recipe, {k: data.pop(k) for k in RECIPE_KEYS if k in data}, source=source, error=OmniDSConfigError
    )
    train_data = _train_section({"base": recipe.base, "train": data.pop("train", None)}, source)
    if variant is not None:
        if variant not in recipe.variants:
            raise OmniDSConfigError(
                f"{source}: --variant {variant!r}: not in config key 'variants' (known: {sorted(recipe.variants)})"
            )
        model_o = [*recipe.variants[variant], *model_o]
    data.setdefault("preset", name if variant is None else f"{name}:{variant}")
    if recipe.model_preset is not None:
        if recipe.model_preset not in PRESET_NAMES:
            raise OmniDSConfigError(
                f"{source}: config key 'model_preset': expected one of {list(PRESET_NAMES)}, got "
                f"{recipe.model_preset!r}"
            )
        data = typed.deep_merge(config_to_dict(load_config(recipe.model_preset)), data)
    model_cfg = config_from_dict(
        apply_overrides(data, model_o), source + (f" with overrides {model_o}" if model_o else "")
    )
    return RunConfig(
        model_cfg, train_config_from_mapping(_steps_over_epochs(train_data, train_o), source, train_o), recipe, source
    )


def _steps_over_epochs(train_data: dict[str, Any], train_o: list[str]) -> dict[str, Any]:
    """An explicit `train.steps=N` override replaces the recipe's epochs (unless train.epochs is given too)."""
    keys = {o.split("=", 1)[0].strip() for o in train_o}
    return {**train_data, "epochs": None} if "train.steps" in keys and "train.epochs" not in keys else train_data


def split_overrides(overrides: list[str]) -> tuple[list[str], list[str]]:
    """(model overrides, train overrides), both as given (train ones keep their 'train.' prefix)."""
    train_o = [o for o in overrides if o.startswith("train.")]
    model_o = [o for o in overrides if not o.startswith("train.")]
    return model_o, train_o


def world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def resolved_config_yaml(model_cfg: OmniDSConfig, train_cfg: TrainConfig) -> bytes:
    """RUN/config.yaml: the resolved model and training configs, which `--config` accepts as they are."""
    doc = {**config_to_dict(model_cfg), "train": typed.to_plain(train_cfg)}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=110).encode()


def rig_of(datasets: list[OmniFrames]) -> RigConfig:
    """The one rig shared by every dataset of a run (a batch, and the model's sweep grids, need one rig)."""
    first = datasets[0].ds
    for d in datasets[1:]:
        if d.ds.config.rig != first.config.rig:
            raise DatasetError(
                f"{d.ds.root}: its rig differs from {first.root}'s; one run trains on one rig "
                "(the sweep grids are built for it)"
            )
        if not np.array_equal(d.invalid, datasets[0].invalid):
            raise DatasetError(
                f"{d.ds.root}: its invalid masks differ from {first.root}'s; a batch needs one set of "
                "masks (delete stale mask%d.png files or train on one dataset)"
            )
    return first.config


def environment() -> dict[str, Any]:
    import rigsim

    return {
        "python": platform.python_version(),
        "torch": str(torch.__version__),
        "numpy": str(np.__version__),
        "omnirig": rigsim.__version__,
        "cuda": torch.cuda.is_available(),
        "torch_threads": torch.get_num_threads(),
    }


def _frames_for(
    model_cfg: OmniDSConfig,
    root: str,
    split: str,
    augment: bool | PhotometricAugment,
    seed: int,
    require_gt: bool = True,
    option: str = "--split",
) -> OmniFrames:
    """The frames of split `split` of `root` as the model reads them; a frame without its camera images (a
    failed render, say) is refused here, naming `option`, before a run starts rather than when it is drawn."""
    m = model_cfg.model
    if not isinstance(augment, PhotometricAugment):
        augment = PhotometricAugment(enabled=augment)
    frames = check_frames(OmniMVSDataset.open(root), split, option=option)
    return OmniFrames(
        root,
        frames,
        erp=ErpGrid.parse(m.erp.grid),
        use_rgb=m.input.use_rgb,
        augment=augment,
        seed=seed,
        require_gt=require_gt,
        image_scale=m.input.image_scale,
        with_intensities=m.dino_reads_intensities,
    )


def make_validator(model_cfg: OmniDSConfig, root: str, split: str, iters: int | None, max_frames: int = 0):
    """Validation = predict the split and score it with the benchmark's own function (legacy protocol)."""
    from benchmark.evaluate import score_predictions

    from .predict import model_predictor

    data = _frames_for(model_cfg, root, split, augment=False, seed=0, option="--val-split")
    if max_frames:
        data.frames = data.frames[:max_frames]

    def validate(model: torch.nn.Module) -> dict[str, Any]:
        device = next(model.parameters()).device
        predict = model_predictor(model, device, iters, data.index.num_invdepth)
        preds = {data.frames[i]: predict(data.get(i, 0))[0] for i in range(len(data))}
        # scored on the reference grid; a coarser model output is resampled on the sphere (benchmark policy)
        res = score_predictions(
            data.ds,
            preds,
            frames=sorted(preds),
            protocol="legacy",
            pred_kind="index",
            grid="legacy",
            resize="bilinear",
            pred_grid=model_cfg.model.erp.grid,
            progress=False,
        )
        model.train()
        return dict(res.legacy)

    return validate


def _check_train_input(model_cfg: OmniDSConfig, root: str, source: str) -> None:
    """Refuse, naming the knob, a model.input.image_scale that gives this data's images no whole input size
    (e.g. the tiny preset's 0.125 on 1/8-scale 96x100 images: 12x12.5)."""
    from rigsim.cameras import CameraError

    rig_config = OmniMVSDataset.open(root).config
    try:
        factory.scaled_rig_config(model_cfg, rig_config)
    except CameraError:
        s, data = model_cfg.model.input.image_scale, InputSize.of(rig_config)
        raise OmniDSConfigError(
            f"{source}: model.input.image_scale {s:g} of {root}'s {data} images gives "
            f"{data.height_px * s:g}x{data.width_px * s:g} px per camera, not a whole size; choose the network's "
            f"input with the override model.input.image_scale=F (e.g. model.input.image_scale=1.0 feeds the {data} "
            "images as they are)"
        ) from None


def _check_weights(weights: list[float] | None, data: list[str]) -> list[float]:
    if weights is None:
        return [1.0] * len(data)
    if len(weights) != len(data) or not all(math.isfinite(w) and w > 0 for w in weights):
        raise OmniDSConfigError(
            f"--weights {weights}: expected one positive finite weight per --data folder ({len(data)})"
        )
    return list(weights)


def run_train(
    config: str,
    data: list[str],
    out: str,
    overrides: list[str] = (),
    weights: list[float] | None = None,
    split: str = "train",
    val: str | None = None,
    val_split: str = "test",
    val_frames: int = 0,
    resume: bool = False,
    init: str | None = None,
    dino_weights: str | None = None,
    augment: bool = True,
    progress: bool = True,
    variant: str | None = None,
) -> TrainResult:
    """`omnids train`: supervised training (paper: OmniThings, 30 epochs), or fine-tuning with --init."""
    from .tasks import SupervisedTask

    overrides = list(overrides)
    if dino_weights:
        overrides.append(f"model.dino.weights={dino_weights}")
    weights = _check_weights(weights, data)
    if val_frames < 0:
        raise OmniDSConfigError(f"--val-frames {val_frames}: expected a number of frames >= 0 (0 = all)")
    check_run_folder(out, resume)
    run_cfg = load_run_config(config, overrides, variant)
    model_cfg, train_cfg = run_cfg.model, run_cfg.train
    if run_cfg.recipe.requires_init and not init:
        raise OmniDSConfigError(
            f"{run_cfg.source}: this recipe fine-tunes a trained model: give it with --init "
            "(e.g. the distilled student STUDENT/model.pt, paper 3.6)"
        )
    torch.manual_seed(train_cfg.seed)
    if init:
        # fine-tuning: the checkpoint's model config decides the data (scale, grid, channels), not --config
        model, ckpt = load_checkpoint(init, OmniMVSDataset.open(data[0]).config)
        model_o, _ = split_overrides(overrides)
        if model_o or variant:
            raise OmniDSConfigError(
                f"--init {init}: the model config comes from the checkpoint; model overrides "
                f"{model_o} and --variant are not allowed (only train.* overrides)"
            )
        model_cfg = config_from_dict(ckpt["config"], f"{init}: field 'config'")
    _check_train_input(model_cfg, data[0], f"--init {init}" if init else f"--config {config}")
    photometric = train_cfg.photometric_augment(augment)
    datasets = [_frames_for(model_cfg, d, split, photometric, train_cfg.seed) for d in data]
    rig_config = rig_of(datasets)
    if not init:
        model = factory.build_model(model_cfg, rig_config)
    train_cfg = train_cfg.resolved(sum(len(d) for d in datasets), world_size())
    task = SupervisedTask(model, gamma=model_cfg.loss.gamma, reference_iters=model_cfg.loss.gamma_reference_iters)
    record = {
        "task": "train",
        "config": run_cfg.source,
        "variant": variant,
        "model_config": config_to_dict(model_cfg),
        "train_config": typed.to_plain(train_cfg),
        "data": [{"root": str(Path(d).resolve()), "split": split} for d in data],
        "weights": weights,
        "init": init,
        "provenance": model.provenance,
        "environment": environment(),
        RECORD_KEY: training_input_record(factory.scaled_rig_config(model_cfg, rig_config), rig_config),
    }
    _warn_random_dino(model.provenance)
    validate = make_validator(model_cfg, val, val_split, None, val_frames) if val else None
    return train(
        task,
        datasets,
        weights,
        train_cfg,
        out,
        record,
        resume=resume,
        validate=validate,
        progress=progress,
        files={"config.yaml": resolved_config_yaml(model_cfg, train_cfg)},
    )


def run_distill(
    teacher: str,
    data: list[str],
    out: str,
    overrides: list[str] = (),
    split: str = "train",
    resume: bool = False,
    progress: bool = True,
    config: str = "distill",
) -> TrainResult:
    """`omnids distill`: train the MobileNetV2 student on the frozen teacher's features (paper 3.6:
    AdamW lr 5e-4, wd 1e-5, 1 epoch on OmniThings, lambda_cnn 1, lambda_dino 10; the `distill` preset).
    Only the `train` section of `config` is used: the model is the teacher's, with model overrides."""
    from .tasks import DistillTask

    check_run_folder(out, resume)
    first = OmniMVSDataset.open(data[0])
    teacher_model, ckpt = load_checkpoint(teacher, first.config)
    model_cfg = config_from_dict(ckpt["config"], f"{teacher}: field 'config'")
    model_o, train_o = split_overrides(list(overrides))
    if model_o:
        model_cfg = config_from_dict(apply_overrides(config_to_dict(model_cfg), model_o), f"overrides {model_o}")
    doc, source, _ = _read_run_document(config)
    train_cfg = train_config_from_mapping(_steps_over_epochs(_train_section(doc, source), train_o), source, train_o)
    _check_train_input(model_cfg, data[0], f"--teacher {teacher}")
    datasets = [_frames_for(model_cfg, d, split, False, train_cfg.seed) for d in data]
    rig_config = rig_of(datasets)
    train_cfg = train_cfg.resolved(sum(len(d) for d in datasets), world_size())
    torch.manual_seed(train_cfg.seed)
    student = factory.build_student_encoder(model_cfg, rig_config)
    task = DistillTask(
        teacher_model, student, rig_config, model_cfg.loss.distill_lambda_cnn, model_cfg.loss.distill_lambda_dino
    )
    record = {
        "task": "distill",
        "teacher": str(teacher),
        "config": source,
        "model_config": config_to_dict(model_cfg),
        "train_config": typed.to_plain(train_cfg),
        "data": [str(Path(d).resolve()) for d in data],
        "provenance": teacher_model.provenance,
        "environment": environment(),
        RECORD_KEY: training_input_record(factory.scaled_rig_config(model_cfg, rig_config), rig_config),
    }
    return train(
        task,
        datasets,
        [1.0] * len(data),
        train_cfg,
        out,
        record,
        resume=resume,
        progress=progress,
        files={"config.yaml": resolved_config_yaml(model_cfg, train_cfg)},
    )


def _warn_random_dino(provenance: dict[str, str]) -> None:
    w = provenance.get("dino_weights", "")
    if "random" in w:
        log.warning(
            "THE DINOv3 STREAM IS RANDOMLY INITIALISED (no --dino-weights): results are not those of the "
            "paper's pretrained model. This is recorded in every checkpoint and prediction."
        )


def default_checkpoint() -> Path | None:
    """The CPU-trained model shipped with the package (see docs/results.md), if present."""
    p = Path(__file__).parent / "weights" / "omnids-cpu.pt"
    return p if p.is_file() else None


def check_prediction_out(ds: OmniMVSDataset, out: str | Path) -> None:
    """Refuse to write predictions into a dataset: its root, or a folder of its images, GT or masks (they
    would overwrite ground truth or inputs), or any folder that is itself a dataset (holds a config.yaml)."""
    root = ds.root.resolve()
    target = Path(out).resolve()
    if (target / "config.yaml").is_file():
        raise DatasetError(f"--out {out}: holds a config.yaml (a dataset folder); predictions need their own folder")
    if target == root or root not in target.parents:
        if target == root:
            raise DatasetError(
                f"--out {out}: is the dataset folder {ds.root} itself; predictions need their own folder"
            )
        return
    own = {p.resolve() for p in root.glob("omnidepth_gt*") if p.is_dir()}
    frames = ds.config.frame_list()
    for k in range(ds.num_cameras):
        own.add(ds.mask_path(k).parent.resolve())
        if frames:
            own.add(ds.image_path(k, frames[0]).parent.resolve())
    own.discard(root)
    hit = sorted(str(p) for p in own if p == target or p in target.parents)
    if hit:
        raise DatasetError(
            f"--out {out}: is inside the dataset's own folder {hit[0]} (images, ground truth or "
            "masks); write predictions to a folder of their own"
        )


_SHIPPED_ANNOUNCED: set[str] = set()
"""Shipped checkpoints already announced in this process ('using the shipped ...' once per run, not once per
robustness cell or demo scene)."""


def check_frames(
    ds: OmniMVSDataset, selection: str | Sequence[int] | None, need_images: bool = True, option: str = "--frames"
) -> list[int]:
    """The selected frames, refused (DatasetError, one line naming `option`, listing the frames and splits the
    dataset has) when there are none or, if `need_images` (every method but the blind prior, which never opens
    an image), when any lacks a camera image: checked before anything is written."""
    from rigsim.dataset import _ranges

    frames = list(selection) if isinstance(selection, list | tuple) else ds.frames(selection)
    cams = range(ds.num_cameras)
    missing = [f for f in frames if not all(ds.image_path(k, f).is_file() for k in cams)] if need_images else []
    if not frames or missing:
        known = sorted({f for v in ds.splits().values() for f in v} | set(ds.config.frame_list()))
        have = [f for f in known if ds.image_path(0, f).is_file()]
        shown = ",".join(_ranges(have)[:8]) or "none"
        splits = "; ".join(f"{name} {','.join(_ranges(v)[:4])}" for name, v in ds.splits().items())
        what = "no frames"
        if frames:
            what = f"{len(missing)} of {len(frames)} selected frames have no camera images ({','.join(_ranges(missing)[:5])})"
        raise DatasetError(
            f"{ds.root}: {option} {selection if isinstance(selection, str) else ','.join(_ranges(frames))}: {what}; "
            f"the dataset has images for frames {shown} (splits: {splits})"
        )
    return frames


def run_predict(
    data: str,
    out: str,
    method: str = "omnids",
    checkpoint: str | None = None,
    frames: str | None = None,
    iters: int | None = None,
    device: str = "cpu",
    point_clouds: bool = False,
    image_scale: float | None = None,
    progress: bool = True,
    sweep_overrides: dict | None = None,
    train: Sequence[str] = (),
    train_split: str = "train",
    prior_cache_dir: str | None = None,
    look_away: bool = False,
    onnx: str | None = None,
    png_max_invdepth_per_m: float | None = None,
    input_size: str | InputSize | None = None,
):
    """`omnids predict`: write predictions of `method` ('omnids', 'sweep' or 'prior') for `frames` of `data`,
    or of the ONNX model `onnx` under the suite's contract (omnids.onnx_model).

    'prior' is the blind prior of the `train_split` frames of the `train` datasets (omnids.prior; cached in
    `prior_cache_dir`, default the benchmark's cache folder). `look_away`: every frame is given the camera
    images of the next selected frame (omnids.predict.look_away_pairs), for the look-away test; the record
    says so and lists the pairs.

    `input_size` ('96x100' or an InputSize): pixels per camera fed to the network or the sweep (omnids.input_size);
    default the checkpoint's training input size (network) or the data's own images (sweep). `image_scale` is
    the older relative form, kept as an alias: the input size becomes the data's image size times it. The
    selected frames are checked up front: frames without camera images are refused before anything is written.
    """
    from .predict import look_away_pairs, look_away_predictor, model_predictor, predict_frames, sweep_predictor
    from .sweep import SweepConfig

    ds = OmniMVSDataset.open(data)
    check_prediction_out(ds, out)
    if image_scale is not None and not (math.isfinite(image_scale) and image_scale > 0):
        raise OmniDSConfigError(f"--image-scale {image_scale}: expected a positive factor")
    if image_scale is not None and input_size is not None:
        raise OmniDSConfigError("--image-scale is the older relative form of --input-size; give one of them")
    size = requested_input_size(ds.config, input_size, image_scale)
    if iters is not None and iters < 1:
        raise OmniDSConfigError(f"--iters {iters}: expected an integer >= 1")
    frames_sel = frames if frames is not None else ("test" if "test" in ds.splits() else None)
    check_frames(ds, frames_sel, need_images=method != "prior")  # before anything is written: no empty --out
    if method != "prior" and train:
        raise OmniDSConfigError(f"--train: only the prior (--method prior) has training data, not --method {method}")
    if method == "prior":
        from .prior import predict_prior

        if not train:
            raise OmniDSConfigError(
                "--method prior: give its training datasets with --train DATASET[,DATASET...] (their "
                f"{train_split!r} split is used)"
            )
        if point_clouds:
            raise OmniDSConfigError("--point-cloud: the prior reads no image to colour points with; drop one of them")
        if size is not None:
            raise OmniDSConfigError("--input-size / --image-scale: the prior reads no image; drop the option")
        frame_list = list(frames_sel) if isinstance(frames_sel, list | tuple) else ds.frames(frames_sel)
        extra: dict[str, Any] = {"environment": environment()}
        if look_away:
            # the prior gives the same map for every frame whatever the images: looking away changes nothing
            _check_look_away_frames(data, frames_sel, frame_list)
            extra["look_away"] = {"images_of": {str(f): g for f, g in look_away_pairs(frame_list).items()}}
        return predict_prior(
            data, out, train, frame_list, train_split, prior_cache_dir, progress=progress, record=extra
        )
    if onnx is not None and (checkpoint or size is not None or iters or method != "omnids"):
        raise OmniDSConfigError(
            f"--onnx {onnx}: the file fixes the model, image size and iterations; drop --checkpoint, "
            "--input-size (--image-scale), --iters and --method"
        )
    if onnx is not None:
        from .onnx_model import onnx_prediction

        frames_ds, predictor, record = onnx_prediction(onnx, data, frames_sel, device)
    elif method == "sweep":
        from .input_size import scale_for

        scale = 1.0 if size is None else scale_for(ds.config, size)
        log.info(
            "sweep input: %s px per camera (%s)",
            size or InputSize.of(ds.config),
            "--input-size" if size is not None else "the data's own images",
        )
        # RomniStereo's inner grid (80x320, +-45 deg), resampled to the reference grid when written
        erp = ErpGrid.parse((sweep_overrides or {}).pop("grid", "80x320@45"))
        frames_ds = OmniFrames(data, frames_sel, erp=erp, require_gt=False, image_scale=scale, read_gt=False)
        scfg = SweepConfig.from_mapping(sweep_overrides or {}, source="sweep options")
        predictor = sweep_predictor(frames_ds.rig, erp, frames_ds.index, scfg, device)
        record = {
            "method": "sweep",
            "sweep_config": dataclasses.asdict(scfg),
            "image_scale": scale,
            "input_size_px": [frames_ds.rig.cameras[0].height, frames_ds.rig.cameras[0].width],
        }
    elif method == "omnids":
        ckpt_path = checkpoint or default_checkpoint()
        if ckpt_path is None:
            raise CheckpointError(
                "--checkpoint: none given and no shipped model found (omnids/weights/omnids-cpu.pt); "
                "train one with `omnids train` or use --method sweep"
            )
        if checkpoint is None and str(ckpt_path) not in _SHIPPED_ANNOUNCED:  # said once per run, not per call
            _SHIPPED_ANNOUNCED.add(str(ckpt_path))
            log.warning("using the shipped CPU-trained model %s (see docs/results.md)", ckpt_path)
        chosen = checkpoint_input(ckpt_path, ds.config, size)
        model, ckpt = load_checkpoint(ckpt_path, ds.config, image_scale=chosen.image_scale)
        m = config_from_dict(model.config, f"{ckpt_path}: field 'config'").model
        frames_ds = OmniFrames(
            data,
            frames_sel,
            erp=ErpGrid.parse(m.erp.grid),
            use_rgb=m.input.use_rgb,
            require_gt=False,
            image_scale=m.input.image_scale,
            with_intensities=m.dino_reads_intensities,
            read_gt=False,  # prediction never needs the GT
        )
        predictor = model_predictor(model, device, iters, frames_ds.index.num_invdepth)
        record = {
            "method": "omnids",
            "checkpoint": str(ckpt_path),
            "checkpoint_sha256": sha256_file(ckpt_path),  # which model made these, whatever the path holds later
            "provenance": model.provenance,
            "model_config": model.config,
            "iters": iters or m.update.iters,
            "input_size_px": [chosen.size.height_px, chosen.size.width_px],
            "input_size_from": chosen.reason,
        }
        _warn_random_dino(model.provenance)
    else:
        raise OmniDSConfigError(f"--method {method!r}: expected 'omnids', 'sweep' or 'prior'")
    record["environment"] = environment()
    if look_away:
        _check_look_away_frames(data, frames_sel, frames_ds.frames)
        pairs = look_away_pairs(list(frames_ds.frames))
        predictor = look_away_predictor(predictor, frames_ds, pairs)
        record["look_away"] = {"images_of": {str(f): g for f, g in pairs.items()}}
    png_top = png_max_invdepth_per_m
    if png_top is not None and not (math.isfinite(png_top) and png_top > 0):
        raise OmniDSConfigError(f"--png-max-invdepth {png_top}: expected a positive inverse depth in 1/m")
    return predict_frames(
        predictor,
        frames_ds,
        out,
        record,
        point_clouds=point_clouds,
        progress=progress,
        png_max_invdepth_per_m=png_max_invdepth_per_m,
    )


def _check_look_away_frames(data: str, selection: Any, frames: Sequence[int]) -> None:
    if len(frames) < 2:
        raise OmniDSConfigError(
            f"--look-away: {data} frames {selection!r} are {len(frames)}; the look-away test gives each frame "
            "another frame's images and needs at least 2 frames"
        )


def measure_latency(
    model: torch.nn.Module,
    rig_config: RigConfig,
    model_cfg: OmniDSConfig,
    device: str = "cpu",
    runs: int = 10,
    burn_in: int = 3,
    iters: int | None = None,
    progress: bool = True,
) -> dict[str, float]:
    """Batch-1 forward latency in ms (inference path: only the last iteration upsampled), after `burn_in`
    untimed runs, with device synchronisation around each timed run; a progress bar per run."""
    if runs < 1 or burn_in < 0:
        raise OmniDSConfigError(f"--runs {runs} / --burn-in {burn_in}: expected runs >= 1 and burn-in >= 0")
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
        from tqdm import tqdm

        for i in tqdm(range(burn_in + runs), desc="latency", unit="run", disable=not progress, dynamic_ncols=True):
            sync()
            t0 = time.perf_counter()
            model(images, masks, iters=iters, all_iterations=False)
            sync()
            if i >= burn_in:
                times.append((time.perf_counter() - t0) * 1000)
    return {
        "mean_ms": float(np.mean(times)),
        "median_ms": float(np.median(times)),
        "min_ms": float(np.min(times)),
        "runs": runs,
        "burn_in": burn_in,
        "device": str(dev),
    }


def run_eval(data: str, out: str, protocol: str = "full", look_away: bool = False, **predict_kwargs) -> dict[str, Any]:
    """`omnids eval`: predict, then score with omnibench into out/results.json.

    look_away: also predict with every frame given the next frame's camera images (out/look_away/predictions,
    scored into out/look_away/results.json) and write the look-away ratio MAE(other images) / MAE(true images)
    of `benchmark.lookaway` to out/lookaway.json.
    """
    from benchmark.evaluate import score_predictions

    out_p = Path(out)
    ds = OmniMVSDataset.open(data)
    check_prediction_out(ds, out_p)  # results.json must not land in the dataset either
    progress = predict_kwargs.get("progress", True)
    selection = predict_kwargs.get("frames") or ("test" if "test" in ds.splits() else None)
    # frames without images: one line listing the dataset's frames, nothing written (the prior reads no image)
    check_frames(ds, selection, need_images=predict_kwargs.get("method", "omnids") != "prior")
    ds.check_gt(ds.frames(selection))  # every frame is scored: missing GT is refused before predicting any
    if look_away:  # checked before the first run
        _check_look_away_frames(data, selection, ds.frames(selection))
    summary = run_predict(data, str(out_p / "predictions"), **predict_kwargs)
    res = score_predictions(data, out_p / "predictions", frames=summary.frames, protocol=protocol, progress=progress)
    res.write(out_p / "results.json")
    answer: dict[str, Any] = {"legacy": res.legacy, "results": str(out_p / "results.json")}
    if look_away:
        from benchmark.lookaway import look_away_report

        from .predict import look_away_pairs

        away_dir = out_p / "look_away" / "predictions"
        run_predict(data, str(away_dir), look_away=True, **{**predict_kwargs, "frames": summary.frames})
        away = score_predictions(data, away_dir, frames=summary.frames, protocol=protocol, progress=progress)
        away.write(out_p / "look_away" / "results.json")
        report = look_away_report(res, away, look_away_pairs(summary.frames), predict_kwargs.get("method", "omnids"))
        report.write(out_p / "lookaway.json")
        answer["look_away"] = report.to_dict()
        answer["look_away_line"] = report.format_line()
    return answer
