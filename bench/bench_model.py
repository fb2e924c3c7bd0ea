"""Benchmark the OmniDS network: parameters, FLOPs and peak memory per module, batch-1 forward latency.

    .venv/bin/python bench/bench_model.py --preset small --variants full distilled
    .venv/bin/python bench/bench_model.py --preset paper --device cuda --amp bf16 --out results.json

    .venv/bin/python bench/bench_model.py --train-step --model v1 --baseline base=363800a \
        --step-variant before=code=base --step-variant after-1t=threads=1 --step-variant after-2t=threads=2

Latency: `--warmup` untimed forwards per variant (burn-in), then `--repeats` timed forwards per variant,
interleaved across the variants (torch.no_grad, eval mode, `all_iterations=False`, i.e. only the final
upsampling, as `OmniDS.predict` and `omnids predict` (omnids.predict.model_predictor); `--predict-path` also
times every variant with every iteration upsampled, the path `omnids predict` ran before a29b6a6); median and
min of the wall time and of the process CPU time; on CPU also the fp32 matrix-product rate of the machine,
measured in the same run, and the fraction of it the forward reaches (FLOPs / median wall time).
Training step (`--train-step`, docs/perf/model.md "Training step"): forward, sequence loss, backward and
AdamW step at `--batch`, for each `--step-variant` (code revision, threads, iterations, bf16, compile),
interleaved round by round; min / median / max of wall and process CPU time, ratios of the medians against
the first variant. `--baseline NAME=REV` imports the omnids package of git revision REV under another name,
so the code before a change is timed in the same process as the code after it.
'distilled' is the same network with the MobileNetV2 student in place of CNN + DINO (paper 3.6).
Module statistics come from one extra forward: FLOPs by torch.utils.flop_counter (per module, summed
over calls), peak memory by torch.distributed._tools.mem_tracker (peak of the tracked tensors live while
that module runs, parameters and inputs included; CPU and CUDA alike). Inputs are random normalised
images with the rig's real invalid masks: timing does not depend on the image content.
Results go to stdout as a Markdown table and, with --out, to a JSON file (written atomically).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from omnicore.files import atomic_write_bytes
from omnids.config import PRESET_NAMES, load_config
from omnids.factory import build_model, scaled_rig_config
from rigsim import load_rig

MODULES = ("encoder", "sweep", "correlation", "consensus", "context", "update")


def rig_from_spec(spec: str):
    """A rigsim rig preset or config.yaml path, or 'ring-N': an equidistant ring of N 220 deg fisheyes
    (rigsim.presets.equidistant_ring, 768 x 800 images like the OmniMVS rig); '@S' after either resamples
    every camera by S."""
    spec, _, scale = spec.partition("@")
    if scale:  # 'NAME@S': the rig resampled by S (the data of bench/results_data.sh: omnimvs-urban@0.25)
        return rig_from_spec(spec).scaled(float(scale))
    if spec.startswith("ring-"):
        from rigsim.presets import equidistant_ring

        return equidistant_ring(num_cameras=int(spec[5:]), image_size=(768, 800))
    return load_rig(spec)


def parse_extra(text: str) -> tuple[str, str | None, list[str]]:
    """'NAME=OVR,OVR,rig=SPEC' -> (NAME, rig or None, overrides) for --extra."""
    name, sep, rest = text.partition("=")
    if not sep or not name:
        raise SystemExit(f"--extra {text!r}: expected NAME=OVERRIDE[,OVERRIDE...] (rig=SPEC switches the rig)")
    rig, overrides = None, []
    for item in filter(None, rest.split(",")):
        if item.startswith("rig="):
            rig = item[4:]
        else:
            overrides.append(item)
    return name, rig, overrides


def _build(preset: str, variant: str, rig: str, overrides: list[str]):
    extra = ["model.encoder=student"] if variant == "distilled" else []
    cfg = load_config(preset, overrides + extra)
    rig_config = rig_from_spec(rig)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # random-init DINO: timing does not depend on weights
        model = build_model(cfg, rig_config)
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in scaled_rig_config(cfg, rig_config).cameras]))
    return cfg, model.eval(), masks


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _autocast(device: torch.device, amp: str):
    if amp == "none":
        return torch.autocast(device.type, enabled=False)
    return torch.autocast(device.type, dtype=torch.bfloat16 if amp == "bf16" else torch.float16)


def parameter_counts(model: torch.nn.Module) -> dict[str, dict[str, int]]:
    out = {}
    for name in MODULES:
        mod = getattr(model, name, None)
        if mod is None:
            continue
        params = list(mod.parameters())
        out[name] = {
            "trainable": sum(p.numel() for p in params if p.requires_grad),
            "frozen": sum(p.numel() for p in params if not p.requires_grad),
        }
    params = list(model.parameters())
    out["total"] = {
        "trainable": sum(p.numel() for p in params if p.requires_grad),
        "frozen": sum(p.numel() for p in params if not p.requires_grad),
    }
    return out


def module_flops(model, images, masks, iters, amp, device) -> dict[str, int]:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False, depth=2)
    # the counter has no formula for torch.mkldnn_convolution (the 3-D U-Net's oneDNN path, the same
    # arithmetic): count the standard convolution instead, else the U-Net's FLOPs read 0
    with torch.no_grad(), _autocast(device, amp), _Without(("onednn",)), counter:
        model(images, masks, iters=iters, all_iterations=False)
    counts = counter.get_flop_counts()
    root = type(model).__name__
    out = {name: int(sum(counts.get(f"{root}.{name}", {}).values())) for name in MODULES}
    out["total"] = int(counter.get_total_flops())
    return out


def module_peak_memory(model, images, masks, iters, amp, device) -> dict[str, int]:
    from torch.distributed._tools.mem_tracker import MemTracker

    # MemTracker hooks the gradient of every parameter, which torch refuses for frozen ones (DINO): flag
    # them trainable for this no_grad pass only (nothing is computed differently), then restore.
    frozen = [p for p in model.parameters() if not p.requires_grad]
    tracker = MemTracker()
    try:
        for p in frozen:
            p.requires_grad_(True)
        tracker.track_external(model, images, masks)
        with torch.no_grad(), _autocast(device, amp), tracker:
            model(images, masks, iters=iters, all_iterations=False)
    finally:
        for p in frozen:
            p.requires_grad_(False)
    by_name = {stats.mod_fqn: stats for stats in tracker.memory_tracking.values() if hasattr(stats, "mod_fqn")}
    root = type(model).__name__
    out = {}
    for name in ("", *MODULES):
        stats = by_name.get(f"{root}.{name}" if name else root)
        if stats is not None:
            out[name or "total"] = int(max(stats.local_peak.values()))
    return out


class ModuleTimer:
    """Wall time spent inside each top-level module (forward pre/post hooks, device-synchronised), summed
    over its calls in one forward (the context module runs once per iteration)."""

    def __init__(self, model: torch.nn.Module, device: torch.device) -> None:
        self.device, self.totals, self._start, self._handles = device, {}, {}, []
        for name in MODULES:
            mod = getattr(model, name, None)
            if mod is not None:
                self._handles.append(mod.register_forward_pre_hook(self._pre(name)))
                self._handles.append(mod.register_forward_hook(self._post(name)))

    def _pre(self, name):
        def hook(mod, args):
            _sync(self.device)
            self._start[name] = time.perf_counter()

        return hook

    def _post(self, name):
        def hook(mod, args, out):
            _sync(self.device)
            self.totals[name] = self.totals.get(name, 0.0) + (time.perf_counter() - self._start[name]) * 1e3

        return hook

    def remove(self) -> None:
        for h in self._handles:
            h.remove()


def time_forward(model, images, masks, iters, amp, device, all_iterations: bool = False) -> tuple[float, float]:
    """Wall-clock and process-CPU time (ms, all threads) of one batch-1 forward; `all_iterations`: every
    iteration upsampled (the path `omnids predict` ran before a29b6a6)."""
    with torch.no_grad(), _autocast(device, amp):
        _sync(device)
        t0, c0 = time.perf_counter(), time.process_time()
        model(images, masks, iters=iters, all_iterations=all_iterations)
        _sync(device)
    return (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3


def module_wall_ms(model, images, masks, iters, amp, device) -> dict[str, float]:
    timer = ModuleTimer(model, device)
    try:
        with torch.no_grad(), _autocast(device, amp):
            model(images, masks, iters=iters, all_iterations=False)
    finally:
        timer.remove()
    return timer.totals


def run(args: argparse.Namespace) -> dict[str, Any]:
    device = torch.device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.flush_denormal:
        torch.set_flush_denormal(True)
    results: dict[str, Any] = {
        "preset": args.preset,
        "rig": args.rig,
        "device": args.device,
        "amp": args.amp,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "cuda_device": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "overrides": args.override,
        "flush_denormal": args.flush_denormal,
        "variants": {},
    }
    if device.type == "cpu":  # measured before and after the forwards: the load of a shared machine drifts
        results["matmul_before"] = dict(zip(("wall_gflops", "cpu_gflops"), matmul_rates(torch.get_num_threads())))
        results["load_average_start"] = list(os.getloadavg())
    setups = {}
    builds = [(v, v, args.rig, args.override) for v in args.variants]
    for text in args.extra:
        name, rig, extra = parse_extra(text)
        builds.append((name, "full", rig or args.rig, args.override + extra))
        results.setdefault("extra_variants", {})[name] = {"rig": rig or args.rig, "overrides": extra}
    for variant, kind, rig, overrides in builds:
        cfg, model, masks = _build(args.preset, kind, rig, overrides)
        g = torch.Generator().manual_seed(0)
        images = torch.randn(1, model.num_cameras, model.in_channels, *model.image_hw, generator=g)
        setups[variant] = (model.to(device), images.to(device), masks.to(device), args.iters or cfg.model.update.iters)
    paths = {v: False for v in setups}
    if args.predict_path:  # the same models, timed with every iteration upsampled as well
        for variant in list(setups):
            setups[f"{variant} (predict path)"] = setups[variant]
            paths[f"{variant} (predict path)"] = True
    # Burn-in, then the variants' timed forwards interleaved (full, distilled, full, ...) so that a shared
    # machine's load drifts affect both alike.
    # On CPU every timed forward is paired with a matmul probe just before it: a shared machine's speed drifts
    # over a run of minutes (run 15 of docs/perf/model.md: the rate halved between the probes before and
    # after), and a forward compared with the rate of its own moment is not moved by that drift.
    timings: dict[str, list[tuple[float, float]]] = {v: [] for v in setups}
    probes: dict[str, list[tuple[float, float]]] = {v: [] for v in setups}
    steps = [(v, i) for i in range(args.warmup + args.repeats) for v in setups]
    for variant, i in tqdm(steps, desc=f"{args.preset} forwards", leave=False):
        model, images, masks, iters = setups[variant]
        if i >= args.warmup and device.type == "cpu":
            probes[variant].append(matmul_rates(torch.get_num_threads()))
        t = time_forward(model, images, masks, iters, args.amp, device, paths[variant])
        if i >= args.warmup:
            timings[variant].append(t)
    for variant, (model, images, masks, iters) in setups.items():
        wall = [t[0] for t in timings[variant]]
        cpu = [t[1] for t in timings[variant]]
        entry: dict[str, Any] = {
            "iters": iters,
            "all_iterations": paths[variant],
            "image_hw": list(model.image_hw),
            "output_erp": list(model.output_erp.shape),
            "params": parameter_counts(model),
            "latency_ms": {"median": statistics.median(wall), "min": min(wall), "all": wall},
            "cpu_time_ms": {"median": statistics.median(cpu), "min": min(cpu), "all": cpu},
            "module_wall_ms": module_wall_ms(model, images, masks, iters, args.amp, device),
        }
        if not args.skip_modules and not paths[variant]:
            entry["flops"] = module_flops(model, images, masks, iters, args.amp, device)
            entry["peak_memory_bytes"] = module_peak_memory(model, images, masks, iters, args.amp, device)
            # the rate the forward reaches, against the fp32 matrix-product rate measured in this run
            entry["achieved_gflops"] = entry["flops"]["total"] / 1e9 / (statistics.median(wall) / 1e3)
            entry["achieved_gflops_cpu"] = entry["flops"]["total"] / 1e9 / (statistics.median(cpu) / 1e3)
            if probes[variant]:
                entry["fraction_of_paired_matmul_rate"] = paired_fractions(
                    entry["flops"]["total"], timings[variant], probes[variant]
                )
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
            with torch.no_grad(), _autocast(device, args.amp):
                model(images, masks, iters=iters, all_iterations=False)
            entry["cuda_max_allocated_bytes"] = int(torch.cuda.max_memory_allocated(device))
        results["variants"][variant] = entry
    if device.type == "cpu":
        results["matmul_gflops"], results["matmul_gflops_cpu"] = matmul_rates(torch.get_num_threads())
        results["load_average_end"] = list(os.getloadavg())
        for e in results["variants"].values():
            if "achieved_gflops" in e:
                e["fraction_of_matmul_rate"] = e["achieved_gflops"] / results["matmul_gflops"]
                # the same by process CPU time (forward and matmul alike): steadier on a shared machine
                e["fraction_of_matmul_rate_cpu"] = e["achieved_gflops_cpu"] / results["matmul_gflops_cpu"]
    v = results["variants"]
    if "full" in v:
        results["over_full"] = {
            name: e["latency_ms"]["median"] / v["full"]["latency_ms"]["median"]
            for name, e in v.items()
            if name != "full"
        }
        results["over_full_cpu_time"] = {
            name: e["cpu_time_ms"]["median"] / v["full"]["cpu_time_ms"]["median"]
            for name, e in v.items()
            if name != "full"
        }
    if "full" in v and "distilled" in v:
        results["distilled_over_full"] = v["distilled"]["latency_ms"]["median"] / v["full"]["latency_ms"]["median"]
        results["distilled_over_full_cpu_time"] = (
            v["distilled"]["cpu_time_ms"]["median"] / v["full"]["cpu_time_ms"]["median"]
        )
        if "flops" in v["full"] and "flops" in v["distilled"]:
            results["distilled_over_full_flops"] = v["distilled"]["flops"]["total"] / v["full"]["flops"]["total"]
    return results


def markdown(results: dict[str, Any]) -> str:
    lines = [
        f"preset `{results['preset']}`, rig `{results['rig']}`, device {results['cuda_device'] or results['device']}"
        f" ({results['threads']} threads), amp {results['amp']}, torch {results['torch']}",
        "",
    ]
    for variant, e in results["variants"].items():
        lat = e["latency_ms"]
        cpu = e["cpu_time_ms"]
        rate = ""
        if "fraction_of_matmul_rate" in e:
            rate = (
                f", {e['achieved_gflops']:.1f} GFLOP/s = {100 * e['fraction_of_matmul_rate']:.1f} % of the fp32 "
                f"matmul rate ({results['matmul_gflops']:.0f} GFLOP/s; by process CPU time "
                f"{e['achieved_gflops_cpu']:.1f} of {results['matmul_gflops_cpu']:.0f} GFLOP/s = "
                f"{100 * e['fraction_of_matmul_rate_cpu']:.1f} %; before the forwards the matmul ran at "
                f"{results['matmul_before']['wall_gflops']:.0f} GFLOP/s)"
            )
        if "fraction_of_paired_matmul_rate" in e:
            pw, pc = e["fraction_of_paired_matmul_rate"]["wall"], e["fraction_of_paired_matmul_rate"]["cpu"]
            rate += (
                f"; paired with a matmul probe just before each forward: {100 * pw['median']:.1f} % median by wall "
                f"time (min {100 * pw['min']:.1f}, max {100 * pw['max']:.1f}), {100 * pc['median']:.1f} % by CPU "
                f"time (min {100 * pc['min']:.1f}, max {100 * pc['max']:.1f})"
            )
        lines.append(
            f"**{variant}**: images {e['image_hw']}, ERP {e['output_erp']}, {e['iters']} iterations, "
            f"{'every iteration upsampled' if e['all_iterations'] else 'last iteration upsampled (omnids predict)'}, "
            f"batch 1 forward {lat['median']:.1f} ms median wall (min {lat['min']:.1f}, n={len(lat['all'])}), "
            f"{cpu['median']:.1f} ms median process CPU time{rate}"
        )
        lines.append("")
        lines.append("| module | trainable params | frozen params | GFLOP | peak memory (MiB) | wall time (ms) |")
        lines.append("|---|---:|---:|---:|---:|---:|")
        for name in (*MODULES, "total"):
            p = e["params"].get(name)
            if p is None:
                continue
            fl = e.get("flops", {}).get(name)
            mem = e.get("peak_memory_bytes", {}).get(name)
            ms = e["module_wall_ms"].get(name) if name != "total" else lat["median"]
            lines.append(
                f"| {name} | {p['trainable']:,} | {p['frozen']:,} | "
                f"{'-' if fl is None else f'{fl / 1e9:.1f}'} | {'-' if mem is None else f'{mem / 2**20:.0f}'} | "
                f"{'-' if ms is None else f'{ms:.0f}'} |"
            )
        lines.append("")
    for name, ratio in results.get("over_full_cpu_time", {}).items():
        lines.append(f"{name} / full process CPU time: **{ratio:.3f}** (wall {results['over_full'][name]:.3f})  ")
    for key, what in (
        ("distilled_over_full", "latency (wall)"),
        ("distilled_over_full_cpu_time", "process CPU time"),
        ("distilled_over_full_flops", "FLOPs"),
    ):
        if key in results:
            lines.append(f"distilled / full {what}: **{results[key]:.3f}** (paper's latency ratio: 102 / 148 = 0.69)  ")
    return "\n".join(lines)


# -- training step (docs/perf/model.md, "Training step") --------------------------------------------
WEIGHTS = Path(__file__).resolve().parents[1] / "omnids" / "weights"
SHIPPED = {"shipped": WEIGHTS / "omnids-cpu.pt", "v1": WEIGHTS / "omnids-cpu-v1.pt"}
"""--model sources that are stored models: the shipped one, and version 1 (shipped until 2026-12-20, the model
of the earlier runs of docs/perf/model.md)."""


def import_revision(rev: str, workdir: Path):
    """The `omnids` package of git revision `rev` of this repository, imported under another name
    (`omnids_at_<rev>`; the package uses relative imports only), so that the code before a change is
    timed in the same process as the code after it."""
    import importlib
    import io
    import tarfile

    repo = Path(__file__).resolve().parents[1]
    name = "omnids_at_" + "".join(ch if ch.isalnum() else "_" for ch in rev)
    if name in sys.modules:
        return sys.modules[name]
    data = subprocess.run(["git", "archive", rev, "omnids"], cwd=repo, capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(workdir / name, filter="data")
    (workdir / name / "omnids").rename(workdir / name / name)
    sys.path.insert(0, str(workdir / name))
    try:
        package = importlib.import_module(name)
        seam = importlib.import_module(f"{name}.models.seam")
    finally:
        sys.path.remove(str(workdir / name))
    if hasattr(seam, "onednn_conv3d"):
        # torch.library names are global: the revision's registration of the operator (and of its backward)
        # now serves the current code too, so levers inside it cannot be compared with this revision
        print(
            f"warning: revision {rev} registers the operator omnids::onednn_conv3d too; from now on its forward "
            "and backward serve the current code as well (docs/perf/model.md, run 14)",
            file=sys.stderr,
        )
    return package


def _autograd_camera_sums(volumes):
    """camera_sums without its fused backward (plain autograd): the `sums` lever switched off."""
    s1, s2 = volumes[0], volumes[0] * volumes[0]
    for v in volumes[1:]:
        s1, s2 = s1 + v, s2 + v * v
    return s1, s2


class _GridSampleAutograd:
    """The sweep's sampling with grid_sample's own backward: the `sparse-adjoint` lever switched off."""

    @staticmethod
    def apply(features, grid, adjoints):
        return torch.nn.functional.grid_sample(
            features, grid, mode="bilinear", padding_mode="zeros", align_corners=True
        )


LEVERS = {
    # name: (module of the current omnids, attribute, replacement that switches the lever off)
    "onednn": ("omnids.models.seam", "_use_onednn", lambda x, weight: False),
    # the oneDNN operator of a compiled graph (omnids::onednn_conv3d): off, compile=1 takes the standard conv
    "onednn-compiled": ("omnids.models.seam", "_use_onednn_compiled", lambda x, weight: False),
    # the backward of a small batch-1 volume with h and w swapped, so that it runs on oneDNN (run 14)
    "onednn-backward-swap": ("omnids.models.seam", "_backward_swaps_hw", lambda shape, groups, kernel: False),
    # oneDNN's input converted to channels-last (run 14)
    "onednn-channels-last": ("omnids.models.seam", "_onednn_input", lambda x: x),
    "blend-matmul": ("omnids.models.volumes", "pointwise_mlp", lambda mlp, x: mlp(x)),
    "fused-sums": ("omnids.models.volumes", "camera_sums", _autograd_camera_sums),
    "sparse-adjoint": ("omnids.models.volumes", "_SweepSample", _GridSampleAutograd),
}
"""Speed levers of the current code that a --step-variant can switch off (without=NAME+NAME) to measure
each one's share in the same run; the values computed are the same to float rounding either way."""


class _Without:
    """Switch levers off (module attributes replaced) while a variant runs, restored after; `package`: the
    omnids package whose levers these are (the current one or a --baseline revision's copy that has them)."""

    def __init__(self, names: tuple[str, ...], package: str = "omnids") -> None:
        self.names, self.package, self.saved = names, package, []

    def __enter__(self) -> None:
        for name in self.names:
            module, attr, off = LEVERS[name]
            mod = importlib.import_module(self.package + module.removeprefix("omnids"))
            self.saved.append((mod, attr, getattr(mod, attr)))
            setattr(mod, attr, off)

    def __exit__(self, *exc: Any) -> None:
        for mod, attr, value in reversed(self.saved):
            setattr(mod, attr, value)
        self.saved = []


@dataclass
class StepVariant:
    """One timed training-step variant: the code (`package`: omnids or an older revision's copy), the model
    source, the torch thread count, the refinement iterations, bf16 autocast, torch.compile."""

    name: str
    package: Any
    source: str
    threads: int
    iters: int | None = None
    amp: str = "none"
    compile: bool = False
    without: tuple[str, ...] = ()
    task: str = "train"
    """'train': a training step; 'predict': one batch-1 eval-mode forward on the path `omnids predict` runs
    (omnids.predict.model_predictor: only the last iteration upsampled, no gradient)."""
    upsample: str = "last"
    """task=predict: 'last' (all_iterations=False, omnids predict since a29b6a6) or 'all' (every iteration
    upsampled, as omnids predict ran before)."""


def parse_step_variant(text: str, packages: dict[str, Any], source: str, threads: int) -> StepVariant:
    """'NAME=key=value,...' with keys code (a --baseline name or 'current'), threads, iters, amp
    (none|bf16), compile (0|1)."""
    name, sep, rest = text.partition("=")
    if not sep or not name:
        raise SystemExit(f"--step-variant {text!r}: expected NAME=KEY=VALUE[,KEY=VALUE...]")
    v = StepVariant(name, packages["current"], source, threads)
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        if key == "code":
            if value not in packages:
                raise SystemExit(f"--step-variant {name}: code={value!r}: expected one of {sorted(packages)}")
            v.package = packages[value]
        elif key == "threads":
            v.threads = int(value)
        elif key == "iters":
            v.iters = int(value)
        elif key == "amp" and value in ("none", "bf16"):
            v.amp = value
        elif key == "compile":
            v.compile = value not in ("0", "false")
        elif key == "task" and value in ("train", "predict"):
            v.task = value
        elif key == "upsample" and value in ("last", "all"):
            v.upsample = value
        elif key == "without" and all(lever in LEVERS for lever in value.split("+")):
            v.without = tuple(value.split("+"))
        else:
            raise SystemExit(
                f"--step-variant {name}: unknown setting {item!r} (code, threads, iters, amp, compile, "
                f"task=train|predict, upsample=last|all, without={'|'.join(LEVERS)}[+...])"
            )
    for lever in v.without:
        module, attr, _ = LEVERS[lever]
        if not hasattr(importlib.import_module(v.package.__name__ + module.removeprefix("omnids")), attr):
            raise SystemExit(f"--step-variant {name}: the code of {v.package.__name__} has no lever {lever!r}")
    return v


def dynamo_graphs(model, task: str, *args, **kwargs) -> dict[str, Any]:
    """`torch._dynamo.explain` of one forward in the mode of `task` (train: with gradients; predict: no_grad):
    graph count, graph breaks and their reasons (first line, file:line, count); `error` if tracing fails."""
    import collections

    model.train(task == "train")
    try:
        with torch.set_grad_enabled(task == "train"):
            e = torch._dynamo.explain(model)(*args, **kwargs)
    except Exception as exc:  # a failed trace is a result too (e.g. an op dynamo cannot run on fake tensors)
        return {"error": f"{type(exc).__name__}: {str(exc).strip().splitlines()[0][:300]}"}
    finally:
        torch._dynamo.reset()
    reasons: collections.Counter = collections.Counter()
    for b in e.break_reasons:
        frame = b.user_stack[-1] if b.user_stack else None
        where = f"{Path(frame.filename).name}:{frame.lineno}" if frame else "?"
        reasons[f"{where} {b.reason.strip().splitlines()[0][:160]}"] += 1
    return {"graphs": e.graph_count, "graph_breaks": e.graph_break_count, "break_reasons": dict(reasons)}


def _model_config(package, source: str):
    """The model config of --model `source`: a model preset, or a training recipe of omnids/presets/train/
    (`omnids train --config NAME`, e.g. cpu-v2: the model section of that recipe), built by `package`."""
    config = importlib.import_module(f"{package.__name__}.config")
    if source in config.PRESET_NAMES:
        return config.load_config(source)
    run = importlib.import_module(f"{package.__name__}.run")
    if source not in run.train_preset_names():
        raise SystemExit(f"--model {source!r}: not 'shipped', 'v1', a model preset nor a training recipe")
    return run.load_run_config(source).model


def build_train_setup(v: StepVariant, rig: str, batch: int, seed: int, explain: bool = False):
    """Model (train mode, AdamW), inputs and GT of one variant, built by the variant's own package. The
    sources 'shipped' and 'v1' are stored CPU models (their config and weights, SHIPPED), else a model preset.
    `explain`: also count the graphs and graph breaks torch.compile's tracer makes of the variant's forward."""
    config, factory, losses = (
        importlib.import_module(f"{v.package.__name__}.{m}") for m in ("config", "factory", "losses")
    )
    rig_config = rig_from_spec(rig)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        if v.source in SHIPPED:
            ckpt = torch.load(SHIPPED[v.source], map_location="cpu", weights_only=True)
            cfg = config.config_from_dict(ckpt["config"], str(SHIPPED[v.source]))
            torch.manual_seed(seed)
            model = factory.build_model(cfg, rig_config)
            model.load_state_dict(ckpt["state_dict"])
        else:
            cfg = _model_config(v.package, v.source)
            torch.manual_seed(seed)
            model = factory.build_model(cfg, rig_config)
    rc = factory.scaled_rig_config(cfg, rig_config)
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in rc.cameras]))
    g = torch.Generator().manual_seed(seed)
    images = torch.randn(batch, model.num_cameras, model.in_channels, *model.image_hw, generator=g)
    h, w = model.output_erp.shape
    gt = torch.rand(batch, h, w, generator=g) * (model.index.num_invdepth - 1)
    valid = torch.rand(batch, h, w, generator=g) < 0.9
    iters = v.iters or cfg.model.update.iters
    info: dict[str, Any] = {
        "iters": iters,
        "image_hw": list(model.image_hw),
        "output_erp": list(model.output_erp.shape),
    }
    if explain:
        with _Without(v.without, v.package.__name__):
            x = images[:1] if v.task == "predict" else images
            info["dynamo"] = dynamo_graphs(model, v.task, x, masks, iters=iters, all_iterations=v.upsample == "all")
    forward = torch.compile(model) if v.compile else model
    if v.task == "predict":
        model.eval()
        images = images[:1]

        def infer() -> float:
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=v.amp == "bf16"):
                return float(forward(images, masks, iters=iters, all_iterations=v.upsample == "all")[-1].mean())

        return infer, info
    model.train()
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-6)
    loss_fn = losses.sequence_loss

    def step() -> float:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=v.amp == "bf16"):
            preds = forward(images, masks, iters=iters)
        loss = loss_fn([p.float() for p in preds], gt, valid, gamma=cfg.loss.gamma).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step, info


def matmul_rates(threads: int, n: int = 2048, repeats: int = 3) -> tuple[float, float]:
    """The fp32 matrix-product rate of this machine at `threads` threads, GFLOP/s: by wall time and by process
    CPU time (each the best of `repeats` products of two n x n matrices)."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    wall = cpu = math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        torch.mm(a, b)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return 2 * n**3 / wall / 1e9, 2 * n**3 / max(cpu, 1e-9) / 1e9


def paired_fractions(
    flops: float, timings_ms: list[tuple[float, float]], probes_gflops: list[tuple[float, float]]
) -> dict[str, Any]:
    """Each timed forward's rate (flops / its wall or CPU milliseconds) as a fraction of the matmul rate probed
    just before it (wall, CPU GFLOP/s), summarised as median / min / max by wall and by CPU time."""

    def summary(fracs: list[float]) -> dict[str, float]:
        return {"median": statistics.median(fracs), "min": min(fracs), "max": max(fracs), "n": len(fracs)}

    wall = [flops / 1e9 / (t[0] / 1e3) / r[0] for t, r in zip(timings_ms, probes_gflops)]
    cpu = [flops / 1e9 / (t[1] / 1e3) / r[1] for t, r in zip(timings_ms, probes_gflops)]
    return {"wall": summary(wall), "cpu": summary(cpu), "probes_gflops": [list(r) for r in probes_gflops]}


def matmul_gflops(threads: int, n: int = 2048, repeats: int = 3) -> float:
    """The fp32 matrix-product rate by wall time (`matmul_rates`), GFLOP/s."""
    return matmul_rates(threads, n, repeats)[0]


def _dispersion(values: list[float]) -> dict[str, Any]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values), "all": values}


def train_step_benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Training steps (forward, sequence loss, backward, AdamW step) of every variant, interleaved: warm-up
    steps, then `repeats` rounds that time one step of each variant in turn (a shared machine's load
    drifts then touch every variant alike). Ratios are medians against the first variant."""
    threads = args.threads or torch.get_num_threads()
    packages: dict[str, Any] = {"current": importlib.import_module("omnids")}
    for text in args.baseline:
        name, _, rev = text.partition("=")
        packages[name] = (name, rev or name)
    results: dict[str, Any] = {
        "mode": "train-step",
        "model": args.model,
        "rig": args.rig,
        "batch": args.batch,
        "torch": torch.__version__,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
        "variants": {},
    }
    with tempfile.TemporaryDirectory(prefix="bench_model_") as tmp:
        for key, value in list(packages.items()):
            if isinstance(value, tuple):
                packages[key] = import_revision(value[1], Path(tmp))
                results.setdefault("baselines", {})[key] = value[1]
        texts = args.step_variant or ["current="]
        variants = [parse_step_variant(t, packages, args.model, threads) for t in texts]
        setups = {}
        for v in tqdm(variants, desc="building", leave=False):
            torch.set_num_threads(v.threads)
            setups[v.name] = build_train_setup(v, args.rig, args.batch, args.seed, args.explain)
        timings: dict[str, list[tuple[float, float]]] = {v.name: [] for v in variants}
        warmups: dict[str, list[tuple[float, float]]] = {v.name: [] for v in variants}
        rounds = [(v, i) for i in range(args.warmup + args.repeats) for v in variants]
        for v, i in tqdm(rounds, desc=f"{args.model} training steps", leave=False):
            torch.set_num_threads(v.threads)
            step = setups[v.name][0]
            with _Without(v.without, v.package.__name__):
                t0, c0 = time.perf_counter(), time.process_time()
                step()
            (timings if i >= args.warmup else warmups)[v.name].append(
                (time.perf_counter() - t0, time.process_time() - c0)
            )
    results["load_average_end"] = list(os.getloadavg())
    results["matmul_gflops"] = {str(t): matmul_gflops(t) for t in sorted({v.threads for v in variants})}
    first = variants[0].name
    for v in variants:
        wall = [t[0] for t in timings[v.name]]
        cpu = [t[1] for t in timings[v.name]]
        results["variants"][v.name] = {
            "code": next(k for k, p in packages.items() if p is v.package),
            "threads": v.threads,
            "amp": v.amp,
            "compile": v.compile,
            "without": list(v.without),
            "task": v.task,
            "upsample": v.upsample,
            **setups[v.name][1],
            "step_s": _dispersion(wall),
            "cpu_s": _dispersion(cpu),
            # the untimed first steps: with compile=1 the first one includes the compilation
            "warmup_s": [t[0] for t in warmups[v.name]],
            "warmup_cpu_s": [t[1] for t in warmups[v.name]],
        }
    base = results["variants"][first]
    for e in results["variants"].values():
        e["wall_over_first"] = e["step_s"]["median"] / base["step_s"]["median"]
        e["cpu_over_first"] = e["cpu_s"]["median"] / base["cpu_s"]["median"]
    return results


def train_step_markdown(r: dict[str, Any]) -> str:
    lines = [
        f"training step, model `{r['model']}`, rig `{r['rig']}`, batch {r['batch']} (task predict: 1), "
        f"torch {r['torch']}, "
        f"{r['cpu_count']} CPUs, load average {r['load_average_start'][0]:.1f} -> {r['load_average_end'][0]:.1f}; "
        "fp32 matmul rate " + ", ".join(f"{g:.0f} GFLOP/s at {t} thread(s)" for t, g in r["matmul_gflops"].items()),
        "",
        "| variant | task | code | levers off | threads | iters | amp | compile | wall s: min / median / max "
        "| process CPU s: median | wall / first | CPU / first |",
        "|---|---|---|---|---:|---:|---|---|---|---:|---:|---:|",
    ]
    for name, e in r["variants"].items():
        s, c = e["step_s"], e["cpu_s"]
        task = e["task"] + (" (every iteration upsampled)" if e.get("upsample") == "all" else "")
        lines.append(
            f"| {name} | {task} | {e['code']} | {'+'.join(e['without']) or '-'} | {e['threads']} | {e['iters']} "
            f"| {e['amp']} "
            f"| {'yes' if e['compile'] else 'no'} "
            f"| {s['min']:.2f} / {s['median']:.2f} / {s['max']:.2f} | {c['median']:.2f} "
            f"| {e['wall_over_first']:.3f} | {e['cpu_over_first']:.3f} |"
        )
    for name, e in r["variants"].items():
        if e["warmup_cpu_s"]:
            lines.append(f"\n{name}: warm-up step(s) " + ", ".join(f"{c:.1f}" for c in e["warmup_cpu_s"]) + " CPU s")
        if "dynamo" in e:
            d = e["dynamo"]
            if "error" in d:
                lines.append(f"{name}: torch.compile's tracer fails: {d['error']}")
            else:
                lines.append(f"{name}: {d['graphs']} graphs, {d['graph_breaks']} graph breaks")
                lines.extend(f"  - {n} x {reason}" for reason, n in d["break_reasons"].items())
    return "\n".join(lines)


# -- fidelity study (docs/model.md "Fidelity decisions"): not a speed measurement --------------------
V1 = ["model.similarity.blend=both_valid", "model.similarity.lookup=bin_centred", "model.erp.seam=zeros"]
FIDELITY_VARIANTS = {
    "version 1 (all three old)": V1,
    "blend both_valid only": ["model.similarity.blend=both_valid"],
    "lookup bin_centred only": ["model.similarity.lookup=bin_centred"],
    "seam zeros only": ["model.erp.seam=zeros"],
    "version 2 (defaults)": [],
}


def blend_coverage(rig_config, cfg) -> dict[str, float]:
    """Of the voxels a reference or target blend sees, the fraction seen by exactly one of its members
    (where version 1 passes the feature through unchanged), from the sweep's FOV/image validity."""
    model = _build_cfg(cfg, rig_config)[0]
    valid = model.sweep.fov_valid  # (N, D, h, w)
    out = {}
    for side in ("reference", "target"):
        cams = list(getattr(model.correlation, side).cameras)
        count = valid[cams].sum(0)
        out[side] = float((count == 1).sum() / (count >= 1).sum())
    return out


def _build_cfg(cfg, rig_config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model = build_model(cfg, rig_config)
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in scaled_rig_config(cfg, rig_config).cameras]))
    return model, masks


def _render_sphere_frames(rig, radii_m, seed: int) -> np.ndarray:
    """Grey images (F, N, H, W) of textured spheres around the rig origin (exact ray casts)."""
    rng = np.random.default_rng(seed)
    freqs = rng.normal(size=(32, 3)) * 9.0
    phases = rng.uniform(0, 2 * np.pi, 32)
    frames = []
    for r in radii_m:
        cams = []
        for k in range(rig.num_cameras):
            c, dirs, _ = rig.pixel_rays_rig(k)
            b = dirs @ c
            t = -b + np.sqrt(b * b - (c @ c - r**2))
            p = c + t[..., None] * dirs
            d = p / np.linalg.norm(p, axis=-1, keepdims=True)
            cams.append((0.5 + np.sin(d @ freqs.T + phases).mean(-1)).astype(np.float32))
        frames.append(np.stack(cams))
    return np.stack(frames)


def _evaluate(model, masks, imgs, gts, seam_cols) -> dict[str, float]:
    """First-iteration and final errors (index units) at the seam columns and elsewhere."""
    model.eval()
    with torch.no_grad():
        first = torch.cat([model(imgs[i : i + 1], masks, iters=1)[-1] for i in range(len(imgs))])
        final = torch.cat([model.predict(imgs[i : i + 1], masks) for i in range(len(imgs))])
    err0 = (first - gts[:, None, None]).abs()
    err = (final - gts[:, None, None]).abs()
    return {
        "first_iteration_seam_mae": float(err0[..., seam_cols].mean()),
        "first_iteration_interior_mae": float(err0[..., ~seam_cols].mean()),
        "first_iteration_border_mean_index": float(first[..., seam_cols].mean()),
        "first_iteration_interior_mean_index": float(first[..., ~seam_cols].mean()),
        "seam_mae": float(err[..., seam_cols].mean()),
        "interior_mae": float(err[..., ~seam_cols].mean()),
        "mae": float(err.mean()),
    }


def fidelity_study(args: argparse.Namespace) -> dict[str, Any]:
    """Seam error before/after and a short training comparison of the fidelity switches on the `tiny`
    preset (CNN context), on analytically rendered textured spheres of several radii (known GT)."""
    from omnids.data import normalize_image
    from omnids.losses import sequence_loss

    torch.set_num_threads(args.threads or torch.get_num_threads())
    rig_config = rig_from_spec(args.rig)
    base = ["model.context.use_dino=false", "model.context.deformable=false", *args.override]
    paper = load_config("paper")
    results: dict[str, Any] = {
        "rig": args.rig,
        "steps": args.fidelity_steps,
        "seed": args.seed,
        "blend_single_member_fraction_paper": blend_coverage(rig_config, paper),
        "variants": {},
    }
    radii = np.random.default_rng(args.seed).uniform(2.0, 20.0, 6)
    cfg0 = load_config("tiny", base)
    rc = scaled_rig_config(cfg0, rig_config)
    grey = _render_sphere_frames(rc.rig, radii, args.seed)
    invalid = np.stack([e.camera.invalid_mask() for e in rc.cameras])
    images = torch.from_numpy(
        np.stack([[normalize_image(g, m, use_rgb=False) for g, m in zip(f, invalid)] for f in grey])
    )
    gt_index = torch.from_numpy(rc.index.invdepth_to_index(1.0 / radii).astype(np.float32))
    test_radii = np.random.default_rng(args.seed + 1).uniform(2.0, 20.0, 2)
    test_images = torch.from_numpy(
        np.stack(
            [
                [normalize_image(g, m, use_rgb=False) for g, m in zip(f, invalid)]
                for f in _render_sphere_frames(rc.rig, test_radii, args.seed + 1)
            ]
        )
    )
    test_gt = torch.from_numpy(rc.index.invdepth_to_index(1.0 / test_radii).astype(np.float32))
    for name, extra in tqdm(FIDELITY_VARIANTS.items(), desc="fidelity variants"):
        cfg = load_config("tiny", base + extra)
        torch.manual_seed(args.seed)
        model, masks = _build_cfg(cfg, rig_config)
        h, w = model.output_erp.shape
        seam_cols = torch.zeros(w, dtype=torch.bool)
        seam_cols[:4] = seam_cols[-4:] = True

        entry = {"overrides": extra, "untrained": _evaluate(model, masks, test_images, test_gt, seam_cols)}
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=2e-3)
        g = torch.Generator().manual_seed(args.seed)
        losses = []
        for _ in tqdm(range(args.fidelity_steps), desc=name, leave=False):
            model.train()
            i = torch.randint(len(images), (2,), generator=g)
            gt = gt_index[i][:, None, None].expand(-1, h, w)
            loss = sequence_loss(
                model(images[i], masks, iters=cfg.model.update.iters),
                gt,
                torch.ones_like(gt, dtype=torch.bool),
                gamma=cfg.loss.gamma,
            ).loss
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        entry["train_loss_first_last10"] = [float(np.mean(losses[:10])), float(np.mean(losses[-10:]))]
        entry["trained"] = _evaluate(model, masks, test_images, test_gt, seam_cols)
        results["variants"][name] = entry
    return results


def fidelity_markdown(r: dict[str, Any]) -> str:
    b = r["blend_single_member_fraction_paper"]
    lines = [
        f"rig `{r['rig']}`, `tiny` preset with CNN context, {r['steps']} AdamW steps (batch 2, lr 2e-3) on 6 "
        f"rendered textured spheres, evaluated on 2 held-out spheres; seam = the 4 output columns on each "
        f"side of 0/360 deg (of 128)",
        "",
        f"paper preset: voxels seen by only one member of the blend: reference {100 * b['reference']:.1f} %, "
        f"target {100 * b['target']:.1f} %",
        "",
        "| variant | untrained 1st-iter border / interior mean index | untrained 1st-iter seam / interior MAE "
        "| trained seam / interior MAE | trained MAE | train loss first10 -> last10 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, e in r["variants"].items():
        u, t = e["untrained"], e["trained"]
        lines.append(
            f"| {name} | {u['first_iteration_border_mean_index']:.1f} / {u['first_iteration_interior_mean_index']:.1f} "
            f"| {u['first_iteration_seam_mae']:.1f} / {u['first_iteration_interior_mae']:.1f} "
            f"| {t['seam_mae']:.2f} / {t['interior_mae']:.2f} | {t['mae']:.2f} "
            f"| {e['train_loss_first_last10'][0]:.2f} -> {e['train_loss_first_last10'][1]:.2f} |"
        )
    return "\n".join(lines)


# -- onnxruntime beside PyTorch eager (docs/perf/model.md, "ONNX Runtime beside PyTorch") -----------
def onnx_latency_benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Batch-1 inference latency of each variant in PyTorch eager and in onnxruntime, in this process at the
    same thread count: the variant is exported with omnids.export (the graph `omnids export` writes, random
    weights), then `--warmup` untimed and `--repeats` timed runs of each (variant, runtime), interleaved. Eager
    runs the exported module itself (omnids.export.ContractModule), so both compute the same thing."""
    import onnxruntime as ort

    from omnids.export import export_model
    from omnids.onnx_model import OnnxRunner

    if args.device != "cpu":
        raise SystemExit("--onnx: CPU only here (the CUDAExecutionProvider needs onnxruntime-gpu)")
    if args.threads:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    results: dict[str, Any] = {
        "preset": args.preset,
        "rig": args.rig,
        "threads": threads,
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "platform": platform.platform(),
        "warmup": args.warmup,
        "repeats": args.repeats,
        "variants": {},
    }
    setups = {}
    for variant in tqdm(args.variants, desc="export", leave=False):
        cfg, model, _ = _build(args.preset, variant, args.rig, args.override)
        exported = export_model(
            model, rig_from_spec(args.rig), args.iters, seed=args.seed, source=f"bench_model {variant}",
            name=f"{args.preset}-{variant}.onnx",
        )  # fmt: skip
        runner = OnnxRunner(exported.info, threads=threads)
        setups[variant] = (exported, runner, exported.feeds())
    runtimes = ("eager", "onnxruntime")
    timings: dict[tuple[str, str], list[tuple[float, float]]] = {(v, r): [] for v in setups for r in runtimes}
    steps = [(v, r, i) for i in range(args.warmup + args.repeats) for v in setups for r in runtimes]
    for variant, runtime, i in tqdm(steps, desc="forwards", leave=False):
        exported, runner, feeds = setups[variant]
        t0, c0 = time.perf_counter(), time.process_time()
        if runtime == "eager":
            with torch.no_grad():
                exported.module(*exported.inputs)
        else:
            runner.run(feeds)
        if i >= args.warmup:
            timings[(variant, runtime)].append(((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3))
    for variant, (exported, runner, _) in setups.items():
        entry: dict[str, Any] = {
            "image_hw": list(exported.module.model.image_hw),
            "output_erp": list(exported.module.model.output_erp.shape),
            "iters": exported.module.iters,
            "onnx_bytes": exported.summary.bytes,
            "export_s": exported.summary.seconds,
            "parity_max_abs_index": exported.summary.parity_max_abs_index,
            "provider": runner.session.get_providers()[0],
        }
        for runtime in runtimes:
            wall = [t[0] for t in timings[(variant, runtime)]]
            cpu = [t[1] for t in timings[(variant, runtime)]]
            entry[runtime] = {
                "median_ms": statistics.median(wall),
                "min_ms": min(wall),
                "all_ms": wall,
                "cpu_median_ms": statistics.median(cpu),
                "cpu_all_ms": cpu,
            }
        entry["onnxruntime_over_eager"] = entry["onnxruntime"]["median_ms"] / entry["eager"]["median_ms"]
        entry["onnxruntime_over_eager_cpu_time"] = (
            entry["onnxruntime"]["cpu_median_ms"] / entry["eager"]["cpu_median_ms"]
        )
        results["variants"][variant] = entry
    return results


def onnx_markdown(r: dict[str, Any]) -> str:
    lines = [
        f"preset `{r['preset']}`, rig `{r['rig']}`, CPU ({r['threads']} threads in both runtimes), torch {r['torch']}, "
        f"onnxruntime {r['onnxruntime']}; {r['repeats']} timed runs after {r['warmup']} untimed, interleaved",
        "",
        "| variant | images | ERP | iterations | PyTorch eager: wall ms median / min, CPU ms | onnxruntime: wall ms "
        "median / min, CPU ms | onnxruntime / eager, wall (CPU) | export s | max abs diff (index) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in r["variants"].items():
        eager, onnx_rt = e["eager"], e["onnxruntime"]
        lines.append(
            f"| {name} | {e['image_hw'][0]}x{e['image_hw'][1]} | {e['output_erp'][0]}x{e['output_erp'][1]} | "
            f"{e['iters']} | {eager['median_ms']:.0f} / {eager['min_ms']:.0f}, {eager['cpu_median_ms']:.0f} | "
            f"{onnx_rt['median_ms']:.0f} / {onnx_rt['min_ms']:.0f}, {onnx_rt['cpu_median_ms']:.0f} | "
            f"{e['onnxruntime_over_eager']:.2f} ({e['onnxruntime_over_eager_cpu_time']:.2f}) | "
            f"{e['export_s']:.0f} | {e['parity_max_abs_index']:.1e} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="small", choices=PRESET_NAMES)
    p.add_argument(
        "--rig",
        default="omnimvs-urban",
        help="rigsim rig preset, config.yaml path, or ring-N (equidistant ring of N cameras); NAME@S resamples "
        "its cameras by S (omnimvs-urban@0.25: the 192x200 images of bench/results_data.sh)",
    )
    p.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="NAME=OVR[,OVR]",
        help="another variant timed in the same run, interleaved: the full model with these overrides "
        "(rig=SPEC switches its rig), e.g. 'seam-zeros=model.erp.seam=zeros' or 'ring6=rig=ring-6'",
    )
    p.add_argument("--variants", nargs="+", default=["full", "distilled"], choices=["full", "distilled"])
    p.add_argument("--device", default="cpu")
    p.add_argument("--amp", default="none", choices=["none", "bf16", "fp16"])
    p.add_argument("--iters", type=int, default=None, help="refinement iterations (default: the preset's)")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--flush-denormal", action="store_true", help="torch.set_flush_denormal(True) (CPU)")
    p.add_argument("--skip-modules", action="store_true", help="latency only (no FLOP / memory pass)")
    p.add_argument(
        "--predict-path",
        action="store_true",
        help="also time every variant with every iteration upsampled (the path `omnids predict` ran before "
        "a29b6a6; it now upsamples only the last), interleaved",
    )
    p.add_argument("--override", nargs="*", default=[], help="dotted config overrides")
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    p.add_argument(
        "--fidelity",
        action="store_true",
        help="instead of timing: the fidelity study of docs/model.md (seam error, short training of "
        "the version-1 / version-2 switches on rendered spheres, tiny preset)",
    )
    p.add_argument("--fidelity-steps", type=int, default=60, help="training steps per variant of --fidelity")
    p.add_argument("--seed", type=int, default=0, help="seed of --fidelity and --train-step (init, inputs)")
    p.add_argument(
        "--train-step",
        action="store_true",
        help="instead of forward latency: time training steps (forward, sequence loss, backward, AdamW step) "
        "of the --step-variant variants, interleaved",
    )
    p.add_argument(
        "--model",
        default="shipped",
        help="--train-step: 'shipped' (the shipped CPU model's config and weights; with --rig omnimvs-urban@0.25, "
        "its training data's size), 'v1' (the version-1 model of the earlier runs of docs/perf/model.md, "
        "on the full-size rig), a model preset or a training recipe (omnids train --config NAME, e.g. cpu-v2 "
        "with --rig omnimvs-urban@0.25) [shipped]",
    )
    p.add_argument("--batch", type=int, default=2, help="--train-step: samples per step [2]")
    p.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="NAME=REV",
        help="--train-step: also load the omnids package of git revision REV as code NAME (timed in this process)",
    )
    p.add_argument(
        "--step-variant",
        action="append",
        default=[],
        metavar="NAME=KEY=VALUE[,...]",
        help="--train-step variant; keys: code (current or a --baseline NAME), threads, iters, amp (none|bf16), "
        f"compile (0|1), without (levers of the current code switched off: {', '.join(LEVERS)}, joined by +); "
        "e.g. 'before=code=base' 'after-1t=threads=1' (the first is the ratios' reference)",
    )
    p.add_argument(
        "--explain",
        action="store_true",
        help="--train-step: also count the graphs and graph breaks of each variant's forward "
        "(torch._dynamo.explain, in the variant's task mode)",
    )
    p.add_argument(
        "--onnx",
        action="store_true",
        help="instead of the module table: latency of each --variants model in PyTorch eager and in onnxruntime "
        "(exported with omnids.export), same process, same thread count (CPU)",
    )
    args = p.parse_args(argv)
    if args.onnx:
        study, table = onnx_latency_benchmark, onnx_markdown
    elif args.train_step:
        study, table = train_step_benchmark, train_step_markdown
    elif args.fidelity:
        study, table = fidelity_study, fidelity_markdown
    else:
        study, table = run, markdown
    results = study(args)
    print(table(results))
    if args.out is not None:
        atomic_write_bytes(args.out, json.dumps(results, indent=2).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
