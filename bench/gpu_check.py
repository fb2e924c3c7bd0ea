"""The GPU check (issue 18): every GPU code path of the suite, run once on one GPU, in under 8 minutes.

    .venv/bin/python bench/gpu_check.py --out runs/gpu_check            # on a machine with a CUDA GPU
    .venv/bin/python bench/gpu_check.py --smoke --out /tmp/gpu_smoke    # tiny sizes on CPU (the test suite)

What it does, in order (each section records its numbers, a verdict and, when it cannot run, why):

1. render: frames 1..F of `things` and `urban` at full resolution with `cuda_ad_rgb` and again with
   `llvm_ad_rgb`, on this machine, through `rigsim render --variant` (one child process per variant);
   seconds per frame of each (the CLI's own number, kernel compilation included); the GT of the two
   variants compared: ERP inverse depth (max absolute and relative difference over pixels finite in both;
   pass: relative <= 1e-5, float32 ray-cast rounding), the visibility bitmask and the instance ids (share
   of differing pixels; pass: <= 1e-4, silhouette pixels where rounding picks the other surface); image
   statistics: per camera and channel, the mean difference in units of its Monte Carlo standard error
   (pass: |z| <= 5).
2. forward: the `paper` preset, full and distilled (MobileNetV2 student), fp32 and bf16 autocast, batch 1,
   burn-in, synchronised (`omnids.run.measure_latency`), against the paper's 148 ms / 102 ms on an RTX 4070
   SUPER; the sweep baseline's seconds per frame (`omnids.run.run_predict`, method sweep) on the frames.
3. train: 200 steps of the `small` preset and 50 of `paper` on the rendered `things` frames with bf16
   autocast (`train.amp`), checkpointing; the loss must fall (mean of the last fifth below the first
   fifth); then the same run stopped at half way and resumed must give the same losses, step by step.
4. gpu_check.json and gpu_check.md in --out.

`--smoke` runs every section on CPU at tiny sizes (1/8 scale renders, the `tiny` preset in place of
`small` and `paper`, a few steps) so that the script cannot rot; the CUDA render is then replaced by a
second LLVM render (the comparison code runs, against itself) and recorded as skipped, with the reason.
Exit status: 0 when every check that ran passed, 1 otherwise, 2 for bad options.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER_MS = {"full": 148.0, "distilled": 102.0}  # paper, Table / section 4.4, RTX 4070 SUPER, batch 1
SCENES = ("things", "urban")
GT_REL_TOL = 1e-5
ID_SHARE_TOL = 1e-4
IMAGE_Z_TOL = 5.0


# --------------------------------------------------------------------------------------------------
def _section(results: dict[str, Any], name: str, fn, *args) -> None:
    """Run one section; a crash is recorded (with its traceback) and the other sections go on."""
    t0 = time.perf_counter()
    try:
        results[name] = fn(*args)
    except Exception as exc:  # the check reports every failure it meets, it does not stop at the first
        results[name] = {
            "passed": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=8),
        }
    results[name]["seconds"] = time.perf_counter() - t0
    print(
        f"[{name}] {'ok' if results[name].get('passed') else 'FAILED'} in {results[name]['seconds']:.1f} s", flush=True
    )


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


# --------------------------------------------------------------------------------------------------
# 1. render
# --------------------------------------------------------------------------------------------------
_RATE = re.compile(r"([0-9.]+) s/frame")


def render_variant(scene: str, variant: str, out: Path, frames: int, scale: float, spp: int, seed: int) -> dict:
    """`rigsim render --variant VARIANT` in a child process (a process holds one Mitsuba variant)."""
    cmd = [
        sys.executable,
        "-m",
        "omnirig.cli.rigsim",
        "render",
        "--scene",
        scene,
        "--rig",
        "omnimvs-urban",
        "--frames",
        f"1-{frames}",
        "--out",
        str(out),
        "--seed",
        str(seed),
        "--scale",
        str(scale),
        "--spp",
        str(spp),
        "--variant",
        variant,
        "--no-fisheye-gt",
        "--no-progress",
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-800:]}")
    m = _RATE.search(proc.stdout)
    return {
        "variant": variant,
        "seconds_per_frame": float(m.group(1)) if m else None,
        "wall_s": wall,
        "stdout": proc.stdout.strip(),
    }


def compare_gt(a: Path, b: Path, frames: int) -> dict[str, Any]:
    """GT of two renders of the same frames: inverse depth, visibility, instance ids, image statistics."""
    from rigsim import OmniMVSDataset
    from rigsim.extras import read_extra

    da, db = OmniMVSDataset.open(a), OmniMVSDataset.open(b)
    width = da.recorded_gt_grid().width  # the GT grid recorded by rigsim render
    worst = {
        "invdepth_max_abs": 0.0,
        "invdepth_max_rel": 0.0,
        "invdepth_finite_mismatch": 0,
        "visibility_diff_share": 0.0,
        "instance_diff_share": 0.0,
        "image_max_abs_z": 0.0,
    }
    for f in range(1, frames + 1):
        ia, ib = da.read_gt_invdepth(f, width), db.read_gt_invdepth(f, width)
        both = np.isfinite(ia) & np.isfinite(ib)
        worst["invdepth_finite_mismatch"] += int((np.isfinite(ia) != np.isfinite(ib)).sum())
        diff = np.abs(ia[both].astype(np.float64) - ib[both])
        rel = diff / np.maximum(np.abs(ia[both].astype(np.float64)), 1e-30)
        worst["invdepth_max_abs"] = max(worst["invdepth_max_abs"], float(diff.max(initial=0.0)))
        worst["invdepth_max_rel"] = max(worst["invdepth_max_rel"], float(rel.max(initial=0.0)))
        for kind, key in (("visibility_erp", "visibility_diff_share"), ("instance_erp", "instance_diff_share")):
            xa, xb = read_extra(a, kind, f), read_extra(b, kind, f)
            worst[key] = max(worst[key], float((xa != xb).mean()))
        for k in range(da.num_cameras):
            pa = da.read_image(k, f).astype(np.float64)
            pb = db.read_image(k, f).astype(np.float64)
            d = (pa - pb).reshape(-1, pa.shape[-1] if pa.ndim == 3 else 1)
            se = d.std(axis=0) / math.sqrt(len(d))
            z = np.where(se > 0, np.abs(d.mean(axis=0)) / np.maximum(se, 1e-30), 0.0)
            worst["image_max_abs_z"] = max(worst["image_max_abs_z"], float(z.max()))
    worst["passed"] = bool(
        worst["invdepth_max_rel"] <= GT_REL_TOL
        and worst["invdepth_finite_mismatch"] == 0
        and worst["visibility_diff_share"] <= ID_SHARE_TOL
        and worst["instance_diff_share"] <= ID_SHARE_TOL
        and worst["image_max_abs_z"] <= IMAGE_Z_TOL
    )
    return worst


def section_render(opts, out: Path) -> dict[str, Any]:
    cuda = opts.device.startswith("cuda")
    res: dict[str, Any] = {"scale": opts.scale, "spp": opts.spp, "frames": opts.frames, "scenes": {}}
    if not cuda:
        res["skipped"] = (
            f"cuda_ad_rgb: no CUDA device in this run (device {opts.device}); the comparison code ran "
            f"on {SCENES[0]} against a second llvm_ad_rgb render instead"
        )
    ok = True
    for scene in SCENES:
        entry = res["scenes"][scene] = {
            "llvm_ad_rgb": render_variant(
                scene, "llvm_ad_rgb", out / "data" / f"{scene}_llvm", opts.frames, opts.scale, opts.spp, opts.seed
            )
        }
        if cuda:
            other, folder = "cuda_ad_rgb", f"{scene}_cuda"
        elif scene == SCENES[0]:
            other, folder = "llvm_ad_rgb (second)", f"{scene}_llvm2"
        else:
            continue
        entry[other] = render_variant(
            scene, other.split()[0], out / "data" / folder, opts.frames, opts.scale, opts.spp, opts.seed
        )
        entry["comparison"] = compare_gt(out / "data" / f"{scene}_llvm", out / "data" / folder, opts.frames)
        ok &= entry["comparison"]["passed"]
    res["passed"] = bool(ok)
    return res


# --------------------------------------------------------------------------------------------------
# 2. forward timing and the sweep
# --------------------------------------------------------------------------------------------------
def section_forward(opts, out: Path) -> dict[str, Any]:
    import torch

    from omnids.config import load_config
    from omnids.factory import build_model
    from omnids.run import measure_latency
    from rigsim import load_rig

    rig = load_rig("omnimvs-urban")
    preset = "tiny" if opts.smoke else "paper"
    res: dict[str, Any] = {
        "preset": preset,
        "device": opts.device,
        "runs": opts.runs,
        "burn_in": opts.burn_in,
        "paper_ms_rtx4070super": PAPER_MS,
        "latency": {},
    }
    dtypes = ("fp32", "bf16")
    if not opts.device.startswith("cuda"):
        res["note"] = "CPU run: the paper's GPU latencies are not comparable"
        # CPU bf16 autocast runs other kernels than the CUDA path this checks (and the MobileNet student took
        # over a minute per forward in it): time fp32 only, and say so
        dtypes = ("fp32",)
        res["skipped"] = "bf16 latency: timed on CUDA only (CPU bf16 autocast is not the path under test)"
    for variant in ("full", "distilled"):
        cfg = load_config(preset, ["model.encoder=student"] if variant == "distilled" else [])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # random-init DINO: timing does not depend on weights
            torch.manual_seed(0)
            model = build_model(cfg, rig)
        for dtype in dtypes:
            ctx = torch.autocast(torch.device(opts.device).type, dtype=torch.bfloat16, enabled=dtype == "bf16")
            with ctx:
                lat = measure_latency(model, rig, cfg, device=opts.device, runs=opts.runs, burn_in=opts.burn_in)
            lat["ratio_to_paper"] = lat["median_ms"] / PAPER_MS[variant]
            res["latency"][f"{variant}/{dtype}"] = lat
        del model
        if opts.device.startswith("cuda"):
            torch.cuda.empty_cache()
    res["sweep"] = section_sweep(opts, out)
    res["passed"] = bool(all(math.isfinite(v["median_ms"]) for v in res["latency"].values()) and res["sweep"]["passed"])
    return res


def section_sweep(opts, out: Path) -> dict[str, Any]:
    from benchmark.evaluate import score_predictions
    from omnids.run import run_predict

    data = out / "data" / "things_llvm"
    if not (data / "config.yaml").is_file():
        return {"passed": False, "error": f"{data}: not rendered (the render section failed)"}
    pred = out / "pred" / "sweep"
    _sync(opts.device)
    # smoke: a 40x160 grid and box aggregation instead of SGM (the same code on any device, the slow part on CPU)
    summary = run_predict(
        str(data),
        str(pred),
        method="sweep",
        device=opts.device,
        frames="train",
        progress=False,
        sweep_overrides={"aggregation": "box", "grid": "40x160@45"} if opts.smoke else None,
    )
    res = score_predictions(data, pred, protocol="legacy", progress=False)
    return {
        "seconds_per_frame": summary.seconds_per_frame,
        "frames": summary.frames,
        "legacy": res.legacy,
        "device": opts.device,
        "passed": bool(res.legacy and math.isfinite(res.legacy["MAE"])),
    }


# --------------------------------------------------------------------------------------------------
# 3. training: loss falls, exact resume
# --------------------------------------------------------------------------------------------------
def _train(
    preset: str, data: Path, out: Path, overrides: list[str], stop_at_step: int | None = None, resume: bool = False
):
    """`omnids train`'s supervised run (omnids.run.run_train) through the engine, so that it can stop at
    `stop_at_step` like an interrupted run."""
    import torch

    from omnids import factory
    from omnids.data import OmniFrames, PhotometricAugment
    from omnids.engine import train
    from omnids.run import load_run_config
    from omnids.tasks import SupervisedTask
    from rigsim import ErpGrid

    run_cfg = load_run_config(preset, overrides)
    m = run_cfg.model.model
    frames = OmniFrames(
        data,
        "train",
        erp=ErpGrid.parse(m.erp.grid),
        use_rgb=m.input.use_rgb,
        augment=PhotometricAugment(enabled=True),
        seed=run_cfg.train.seed,
        image_scale=m.input.image_scale,
    )
    torch.manual_seed(run_cfg.train.seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model = factory.build_model(run_cfg.model, frames.ds.config)
    task = SupervisedTask(
        model, gamma=run_cfg.model.loss.gamma, reference_iters=run_cfg.model.loss.gamma_reference_iters
    )
    return train(
        task,
        [frames],
        [1.0],
        run_cfg.train,
        out,
        {"task": "gpu_check", "preset": preset},
        resume=resume,
        progress=False,
        stop_at_step=stop_at_step,
    )


def train_check(preset: str, steps: int, data: Path, out: Path, device: str, extra: list[str]) -> dict[str, Any]:
    overrides = [
        f"train.steps={steps}",
        f"train.ckpt_every={max(1, steps // 2)}",
        "train.log_every=1",
        "train.amp=true",
        f"train.device={device}",
        "train.num_workers=0",
        *extra,
    ]
    _sync(device)
    t0 = time.perf_counter()
    full = _train(preset, data, out / "full", overrides)
    _sync(device)
    seconds = time.perf_counter() - t0
    losses = [float(h["loss"]) for h in full.history]
    k = max(1, len(losses) // 5)
    first, last = float(np.mean(losses[:k])), float(np.mean(losses[-k:]))
    half = steps // 2
    _train(preset, data, out / "resumed", overrides, stop_at_step=half)
    resumed = _train(preset, data, out / "resumed", overrides, resume=True)
    again = [float(h["loss"]) for h in resumed.history]
    diffs = [abs(a - b) for a, b in zip(losses, again)]
    first_diff = next((i + 1 for i, d in enumerate(diffs) if d != 0.0), None)
    res = {
        "preset": preset,
        "steps": steps,
        "overrides": overrides,
        "seconds": seconds,
        "seconds_per_step": seconds / max(1, steps),
        "loss_first_fifth": first,
        "loss_last_fifth": last,
        "loss_falls": bool(last < first),
        "resume_stopped_at": half,
        "resume_same_losses": bool(len(again) == len(losses) and first_diff is None),
        "resume_first_differing_step": first_diff,
        "resume_max_loss_diff": max(diffs) if diffs else None,
        "checkpoints": sorted(p.name for p in (out / "full").glob("*.pt")),
    }
    res["passed"] = bool(res["loss_falls"] and res["resume_same_losses"])
    return res


def section_train(opts, out: Path) -> dict[str, Any]:
    data = out / "data" / "things_llvm"
    if not (data / "config.yaml").is_file():
        return {"passed": False, "error": f"{data}: not rendered (the render section failed)"}
    res: dict[str, Any] = {"device": opts.device, "runs": {}}
    if opts.smoke:
        # the smoke frames are already 1/8 scale: feed them as they are; one run, the `paper` one would be the
        # same tiny network again
        runs = {"small": ("tiny", opts.small_steps, ["model.input.image_scale=1.0", "train.batch_size=1"])}
        res["skipped"] = "paper: its 768x800 network needs a GPU; the tiny run exercises the same code"
    else:
        runs = {"small": ("small", opts.small_steps, []), "paper": ("paper", opts.paper_steps, [])}
    if not opts.device.startswith("cuda"):
        res["note"] = "CPU run: bf16 autocast is on only on CUDA (train.amp), so this ran in fp32"
    for name, (preset, steps, extra) in runs.items():
        res["runs"][name] = train_check(preset, steps, data, out / "train" / name, opts.device, extra)
    res["passed"] = all(r["passed"] for r in res["runs"].values())
    return res


# --------------------------------------------------------------------------------------------------
# 4. summary
# --------------------------------------------------------------------------------------------------
def environment(device: str) -> dict[str, Any]:
    import torch

    env = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "device": device,
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        env["gpu"] = torch.cuda.get_device_name()
        env["cuda"] = torch.version.cuda
    try:
        import mitsuba

        env["mitsuba"] = mitsuba.__version__
    except ImportError:
        pass
    return env


def _f(v: Any, digits: int = 2) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e-3 and v != 0 else f"{v:.{digits}f}"
    return str(v)


def markdown(results: dict[str, Any]) -> str:
    env = results["environment"]
    lines = [
        f"# GPU check ({'smoke, CPU' if results['smoke'] else env.get('gpu', env['device'])})",
        "",
        f"torch {env['torch']}, mitsuba {env.get('mitsuba', '?')}, Python {env['python']}, "
        f"{env['cpu_count']} CPU cores; {results['seconds']:.0f} s in all; "
        f"overall: {'PASSED' if results['passed'] else 'FAILED'}",
        "",
    ]
    for name in ("render", "forward", "train"):
        if name not in results:  # not among --sections
            continue
        r = results[name]
        if "error" in r:
            lines += [f"## {name}: FAILED", "", f"`{r['error']}`", ""]
            continue
        lines += [f"## {name}: {'passed' if r.get('passed') else 'FAILED'} ({r.get('seconds', 0):.0f} s)", ""]
        for key in ("skipped", "note"):
            if key in r:
                lines += [f"*{key}: {r[key]}*", ""]
        if name == "render":
            lines += ["| scene | variant | s/frame | wall s |", "|---|---|---|---|"]
            for scene, s in r["scenes"].items():
                for v, t in s.items():
                    if v != "comparison":
                        lines.append(f"| {scene} | {v} | {_f(t['seconds_per_frame'])} | {_f(t['wall_s'], 1)} |")
            lines += [
                "",
                "| scene | invdepth max abs | max rel | finite mismatch | visibility diff | ids diff | "
                "image max abs z | passed |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for scene, s in r["scenes"].items():
                if "comparison" not in s:
                    continue
                c = s["comparison"]
                lines.append(
                    f"| {scene} | {_f(c['invdepth_max_abs'], 3)} | {_f(c['invdepth_max_rel'], 3)} | "
                    f"{c['invdepth_finite_mismatch']} | {_f(c['visibility_diff_share'], 3)} | "
                    f"{_f(c['instance_diff_share'], 3)} | {_f(c['image_max_abs_z'])} | {_f(c['passed'])} |"
                )
        elif name == "forward":
            lines += [
                f"preset `{r['preset']}`, batch 1, {r['burn_in']} burn-in + {r['runs']} timed runs, synchronised",
                "",
                "| variant | median ms | min ms | paper ms (RTX 4070 SUPER) | ratio |",
                "|---|---|---|---|---|",
            ]
            for k, v in r["latency"].items():
                lines.append(
                    f"| {k} | {_f(v['median_ms'], 1)} | {_f(v['min_ms'], 1)} | {PAPER_MS[k.split('/')[0]]:.0f} | "
                    f"{_f(v['ratio_to_paper'])} |"
                )
            sw = r.get("sweep", {})
            if "error" in sw:
                lines += ["", f"sweep: FAILED `{sw['error']}`"]
            else:
                lines += [
                    "",
                    f"sweep baseline: {_f(sw['seconds_per_frame'])} s/frame on {sw['device']}, legacy MAE "
                    f"{_f((sw['legacy'] or {}).get('MAE'))} over frames {sw['frames']}",
                ]
        elif name == "train":
            lines += [
                "| run | preset | steps | s/step | loss first 1/5 | last 1/5 | falls | resume equal | "
                "first differing step | max diff |",
                "|---|---|---|---|---|---|---|---|---|---|",
            ]
            for k, v in r["runs"].items():
                if "error" in v:
                    lines.append(f"| {k} | FAILED: {v['error']} |")
                    continue
                lines.append(
                    f"| {k} | {v['preset']} | {v['steps']} | {_f(v['seconds_per_step'], 3)} | "
                    f"{_f(v['loss_first_fifth'], 4)} | {_f(v['loss_last_fifth'], 4)} | {_f(v['loss_falls'])} | "
                    f"{_f(v['resume_same_losses'])} | {_f(v['resume_first_differing_step'])} | "
                    f"{_f(v['resume_max_loss_diff'], 3)} |"
                )
        lines.append("")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gpu_check.py",
        description=__doc__.split("\n\n")[0],
        epilog="See docs/perf/gpu.md.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, type=Path, help="output folder (data, runs, gpu_check.json, gpu_check.md)")
    p.add_argument("--smoke", action="store_true", help="tiny sizes on CPU (what the test suite runs)")
    p.add_argument("--device", default=None, help="cuda (default) or cpu (default with --smoke)")
    p.add_argument("--frames", type=int, default=None, help="frames per scene and variant (default: 2; 1 with --smoke)")
    p.add_argument("--scale", type=float, default=None, help="render scale (default: 1.0; 0.125 with --smoke)")
    p.add_argument("--spp", type=int, default=None, help="samples per pixel (default: 16; 2 with --smoke)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", type=int, default=None, help="timed forwards per variant (default: 20; 1 with --smoke)")
    p.add_argument("--burn-in", type=int, default=None, help="untimed forwards first (default: 5; 0 with --smoke)")
    p.add_argument("--small-steps", type=int, default=None, help="training steps of `small` (default: 200; 4 smoke)")
    p.add_argument("--paper-steps", type=int, default=None, help="training steps of `paper` (default: 50; 4 smoke)")
    p.add_argument("--sections", default="render,forward,train", help="comma list of render, forward, train")
    return p


def main(argv: list[str] | None = None) -> int:
    opts = build_parser().parse_args(argv)
    smoke = opts.smoke
    defaults = {
        "device": "cpu" if smoke else "cuda",
        "frames": 1 if smoke else 2,
        "scale": 0.125 if smoke else 1.0,
        "spp": 2 if smoke else 16,
        "runs": 1 if smoke else 20,
        "burn_in": 0 if smoke else 5,
        "small_steps": 4 if smoke else 200,
        "paper_steps": 4 if smoke else 50,
    }
    for k, v in defaults.items():
        if getattr(opts, k) is None:
            setattr(opts, k, v)
    sections = [s.strip() for s in opts.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in ("render", "forward", "train")]
    if bad or opts.frames < 1 or opts.small_steps < 2 or opts.paper_steps < 2:
        print(
            "gpu_check.py: error: --sections must list render, forward, train; --frames >= 1; steps >= 2",
            file=sys.stderr,
        )
        return 2
    if opts.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            print(
                "gpu_check.py: error: --device cuda: no CUDA device here (use --smoke on a CPU machine)",
                file=sys.stderr,
            )
            return 2
    out: Path = opts.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict[str, Any] = {
        "format": "omnirig-gpu-check/1",
        "smoke": smoke,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(opts).items()},
        "environment": environment(opts.device),
    }
    fns = {"render": section_render, "forward": section_forward, "train": section_train}
    for name in sections:
        _section(results, name, fns[name], opts, out)
    results["seconds"] = time.perf_counter() - t0
    results["passed"] = all(results[s].get("passed") for s in sections)
    from omnicore.files import atomic_write_bytes

    atomic_write_bytes(out / "gpu_check.json", json.dumps(results, indent=1, default=str).encode())
    atomic_write_bytes(out / "gpu_check.md", markdown(results).encode())
    print(markdown(results))
    return 0 if results["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
