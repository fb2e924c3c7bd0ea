"""How photo-like are rendered frames? Image statistics of datasets next to a real frame.

For each dataset folder (OmniMVS layout: config.yaml, cam%d/%04d.png) the statistics are computed over
the valid pixels (inside each camera's field of view, from its mask or its camera model) of all the
fisheye images of one frame:

* saturation: mean and standard deviation of HSV saturation (0..1);
* luminance: mean and standard deviation of Rec. 709 luma of the sRGB values (0..1), and the
  64-bin luminance histogram;
* gradient magnitude: the 64-bin histogram of |Sobel(luma)| (0..1 per pixel step, clipped at 0.5);
* power-spectrum slope: the slope of log power against log spatial frequency of the radially
  averaged spectrum of each image's luma (Hann-windowed central 512x512 crop), averaged over the
  cameras (natural images: about -2);
* textureless share: share of valid pixels whose luma standard deviation over a 7x7 window is
  below 0.01 (nothing for stereo matching to hold on to); for rendered folders (which carry
  rigsim_gt/instance_cam%d maps) also the share among the pixels that see geometry, not sky.

The histograms of each dataset are compared with the reference (the first folder given, normally
a real frame) by the Jensen-Shannon distance (0 = same, 1 = disjoint, scipy). Scalars are also given
as the relative difference to the reference.

    .venv/bin/python bench/bench_realism.py REFERENCE_DIR DATASET_DIR [DATASET_DIR ...] \\
        [--frame 1] [--names sunny,urban,...] [--json out.json] [--montage out.jpg]

``--montage`` writes a side-by-side JPEG: one row per dataset, its four fisheyes left to right.

``--render-scenes things,urban,house --render-out DIR`` first renders frame ``--frame`` of each
generator at full resolution (``rigsim render --seed --spp``, one after the other in this process's
children) into ``DIR/<name>``, reporting the wall-clock and CPU seconds of each and their ratios to
the first scene (CPU seconds are the fairer measure on a shared machine), and then compares the
rendered folders too:

    .venv/bin/python bench/bench_realism.py SUNNY_DIR --render-scenes things,urban,house \
        --render-out runs/realism --spp 16 --seed 0 --json runs/realism.json --montage runs/realism.jpg
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial.distance import jensenshannon

from omnicore.errors import UserError
from rigsim.dataset import OmniMVSDataset

HIST_BINS = 64
GRAD_CLIP = 0.5
TEXTURELESS_STD = 0.01
TEXTURELESS_WIN = 7
SPECTRUM_CROP = 512


@dataclass
class FrameStats:
    """Statistics of one frame (all cameras' valid pixels together)."""

    saturation_mean: float
    saturation_std: float
    luminance_mean: float
    luminance_std: float
    spectrum_slope: float
    textureless_share: float
    textureless_share_no_sky: float
    luminance_hist: list[float]
    gradient_hist: list[float]


def luma(rgb01: np.ndarray) -> np.ndarray:
    """Rec. 709 luma of sRGB-encoded values in [0, 1] (no linearisation, as an image viewer sees it)."""
    return rgb01 @ np.array([0.2126, 0.7152, 0.0722])


def saturation(rgb01: np.ndarray) -> np.ndarray:
    """HSV saturation (max - min) / max, 0 where max = 0 (as colorsys / matplotlib define it)."""
    mx, mn = rgb01.max(axis=-1), rgb01.min(axis=-1)
    return np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-12), 0.0)


def spectrum_slope(y: np.ndarray) -> float:
    """Slope of log10 power vs log10 frequency of the radially averaged power spectrum of the central
    SPECTRUM_CROP^2 crop of luma image `y` (Hann window), fitted between 4 cycles/crop and 1/4 Nyquist."""
    h, w = y.shape
    n = min(SPECTRUM_CROP, h, w)
    c = y[(h - n) // 2 : (h - n) // 2 + n, (w - n) // 2 : (w - n) // 2 + n]
    c = (c - c.mean()) * np.outer(np.hanning(n), np.hanning(n))
    p = np.abs(np.fft.fftshift(np.fft.fft2(c))) ** 2
    yy, xx = np.indices(p.shape)
    r = np.hypot(yy - n // 2, xx - n // 2).astype(np.int64)
    radial = np.bincount(r.ravel(), p.ravel()) / np.maximum(np.bincount(r.ravel()), 1)
    f = np.arange(len(radial))
    sel = (f >= 4) & (f <= n // 8)
    slope, _ = np.polyfit(np.log10(f[sel]), np.log10(radial[sel] + 1e-30), 1)
    return float(slope)


def frame_stats(images: list[np.ndarray], valid: list[np.ndarray], sky: list[np.ndarray] | None = None) -> FrameStats:
    """Statistics of uint8 RGB `images` over their `valid` (bool) pixels; `sky` (bool, optional): pixels
    that see no geometry, left out of textureless_share_no_sky (NaN without it)."""
    sats, lums, grads, flat, slopes, flat_geo = [], [], [], [], [], []
    for k, (img, ok) in enumerate(zip(images, valid)):
        rgb = img[..., :3].astype(np.float64) / 255.0
        y = luma(rgb)
        # erode the field-of-view mask so filters do not straddle its edge
        inner = ndimage.binary_erosion(ok, iterations=TEXTURELESS_WIN)
        sats.append(saturation(rgb)[ok])
        lums.append(y[ok])
        g = np.hypot(ndimage.sobel(y, axis=0), ndimage.sobel(y, axis=1)) / 8.0
        grads.append(g[inner])
        m = ndimage.uniform_filter(y, TEXTURELESS_WIN)
        var = np.maximum(ndimage.uniform_filter(y * y, TEXTURELESS_WIN) - m * m, 0.0)
        flat.append(np.sqrt(var)[inner] < TEXTURELESS_STD)
        if sky is not None:
            flat_geo.append(np.sqrt(var)[inner & ~sky[k]] < TEXTURELESS_STD)
        slopes.append(spectrum_slope(y))
    s, lu, gr, fl = (np.concatenate(a) for a in (sats, lums, grads, flat))
    lh, _ = np.histogram(lu, HIST_BINS, (0.0, 1.0))
    gh, _ = np.histogram(np.minimum(gr, GRAD_CLIP), HIST_BINS, (0.0, GRAD_CLIP))
    return FrameStats(
        saturation_mean=float(s.mean()),
        saturation_std=float(s.std()),
        luminance_mean=float(lu.mean()),
        luminance_std=float(lu.std()),
        spectrum_slope=float(np.mean(slopes)),
        textureless_share=float(fl.mean()),
        textureless_share_no_sky=float(np.concatenate(flat_geo).mean()) if sky is not None else float("nan"),
        luminance_hist=(lh / lh.sum()).tolist(),
        gradient_hist=(gh / gh.sum()).tolist(),
    )


def read_frame(root: Path, frame: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(images, valid masks) of every camera of `frame` in the dataset at `root`."""
    ds = OmniMVSDataset.open(root)
    images = [ds.read_image(i, frame) for i in range(ds.num_cameras)]
    valid = [~ds.invalid_mask(i) for i in range(ds.num_cameras)]
    return images, valid


def read_sky(root: Path, frame: int, n_cameras: int) -> list[np.ndarray] | None:
    """Per-camera sky masks (instance 0) from a rendered folder's rigsim_gt/instance_cam%d maps, or None."""
    from PIL import Image

    paths = [root / "rigsim_gt" / f"instance_cam{k + 1}" / f"{frame:05d}.png" for k in range(n_cameras)]
    if not all(p.is_file() for p in paths):
        return None
    return [np.asarray(Image.open(p)) == 0 for p in paths]


SCALARS = (
    "saturation_mean",
    "saturation_std",
    "luminance_mean",
    "luminance_std",
    "spectrum_slope",
    "textureless_share",
    "textureless_share_no_sky",
)


def compare(ref: FrameStats, other: FrameStats) -> dict[str, float]:
    """Relative differences of the scalars and Jensen-Shannon distances of the histograms."""
    out = {}
    for k in SCALARS:
        r, o = getattr(ref, k), getattr(other, k)
        out[f"{k}_rel"] = float((o - r) / abs(r)) if r != 0 and np.isfinite(r) else float("nan")
    out["luminance_hist_js"] = float(jensenshannon(ref.luminance_hist, other.luminance_hist, base=2))
    out["gradient_hist_js"] = float(jensenshannon(ref.gradient_hist, other.gradient_hist, base=2))
    return out


def montage(rows: list[list[np.ndarray]], width_px: int) -> np.ndarray:
    """One row per dataset, its cameras left to right, scaled to `width_px` wide in total."""
    from PIL import Image

    lines = []
    for imgs in rows:
        line = np.concatenate([im[..., :3] for im in imgs], axis=1)
        h = round(line.shape[0] * width_px / line.shape[1])
        lines.append(np.asarray(Image.fromarray(line).resize((width_px, h), Image.LANCZOS)))
    return np.concatenate(lines, axis=0)


def render_scenes(names: list[str], out: Path, frame: int, seed: int, spp: int) -> dict[str, dict[str, float]]:
    """Render `frame` of each generator at full resolution into out/<name>; wall and CPU seconds each."""
    times = {}
    for name in names:
        dest = out / name
        cmd = [
            sys.executable,
            "-m",
            "omnirig.cli.rigsim",
            "render",
            "--scene",
            name,
            "--frames",
            str(frame),
            "--out",
            str(dest),
            "--seed",
            str(seed),
            "--spp",
            str(spp),
            "--no-progress",
        ]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        times[name] = {"wall_s": wall, "cpu_s": cpu}
        print(f"rendered {name}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    first = names[0]
    for name in names:
        times[name]["wall_ratio"] = times[name]["wall_s"] / times[first]["wall_s"]
        times[name]["cpu_ratio"] = times[name]["cpu_s"] / times[first]["cpu_s"]
        print(f"{name:<10} wall {times[name]['wall_ratio']:.2f}x, CPU {times[name]['cpu_ratio']:.2f}x {first}")
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="Image statistics (saturation, luminance, gradients, spectrum slope, textureless "
        "share) of the fisheye images of one frame of each dataset, compared with the first "
        "(reference) dataset, e.g. a real Sunny frame."
    )
    ap.add_argument("reference", type=Path, help="reference dataset folder (config.yaml + cam%%d/%%04d.png)")
    ap.add_argument("datasets", type=Path, nargs="*", help="dataset folders to compare with it")
    ap.add_argument(
        "--render-scenes",
        default=None,
        help="comma-separated generators to render first at full resolution and compare too",
    )
    ap.add_argument(
        "--render-out",
        type=Path,
        default=Path("runs/realism"),
        help="where --render-scenes writes (default runs/realism)",
    )
    ap.add_argument("--seed", type=int, default=0, help="--render-scenes seed (default 0)")
    ap.add_argument("--spp", type=int, default=16, help="--render-scenes samples per pixel (default 16)")
    ap.add_argument("--frame", type=int, default=1, help="frame number in every folder (default: 1)")
    ap.add_argument("--reference-frame", type=int, default=None, help="frame of the reference (default: --frame)")
    ap.add_argument("--names", default=None, help="comma-separated labels, reference first (default: folder names)")
    ap.add_argument("--json", type=Path, default=None, help="write all numbers to this JSON file")
    ap.add_argument("--montage", type=Path, default=None, help="write a side-by-side JPEG of all the frames")
    ap.add_argument("--montage-width", type=int, default=1600, help="montage width in pixels (default: 1600)")
    args = ap.parse_args(argv)
    timing = None
    rendered: list[Path] = []
    if args.render_scenes:
        names_r = [n for n in args.render_scenes.split(",") if n]
        timing = render_scenes(names_r, args.render_out, args.frame, args.seed, args.spp)
        rendered = [args.render_out / n for n in names_r]
    roots = [args.reference, *args.datasets, *rendered]
    if len(roots) < 2:
        print("error: give at least one dataset folder or --render-scenes", file=sys.stderr)
        return 2
    names = args.names.split(",") if args.names else [r.name for r in roots]
    if len(names) != len(roots):
        print(f"error: --names: expected {len(roots)} labels, got {len(names)}", file=sys.stderr)
        return 2
    stats, frames = [], []
    try:
        for i, root in enumerate(roots):
            frame = args.reference_frame if (i == 0 and args.reference_frame) else args.frame
            images, valid = read_frame(root, frame)
            frames.append(images)
            stats.append(frame_stats(images, valid, read_sky(root, frame, len(images))))
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    report = {"reference": names[0], "frame": args.frame, "stats": {}, "vs_reference": {}, "render_times": timing}
    head = f"{'':<26}" + "".join(f"{n:>14}" for n in names)
    print(head)
    for k in SCALARS:
        print(f"{k:<26}" + "".join(f"{getattr(s, k):>14.4f}" for s in stats))
    for n, s in zip(names, stats):
        report["stats"][n] = asdict(s)
    print("relative to", names[0])
    cmp = [compare(stats[0], s) for s in stats[1:]]
    for k in [*(f"{k}_rel" for k in SCALARS), "luminance_hist_js", "gradient_hist_js"]:
        print(f"{k:<30}" + " " * 10 + "".join(f"{c[k]:>14.3f}" for c in cmp))
    for n, c in zip(names[1:], cmp):
        report["vs_reference"][n] = c
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    if args.montage:
        from PIL import Image

        Image.fromarray(montage(frames, args.montage_width)).save(args.montage, quality=85)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
