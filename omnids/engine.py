"""One training loop for every task (supervised training, distillation): readable on a screen or two.

Determinism and exact resume: the sample drawn at global position p (step * batch * world + rank *
batch + j) is a pure function of (seed, p) (`StepSampler`), its augmentation a pure function of
(seed, dataset, p) (omnids.data), the DataLoader has its own seeded generator, and a checkpoint stores
the model, optimiser, scheduler, step, loss history and the torch (and CUDA) RNG states. Resuming with
another training config is refused. A resumed run therefore continues exactly as the uninterrupted one
(bit-identical on CPU, dropout included; a test checks weights, losses and the CSV log).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from rigsim.config import atomic_write_bytes

from .data import FrameSample, OmniFrames, collate_frames

CHECKPOINT_FORMAT = "omnids-checkpoint/1"


class TrainingDiverged(RuntimeError):
    """The loss or the gradients became NaN/inf; the message names the step and the batch."""


@dataclass
class TrainConfig:
    """Optimisation and bookkeeping of one run (defaults: RAFT-Stereo / RomniStereo-like, see docs/training.md)."""

    steps: int = 1000
    batch_size: int = 1
    lr: float = 2e-4
    weight_decay: float = 1e-5
    pct_start: float = 0.01  # one-cycle warm-up share (RAFT-Stereo)
    grad_clip: float = 1.0
    amp: bool = True  # bf16 autocast, only on CUDA
    iters: int | None = None  # refinement iterations while training (None: the model's default)
    val_every: int = 0  # validate every K steps (0: only at the end)
    ckpt_every: int = 100
    log_every: int = 10
    seed: int = 0
    num_workers: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    time_limit_s: float = 0.0  # stop (with a checkpoint) after this wall time; 0 = no limit. Resume continues.

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "ckpt_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"train.lr must be > 0, got {self.lr}")


class Task(Protocol):
    """What the loop trains: its trainable module(s), a loss per batch, and what a checkpoint stores."""

    name: str

    def trainable(self) -> torch.nn.Module: ...

    def loss(self, module: torch.nn.Module, batch: dict[str, Any], iters: int | None
             ) -> tuple[torch.Tensor, dict[str, float]]:
        """`module` is trainable() as the loop runs it (wrapped in DistributedDataParallel when distributed)."""
        ...

    def export(self, path: Path, **extra: Any) -> None:
        """Write the trained model as an omnids.factory checkpoint (for predict and --init)."""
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

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], batch_size: int, steps: int, seed: int,
                 start_step: int = 0, rank: int = 0, world: int = 1) -> None:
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
# Checkpoints
# --------------------------------------------------------------------------------------------------
def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """torch.save to memory, then an atomic write: a crash never leaves a truncated checkpoint."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise ValueError(f"{path}: not a readable checkpoint ({exc})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an omnids checkpoint (field 'format' must be {CHECKPOINT_FORMAT!r})")
    return ckpt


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
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo",
                                timeout=datetime.timedelta(hours=2))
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
) -> TrainResult:
    """Train `task` for cfg.steps steps, writing checkpoints, CSV and TensorBoard logs to `out_dir`.

    `run_record` (resolved configs, data, provenance) is stored in every checkpoint and in run.json.
    With `resume`, training continues from out_dir/last.pt (or starts if there is none). The run stops
    early, with a checkpoint, at `stop_at_step` or after cfg.time_limit_s seconds (the schedule still
    spans cfg.steps, so a resumed run continues it exactly).
    """
    out = Path(out_dir)
    device = resolve_device(cfg.device, int(os.environ.get("LOCAL_RANK", "0")))
    dinfo = init_distributed(device)
    module = task.trainable().to(device)
    params = [p for p in module.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, eps=1e-8)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, cfg.lr, total_steps=cfg.steps + 100,
                                                    pct_start=cfg.pct_start, cycle_momentum=False,
                                                    anneal_strategy="linear")
    start = 0
    history: list[dict[str, float]] = []
    last = out / "last.pt"
    if resume and last.is_file():
        ckpt = load_checkpoint(last)
        stored = {k: v for k, v in ckpt.get("train_config", {}).items() if k != "time_limit_s"}
        now = {k: v for k, v in asdict(cfg).items() if k != "time_limit_s"}
        changed = sorted(k for k in now if stored.get(k) != now[k])
        if changed:
            raise ValueError(f"{last}: cannot resume with a different training config ({', '.join(changed)} "
                             "changed); an exact resume needs the same settings (only train.time_limit_s may change)")
        module.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        if torch.cuda.is_available() and ckpt["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state_all(ckpt["rng"]["cuda"])
        start = int(ckpt["step"])
        history = list(ckpt.get("history", []))
        if dinfo.main:  # drop log rows written after the checkpoint by the interrupted run
            (out / "train_log.csv").unlink(missing_ok=True)
            _append_csv(out / "train_log.csv", history)
        if start >= cfg.steps:
            return TrainResult(start, history[-1]["loss"] if history else math.nan, history)
    elif out.exists() and any(out.glob("*.pt")) and not resume:
        raise FileExistsError(f"{out}: already holds checkpoints; pass --resume to continue or choose another --out")
    train_module = module
    if dinfo.world > 1:
        train_module = torch.nn.parallel.DistributedDataParallel(
            module, device_ids=[device.index] if device.type == "cuda" else None)

    sampler = StepSampler([len(d) for d in datasets], weights, cfg.batch_size, cfg.steps, cfg.seed, start,
                          dinfo.rank, dinfo.world)
    # An explicit generator: iterating a DataLoader otherwise draws its base seed from the global torch
    # RNG, which would shift the RNG stream of a resumed run against the uninterrupted one.
    loader = DataLoader(MixedFrames(datasets), batch_sampler=sampler, num_workers=cfg.num_workers,
                        collate_fn=collate_frames, persistent_workers=False,
                        generator=torch.Generator().manual_seed(cfg.seed))
    writer = None
    if dinfo.main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / "run.json", json.dumps(run_record, indent=2, default=str).encode())
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"), purge_step=start)
    csv_path = out / "train_log.csv"
    use_amp = cfg.amp and device.type == "cuda"
    validation: list[dict[str, Any]] = []

    def checkpoint(step: int, name: str = "last.pt") -> None:
        if not dinfo.main:
            return
        save_checkpoint(out / name, {
            "format": CHECKPOINT_FORMAT, "task": task.name, "step": step, "model": module.state_dict(),
            "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
            "rng": {"torch": torch.get_rng_state(),
                    "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None},
            "train_config": asdict(cfg), "record": run_record,
            "history": history,
        })
        task.export(out / "model.pt", step=step, record=run_record)

    bar = tqdm(total=cfg.steps, initial=start, desc=f"{task.name}", unit="step", disable=not (progress and dinfo.main),
               dynamic_ncols=True)
    step = start
    logged_step = start
    t0 = time.perf_counter()
    loss_value = math.nan
    train_module.train()
    for batch in loader:
        batch = _to_device(batch, device)
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=use_amp):
            loss, logs = task.loss(train_module, batch, cfg.iters)
        if not torch.isfinite(loss):
            raise TrainingDiverged(f"step {step}: loss is {loss.item()} on batch frames {batch['frame']} of "
                                   f"datasets {batch['dataset']}")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        if not torch.isfinite(grad_norm):
            raise TrainingDiverged(f"step {step}: gradient norm is {grad_norm.item()} on batch frames {batch['frame']}")
        optimizer.step()
        scheduler.step()
        step += 1
        loss_value = float(loss.detach())
        if dinfo.world > 1:  # report the mean loss over ranks
            t = torch.tensor([loss_value], device=device)
            dist.all_reduce(t)
            loss_value = float(t) / dinfo.world
        row = {"step": step, "loss": loss_value, "lr": scheduler.get_last_lr()[0], "grad_norm": float(grad_norm),
               "seconds": time.perf_counter() - t0, **logs}
        history.append(row)
        bar.update(1)
        bar.set_postfix(loss=f"{loss_value:.4f}")
        if dinfo.main and (step % cfg.log_every == 0 or step == cfg.steps):
            _append_csv(csv_path, [r for r in history if r["step"] > logged_step])
            logged_step = step
            for k, v in row.items():
                if k != "step" and isinstance(v, float):
                    writer.add_scalar(f"train/{k}", v, step)
        do_val = validate is not None and ((cfg.val_every and step % cfg.val_every == 0) or step == cfg.steps)
        if do_val and dinfo.main:  # the other ranks wait at the barrier below
            module.eval()
            with torch.no_grad():
                metrics = validate(module)
            module.train()
            validation.append({"step": step, **metrics})
            for k, v in metrics.items():
                if isinstance(v, int | float):
                    writer.add_scalar(f"val/{k}", v, step)
            _append_csv(out / "val_log.csv", [{"step": step, **{k: v for k, v in metrics.items()
                                                                 if isinstance(v, int | float)}}])
        if do_val and dinfo.world > 1:
            dist.barrier()
        out_of_time = cfg.time_limit_s > 0 and time.perf_counter() - t0 > cfg.time_limit_s
        if dinfo.world > 1 and cfg.time_limit_s > 0:  # every rank must stop at the same step
            flag = torch.tensor([float(out_of_time)], device=device)
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            out_of_time = bool(flag.item())
        early = out_of_time or (stop_at_step is not None and step >= stop_at_step)
        if step % cfg.ckpt_every == 0 or step == cfg.steps or early:
            checkpoint(step)
        if early:
            break
    bar.close()
    if writer is not None:
        writer.close()
    if dinfo.world > 1:
        dist.barrier()
    return TrainResult(step, loss_value, history, validation)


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
