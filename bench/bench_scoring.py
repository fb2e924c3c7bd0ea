"""Scoring throughput of omnibench (targets: >= 50 frames/s legacy, >= 10 frames/s with all regions, 160x640).

Builds a synthetic OmniMVS dataset of analytic box-wall scenes (benchmark.synthetic) on the reference
evaluation grid, writes noisy predictions as two-page TIFFs (the folder format), and times
`score_predictions` end to end (reading GT and predictions included) for each configuration. Results
are printed as a Markdown table (docs/perf/benchmark.md) and optionally written as JSON.

    .venv/bin/python bench/bench_scoring.py --frames 100 --workers 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmark import ScoreConfig, score_predictions
from benchmark.regions import RegionConfig
from benchmark.synthetic import small_rig_config, write_box_wall_dataset
from omnicore.files import atomic_write_bytes
from rigsim.dataset import OmniMVSDataset, write_invdepth_tiff
from rigsim.erp import ERP_PRESETS


def build(root: Path, frames: int, extras: bool, seed: int) -> tuple[Path, Path]:
    rng = np.random.default_rng(seed)
    ds_root = write_box_wall_dataset(
        root / ("extras" if extras else "plain"),
        small_rig_config(32),
        ERP_PRESETS["legacy"],
        frames=frames,
        rng=rng,
        extras=extras,
        images=False,
    )
    ds = OmniMVSDataset.open(ds_root)
    pred = root / ("pred_extras" if extras else "pred_plain")
    for f in range(1, frames + 1):
        gt = ds.read_gt_invdepth(f)
        noisy = np.where(gt > 0, gt * (1 + 0.03 * rng.standard_normal(gt.shape)), 0).astype(np.float32)
        write_invdepth_tiff(pred / f"{f:05d}.tiff", noisy)
    return ds_root, pred


def timed(ds: Path, pred: Path, cfg: ScoreConfig, repeats: int) -> tuple[float, int]:
    best = float("inf")
    n = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = score_predictions(ds, pred, config=cfg)
        best = min(best, time.perf_counter() - t0)
        n = len(res.frames["scored"])
    return best, n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="best of N (warm file cache)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the numbers here")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="omnibench-bench-") as tmp:
        tmp = Path(tmp)
        plain, pred_plain = build(tmp, a.frames, extras=False, seed=a.seed)
        extras, pred_extras = build(tmp, a.frames, extras=True, seed=a.seed + 1)
        base = ScoreConfig(progress=False, workers=a.workers, cache_dir=str(tmp / "cache"))
        cases = [
            ("legacy protocol, 1 worker", plain, pred_plain, dict(protocol="legacy", workers=1), a.repeats),
            ("legacy protocol", plain, pred_plain, dict(protocol="legacy"), a.repeats),
            ("full, no regions", plain, pred_plain, dict(regions=RegionConfig(sets="none")), a.repeats),
            ("full, all regions, rigsim extras, no cache", extras, pred_extras, dict(cache=False), a.repeats),
            ("full, all regions, rigsim extras, first run (fills cache)", extras, pred_extras, {}, 1),
            ("full, all regions, rigsim extras, warm cache", extras, pred_extras, {}, a.repeats),
            ("full, all regions, derived (ray casting), no cache", plain, pred_plain, dict(cache=False), 1),
            ("full, all regions, derived, first run (fills cache)", plain, pred_plain, {}, 1),
            ("full, all regions, derived, warm cache", plain, pred_plain, {}, a.repeats),
            (
                "full, basic regions (no ray casting), no cache",
                plain,
                pred_plain,
                dict(cache=False, regions=RegionConfig(sets="basic")),
                a.repeats,
            ),
        ]
        for name, ds, pred, over, rep in cases:
            cfg = dataclasses.replace(base, **over)
            secs, n = timed(ds, pred, cfg, rep)
            rows.append({"case": name, "frames": n, "seconds": round(secs, 3), "frames_per_s": round(n / secs, 1)})
            print(f"{name:55s} {n:4d} frames {secs:7.2f} s {n / secs:7.1f} frames/s", flush=True)
    env = {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "workers": a.workers,
        "grid": "160x640 +-45 deg",
        "frames": a.frames,
    }
    print("\n| case | frames/s | seconds |\n|---|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['frames_per_s']} | {r['seconds']} |")
    print(f"\n{env}")
    if a.json:
        atomic_write_bytes(a.json, (json.dumps({"env": env, "rows": rows}, indent=1) + "\n").encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
