"""One training loop for every task (supervised training, distillation): readable on a screen or two.

Determinism and exact resume: the sample drawn at global position p (step * batch * world + rank *
batch + j) is a pure function of (seed, p) (`StepSampler`), its augmentation a pure function of
(seed, dataset, p) (omnids.data), the DataLoader has its own seeded generator, and a checkpoint stores
the model, optimiser, scheduler, step, loss history and the torch (and CUDA) RNG states, all as tensors
and plain values (read back with `torch.load(weights_only=True)`, omnids.checkpoint). Resuming with
another training config is refused. A resumed run therefore continues exactly as the uninterrupted one
(bit-identical on CPU, dropout included; tests check weights, losses and the CSV log, also after
SIGINT, SIGTERM, kill -9 and a full disk).

Stopping: SIGINT (Ctrl-C) and SIGTERM finish the current step, write `last.pt` (atomically) and raise
`TrainingInterrupted` (the CLI exits 130 / 143); a second signal stops at once, leaving the previous
checkpoint. The run's events (start, "resumed from step N", checkpoints, stop) go to the `omnids.train`
logger and to RUN/train.log.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from omnicore import typed
from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes

from .checkpoint import CheckpointError, check_finite, check_state_dict, read_checkpoint, write_checkpoint
from .config import OmniDSConfigError
from .data import FrameSample, OmniFrames, collate_frames

CHECKPOINT_FORMAT = "omnids-checkpoint/1"
RESUME_MAY_CHANGE = ("time_limit_s", "threads", "frame_cache_mb", "compile", "ema_decay")
"""Training-config fields a resumed run may change: they set how fast it runs, or what it keeps beside the
weights it trains (the weight average), not what it computes."""
TRAIN_LOG_CSV = "train_log.csv"
"""The run's CSV log (RUN/train_log.csv), one row per step."""
TRAINING_STATE_KEYS = ("format", "task", "step", "model", "optimizer", "scheduler", "rng", "train_config", "history")
EMA_SNAPSHOTS = "snapshots/ema"
"""Where the weight average's snapshots go (RUN/snapshots/ema/step_NNNNNN.pt), beside the trained weights'."""
EMA_MODEL = "model_ema.pt"
"""The weight average's model checkpoint (RUN/model_ema.pt), written with RUN/model.pt."""

log = logging.getLogger("omnids.train")


class TrainingDiverged(RuntimeError):
    """The loss or the gradients became NaN/inf; the message names the step and the batch."""


class RunFolderError(UserError, FileExistsError):
    """The run folder cannot be used as asked (holds another run, is a file, or its run differs)."""


class TrainingInterrupted(Exception):
    """SIGINT or SIGTERM stopped the run after `step`, with a checkpoint at `checkpoint`."""

    def __init__(self, signum: int, step: int, checkpoint: Path) -> None:
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
        super().__init__(
            f"stopped by {signal.Signals(signum).name} after step {step}; checkpoint {checkpoint} "
            "(continue with --resume)"
        )

    @property
    def exit_code(self) -> int:
        """The shell convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


def _check(ok: bool, key: str, expected: str, got: Any) -> None:
    if not ok:
        raise OmniDSConfigError(f"config key 'train.{key}': expected {expected}, got {got!r}")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and bookkeeping of one run (defaults: RAFT-Stereo / RomniStereo-like, docs/training.md).

    Typed through omnicore.typed (`train_config_from_mapping`): `steps=1.5` or `amp=1` are refused with
    the key named. The presets are YAML files in omnids/presets/train/.
    """

    steps: int = 1000
    """Optimiser steps of the run (the one-cycle schedule spans steps + 100, RAFT-Stereo)."""
    epochs: float | None = None
    """If set, the run's steps are ceil(epochs * training frames / (batch_size * ranks)) instead of `steps`
    (the resolved value is what run.json, config.yaml and last.pt record)."""
    batch_size: int = 1
    """Samples per step and rank."""
    lr: float = 2e-4
    """Peak learning rate of the one-cycle schedule (AdamW)."""
    weight_decay: float = 1e-5
    pct_start: float = 0.01
    """One-cycle warm-up share (RAFT-Stereo)."""
    grad_clip: float = 1.0
    """Gradient-norm clipping threshold."""
    amp: bool = True
    """bf16 autocast, only on CUDA."""
    iters: int | None = None
    """Refinement iterations while training (None: the model's default)."""
    val_every: int = 0
    """Validate every K steps (0: only at the end)."""
    ckpt_every: int = 100
    log_every: int = 10
    snapshot_every: int = 0
    """Also keep the exported model of every K-th step as RUN/snapshots/step_NNNNNN.pt (0: none), so a
    learning curve can be measured afterwards on any data."""
    seed: int = 0
    num_workers: int = 0
    device: str = "auto"
    """auto | cpu | cuda | cuda:N"""
    time_limit_s: float = 0.0
    """Stop (with a checkpoint) after this wall time; 0 = no limit. Resume continues."""
    frame_cache_mb: float = 1024.0
    """Memory for decoded training frames and their GT (omnids.data, "Frame cache"), shared by the
    datasets of the run, per DataLoader worker; 0 = decode every draw. A frame is decoded once and
    then only augmented and normalised: the samples are the same either way."""
    threads: int = 0
    """torch CPU threads while the run trains (restored after); 0 = leave torch's count as it is (its default:
    one per core). On a machine busy with other work, fewer threads than cores are faster (docs/training.md,
    "Speed"); `omnids train --threads` sets it. A resume may change it (the steps then continue to float
    rounding, not bit for bit: the summation order of the CPU kernels depends on the thread count)."""

    ema_decay: float = 0.0
    """Also keep an exponential moving average of the weights and batch-norm statistics (0 = none): after each
    step avg = decay * avg + (1 - decay) * weights, so it averages over about 1 / (1 - decay) steps. The
    trained weights and their steps are untouched; the average is exported beside them (RUN/model_ema.pt,
    RUN/snapshots/ema/step_NNNNNN.pt) and kept in last.pt. A resume may switch it on or change it: the
    average then starts again from the resumed weights (docs/training.md, "Weight average")."""
    compile: bool = False
    """Run the training steps through `torch.compile` (inductor; needs a C++ compiler on CPU). Measured on the
    2-core CPU machine, after a first step that compiles for minutes (inductor's on-disk cache shortens a later
    start on the same machine): at batch 2 a step of the shipped architecture in 0.78x the eager CPU time, at
    batch 1 (the cpu-v2 recipe) in 0.77-0.78x the eager wall and CPU time in the benchmark, now that compiled
    training keeps the oneDNN 3-D convolutions of eager batch-1 steps (0.88x with the standard convolution it
    took before; docs/perf/model.md, run 12). Inside `omnids train` that recipe was 1.26x slower compiled
    before the change (run 11) and no faster after it (10.2 against 9.8 s per step, run 13).
    Validation, snapshots and checkpoints use the eager module (same weights, same state_dict keys). A
    resume may change it (the steps then continue to float rounding: inductor reorders sums)."""

    augment_corruptions: tuple[str, ...] = ()
    """Per-camera corruptions of the robustness benchmark added to the photometric augmentation
    (benchmark.corruptions names, e.g. exposure_mismatch, jpeg; () = none). A model trained with them is no
    longer unseen by those corruptions in `omnibench robustness` (docs/training.md)."""
    augment_corruption_prob: float = 0.0
    """Chance per camera and sample that one of `augment_corruptions` is applied."""
    augment_corruption_max_severity: int = 1
    """Its severity is drawn uniformly from 1 to this (1-5)."""

    def photometric_augment(self, enabled: bool):
        """The training data's augmentation (omnids.data.PhotometricAugment) with this run's corruptions."""
        from .data import PhotometricAugment

        return PhotometricAugment(
            enabled=enabled,
            corruptions=self.augment_corruptions,
            corruption_prob=self.augment_corruption_prob,
            corruption_max_severity=self.augment_corruption_max_severity,
        )

    def __post_init__(self) -> None:
        from .data import corruption_settings_problem

        bad = corruption_settings_problem(
            self.augment_corruptions, self.augment_corruption_prob, self.augment_corruption_max_severity
        )
        if bad:
            field, expected, got = bad
            _check(False, f"augment_{field}", expected, got)
        for name in ("steps", "batch_size", "ckpt_every", "log_every"):
            _check(getattr(self, name) >= 1, name, "an integer >= 1", getattr(self, name))
        _check(
            self.epochs is None or (math.isfinite(self.epochs) and self.epochs > 0),
            "epochs",
            "null or a positive number",
            self.epochs,
        )
        _check(math.isfinite(self.lr) and self.lr > 0, "lr", "a positive finite number", self.lr)
        _check(
            math.isfinite(self.weight_decay) and self.weight_decay >= 0,
            "weight_decay",
            "a number >= 0",
            self.weight_decay,
        )
        _check(0 < self.pct_start < 1, "pct_start", "a number in (0, 1)", self.pct_start)
        _check(
            math.isfinite(self.grad_clip) and self.grad_clip > 0,
            "grad_clip",
            "a positive finite number",
            self.grad_clip,
        )
        _check(self.iters is None or self.iters >= 1, "iters", "null or an integer >= 1", self.iters)
        for name in ("val_every", "snapshot_every", "num_workers", "seed", "threads"):
            _check(getattr(self, name) >= 0, name, "an integer >= 0", getattr(self, name))
        _check(0 <= self.ema_decay < 1, "ema_decay", "a number in [0, 1) (0: no weight average)", self.ema_decay)
        _check(
            math.isfinite(self.frame_cache_mb) and self.frame_cache_mb >= 0,
            "frame_cache_mb",
            "a number of MiB >= 0",
            self.frame_cache_mb,
        )
        _check(
            math.isfinite(self.time_limit_s) and self.time_limit_s >= 0,
            "time_limit_s",
            "a number of seconds >= 0",
            self.time_limit_s,
        )
        _check(
            self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:") and self.device[5:].isdigit(),
            "device",
            "auto, cpu, cuda or cuda:N",
            self.device,
        )

    def resolved(self, num_samples: int, world: int = 1) -> TrainConfig:
        """The config with `steps` computed from `epochs` for `num_samples` training samples and `world` ranks."""
        if self.epochs is None:
            return self
        return replace(self, steps=max(1, math.ceil(self.epochs * num_samples / (self.batch_size * world))))


def auto_threads() -> int:
    """The torch CPU thread count `--threads auto` picks: the cores not busy with other work when the command
    starts (CPU count minus the 1-minute load average, rounded), at least 1 and at most torch's default.
    On an idle machine that is every core; on a shared one, fewer threads than cores avoid threads waiting
    on each other (measured in docs/perf/model.md: 1 thread 2.9-4.6x faster per step than 2 on a busy
    2-core machine, 2 threads 1.58x faster than 1 on the idle one)."""
    cores = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0]
    except OSError:  # not available on this platform
        busy = 0.0
    return max(1, min(torch.get_num_threads(), cores - round(busy)))


def parse_threads(text: str) -> int:
    """`--threads` value: 'auto' (auto_threads) or an integer >= 1."""
    if text == "auto":
        return auto_threads()
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise OmniDSConfigError(f"--threads {text!r}: expected 'auto' or an integer >= 1")
    return n


def train_config_from_mapping(data: Any, source: str, overrides: Sequence[str] = ()) -> TrainConfig:
    """A TrainConfig from a (partial) mapping and dotted `train.KEY=VALUE` overrides, type-checked by
    omnicore.typed; every error names `source` and the dotted key."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise OmniDSConfigError(f"{source}: config key 'train': expected a mapping, got {data!r}")
    plain = typed.apply_overrides(
        {"train": typed.to_plain(TrainConfig())}, {"train": data}, overrides, OmniDSConfigError
    )
    src = source + (f" with overrides {list(overrides)}" if overrides else "")
    return typed.from_mapping(TrainConfig, plain["train"], source=src, prefix="train", error=OmniDSConfigError)


class Task(Protocol):
    """What the loop trains: its trainable module(s), a loss per batch, and what a checkpoint stores."""

    name: str

    def trainable(self) -> torch.nn.Module: ...

    def loss(
        self, module: torch.nn.Module, batch: dict[str, Any], iters: int | None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """`module` is trainable() as the loop runs it (wrapped in DistributedDataParallel when distributed)."""
        ...

    def export(self, path: Path, **extra: Any) -> None:
        """Write the trained model as an omnids.checkpoint model checkpoint (for predict and --init)."""
        ...


# --------------------------------------------------------------------------------------------------
# Sampling: a pure function of (seed, position)
# --------------------------------------------------------------------------------------------------
class MixedFrames(Dataset):
    """Several OmniFrames datasets addressed by (dataset, index, epoch) keys."""

    def __init__(self, datasets: Sequence[OmniFrames]) -> None:
        self.datasets = list(datasets)

    def __len__(self) -> int:
        return sum(len(d) for d in self.datasets)

    def __getitem__(self, key: tuple[int, int, int]) -> FrameSample:
        d, i, p = key
        return self.datasets[d].get(i, (d, p))


class StepSampler(Sampler):
    """Yields the batches of steps [start_step, steps) for one rank, as lists of (dataset, index, position).

    Global sample position p picks dataset d with probability weights[d] / sum (uniformly within it)
    from `numpy.random.default_rng([seed, p])`. No state: resume and any worker count give the same
    samples; the augmentation of a sample is keyed by (seed, d, p).
    """

    def __init__(
        self,
        sizes: Sequence[int],
        weights: Sequence[float],
        batch_size: int,
        steps: int,
        seed: int,
        start_step: int = 0,
        rank: int = 0,
        world: int = 1,
    ) -> None:
        if len(sizes) != len(weights) or any(w <= 0 for w in weights) or any(n < 1 for n in sizes):
            raise ValueError(f"StepSampler: bad sizes {list(sizes)} / weights {list(weights)}")
        self.sizes, self.batch, self.steps, self.seed = list(sizes), batch_size, steps, seed
        self.start, self.rank, self.world = start_step, rank, world
        w = np.asarray(weights, np.float64)
        self.probs = w / w.sum()
        self.total = int(sum(sizes))

    def key(self, p: int) -> tuple[int, int, int]:
        rng = np.random.default_rng([self.seed, p])
        d = int(rng.choice(len(self.sizes), p=self.probs)) if len(self.sizes) > 1 else 0
        return d, int(rng.integers(self.sizes[d])), p

    def __iter__(self):
        for step in range(self.start, self.steps):
            base = (step * self.world + self.rank) * self.batch
            yield [self.key(base + j) for j in range(self.batch)]

    def __len__(self) -> int:
        return max(0, self.steps - self.start)


# --------------------------------------------------------------------------------------------------
# The training state (RUN/last.pt): tensors and plain values only, through omnids.checkpoint
# --------------------------------------------------------------------------------------------------
def read_training_state(path: str | Path) -> dict[str, Any]:
    """The training state of a run, read safely (weights_only) and checked: format, fields, types, finiteness."""
    ckpt = read_checkpoint(path, TRAINING_STATE_KEYS)
    if ckpt["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: field 'format': expected {CHECKPOINT_FORMAT!r}, got {ckpt['format']!r}")
    if isinstance(ckpt["step"], bool) or not isinstance(ckpt["step"], int) or ckpt["step"] < 0:
        raise CheckpointError(f"{path}: field 'step': expected an integer >= 0, got {ckpt['step']!r}")
    for key in ("optimizer", "scheduler", "rng", "train_config"):
        if not isinstance(ckpt[key], dict):
            raise CheckpointError(f"{path}: field '{key}': expected a mapping, got {type(ckpt[key]).__name__}")
    rng = ckpt["rng"].get("torch")
    if not isinstance(rng, torch.Tensor) or rng.dtype != torch.uint8:
        raise CheckpointError(f"{path}: field 'rng.torch': expected a uint8 tensor (torch.get_rng_state())")
    hist = ckpt["history"]
    if not isinstance(hist, list) or not all(isinstance(r, dict) and "step" in r and "loss" in r for r in hist):
        raise CheckpointError(f"{path}: field 'history': expected a list of rows with 'step' and 'loss'")
    check_finite(path, "optimizer", ckpt["optimizer"].get("state", {}))
    return ckpt


def _plain_record(record: dict[str, Any]) -> dict[str, Any]:
    """The run record as JSON values (paths and other objects as strings), fit for weights_only loading."""
    return json.loads(json.dumps(record, default=str))


def check_run_folder(out: str | Path, resume: bool) -> None:
    """Refuse a run folder that is a file, or that already holds checkpoints when not resuming."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"{out}: --out is a file, expected a run folder")
    if not resume and out.is_dir() and any(out.glob("*.pt")):
        raise RunFolderError(
            f"{out}: --out already holds checkpoints; pass --resume to continue or choose another --out"
        )


class _StopOnSignal:
    """SIGINT / SIGTERM set a flag the loop checks after each step; a second signal acts at once."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:  # the second one: the default action now, the last checkpoint stays
            signal.signal(signum, self.previous.get(signum, signal.SIG_DFL))
            os.kill(os.getpid(), signum)
            return
        self.signum = signum
        log.warning(
            "%s received: stopping after this step with a checkpoint (send it again to stop at once)",
            signal.Signals(signum).name,
        )

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self.previous.items():
            signal.signal(s, h)


def _ignore_sigint(worker_id: int) -> None:
    """DataLoader workers leave Ctrl-C to the main process, which stops with a checkpoint."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# --------------------------------------------------------------------------------------------------
# Distributed helpers (torchrun sets RANK / WORLD_SIZE / LOCAL_RANK)
# --------------------------------------------------------------------------------------------------
@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: torch.device) -> DistInfo:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        import datetime

        if device.type == "cuda":
            torch.cuda.set_device(device)
        # a long timeout: rank 0 validates while the others wait at the next collective
        dist.init_process_group(
            backend="nccl" if device.type == "cuda" else "gloo", timeout=datetime.timedelta(hours=2)
        )
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """'auto' -> cuda:LOCAL_RANK if CUDA is usable, else cpu; a bare 'cuda' also gets the local rank."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    if name == "cuda":
        return torch.device(f"cuda:{local_rank}")
    return torch.device(name)


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


# --------------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    step: int
    last_loss: float
    history: list[dict[str, float]] = field(default_factory=list)
    validation: list[dict[str, Any]] = field(default_factory=list)


def train(
    task: Task,
    datasets: Sequence[OmniFrames],
    weights: Sequence[float],
    cfg: TrainConfig,
    out_dir: str | Path,
    run_record: dict[str, Any],
    resume: bool = False,
    validate: Callable[[torch.nn.Module], dict[str, Any]] | None = None,
    progress: bool = True,
    stop_at_step: int | None = None,
    files: dict[str, bytes] | None = None,
) -> TrainResult:
    """Train `task` for cfg.steps steps (or cfg.epochs), writing checkpoints, CSV and TensorBoard logs and
    RUN/train.log to `out_dir`.

    `run_record` (resolved configs, data, provenance) is stored in every checkpoint and in run.json, with
    the resolved training config under "train_config". With `resume`, training continues from
    out_dir/last.pt (or starts if there is none). The run stops early, with a checkpoint, at
    `stop_at_step`, after cfg.time_limit_s seconds or on SIGINT/SIGTERM (then `TrainingInterrupted` is
    raised); the schedule still spans cfg.steps, so a resumed run continues it exactly. `files` (name ->
    bytes, e.g. the resolved config.yaml) are written into `out_dir` with run.json, after the resume check.
    """
    out = Path(out_dir)
    check_run_folder(out, resume)
    device = resolve_device(cfg.device, int(os.environ.get("LOCAL_RANK", "0")))
    dinfo = init_distributed(device)
    cfg = cfg.resolved(sum(len(d) for d in datasets), dinfo.world)
    threads = cfg.threads or torch.get_num_threads()
    run_record = _plain_record({**run_record, "train_config": typed.to_plain(cfg), "torch_threads": threads})
    handler = None
    if dinfo.main:
        out.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(out / "train.log", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
    level = log.level
    log.setLevel(logging.INFO)
    threads_before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with _StopOnSignal() as stop:
            return _train(
                task,
                datasets,
                weights,
                cfg,
                out,
                run_record,
                resume,
                validate,
                progress,
                stop_at_step,
                device,
                dinfo,
                stop,
                files or {},
            )
    finally:
        torch.set_num_threads(threads_before)
        log.setLevel(level)
        if handler is not None:
            log.removeHandler(handler)
            handler.close()


def _train(
    task: Task,
    datasets: Sequence[OmniFrames],
    weights: Sequence[float],
    cfg: TrainConfig,
    out: Path,
    run_record: dict[str, Any],
    resume: bool,
    validate: Callable[[torch.nn.Module], dict[str, Any]] | None,
    progress: bool,
    stop_at_step: int | None,
    device: torch.device,
    dinfo: DistInfo,
    stop: _StopOnSignal,
    files: dict[str, bytes],
) -> TrainResult:
    """The training loop: restore (with `resume`), then per batch one step, its log row, validation, the stop
    reason and the snapshot/checkpoint writes (`_due` decides which), each in its own function below."""
    module = task.trainable().to(device)
    params, optimizer, scheduler = _optimiser(module, cfg)
    last = out / "last.pt"
    start, history, state = _start(task, cfg, out, module, optimizer, scheduler, resume, device, dinfo)
    run_record = _with_training_data(run_record, datasets, weights, state, start)
    ema = None
    if cfg.ema_decay:
        ema = (
            WeightAverage.restored(state, module, cfg.ema_decay, start, last)
            if state
            else WeightAverage(module, cfg.ema_decay, start)
        )
    if start >= cfg.steps:
        return TrainResult(start, history[-1]["loss"] if history else math.nan, history)
    train_module = _parallel(module, device, dinfo)
    if cfg.compile:
        log.info("torch.compile: the first step compiles the model (minutes on a CPU)")
        train_module = torch.compile(train_module)
    loader = _loader(datasets, weights, cfg, start, dinfo)
    writer = _open_run(out, run_record, files, start) if dinfo.main else None
    train_log = _TrainLog(out / TRAIN_LOG_CSV, history, start, writer)
    validation: list[dict[str, Any]] = []
    bar = _progress_bar(task, cfg, start, progress and dinfo.main)
    step, t0, loss_value = start, time.perf_counter(), math.nan
    train_module.train()
    try:
        for batch in loader:
            loss_value, grad_norm, logs = _step(
                task, train_module, params, optimizer, scheduler, _to_device(batch, device), cfg, step, device, dinfo
            )
            step += 1
            if ema is not None:
                ema.update(module)
            due = _due(cfg, step, validate is not None)
            train_log.add(_log_row(step, loss_value, scheduler, grad_norm, time.perf_counter() - t0, logs), due.log)
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}")
            if due.validate:
                validation += _validate_on_main(module, validate, step, writer, out / "val_log.csv", dinfo)
            out_of_time, signum = _stop_reason(cfg, t0, stop, dinfo, device)
            early = out_of_time or bool(signum) or (stop_at_step is not None and step >= stop_at_step)
            # The snapshot before the checkpoint: a snapshot that fails (a full disk) leaves last.pt at an
            # earlier step, so a resumed run redoes this step and writes it (same weights, same bytes).
            if due.snapshot and dinfo.main:
                task.export(out / "snapshots" / f"step_{step:06d}.pt", step=step, record=run_record)
                if ema is not None:
                    ema.exported(
                        task, module, out / EMA_SNAPSHOTS / f"step_{step:06d}.pt", step=step, record=run_record
                    )
            if (due.checkpoint or early) and dinfo.main:
                train_log.flush(step)  # the CSV matches the checkpoint
                _write_state(last, task, module, optimizer, scheduler, cfg, run_record, history, step, ema)
            if early:
                _stop_early(step, out_of_time, signum, last)  # raises TrainingInterrupted after a signal
                break
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    if dinfo.world > 1:
        dist.barrier()
    if step >= cfg.steps:
        log.info("finished at step %d, last loss %.6g", step, loss_value)
    return TrainResult(step, loss_value, history, validation)


def _optimiser(
    module: torch.nn.Module, cfg: TrainConfig
) -> tuple[list[torch.nn.Parameter], torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """The trainable parameters, AdamW on them and the one-cycle schedule over cfg.steps + 100 (RAFT-Stereo)."""
    params = [p for p in module.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, eps=1e-8)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer,
        cfg.lr,
        total_steps=cfg.steps + 100,
        pct_start=cfg.pct_start,
        cycle_momentum=False,
        anneal_strategy="linear",
    )
    return params, optimizer, scheduler


def _start(
    task: Task,
    cfg: TrainConfig,
    out: Path,
    module: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    resume: bool,
    device: torch.device,
    dinfo: DistInfo,
) -> tuple[int, list[dict[str, float]], dict[str, Any] | None]:
    """(step, log rows, training state read) the run starts from: with `resume` and out/last.pt, the
    checkpoint's (`_restore`, the CSV log cut back to its rows); otherwise (0, [], None), the start logged."""
    last = out / "last.pt"
    if resume and last.is_file():
        start, history, state = _restore(last, cfg, module, optimizer, scheduler)
        if dinfo.main:  # drop log rows written after the checkpoint by the interrupted run
            atomic_write_bytes(out / TRAIN_LOG_CSV, _csv_bytes(history))
        return start, history, state
    if resume:
        log.info("no checkpoint in %s: starting at step 0", out)
    log.info(
        "%s: %d steps of batch %d on %s, %d torch threads (%s)",
        task.name,
        cfg.steps,
        cfg.batch_size,
        device,
        torch.get_num_threads(),
        out,
    )
    return 0, [], None


def _with_training_data(
    run_record: dict[str, Any],
    datasets: Sequence[OmniFrames],
    weights: Sequence[float],
    state: dict[str, Any] | None,
    step: int,
) -> dict[str, Any]:
    """`run_record` with `training_data` (every dataset's folder and frame numbers, and the sampling weights)
    and `data_changes`, the stored run's list carried on. A resume whose training data differ from the stored
    run's (frames added, a dataset or a weight changed) is allowed, since the weights and schedule still fit, but
    it is no longer the uninterrupted run's sample stream: it is logged as a warning and appended to
    `data_changes` as {step, before, after}, so run.json and every checkpoint say from which step which data
    were used. A stored run written before `training_data` was recorded has nothing to compare."""
    now = {
        "datasets": [{"root": str(Path(d.ds.root).resolve()), "frames": [int(f) for f in d.frames]} for d in datasets],
        "weights": [float(w) for w in weights],
    }
    stored = state.get("record") if state else None
    stored = stored if isinstance(stored, dict) else {}
    changes = list(stored.get("data_changes") or [])
    before = stored.get("training_data")
    if before is not None and before != now:
        log.warning(
            "resumed at step %d with other training data than the stored run (%s): from here the samples differ "
            "from an uninterrupted run's; recorded in run.json 'data_changes'",
            step,
            _data_difference(before, now),
        )
        changes.append({"step": step, "before": before, "after": now})
    return {**run_record, "training_data": now, "data_changes": changes}


def _data_difference(before: dict[str, Any], after: dict[str, Any]) -> str:
    """One line: which datasets' frames or which weights differ between two `training_data` records."""

    def frames(rec: dict[str, Any]) -> dict[str, list[int]]:
        return {d.get("root"): d.get("frames") or [] for d in rec.get("datasets") or []}

    b, a = frames(before), frames(after)
    parts = [
        f"{Path(r).name}: {len(b.get(r, []))} -> {len(a.get(r, []))} frames" for r in {**b, **a} if b.get(r) != a.get(r)
    ]
    if before.get("weights") != after.get("weights"):
        parts.append(f"weights {before.get('weights')} -> {after.get('weights')}")
    return "; ".join(parts) or "the dataset order"


def _parallel(module: torch.nn.Module, device: torch.device, dinfo: DistInfo) -> torch.nn.Module:
    """The module the steps run: `module` itself, or wrapped in DistributedDataParallel on several ranks."""
    if dinfo.world <= 1:
        return module
    return torch.nn.parallel.DistributedDataParallel(
        module, device_ids=[device.index] if device.type == "cuda" else None
    )


def _open_run(out: Path, run_record: dict[str, Any], files: dict[str, bytes], start: int) -> Any:
    """Write run.json and `files` into `out` (main rank) and return the TensorBoard writer of out/tb, its
    events after `start` dropped (a resumed run writes them again)."""
    atomic_write_bytes(out / "run.json", json.dumps(run_record, indent=2).encode())
    for name, data in files.items():
        atomic_write_bytes(out / name, data)
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(out / "tb"), purge_step=start)


def _progress_bar(task: Task, cfg: TrainConfig, start: int, show: bool) -> tqdm:
    return tqdm(total=cfg.steps, initial=start, desc=f"{task.name}", unit="step", disable=not show, dynamic_ncols=True)


@dataclass(frozen=True)
class _Due:
    """What happens after a step besides its log row in memory (`_due`)."""

    log: bool
    """The new rows go to the CSV log and this row's numbers to TensorBoard."""
    validate: bool
    snapshot: bool
    """The exported model is kept as RUN/snapshots/step_NNNNNN.pt."""
    checkpoint: bool
    """last.pt and model.pt are written (also when the run stops early, decided after validation)."""


def _due(cfg: TrainConfig, step: int, validating: bool) -> _Due:
    """What the schedule of `cfg` asks for after `step` (1-based); the last step logs, validates and checkpoints."""
    final = step == cfg.steps
    return _Due(
        log=step % cfg.log_every == 0 or final,
        validate=validating and (bool(cfg.val_every and step % cfg.val_every == 0) or final),
        snapshot=bool(cfg.snapshot_every and step % cfg.snapshot_every == 0),
        checkpoint=step % cfg.ckpt_every == 0 or final,
    )


def _log_row(
    step: int,
    loss: float,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    grad_norm: float,
    seconds: float,
    logs: dict[str, float],
) -> dict[str, float]:
    """The log row of `step` (the CSV's columns in this order): loss, learning rate now, gradient norm before
    clipping, seconds since the run (or its resume) started, then the task's own numbers."""
    return {
        "step": step,
        "loss": loss,
        "lr": scheduler.get_last_lr()[0],
        "grad_norm": grad_norm,
        "seconds": seconds,
        **logs,
    }


class _TrainLog:
    """The run's log rows: all in `history` (stored in every checkpoint), on the main rank also in the CSV
    log, appended at log steps and before each checkpoint so that the CSV holds what last.pt holds."""

    def __init__(self, path: Path, history: list[dict[str, float]], logged_step: int, writer: Any) -> None:
        self.path, self.history, self.logged_step, self.writer = path, history, logged_step, writer

    def add(self, row: dict[str, float], write: bool) -> None:
        """Keep `row`; with `write` (a log step) and a TensorBoard writer (the main rank), also write it out."""
        self.history.append(row)
        if write and self.writer is not None:
            self.flush(row["step"])
            for k, v in row.items():
                if k != "step" and isinstance(v, float):
                    self.writer.add_scalar(f"train/{k}", v, row["step"])

    def flush(self, step: int) -> None:
        """Append the rows the CSV does not hold yet, up to `step`."""
        _append_csv(self.path, [r for r in self.history if r["step"] > self.logged_step])
        self.logged_step = step


class WeightAverage:
    """Exponential moving average of a module's floating-point state (parameters and batch-norm statistics;
    integer entries such as batch-norm step counts follow the module): `update` after each optimiser step,
    `exported` to write the module with the average in place of its weights.

    Written here rather than with torch.optim.swa_utils.AveragedModel or timm's ModelEma, which deep-copy the
    whole module: that would copy the model's geometry buffers, which are not weights (the sweep's sampling
    grid and the context's ray directions, 22 MB on the cpu-v2 model), and with their buffers averaged, average
    them on every step. This keeps only the floating-point entries of `state_dict`, in their own dtypes.
    """

    def __init__(self, module: torch.nn.Module, decay: float, start_step: int) -> None:
        self.decay, self.start_step = decay, start_step
        self.average = {k: v.detach().clone() for k, v in module.state_dict().items() if v.is_floating_point()}

    @torch.no_grad()
    def update(self, module: torch.nn.Module) -> None:
        """avg = decay * avg + (1 - decay) * the module's current values."""
        state = module.state_dict()
        for k, avg in self.average.items():
            avg.lerp_(state[k].detach(), 1.0 - self.decay)

    def state_dict(self, module: torch.nn.Module) -> dict[str, torch.Tensor]:
        """The module's state_dict with the averaged entries in place of its own (what an exported model holds)."""
        return {k: self.average.get(k, v) for k, v in module.state_dict().items()}

    def exported(self, task: Task, module: torch.nn.Module, path: Path, **extra: Any) -> None:
        """task.export of `module` with the average loaded, then the module's own values put back exactly."""
        own = {k: v.detach().clone() for k, v in module.state_dict().items()}
        module.load_state_dict(self.state_dict(module))
        try:
            task.export(path, ema_decay=self.decay, ema_start_step=self.start_step, **extra)
        finally:
            module.load_state_dict(own)

    def to_checkpoint(self) -> dict[str, Any]:
        """The fields of last.pt that hold the average (`ema`: the tensors, hashed like the weights)."""
        return {"ema": dict(self.average), "ema_info": {"decay": self.decay, "start_step": self.start_step}}

    @classmethod
    def restored(
        cls, ckpt: dict[str, Any], module: torch.nn.Module, decay: float, step: int, last: Path
    ) -> WeightAverage:
        """The average stored in the training state `ckpt` (read from `last`) if it has the same decay;
        otherwise (none stored, or another decay) a new one starting from the resumed weights at `step`."""
        info, stored = ckpt.get("ema_info"), ckpt.get("ema")
        fresh = cls(module, decay, step)
        if not (isinstance(info, dict) and isinstance(stored, dict) and info.get("decay") == decay):
            log.info("weight average (decay %g) starts at step %d from the resumed weights", decay, step)
            return fresh
        check_state_dict(last, "ema", stored, fresh.average)  # names, shapes, finite and plausible values
        for k, v in stored.items():
            if v.dtype != fresh.average[k].dtype:
                raise CheckpointError(
                    f"{last}: field 'ema.{k}': expected a {fresh.average[k].dtype} tensor, got {v.dtype}"
                )
        start = info.get("start_step")
        if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start <= step:
            raise CheckpointError(
                f"{last}: field 'ema_info.start_step': expected an integer in 0..{step}, got {start!r}"
            )
        fresh.average = {k: stored[k].clone() for k in fresh.average}
        fresh.start_step = start
        return fresh


def resume_changes(stored_train_config: dict[str, Any], cfg: TrainConfig) -> list[str]:
    """The training-config fields in which `cfg` differs from a checkpoint's stored `train_config`, leaving out
    RESUME_MAY_CHANGE; a field added since the checkpoint was written counts with its default. Non-empty:
    an exact resume is refused."""
    stored = {**typed.to_plain(TrainConfig()), **stored_train_config}
    now = typed.to_plain(cfg)
    return sorted(k for k in now if k not in RESUME_MAY_CHANGE and stored.get(k) != now[k])


def _restore(
    last: Path,
    cfg: TrainConfig,
    module: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
) -> tuple[int, list[dict[str, float]], dict[str, Any]]:
    """Load the training state `last` into module, optimizer, scheduler and the RNG after checking that it
    belongs to this run (same settings, a step within cfg.steps, matching weights). Returns (step, history,
    the state read)."""
    ckpt = read_training_state(last)
    changed = resume_changes(ckpt["train_config"], cfg)
    if changed:
        raise RunFolderError(
            f"{last}: cannot resume with a different training config ({', '.join(changed)} "
            "changed); an exact resume needs the same settings (only "
            f"{' and '.join('train.' + k for k in RESUME_MAY_CHANGE)} may change)"
        )
    if ckpt["step"] > cfg.steps:  # checked against the run being resumed, not only the file's own record
        raise CheckpointError(
            f"{last}: field 'step': {ckpt['step']} is beyond the {cfg.steps} steps of the run being resumed "
            "(train.steps); not a checkpoint of this run"
        )
    check_state_dict(last, "model", ckpt["model"], module.state_dict())
    module.load_state_dict(ckpt["model"])
    try:
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{last}: field 'optimizer'/'scheduler': does not fit this run ({exc})") from None
    torch.set_rng_state(ckpt["rng"]["torch"])
    if torch.cuda.is_available() and ckpt["rng"].get("cuda") is not None:
        torch.cuda.set_rng_state_all(ckpt["rng"]["cuda"])
    log.info("resumed from step %d (%s)", int(ckpt["step"]), last)
    return int(ckpt["step"]), list(ckpt["history"]), ckpt


def _loader(
    datasets: Sequence[OmniFrames], weights: Sequence[float], cfg: TrainConfig, start: int, dinfo: DistInfo
) -> DataLoader:
    """The batches of steps start+1 .. cfg.steps (StepSampler), frames decoded once (omnids.data, "Frame cache")."""
    for d in datasets:
        d.cache_mb = cfg.frame_cache_mb / len(datasets)
    sampler = StepSampler(
        [len(d) for d in datasets], weights, cfg.batch_size, cfg.steps, cfg.seed, start, dinfo.rank, dinfo.world
    )
    # An explicit generator: iterating a DataLoader otherwise draws its base seed from the global torch
    # RNG, which would shift the RNG stream of a resumed run against the uninterrupted one.
    return DataLoader(
        MixedFrames(datasets),
        batch_sampler=sampler,
        num_workers=cfg.num_workers,
        collate_fn=collate_frames,
        persistent_workers=False,
        worker_init_fn=_ignore_sigint if cfg.num_workers else None,
        generator=torch.Generator().manual_seed(cfg.seed),
    )


def _step(
    task: Task,
    train_module: torch.nn.Module,
    params: list[torch.nn.Parameter],
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    batch: dict[str, Any],
    cfg: TrainConfig,
    step: int,
    device: torch.device,
    dinfo: DistInfo,
) -> tuple[float, float, dict[str, float]]:
    """One optimisation step (the step after `step`): loss, backward, gradient clipping, optimizer and
    schedule. Returns (loss, gradient norm before clipping, the task's logs); the loss is the mean over ranks.
    A non-finite loss or gradient norm raises TrainingDiverged naming the batch."""
    use_amp = cfg.amp and device.type == "cuda"  # bf16 autocast only on CUDA
    with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=use_amp):
        loss, logs = task.loss(train_module, batch, cfg.iters)
    if not torch.isfinite(loss):
        raise TrainingDiverged(
            f"step {step}: loss is {loss.item()} on batch frames {batch['frame']} of datasets {batch['dataset']}"
        )
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
    if not torch.isfinite(grad_norm):
        raise TrainingDiverged(f"step {step}: gradient norm is {grad_norm.item()} on batch frames {batch['frame']}")
    optimizer.step()
    scheduler.step()
    loss_value = float(loss.detach())
    if dinfo.world > 1:  # report the mean loss over ranks
        t = torch.tensor([loss_value], device=device)
        dist.all_reduce(t)
        loss_value = float(t) / dinfo.world
    return loss_value, float(grad_norm), logs


def _validate(
    module: torch.nn.Module,
    validate: Callable[[torch.nn.Module], dict[str, Any]],
    step: int,
    writer: Any,
    val_csv: Path,
) -> dict[str, Any]:
    """Run `validate` on the model in eval mode without gradients, log its numbers (TensorBoard, val_csv)
    and return them with the step."""
    module.eval()
    with torch.no_grad():
        metrics = validate(module)
    module.train()
    for k, v in metrics.items():
        if isinstance(v, int | float):
            writer.add_scalar(f"val/{k}", v, step)
    _append_csv(val_csv, [{"step": step, **{k: v for k, v in metrics.items() if isinstance(v, int | float)}}])
    return {"step": step, **metrics}


def _validate_on_main(
    module: torch.nn.Module,
    validate: Callable[[torch.nn.Module], dict[str, Any]],
    step: int,
    writer: Any,
    val_csv: Path,
    dinfo: DistInfo,
) -> list[dict[str, Any]]:
    """`_validate` on the main rank (its numbers in a list of one), the other ranks waiting for it ([])."""
    validation = [_validate(module, validate, step, writer, val_csv)] if dinfo.main else []
    if dinfo.world > 1:
        dist.barrier()
    return validation


def _stop_reason(
    cfg: TrainConfig, t0: float, stop: _StopOnSignal, dinfo: DistInfo, device: torch.device
) -> tuple[bool, int]:
    """(out of time: cfg.time_limit_s passed since t0, the signal number that asked to stop or 0), the same
    on every rank (so all ranks stop after the same step)."""
    out_of_time = cfg.time_limit_s > 0 and time.perf_counter() - t0 > cfg.time_limit_s
    signum = stop.signum or 0
    if dinfo.world > 1:
        flags = torch.tensor([float(out_of_time), float(signum)], device=device)
        dist.all_reduce(flags, op=dist.ReduceOp.MAX)
        out_of_time, signum = bool(flags[0].item()), int(flags[1].item())
    return out_of_time, signum


def _stop_early(step: int, out_of_time: bool, signum: int, last: Path) -> None:
    """Log why the run stops after `step`; after a signal, raise TrainingInterrupted (the checkpoint is `last`)."""
    if signum:
        log.warning("stopped by %s after step %d", signal.Signals(signum).name, step)
        raise TrainingInterrupted(signum, step, last)
    log.info("stopped early after step %d (%s)", step, "time limit" if out_of_time else "stop_at_step")


def _write_state(
    last: Path,
    task: Task,
    module: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    cfg: TrainConfig,
    run_record: dict[str, Any],
    history: list[dict[str, float]],
    step: int,
    ema: WeightAverage | None = None,
) -> None:
    """The training state after `step` (RUN/last.pt, what _restore reads) and the exported model (RUN/model.pt;
    with a weight average also RUN/model_ema.pt)."""
    write_checkpoint(
        last,
        {
            "format": CHECKPOINT_FORMAT,
            "task": task.name,
            "step": step,
            "model": module.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "rng": {
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            },
            "train_config": typed.to_plain(cfg),
            "record": run_record,
            "history": history,
            **(ema.to_checkpoint() if ema is not None else {}),
        },
    )
    task.export(last.parent / "model.pt", step=step, record=run_record)
    if ema is not None:
        ema.exported(task, module, last.parent / EMA_MODEL, step=step, record=run_record)
    log.info("checkpoint at step %d: %s", step, last)


def _csv_bytes(rows: list[dict[str, Any]]) -> bytes:
    """The CSV log of `rows` (header from the first row), as written by _append_csv."""
    buf = io.StringIO(newline="")
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()), extrasaction="ignore", lineterminator="\r\n")
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue().encode()


def _append_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    new = not path.is_file()
    fields = list(rows[0].keys())
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerows(rows)
