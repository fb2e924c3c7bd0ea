"""Equivariance of a trained OmniDS model to turning the rig about its vertical axis by k inner ERP columns.

The same images are fed to the model built for the rig and for the rig turned by k * 360 / W_inner degrees
(same weights); an equivariant model predicts the first panorama rolled by k * W_out / W_inner output
columns. Prints, per k, the mean and the 99th percentile of |turned - rolled| in inverse-index units
(0..191) and the share of pixels more than 1 index unit off, and writes them as JSON to --out.

    .venv/bin/python bench/rotation_equivariance.py --data DATASET --frame 1 --ks 1-8 --out rot.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from omnicore.cli import run_main
from omnicore.files import atomic_write_bytes
from omnids.checkpoint import load_checkpoint
from omnids.data import OmniFrames
from omnids.predict import model_predictor
from omnids.run import default_checkpoint
from rigsim import ErpGrid, OmniMVSDataset, Pose, Rig, RigConfig

SEAM_COLS = 32


def yaw_rotated(rig_config: RigConfig, theta_rad: float) -> RigConfig:
    """The same rig turned by `theta_rad` about the vertical axis (rig frame Y down)."""
    r = Rotation.from_rotvec([0.0, theta_rad, 0.0]).as_matrix()
    rig = rig_config.rig
    poses = tuple(Pose.from_matrix(r @ p.rotation, r @ p.centre_m) for p in rig.poses)
    return RigConfig.from_rig(Rig(rig.cameras, poses), min_depth_m=rig_config.min_depth_m, img_fmt=rig_config.img_fmt)


def measure(data: str, frame: int, ks: list[int], checkpoint: str | None) -> dict:
    ckpt_path = checkpoint or default_checkpoint()
    rc = OmniMVSDataset.open(data).config
    model, _ = load_checkpoint(ckpt_path, rc)
    m = model.config["model"]
    frames = OmniFrames(
        data,
        [frame],
        erp=ErpGrid.parse(m["erp"]["grid"]),
        use_rgb=m["input"]["use_rgb"],
        require_gt=False,
        image_scale=m["input"]["image_scale"],
        read_gt=False,
    )
    sample = frames[0]
    base, _ = model_predictor(model)(sample)
    w_inner, w_out = model.inner_erp.width, model.output_erp.width
    out = {
        "checkpoint": str(ckpt_path),
        "data": data,
        "frame": frame,
        "inner_width": w_inner,
        "output_width": w_out,
        "context": m.get("context", {}).get("type"),
        "seam": m["erp"].get("seam", "zeros (version 1)"),
        "seam_cols": SEAM_COLS,
        "k": {},
    }
    for k in ks:
        turned, _ = load_checkpoint(ckpt_path, yaw_rotated(rc, k * 2 * math.pi / w_inner))
        pred, _ = model_predictor(turned)(sample)
        shift = k * w_out // w_inner
        diff = np.abs(pred - np.roll(base, shift, axis=-1))
        cols = np.arange(w_out)
        # the output columns within SEAM_COLS of the 0/360 deg seam of either prediction (zero padding there)
        near = np.minimum.reduce([np.abs((cols - c + w_out // 2) % w_out - w_out // 2) for c in (0, shift)])
        away = diff[:, near > SEAM_COLS]
        out["k"][k] = {
            "output_columns": shift,
            "mean_abs_index": float(diff.mean()),
            "p99_abs_index": float(np.percentile(diff, 99)),
            "share_over_1": float((diff > 1).mean()),
            "mean_abs_index_away_from_seams": float(away.mean()),
            "share_over_1_away_from_seams": float((away > 1).mean()),
        }
        print(
            f"k={k} ({shift} output columns): mean {diff.mean():.3f}, p99 {np.percentile(diff, 99):.3f}, "
            f">1: {100 * (diff > 1).mean():.1f} %; "
            f"more than {SEAM_COLS} columns from both seams: mean {away.mean():.3f}, >1: {100 * (away > 1).mean():.1f} %",
            flush=True,
        )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="OmniMVS-layout dataset folder")
    p.add_argument("--frame", type=int, default=1, help="frame number (default: 1)")
    p.add_argument("--ks", default="1-8", help="turns in inner ERP columns, a range A-B (default: 1-8)")
    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped omnids/weights/omnids-cpu.pt)")
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    a, b = (int(v) for v in args.ks.split("-"))
    torch.set_num_threads(1)
    res = measure(args.data, args.frame, list(range(a, b + 1)), args.checkpoint)
    atomic_write_bytes(Path(args.out), (json.dumps(res, indent=1) + "\n").encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main("rotation_equivariance", main))
