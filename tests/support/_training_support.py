"""Shared helpers of the training tests (test_engine, test_training, test_faults_training,
test_malformed_omnids): a toy dataset, a toy network, and a command line that trains it in a child
process (the fault tests signal and kill that process).

Imported by the test files as a module (pytest puts tests/support/ on sys.path); the child process runs this
file as a script:

    python tests/_training_support.py DATA OUT STEPS [--resume] [--sleep S]

It exits 0 when done, 128 + signal number after SIGINT/SIGTERM (with a checkpoint), like `omnids train`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn


def make_toy_dataset(root: Path, frames: tuple[int, ...] = (1, 2, 3), seed: int = 0):
    """A 1/8-scale urban-rig dataset (four 96x100 cameras, random images and GT): all frames but the
    last in split `train`, the last in `test`. Returns its RigConfig."""
    from small_dataset import write_small_dataset

    from rigsim import load_rig

    cfg = load_rig("omnimvs-urban").scaled(0.125)
    rng = np.random.default_rng(seed)
    h, w = cfg.cameras[0].camera.image_size
    return write_small_dataset(
        root, cfg, frames, masks=True, splits={"train": list(frames[:-1]), "test": [frames[-1]]},
        dataset={"img_fmt": "cam%d/%05d.png"},
        image=lambda f, k: rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        gt_invdepth_per_m=lambda f: rng.uniform(0.01, 0.6, (320, 640)).astype(np.float32),
    )  # fmt: skip


class ToyDepthNet(nn.Module):  # not an OmniDS: SupervisedTask.export writes nothing for it
    """images (B, N, C, H, W) -> [inverse index (B, h, w)] * iters: pooled features -> a per-pixel map."""

    def __init__(self, erp_hw=(160, 640), n_cam=4):
        super().__init__()
        self.conv = nn.Conv2d(n_cam, 8, 3, padding=1)
        self.drop = nn.Dropout(0.5)  # a random op: exact resume must restore the RNG stream too
        self.head = nn.Conv2d(8, 1, 1)
        self.erp_hw = erp_hw

    def forward(self, images, invalid, iters=None):
        x = images[:, :, 0]  # (B, N, H, W)
        x = self.drop(torch.relu(self.conv(x)))
        x = nn.functional.interpolate(self.head(x), size=self.erp_hw, mode="bilinear", align_corners=False)
        out = 96 + 50 * torch.tanh(x[:, 0])
        return [out] * (iters or 2)


def toy_config(steps: int, **kw):
    from omnids.engine import TrainConfig

    return TrainConfig(
        **{
            "steps": steps,
            "batch_size": 2,
            "lr": 1e-3,
            "ckpt_every": 3,
            "log_every": 1,
            "seed": 0,
            "device": "cpu",
            **kw,
        }
    )


def toy_task(sleep_s: float = 0.0):
    """A SupervisedTask on ToyDepthNet (torch seed 0); `sleep_s` per step keeps a child process busy
    long enough to be signalled mid-run (it changes no number)."""
    from omnids.tasks import SupervisedTask

    class Slow(SupervisedTask):
        def loss(self, module, batch, iters):
            if sleep_s:
                time.sleep(sleep_s)
            return super().loss(module, batch, iters)

    torch.manual_seed(0)
    return Slow(ToyDepthNet())


def main(argv: list[str]) -> int:
    from omnids.data import OmniFrames
    from omnids.engine import TrainingInterrupted, train

    data, out, steps = argv[0], argv[1], int(argv[2])
    resume = "--resume" in argv
    sleep_s = float(argv[argv.index("--sleep") + 1]) if "--sleep" in argv else 0.0
    torch.set_num_threads(1)
    try:
        train(
            toy_task(sleep_s),
            [OmniFrames(data, "train")],
            [1.0],
            toy_config(steps),
            out,
            {"test": True},
            resume=resume,
            progress=False,
        )
    except TrainingInterrupted as exc:
        print(exc, file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
