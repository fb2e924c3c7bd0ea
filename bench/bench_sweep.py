"""Time of the classical sweep baseline (omnids.sweep) per frame, on several ERP grids, on a rendered dataset.

For each grid: the construction, the first frame (which projects and keeps the sampling positions) and the
following frames (steady state), in CPU seconds of this process and wall seconds, with the load average, so
that numbers from a shared machine can be read. Printed as a Markdown table (docs/performance.md).

    rigsim render --scene things --rig omnimvs-urban --scale 0.25 --spp 16 --frames 1-2 --out /tmp/x --seed 3
    .venv/bin/python bench/bench_sweep.py --data /tmp/x --frames 1-2 --grids 40x160@45 80x320@45 160x640@45
"""

from __future__ import annotations

import argparse
import os
import time

from omnids.data import OmniFrames
from omnids.sweep import SphericalSweep, SweepConfig
from rigsim import ErpGrid


def _timed(fn, *args):
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn(*args)
    return out, time.process_time() - cpu, time.perf_counter() - wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="an OmniMVS-layout dataset (e.g. rendered at 1/4 scale)")
    ap.add_argument("--frames", default=None, help="frames to time (at least two: the first includes the set-up)")
    ap.add_argument("--grids", nargs="+", default=["40x160@45", "80x320@45", "160x640@45"], help="ERP grids HxW@PHI")
    ap.add_argument("--image-scale", type=float, default=1.0, help="resample the images by this factor [1]")
    a = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2-core machine: above 2 means other jobs share the CPU)")
    print("| grid | hypotheses | set-up CPU s | first frame CPU s (wall) | next frames CPU s / frame (wall) | load |")
    print("|---|---|---|---|---|---|")
    for spec in a.grids:
        erp = ErpGrid.parse(spec)
        ds = OmniFrames(a.data, a.frames, erp=erp, require_gt=False, image_scale=a.image_scale)
        samples = [ds.get(i, 0) for i in range(len(ds))]
        sweep, setup_cpu, _ = _timed(SphericalSweep, ds.rig, erp, ds.index, SweepConfig())
        times = [_timed(sweep, s.images[:, 0], s.invalid)[1:] for s in samples]
        rest = times[1:] or times
        cpu = sum(t[0] for t in rest) / len(rest)
        wall = sum(t[1] for t in rest) / len(rest)
        print(
            f"| {spec} | {len(sweep.hyp_index)} | {setup_cpu:.2f} | {times[0][0]:.2f} ({times[0][1]:.2f}) | "
            f"{cpu:.2f} ({wall:.2f}) | {os.getloadavg()[0]:.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
