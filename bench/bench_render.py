"""Renderer benchmarks (results in docs/perf/render.md; nothing here is asserted by the tests).

1. Radiance throughput, samples/s (camera pixels x spp / s), all in one process and interleaved:
   * `rig`           the rig sensor: every camera on one film, one `mi.render` (what `rigsim render` uses)
   * `per_camera`    the same sensor class, one film and one `mi.render` per camera
   * `pinhole_table` the rig sensor class fed the rays of a pinhole camera (one camera, same pixel count):
                     the same rays as Mitsuba's perspective sensor, so the ratio to `perspective` isolates
                     the cost of the Python sensor itself
   * `perspective`   Mitsuba's own `perspective` sensor at the rig origin, same pixel count, same spp
   On an isotropic scene (the rig inside a textured sphere: every ray costs the same wherever it
   points) and on a generated scene (`--scene`, where fisheye and pinhole rays see different things).
2. Ground-truth pass (ERP inverse depth, ids, normals, visibility of every camera, back faces, thin)
   against the bare `scene.ray_intersect` of the same rays (the ERP rays, then the rays from each camera
   to the ERP points inside its FOV), rays built from numpy and hits evaluated, nothing else.
3. `--full-frame`: seconds for one full-resolution frame (4 x 768 x 800 at 16 spp plus ground truth,
   encoded and written), with its breakdown.

    .venv/bin/python bench/bench_render.py                      # sections 1-2, scale 0.5, 8 spp
    .venv/bin/python bench/bench_render.py --full-frame --json runs/bench_render.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _pinhole_sensor(mi, height: int, width: int, fov_x_deg: float):
    """The rig sensor class with a one-camera table holding pinhole rays at the origin."""
    from rigsim.render.sensor import SENSOR_PLUGIN, FilmLayout, PixelFilter, sensor_class

    sensor_class(mi.variant())
    layout = FilmLayout(((height, width),), gap_px=1, margin_px=2)
    m = layout.margin_px
    f = (width / 2) / math.tan(math.radians(fov_x_deg) / 2)
    rows, cols = np.meshgrid(np.arange(-m, height + m), np.arange(-m, width + m), indexing="ij")
    d = np.stack([(cols + 0.5 - width / 2) / f, (rows + 0.5 - height / 2) / f, np.ones_like(cols, float)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    table = np.concatenate([d, np.ones(d.shape[:2] + (1,))], -1).astype(np.float32)
    s = mi.load_dict(
        {
            "type": SENSOR_PLUGIN,
            "film": {
                "type": "hdrfilm",
                "width": layout.film_width,
                "height": layout.film_height,
                "pixel_format": "rgb",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent"},
        }
    )
    s.configure(layout, table, np.zeros((1, 3)), PixelFilter())
    return s


def _perspective_sensor(mi, height: int, width: int, fov_x_deg: float):
    return mi.load_dict(
        {
            "type": "perspective",
            "fov": fov_x_deg,
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, -1, 0]),
            "film": {
                "type": "hdrfilm",
                "width": width,
                "height": height,
                "pixel_format": "rgb",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent"},
        }
    )


def _camera_sensors(mi, rig, pixel_filter):
    """One sensor (film) per camera, built from the same layout and ray table as the rig sensor."""
    from rigsim.render.sensor import SENSOR_PLUGIN, FilmLayout, build_ray_table

    full = FilmLayout.for_rig(rig, pixel_filter)
    table, origins = build_ray_table(rig, full)
    m = full.margin_px
    out = []
    for k, (h, w) in enumerate(full.sizes):
        layout = FilmLayout(((h, w),), gap_px=1, margin_px=m)
        x0 = full.table_x0[k]
        s = mi.load_dict(
            {
                "type": SENSOR_PLUGIN,
                "film": {"type": "hdrfilm", "width": w, "height": h, "pixel_format": "rgb", "rfilter": {"type": "box"}},
                "sampler": {"type": "independent"},
            }
        )
        s.configure(
            layout, np.ascontiguousarray(table[: h + 2 * m, x0 : x0 + w + 2 * m]), origins[k : k + 1], pixel_filter
        )
        out.append(s)
    return out


def bench_radiance(mi, rig, scene, spp: int, repeats: int, label: str) -> dict:
    from rigsim.render.sensor import PixelFilter, make_rig_sensor
    from rigsim.render.translate import scene_to_mitsuba

    ms = scene_to_mitsuba(scene)
    integrator = mi.load_dict({"type": "path", "max_depth": 8, "rr_depth": 5})
    rs = make_rig_sensor(rig, PixelFilter())
    cams = _camera_sensors(mi, rig, PixelFilter())
    pixels = rs.layout.useful_pixels()
    h = rs.layout.film_height
    w = pixels // h  # same pixel count as the rig for the pinhole films
    pin = _pinhole_sensor(mi, h, w, 90.0)
    persp = _perspective_sensor(mi, h, w, 90.0)

    def run(sensor):
        return lambda: np.asarray(mi.render(ms.scene, sensor=sensor, integrator=integrator, spp=spp, seed=1))

    def run_cams():
        for s in cams:
            np.asarray(mi.render(ms.scene, sensor=s, integrator=integrator, spp=spp, seed=1))

    cases = {"rig": run(rs.sensor), "per_camera": run_cams, "pinhole_table": run(pin), "perspective": run(persp)}
    for fn in cases.values():  # compile every kernel first
        fn()
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):  # interleaved, so that load from other processes hits every case alike
        for k, fn in cases.items():
            times[k] += _timed(fn, 1)
    samples = pixels * spp
    res = {
        k: {
            "seconds_median": statistics.median(v),
            "seconds": v,
            "msamples_per_s": samples / statistics.median(v) / 1e6,
        }
        for k, v in times.items()
    }
    res["ratio_rig_to_perspective"] = res["rig"]["msamples_per_s"] / res["perspective"]["msamples_per_s"]
    res["ratio_pinhole_table_to_perspective"] = (
        res["pinhole_table"]["msamples_per_s"] / res["perspective"]["msamples_per_s"]
    )
    res["ratio_per_camera_to_rig"] = res["per_camera"]["msamples_per_s"] / res["rig"]["msamples_per_s"]
    res.update(
        scene=label,
        pixels=pixels,
        spp=spp,
        film=f"{rs.layout.film_width}x{rs.layout.film_height}",
        wasted_film_fraction=1 - pixels / rs.layout.film_pixels(),
    )
    return res


def bench_ground_truth(mi, rig, scene, erp, repeats: int) -> dict:
    import drjit as dr

    from rigsim.render.groundtruth import GroundTruthSettings, RigRays, erp_ground_truth, fisheye_ground_truth
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    ms = scene_to_mitsuba(scene)
    caster = RayCaster(ms)
    rays = RigRays.build(rig, erp, fisheye=True)
    settings = GroundTruthSettings(erp)
    gt = erp_ground_truth(caster, rig, rays, settings)  # warm-up (and the visibility rays for the baseline)
    dirs = rays.erp_dirs.reshape(-1, 3)
    pts = (dirs / np.where(gt.invdepth > 0, gt.invdepth, np.inf).reshape(-1, 1))[gt.hit.ravel()]
    vis_rays = []
    for k, cam in enumerate(rig.cameras):
        pix, ok = rig.project(pts, k)
        p = pts[ok & cam.in_image(pix)]
        c = rig.poses[k].centre_m
        d = p - c
        vis_rays.append((c, d / np.linalg.norm(d, axis=1, keepdims=True)))

    def intersect(o, d):
        ray = mi.Ray3f(
            mi.Point3f(np.broadcast_to(o, d.shape).T.astype(np.float32)), mi.Vector3f(d.T.astype(np.float32))
        )
        si = ms.scene.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal, coherent=False)
        t, shape = si.t, dr.reinterpret_array(mi.UInt32, si.shape)
        dr.eval(t, shape, si.n)
        np.asarray(t), np.asarray(shape)

    def test(o, d):
        ray = mi.Ray3f(mi.Point3f(*(float(v) for v in o)), mi.Vector3f(d.T.astype(np.float32)))
        np.asarray(ms.scene.ray_test(ray, coherent=False))

    def bare_intersect():
        intersect(np.zeros(3), dirs)
        for c, d in vis_rays:
            intersect(c, d)

    def bare_test():
        intersect(np.zeros(3), dirs)
        for c, d in vis_rays:
            test(c, d)

    def ours():
        erp_ground_truth(caster, rig, rays, settings)

    fish_dirs = [(o, d.reshape(-1, 3)) for o, d in zip(rays.cam_origins, rays.cam_dirs)]

    def bare_fisheye():
        for o, d in fish_dirs:
            intersect(o, d)

    def ours_fisheye():
        fisheye_ground_truth(caster, rays)

    cases = {
        "ours_erp": ours,
        "bare_intersect": bare_intersect,
        "bare_intersect_plus_test": bare_test,
        "ours_fisheye": ours_fisheye,
        "bare_fisheye": bare_fisheye,
    }
    for fn in cases.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):
        for k, fn in cases.items():
            times[k] += _timed(fn, 1)
    med = {k: statistics.median(v) for k, v in times.items()}
    n_vis = sum(len(d) for _, d in vis_rays)
    return {
        "erp": f"{erp.height}x{erp.width}",
        "erp_rays": len(dirs),
        "visibility_rays": n_vis,
        "fisheye_rays": sum(len(d) for _, d in fish_dirs),
        "seconds_median": med,
        "seconds": times,
        "ratio_bare_intersect_to_ours": med["bare_intersect"] / med["ours_erp"],
        "ratio_bare_intersect_plus_test_to_ours": med["bare_intersect_plus_test"] / med["ours_erp"],
        "ratio_bare_to_ours_fisheye": med["bare_fisheye"] / med["ours_fisheye"],
    }


def bench_full_frame(scene_name: str, spp: int, seed: int) -> dict:
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, render_dataset

    with tempfile.TemporaryDirectory() as tmp:
        job = DatasetJob(
            out=Path(tmp) / "frame",
            rig_source="omnimvs-urban",
            scene=SceneSource(scene_name),
            frames=(1, 2),
            seed=seed,
            settings=RenderSettings(spp=spp),
            progress=False,
        )
        import rigsim.render.generate as gen

        timings = []
        real = gen._run_frame

        def keep(frame):
            out = real(frame)
            timings.append({"frame": frame, "seconds": out.seconds, **out.timings})
            return out

        gen._run_frame = keep
        try:
            t0 = time.perf_counter()
            summary = render_dataset(job, log=lambda m: None)
            total = time.perf_counter() - t0
        finally:
            gen._run_frame = real
        size = sum(p.stat().st_size for p in (Path(tmp) / "frame").rglob("*") if p.is_file())
    return {
        "scene": scene_name,
        "spp": spp,
        "frames": timings,
        "total_seconds_incl_setup": total,
        "ok": summary.ok,
        "bytes_written": size,
        "variant": summary.variant,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=0.5, help="rig scale for sections 1-2 (default 0.5)")
    ap.add_argument("--spp", type=int, default=8, help="spp for section 1 (default 8)")
    ap.add_argument("--scene", default="things", help="generated scene (default things)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--full-frame", action="store_true", help="also time full-resolution frames (minutes)")
    ap.add_argument("--full-spp", type=int, default=16)
    ap.add_argument("--only", choices=("radiance", "gt"), default=None, help="run one section only")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)

    import scenes
    from rigsim import ERP_PRESETS, load_rig
    from rigsim.render.variant import mitsuba

    mi = mitsuba()
    rig = load_rig("omnimvs-urban").scaled(args.scale).rig
    iso = scenes.build_scene("analytic", {"shape": "sphere", "sphere_radius_m": 6.0}, np.random.default_rng(0))
    gen_scene = scenes.build_scene(args.scene, None, np.random.default_rng(0))
    out = {
        "machine": {
            "cpus": os.cpu_count(),
            "load_avg_start": os.getloadavg(),
            "python": platform.python_version(),
            "variant": mi.variant(),
        },
        "scale": args.scale,
    }
    print(
        f"variant {mi.variant()}, rig omnimvs-urban x{args.scale}, {args.spp} spp, load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    out["radiance"] = (
        []
        if args.only == "gt"
        else [
            bench_radiance(mi, rig, iso, args.spp, args.repeats, "analytic sphere (isotropic)"),
            bench_radiance(mi, rig, gen_scene, args.spp, args.repeats, args.scene),
        ]
    )
    for r in out["radiance"]:
        print(
            f"radiance [{r['scene']}] {r['pixels']} px x {r['spp']} spp: "
            + ", ".join(
                f"{k} {r[k]['msamples_per_s']:.2f} Ms/s" for k in ("rig", "per_camera", "pinhole_table", "perspective")
            )
            + f"; rig/perspective {r['ratio_rig_to_perspective']:.3f}, pinhole_table/perspective "
            f"{r['ratio_pinhole_table_to_perspective']:.3f}",
            flush=True,
        )
    if args.only == "radiance":
        args.json and args.json.write_text(json.dumps(out, indent=1))
        return 0
    out["ground_truth"] = bench_ground_truth(mi, rig, gen_scene, ERP_PRESETS["full"], args.repeats)
    g = out["ground_truth"]
    print(
        f"ground truth [{args.scene}] ERP {g['erp']} + {g['visibility_rays']} visibility rays: ours "
        f"{g['seconds_median']['ours_erp']:.3f} s, bare intersect {g['seconds_median']['bare_intersect']:.3f} s "
        f"(ratio {g['ratio_bare_intersect_to_ours']:.2f}), bare intersect+test "
        f"{g['seconds_median']['bare_intersect_plus_test']:.3f} s (ratio {g['ratio_bare_intersect_plus_test_to_ours']:.2f}); "
        f"fisheye maps {g['fisheye_rays']} rays: ratio {g['ratio_bare_to_ours_fisheye']:.2f}",
        flush=True,
    )
    if args.full_frame:
        out["full_frame"] = bench_full_frame(args.scene, args.full_spp, 0)
        for f in out["full_frame"]["frames"]:
            print(
                f"full frame {f['frame']} [{args.scene}, 4x768x800, {args.full_spp} spp]: {f['seconds']:.1f} s = "
                + ", ".join(f"{k} {v:.2f}" for k, v in f.items() if k not in ("frame", "seconds")),
                flush=True,
            )
    out["machine"]["load_avg_end"] = os.getloadavg()
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
