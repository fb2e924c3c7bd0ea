"""Image noise of rendered frames, with and without denoising, against a converged reference.

Per scene family (things, house, urban sunny / cloudy / sunset, stress), frame 1 of base seed `--seed`,
rig omnimvs-urban at `--scale` (0.25: 4 x 192 x 200):

* PSNR (dB, 8-bit sRGB, pixels inside the field of view) of two `--crop`-pixel square windows (cameras 1
  and 3, halfway from the image centre to the edge of the field of view) against a converged reference of
  those windows: `--ref-spp` samples per pixel, not denoised, rendered through cameras that are exactly
  those windows (same rays, same pixel filter). Only the
  window is rendered at the reference spp: the whole rig at 1024 spp costs too much CPU on a shared
  machine. The frames under test are the whole rig rendered as `rigsim render` renders it (each camera
  denoised as a whole image), then cropped.
* noise estimate (Immerkaer 1996: sigma = sqrt(pi / 2) / 6 x mean |I * [[1,-2,1],[-2,4,-2],[1,-2,1]]|), grey
  0-255, every image area-resized to 200 x 192, the outer 15 % of the fisheye radius left out, mean of
  the cameras; also for the real frames `--real` (texture counts as noise too: an upper bound).
* CPU seconds (`time.process_time`: every thread of this process; wall clock too, in the JSON; after a
  warm-up render that compiles the kernels) of the radiance and of the denoiser, and the lowest spp whose denoised PSNR reaches plain `--plain-spp`'s
  ("time to reach the PSNR of plain 64 spp"). Plain `--plain-spp` is rendered on the windows only (its
  PSNR); its whole-rig CPU time is the measured plain `--default-spp` whole-rig one x the spp ratio (path
  tracing time is linear in spp), which saves rendering the whole rig at 64 spp.

Prints a markdown table (also to `--md`), writes `--json` and side-by-side crops (`--crops`: noisy at the
default spp, denoised at the default spp, reference; one row per family).

    nice -n 10 .venv/bin/python bench/bench_noise.py --scale 0.25 --md runs/noise.md \\
        --json runs/noise.json --crops docs/img/noise_crops.png
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FAMILIES = {
    "things": ("things", {}),
    "house": ("house", {}),
    "urban sunny": ("urban", {"weather": "sunny"}),
    "urban cloudy": ("urban", {"weather": "cloudy"}),
    "urban sunset": ("urban", {"weather": "sunset"}),
    "stress": ("stress", {}),
}
NOISE_SIZE_WH = (200, 192)
NOISE_INNER_FRACTION = 0.85
IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)


# --------------------------------------------------------------------------------------------------
# measures
# --------------------------------------------------------------------------------------------------
def inner_fov_mask(invalid: np.ndarray, fraction: float = NOISE_INNER_FRACTION) -> np.ndarray:
    """(H, W) bool: pixels within `fraction` of the fisheye radius (radius and centre of the valid disc)."""
    valid = ~np.asarray(invalid, bool)
    rows, cols = np.nonzero(valid)
    r_px = math.sqrt(valid.sum() / math.pi)
    cy, cx = rows.mean(), cols.mean()
    yy, xx = np.mgrid[: valid.shape[0], : valid.shape[1]]
    return valid & (np.hypot(yy - cy, xx - cx) < fraction * r_px)


def immerkaer_sigma(grey: np.ndarray, mask: np.ndarray) -> float:
    """Immerkaer's noise standard deviation (grey levels) over the pixels whose 3x3 window lies in `mask`."""
    from scipy import ndimage

    lap = ndimage.convolve(np.asarray(grey, np.float64), IMMERKAER, mode="nearest")
    inside = ndimage.binary_erosion(mask, np.ones((3, 3), bool))
    return float(math.sqrt(math.pi / 2.0) / 6.0 * np.abs(lap[inside]).mean())


def noise_estimate(images: list[np.ndarray], invalid: list[np.ndarray]) -> float:
    """Mean over cameras of `immerkaer_sigma` of the grey image, area-resized to 200 x 192."""
    import cv2

    out = []
    for img, inv in zip(images, invalid):
        grey = img if img.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
        small = cv2.resize(grey.astype(np.float32), NOISE_SIZE_WH, interpolation=cv2.INTER_AREA)
        keep = cv2.resize(inner_fov_mask(inv).astype(np.float32), NOISE_SIZE_WH, interpolation=cv2.INTER_AREA)
        out.append(immerkaer_sigma(small, keep > 0.999))
    return float(np.mean(out))


def psnr_db(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> float:
    diff = a.astype(np.float64)[valid] - b.astype(np.float64)[valid]
    mse = float(np.mean(diff**2))
    return float("inf") if mse == 0 else 10.0 * math.log10(255.0**2 / mse)


def real_noise(root: Path) -> float:
    from rigsim.dataset import OmniMVSDataset

    ds = OmniMVSDataset.open(root)
    frame = ds.frames()[0]
    images = ds.read_images(frame)
    return noise_estimate(images, [ds.invalid_mask(k) for k in range(ds.num_cameras)])


# --------------------------------------------------------------------------------------------------
# the crop camera: a window of a camera, same rays
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WindowCamera:
    """Pixels [x0, x0 + w) x [y0, y0 + h) of `base` as a camera of their own (for the reference render)."""

    base: object
    x0: int
    y0: int
    w: int
    h: int

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.h, self.w)

    def pixel_to_ray(self, pix):
        return self.base.pixel_to_ray(np.asarray(pix, np.float64) + np.array([self.x0, self.y0], np.float64))


def crop_window(cam, size_px: int) -> tuple[int, int]:
    """(x0, y0) of a size_px square halfway between the image centre and the right edge of the valid disc."""
    valid = ~cam.invalid_mask()
    rows, cols = np.nonzero(valid)
    cy, cx = rows.mean(), cols.mean()
    r_px = math.sqrt(valid.sum() / math.pi)
    x0 = int(round(cx + 0.5 * r_px - size_px / 2))
    y0 = int(round(cy - size_px / 2))
    h, w = cam.image_size
    return min(max(x0, 0), w - size_px), min(max(y0, 0), h - size_px)


def markdown_table(rows: list[dict], real: dict[str, float], d: int, p: int, spp_list: str) -> str:
    """The docs table: one row per family (default spp `d`, plain spp `p`), then the real frames."""
    sunny = next((v for k, v in real.items() if "sunny" in k), None)
    lines = [
        f"| family | PSNR {d} spp plain (dB) | PSNR {d} spp + OIDN (dB) | PSNR {p} spp plain (dB) | noise {d} spp plain "
        f"| noise {d} spp + OIDN | noise + OIDN / real Sunny | CPU s {d} spp plain | CPU s {d} spp + OIDN (OIDN) "
        f"| spp + OIDN reaching plain {p} spp | its CPU time / plain {p} spp's |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        r = row["runs"]
        a, b, c = r[f"none@{d}"], r[f"oidn@{d}"], row["plain"]
        ratio = f"{b['noise'] / sunny:.2f}" if sunny else "n/a"
        reach = row["reach_plain"]
        reach_ratio = f"{reach['ratio']:.2f}" if reach else "-"
        cpu_b = b["radiance_cpu_seconds"] + b["denoise_cpu_seconds"]
        lines.append(
            f"| {row['family']} | {a['psnr_db']:.1f} | {b['psnr_db']:.1f} | {c['psnr_db']:.1f} | {a['noise']:.1f} "
            f"| {b['noise']:.1f} | {ratio} | {a['radiance_cpu_seconds']:.1f} | {cpu_b:.1f} "
            f"({b['denoise_cpu_seconds']:.1f}) | {reach['spp'] if reach else 'none of ' + spp_list} | {reach_ratio} |"
        )
    for k, v in real.items():
        ratio = f"{v / sunny:.2f}" if sunny else "n/a"
        lines.append(f"| real frame: {Path(k).name} | | | | {v:.1f} | | {ratio} | | | | |")
    return "\n".join(lines) + "\n"


def merge(jsons: list[Path], crop_pngs: list[Path], md_out: Path | None, crops_out: Path | None) -> str:
    """Join the outputs of runs over parts of the families (run side by side: same numbers, less wall time)."""
    from omnicore.files import atomic_write_bytes
    from rigsim.dataset import encode_png, read_png

    docs = [json.loads(Path(j).read_text()) for j in jsons]
    rows = [r for doc in docs for r in doc["families"]]
    real = {k: v for doc in docs for k, v in doc["real"].items()}
    m = docs[0]["meta"]
    md = markdown_table(rows, real, m["default_spp"], m["plain_spp"], m["spp"])
    if md_out:
        atomic_write_bytes(md_out, md.encode())
    if crops_out:
        atomic_write_bytes(crops_out, encode_png(np.concatenate([read_png(c) for c in crop_pngs], axis=0)))
    return md


# --------------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=0.25, help="rig omnimvs-urban scale (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="base scene seed; frame 1 is rendered (default: 0)")
    ap.add_argument("--families", default=",".join(FAMILIES), help="comma list of %(default)s")
    ap.add_argument("--spp", default="4,16", help="denoised spp to measure (default: %(default)s)")
    ap.add_argument("--default-spp", type=int, default=16, help="the default settings' spp (default: 16)")
    ap.add_argument("--plain-spp", type=int, default=64, help="plain spp to beat (default: %(default)s)")
    ap.add_argument("--ref-spp", type=int, default=1024, help="reference spp (default: %(default)s)")
    ap.add_argument("--crop", type=int, default=48, help="reference window side, pixels (default: %(default)s)")
    ap.add_argument("--real", action="append", type=Path, default=[], help="real dataset folder (repeatable)")
    ap.add_argument("--md", type=Path, help="write the markdown table here")
    ap.add_argument("--json", type=Path, help="write every number here")
    ap.add_argument("--crops", type=Path, help="write the side-by-side crops (PNG) here")
    ap.add_argument("--merge", nargs="+", type=Path, help="render nothing: join these --json outputs into --md")
    ap.add_argument("--merge-crops", nargs="*", type=Path, default=[], help="with --merge: crop PNGs to stack")
    args = ap.parse_args(argv)
    if args.merge:
        print(merge(args.merge, args.merge_crops, args.md, args.crops))
        return 0

    from tqdm import tqdm

    from omnicore.files import atomic_write_bytes
    from rigsim import Rig, load_rig
    from rigsim.dataset import encode_png
    from rigsim.render.frame import RenderSettings, RigRenderer, radiance_to_srgb8, spp_passes
    from rigsim.render.generate import SceneSource, frame_seeds
    from rigsim.render.sensor import make_rig_sensor
    from rigsim.render.translate import scene_to_mitsuba
    from rigsim.render.variant import mitsuba

    real = {str(p): real_noise(p) for p in args.real}  # first: a wrong folder fails before any rendering
    mi = mitsuba()
    rig = load_rig("omnimvs-urban").scaled(args.scale).rig
    invalid = [c.invalid_mask() for c in rig.cameras]
    # the reference windows: one square in camera 1 and one in camera 3 (a rig needs two cameras)
    ref_cams = (0, 2)
    wins, window_cams = [], []
    for k in ref_cams:
        x0, y0 = crop_window(rig.cameras[k], args.crop)
        wins.append((slice(y0, y0 + args.crop), slice(x0, x0 + args.crop)))
        window_cams.append(WindowCamera(rig.cameras[k], x0, y0, args.crop, args.crop))
    ref_sensor = make_rig_sensor(Rig(tuple(window_cams), tuple(rig.poses[k] for k in ref_cams)))
    ref_integrator = mi.load_dict({"type": "path", "max_depth": 8, "rr_depth": 5, "hide_emitters": False})
    spps = sorted({int(s) for s in args.spp.split(",")} | {args.default_spp})
    renderers = {("oidn", s): RigRenderer(rig, RenderSettings(spp=s, denoise="oidn")) for s in spps}
    renderers[("none", args.default_spp)] = RigRenderer(rig, RenderSettings(spp=args.default_spp, denoise="none"))
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    rows, crops = [], []

    def render_windows(ms, spp: int, seed: int) -> list[np.ndarray]:
        """8-bit sRGB of the reference windows, plain path tracing at `spp`."""
        film = None
        for n, pass_seed in spp_passes(spp, seed):
            part = np.asarray(
                mi.render(ms.scene, sensor=ref_sensor.sensor, integrator=ref_integrator, spp=n, seed=pass_seed),
                np.float32,
            )
            film = part * np.float32(n / spp) if film is None else film + part * np.float32(n / spp)
        return [radiance_to_srgb8(f, ms.film_gain) for f in ref_sensor.crop_all(film)]

    for name in tqdm(families, desc="families", file=sys.stderr):
        generator, params = FAMILIES[name]
        rng, mseed = frame_seeds(args.seed, 1)
        scene = SceneSource(generator, params).build(rng, load_rig("omnimvs-urban").rig.radius_m())
        ms = scene_to_mitsuba(scene)
        t = time.perf_counter()
        refs = render_windows(ms, args.ref_spp, mseed ^ 0x5EED)  # other samples than the frames under test
        t_ref = time.perf_counter() - t
        valid = np.concatenate([~invalid[k][w] for k, w in zip(ref_cams, wins)], axis=1)
        ref = np.concatenate(refs, axis=1)
        row = {"family": name, "reference_seconds": t_ref, "runs": {}}
        plain_win = np.concatenate(render_windows(ms, args.plain_spp, mseed), axis=1)
        # warm-up: Dr.Jit compiles each integrator's kernel once per scene, OIDN loads its weights once per
        # process; neither belongs in the timings (a dataset renders many frames)
        for mode in ("none", "oidn"):
            warm = RigRenderer(rig, RenderSettings(spp=1, denoise=mode))
            warm.images_from_film(warm.render_film(ms, mseed), ms.film_gain)
        for (mode, s), renderer in renderers.items():
            t, c = time.perf_counter(), time.process_time()
            films = renderer.render_film(ms, mseed)
            t_rad, c_rad = time.perf_counter() - t, time.process_time() - c
            t, c = time.perf_counter(), time.process_time()
            images = renderer.images_from_film(films, ms.film_gain)  # the denoiser (if any) and the sRGB encoding
            t_dn, c_dn = time.perf_counter() - t, time.process_time() - c
            row["runs"][f"{mode}@{s}"] = {
                "spp": s,
                "denoise": mode,
                "psnr_db": psnr_db(np.concatenate([images[k][w] for k, w in zip(ref_cams, wins)], 1), ref, valid),
                "noise": noise_estimate(images, invalid),
                "radiance_seconds": t_rad,  # wall clock
                "denoise_seconds": t_dn,  # wall clock, denoiser + sRGB encoding
                "radiance_cpu_seconds": c_rad,  # CPU seconds of this process (every thread): the fair measure
                "denoise_cpu_seconds": c_dn,
            }
            if (mode, s) in (("none", args.default_spp), ("oidn", args.default_spp)):
                row[f"crop_{mode}"] = images[ref_cams[0]][wins[0]]
        # plain --plain-spp: PSNR measured on the windows; whole-rig time = spp ratio x the measured plain
        # --default-spp whole-rig time (radiance time is linear in spp; see docs/scenes.md)
        plain_d = row["runs"][f"none@{args.default_spp}"]
        plain = {
            "spp": args.plain_spp,
            "psnr_db": psnr_db(plain_win, ref, valid),
            "cpu_seconds_estimated": plain_d["radiance_cpu_seconds"] * args.plain_spp / args.default_spp,
        }
        row["plain"] = plain
        reach = [r for r in row["runs"].values() if r["denoise"] == "oidn" and r["psnr_db"] >= plain["psnr_db"]]
        best = min(reach, key=lambda r: r["radiance_cpu_seconds"] + r["denoise_cpu_seconds"]) if reach else None
        row["reach_plain"] = (
            None
            if best is None
            else {
                "spp": best["spp"],
                "cpu_seconds": best["radiance_cpu_seconds"] + best["denoise_cpu_seconds"],
                "ratio": (best["radiance_cpu_seconds"] + best["denoise_cpu_seconds"]) / plain["cpu_seconds_estimated"],
            }
        )
        crops.append(np.concatenate([row.pop("crop_none"), row.pop("crop_oidn"), refs[0]], axis=1))
        rows.append(row)
        tqdm.write(json.dumps({k: v for k, v in row.items() if k != "runs"} | {"runs": row["runs"]}), file=sys.stderr)

    md = markdown_table(rows, real, args.default_spp, args.plain_spp, args.spp)
    print(md)
    meta = {
        "scale": args.scale,
        "seed": args.seed,
        "ref_spp": args.ref_spp,
        "windows": [[k + 1, w[1].start, w[0].start, args.crop] for k, w in zip(ref_cams, wins)],
        "default_spp": args.default_spp,
        "plain_spp": args.plain_spp,
        "spp": args.spp,
        "variant": mi.variant(),
        "threads": __import__("drjit").thread_count(),
        "load": os.getloadavg()[0],
    }
    if args.md:
        atomic_write_bytes(args.md, md.encode())
    if args.json:
        atomic_write_bytes(
            args.json, (json.dumps({"meta": meta, "families": rows, "real": real}, indent=1) + "\n").encode()
        )
    if args.crops:
        sheet = np.concatenate(crops, axis=0)
        atomic_write_bytes(args.crops, encode_png(sheet))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
