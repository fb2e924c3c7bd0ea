"""Ray scale-out benchmark (results in docs/perf/render.md, section "Scale-out on Ray"; nothing is asserted).

On one machine with a Ray instance of `--cpus` CPUs (default: all cores), renders the same `--frames`
frames with three executors, interleaved in each round (local, ray-1, ray-W, local, ray-1, ...) so that
load from other processes hits them alike:

* `local`   `render_dataset(jobs=1)`: one process, Dr.Jit on every core (what `rigsim render` does)
* `ray-1`   one Ray task at a time (`cpus_per_task` = all CPUs, as many Dr.Jit threads)
* `ray-W`   W = `--cpus` tasks at a time, 1 CPU and 1 Dr.Jit thread each

Each case renders into a fresh folder; round 0 is a warm-up (worker start-up, kernel compilation) and is
reported apart. Reported per case: frames/s (frames / wall time of `render_dataset`, including its
setup: lock, config, verification of the folder) and, for the two serial cases (local, ray-1), the
time per frame spent outside the frame function (`_run_frame`: render, encode, write):
(wall - sum of the frames' own seconds) / frames. Its difference between ray-1 and local is the
scheduling overhead Ray adds per frame. Also measured: Ray start-up, the round trip of an empty Ray
task, and the driver's re-verification of one frame (SHA-256 of its files). Every Ray folder is checked
to hold the same bytes as the local one.

    .venv/bin/python bench/bench_ray.py --scene analytic --scale 0.0625 --spp 2 --erp 40x80@90 --frames 8
    .venv/bin/python bench/bench_ray.py --scene things --scale 0.25 --spp 4 --frames 6 --json runs/bench_ray.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="analytic", help="scene generator (default: analytic)")
    ap.add_argument("--scale", type=float, default=0.0625, help="rig scale (default: 0.0625, 48x50 px)")
    ap.add_argument("--spp", type=int, default=2)
    ap.add_argument("--erp", default="40x80@90", help="ground-truth ERP grid (default: 40x80@90)")
    ap.add_argument("--frames", type=int, default=8, help="frames per case and round (default: 8)")
    ap.add_argument("--rounds", type=int, default=3, help="measured rounds after the warm-up (default: 3)")
    ap.add_argument("--cpus", type=int, default=None, help="CPUs of the Ray instance (default: all cores)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)

    import ray

    import rigsim.render.generate as gen
    from rigsim import extras
    from rigsim.erp import ErpGrid
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, available_cores, render_dataset
    from rigsim.render.groundtruth import GroundTruthSettings
    from rigsim.render.ray_executor import RayExecutor, RayOptions

    cpus = args.cpus or available_cores()
    settings = RenderSettings(
        spp=args.spp, max_depth=3 if args.scene == "analytic" else 8, gt=GroundTruthSettings(ErpGrid.parse(args.erp))
    )
    scene = SceneSource(args.scene, {"shape": "spheres", "texture_res": 32} if args.scene == "analytic" else {})
    frames = tuple(range(1, args.frames + 1))
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    ray.init(num_cpus=cpus, include_dashboard=False, logging_level=logging.WARNING)
    t_ray_init = time.perf_counter() - t0

    @ray.remote(num_cpus=1)
    def noop(x):
        return x

    ray.get([noop.remote(i) for i in range(cpus)])  # start the workers
    trips = []
    for i in range(50):
        t = time.perf_counter()
        ray.get(noop.remote(i))
        trips.append(time.perf_counter() - t)

    frame_s: list[float] = []

    class Timed(RayExecutor):  # the frames' own seconds, as the workers measured them
        def run(self, job, cfg, fingerprint, variant, pending, handle, note):
            def keep(outcome):
                frame_s.append(outcome.seconds)
                return handle(outcome)

            return super().run(job, cfg, fingerprint, variant, pending, keep, note)

    real_run_frame = gen._run_frame

    def timed_run_frame(frame):  # the local path looks `_run_frame` up in its module at each call
        outcome = real_run_frame(frame)
        frame_s.append(outcome.seconds)
        return outcome

    gen._run_frame = timed_run_frame
    cases = {
        "local": None,
        "ray-1": RayOptions(cpus_per_task=float(cpus)),
        f"ray-{cpus}": RayOptions(cpus_per_task=1.0),
    }
    walls: dict[str, list[float]] = {k: [] for k in cases}
    outside: dict[str, list[float]] = {k: [] for k in cases}
    warm: dict[str, float] = {}
    identical = True
    verify_s: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.rounds + 1):
            digests = {}
            for name, opts in cases.items():
                out = Path(tmp) / f"r{rnd}" / name / "ds"
                job = DatasetJob(
                    out=out,
                    rig_source="omnimvs-urban",
                    scene=scene,
                    frames=frames,
                    seed=0,
                    scale=args.scale,
                    settings=settings,
                    progress=False,
                )
                frame_s.clear()
                t = time.perf_counter()
                summary = render_dataset(job, log=lambda m: None, executor=None if opts is None else Timed(opts))
                wall = time.perf_counter() - t
                if rnd:
                    outside[name].append((wall - sum(frame_s)) / len(frames))
                if not summary.ok:
                    raise SystemExit(f"{name}: {[f.message for f in summary.failed]}")
                (walls[name].append(wall) if rnd else warm.__setitem__(name, wall))
                digests[name] = _hashes(out)
                print(
                    f"round {rnd}{' (warm-up)' if rnd == 0 else ''} {name}: {wall:.2f} s, "
                    f"{len(frames) / wall:.2f} frames/s",
                    flush=True,
                )
            identical &= all(d == digests["local"] for d in digests.values())
            for f in frames[:3]:
                t = time.perf_counter()
                extras.verify_frame(Path(tmp) / f"r{rnd}" / "local" / "ds", f)
                verify_s.append(time.perf_counter() - t)
    ray.shutdown()

    med = {k: statistics.median(v) for k, v in walls.items()}
    n = len(frames)
    res = {
        "machine": {"cpus": os.cpu_count(), "ray_cpus": cpus, "load_avg_start": load0, "load_avg_end": os.getloadavg()},
        "config": vars(args) | {"json": str(args.json) if args.json else None},
        "ray_init_s": t_ray_init,
        "empty_task_round_trip_ms_median": 1e3 * statistics.median(trips),
        "verify_frame_ms_median": 1e3 * statistics.median(verify_s),
        "warm_up_wall_s": warm,
        "wall_s": walls,
        "wall_s_median": med,
        "frames_per_s": {k: n / v for k, v in med.items()},
        "outside_frame_s_per_frame_median": {k: statistics.median(outside[k]) for k in ("local", "ray-1")},
        "ray_overhead_per_frame_s": statistics.median(outside["ray-1"]) - statistics.median(outside["local"]),
        "speedup_ray_w_over_ray_1": med["ray-1"] / med[f"ray-{cpus}"],
        "bytes_identical_to_local": identical,
    }
    print(json.dumps({k: v for k, v in res.items() if k not in ("wall_s", "config")}, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
