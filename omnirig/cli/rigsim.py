"""`rigsim`: render multi-fisheye datasets in the OmniMVS layout, and inspect rigs.

Thin command-line layer: every subcommand parses its options and calls a function of
`rigsim.render` (or the rig contract). Run `rigsim <command> --help` for the details.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

from omnicore.cli import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, add_deprecated_alias, run_main
from omnicore.errors import UserError
from omnirig.cli import refuse_out_in_dataset

EXAMPLES = """\
first steps:
  rigsim doctor                                   which Mitsuba variant will render, and why
  rigsim scenes                                   the scene generators and their parameters
  rigsim info omnimvs-urban                       cameras, fields of view, baselines of a rig
  rigsim masks omnimvs-urban --out runs/masks     mask%d.png, config.yaml and an ERP coverage map
  rigsim preview --scene things --rig omnimvs-urban --out runs/things.png
  rigsim render --scene things --rig omnimvs-urban --frames 1-8 --out runs/things --seed 0 --scale 0.25

The rendered folder is read unchanged by the OmniMVS / RomniStereo loaders (docs/dataset-format.md).
"""


class CliError(UserError):
    """A usage problem reported as 'rigsim: error: ...' with exit status 2."""


# --------------------------------------------------------------------------------------------------
# option helpers
# --------------------------------------------------------------------------------------------------
def _add_rig_options(
    p: argparse.ArgumentParser,
    positional: bool = False,
    scale_default: float = 1.0,
    scale_why: str = "the rig's own image size",
) -> None:
    help_rig = (
        "rig: a preset (omnimvs-urban, itbt, equidistant-220) or a path to an OmniMVS config.yaml "
        "(or the folder holding it)"
    )
    if positional:
        p.add_argument("rig", help=help_rig)
    else:
        p.add_argument("--rig", default="omnimvs-urban", help=help_rig + " (default: %(default)s)")
    p.add_argument(
        "--scale",
        type=float,
        default=scale_default,
        help="resample every camera by this factor, e.g. 0.25 for 192x200 images from 768x800 "
        f"(default: %(default)s, {scale_why})",
    )


def _add_scene_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--scene", metavar="NAME", help="a scene generator (list them with `rigsim scenes`)")
    g.add_argument("--scene-file", metavar="FILE", type=Path, help="a YAML scene file (docs/scene-format.md)")
    p.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="generator parameter, repeatable; VALUE is YAML (e.g. -p weather=sunset, -p n_objects_max=60)",
    )
    p.add_argument(
        "--allow-outside", action="store_true", help="let a scene file reference files outside its own folder"
    )


def _add_render_options(p: argparse.ArgumentParser, spp_default: int) -> None:
    p.add_argument("--seed", type=int, default=0, help="base seed; frame k uses SeedSequence([seed, k]) (default: 0)")
    p.add_argument("--spp", type=int, default=spp_default, help="samples per pixel (default: %(default)s)")
    p.add_argument(
        "--max-depth",
        type=int,
        default=8,
        help="longest light path, Mitsuba's convention, 2 = direct light only (default: %(default)s)",
    )
    p.add_argument(
        "--pixel-filter", default="box", help="'box' (area sampling) or 'gaussian[:SIGMA_PX]' (default: %(default)s)"
    )
    p.add_argument(
        "--denoise",
        choices=("oidn", "none"),
        default="oidn",
        help="'oidn': denoise every image with Intel Open Image Denoise, guided by albedo and normal buffers of "
        "the same render (edges stay put); 'none': the path tracer's noisy radiance (default: %(default)s)",
    )
    p.add_argument(
        "--erp",
        default="full",
        help="ground-truth ERP grid: 'full' (320x640, +-90 deg), 'legacy' (160x640, +-45 deg), "
        "'HxW' or 'HxW@PHI_MAX_DEG' (default: %(default)s)",
    )
    p.add_argument(
        "--min-depth",
        type=float,
        default=None,
        help="config.yaml omnimvs_sweep_min_depth in metres (default: the rig's)",
    )
    p.add_argument(
        "--blackout-invalid",
        action="store_true",
        help="paint pixels beyond each camera's max_fov black (default: render the whole rectangle, "
        "as the OmniMVS data does)",
    )
    p.add_argument(
        "--thin-width-px",
        type=int,
        default=4,
        help="instance regions narrower than this many ERP pixels are marked thin (default: %(default)s)",
    )
    p.add_argument(
        "--visibility-tol",
        type=float,
        default=1e-3,
        help="relative range tolerance of the visibility shadow rays (default: %(default)s)",
    )
    p.add_argument(
        "--mesh-only", action="store_true", help="render the meshes of objects that also have an exact analytic shape"
    )
    p.add_argument(
        "--variant", default=None, help="force a Mitsuba variant (e.g. scalar_rgb); default: `rigsim doctor`'s choice"
    )


def _parse_params(items: list[str]) -> dict[str, Any]:
    """`-p KEY=VALUE` items -> {KEY: VALUE read as YAML} (omnicore.typed.parse_override does the parsing)."""
    from omnicore.typed import parse_override

    params: dict[str, Any] = {}
    for item in items:
        try:
            keys, value = parse_override(item, error=CliError)
        except CliError as exc:
            raise CliError(f"--param: {exc} (KEY=VALUE, VALUE is YAML)") from None
        params[".".join(keys)] = value
    return params


def _scene_source(args):
    from rigsim.render.generate import SceneSource

    params = _parse_params(args.param)
    if args.scene_file is not None:
        if params:
            raise CliError("--param applies to --scene generators, not to --scene-file")
        return SceneSource(scene_file=str(args.scene_file), allow_outside=args.allow_outside)
    from scenes import list_generators

    if args.scene not in list_generators():
        raise CliError(f"unknown scene generator {args.scene!r}; available: {', '.join(list_generators())}")
    return SceneSource(generator=args.scene, params=params)


def _render_settings(args, fisheye_maps: bool = True):
    from rigsim.render.frame import RenderSettings
    from rigsim.render.groundtruth import GroundTruthSettings
    from rigsim.render.sensor import PixelFilter

    erp = _parse_erp(args.erp)
    try:
        pixel_filter = PixelFilter.parse(args.pixel_filter)
    except ValueError as exc:
        raise CliError(f"--pixel-filter {args.pixel_filter!r}: {exc}") from None
    checks = (
        ("--spp", args.spp, 1 <= args.spp <= 1 << 16, "an integer in [1, 65536]"),
        ("--max-depth", args.max_depth, 1 <= args.max_depth <= 256, "an integer in [1, 256]"),
        ("--thin-width-px", args.thin_width_px, args.thin_width_px >= 1, "a width >= 1 pixel"),
        ("--visibility-tol", args.visibility_tol, 0 < args.visibility_tol < 1, "a relative tolerance in (0, 1)"),
    )
    for flag, value, ok, expected in checks:
        if not ok:
            raise CliError(f"{flag}: expected {expected}, got {value}")
    try:
        return RenderSettings(
            spp=args.spp,
            max_depth=args.max_depth,
            pixel_filter=pixel_filter,
            blackout_invalid=args.blackout_invalid,
            use_analytic=not args.mesh_only,
            denoise=args.denoise,
            gt=GroundTruthSettings(
                erp,
                visibility_range_tol=args.visibility_tol,
                thin_width_px=args.thin_width_px,
                fisheye_maps=fisheye_maps,
            ),
        )
    except ValueError as exc:  # the settings' own checks: an option out of range
        raise CliError(f"render settings: {exc}") from None


def _parse_erp(text: str):
    from rigsim.erp import ErpGrid

    try:
        return ErpGrid.parse(text)
    except ValueError as exc:
        raise CliError(f"--erp: {exc}") from None


def _check_seed(seed: int) -> None:
    if not 0 <= seed < 2**63:
        raise CliError(f"--seed: expected an integer in [0, 2**63), got {seed}")


MASKS_FILES = ("config.yaml", "coverage_erp.png")


def _check_masks_out(out: Path, cfg, force: bool) -> None:
    """`rigsim masks --out` must be new, empty or hold only what `rigsim masks` writes (unless --force)."""
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: is a file; give a folder")
    if not out.is_dir() or force:
        return
    mine = set(MASKS_FILES) | {e.invalid_mask for e in cfg.cameras}
    foreign = sorted(p.name for p in out.iterdir() if p.name not in mine)
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise CliError(
            f"--out {out}: holds files that `rigsim masks` does not write ({shown}); give a new or empty "
            "folder, or pass --force"
        )


def _set_variant(args) -> None:
    if getattr(args, "variant", None):
        from rigsim.render.variant import VARIANT_ENV

        os.environ[VARIANT_ENV] = args.variant


def _load_cfg(spec: str, scale: float, min_depth_m: float | None = None):
    """The rig as the command uses it: loaded, scaled, overrides applied once (rigsim.config.with_overrides);
    implausible things about it are printed as warnings."""
    from rigsim.presets import load_rig
    from rigsim.riginfo import rig_warnings

    if not (scale > 0 and scale == scale and scale != float("inf")):
        raise CliError(f"--scale: expected a positive factor such as 0.25, got {scale}")
    cfg = load_rig(spec)
    cfg = (cfg.scaled(scale) if scale != 1.0 else cfg).with_overrides(min_depth_m=min_depth_m)
    for line in rig_warnings(cfg, source=spec):
        print(f"rigsim: warning: {line}", file=sys.stderr)
    return cfg


# --------------------------------------------------------------------------------------------------
# subcommands
# --------------------------------------------------------------------------------------------------
def cmd_doctor(args) -> int:
    from rigsim.render.variant import doctor_report

    rep = doctor_report(try_cuda=not args.no_cuda)
    if args.json:
        print(json.dumps(rep, indent=2))
        return EXIT_OK
    d = rep["decision"]
    print(f"Mitsuba {rep['mitsuba']}, Dr.Jit {rep['drjit']}, Python {rep['python']}, {rep['cpu_count']} CPU cores")
    print(f"chosen variant: {d['variant']}")
    print(f"  why: {d['reason']}")
    if d.get("llvm_path"):
        print(f"  DRJIT_LIBLLVM_PATH={d['llvm_path']}")
    print("probes (each in a child process: a broken LLVM aborts instead of raising):")
    for p in rep["probes"]:
        lib = f" [{p['llvm_path']}]" if p["llvm_path"] else ""
        print(f"  {'ok ' if p['ok'] else 'FAIL'} {p['variant']}{lib}: {p['message']}")
    libs = rep["llvm_libraries"]
    print("libLLVM on this system: " + (", ".join(libs) if libs else "none found"))
    if d["variant"] == "scalar_rgb":
        print(
            "WARNING: scalar_rgb renders one ray at a time (minutes per small frame). Install LLVM >= 16 "
            "(Debian/Ubuntu: apt-get install libllvm19) or point DRJIT_LIBLLVM_PATH at one."
        )
    return EXIT_OK


def cmd_scenes(args) -> int:
    from scenes import list_generators

    gens = list_generators()
    if args.name and args.name not in gens:
        raise CliError(f"unknown scene generator {args.name!r}; available: {', '.join(gens)}")
    if args.json:
        out = {
            n: {"description": g.description, "params": [vars(p) for p in g.params()]}
            for n, g in gens.items()
            if not args.name or n == args.name
        }
        print(json.dumps(out, indent=2, default=list))
        return EXIT_OK
    for name, g in gens.items():
        if args.name and name != args.name:
            continue
        print(f"{name}: {g.description}")
        if args.name or args.verbose:
            for p in g.params():
                extra = f" choices {list(p.choices)}" if p.choices else ""
                if p.min is not None or p.max is not None:
                    extra += f" range [{'' if p.min is None else p.min}, {'' if p.max is None else p.max}]"
                print(f"    {p.name} ({p.type}, default {p.default!r}){extra}: {p.help}")
    if not args.name and not args.verbose:
        print("\n`rigsim scenes NAME` lists the parameters of one generator (set them with -p KEY=VALUE).")
    return EXIT_OK


def cmd_info(args) -> int:
    from rigsim.riginfo import format_rig_summary, rig_summary

    cfg = _load_cfg(args.rig, args.scale)
    if args.json:
        print(json.dumps(rig_summary(cfg), indent=2))
    else:
        print(format_rig_summary(cfg, args.rig + (f" x{args.scale:g}" if args.scale != 1.0 else "")))
    return EXIT_OK


def cmd_masks(args) -> int:
    from rigsim.riginfo import write_masks_folder

    cfg = _load_cfg(args.rig, args.scale, args.min_depth)
    erp = _parse_erp(args.erp)
    if not args.distance > 0:
        raise CliError(f"--distance: expected a positive distance in metres, got {args.distance}")
    _check_masks_out(args.out, cfg, args.force)
    res = write_masks_folder(cfg, args.out, erp, args.distance)
    for f in res["files"]:
        print(f"wrote {f}")
    cov = ", ".join(f"{n} cameras {100 * v:.1f}%" for n, v in res["coverage"].items())
    print(f"coverage at {args.distance:g} m (fraction of the {'sphere' if res['full_sphere'] else 'ERP band'}): {cov}")
    return EXIT_OK


_RAY_ONLY = {
    "address": "--ray-address",
    "retries": "--retries",
    "cpus_per_task": "--cpus-per-task",
    "gpus_per_task": "--gpus-per-task",
    "frames_per_task": "--frames-per-task",
}


def _executor(args):
    """None (local) or a RayExecutor built from the --executor ray options."""
    given = [flag for key, flag in _RAY_ONLY.items() if getattr(args, key) is not None]
    if args.executor == "local":
        if given:
            raise CliError(f"{', '.join(given)} apply to --executor ray only")
        return None
    if args.jobs != 1:
        raise CliError(
            "--jobs is for --executor local; with --executor ray use --cpus-per-task (Ray runs as many "
            "tasks at a time as the cluster has room for)"
        )
    from rigsim.render.ray_executor import RayOptions, make_executor

    opts = RayOptions(
        address=args.address,
        **{k: getattr(args, k) for k in _RAY_ONLY if k != "address" and getattr(args, k) is not None},
    )
    return make_executor("ray", opts)


def cmd_render(args) -> int:
    from rigsim.dataset import parse_frame_spec
    from rigsim.render.generate import DatasetJob, render_dataset

    _set_variant(args)
    frames = tuple(parse_frame_spec(args.frames, "--frames"))
    test = tuple(parse_frame_spec(args.test_frames, "--test-frames")) if args.test_frames else ()
    _check_seed(args.seed)
    _load_cfg(args.rig, args.scale, args.min_depth)  # refuse a bad rig (and warn) before anything else
    settings = _render_settings(args, fisheye_maps=not args.no_fisheye_gt)
    job = DatasetJob(
        out=args.out,
        rig_source=args.rig,
        scene=_scene_source(args),
        frames=frames,
        seed=args.seed,
        scale=args.scale,
        settings=settings,
        min_depth_m=args.min_depth,
        test_frames=test,
        jobs=args.jobs,
        fail_fast=args.fail_fast,
        progress=not args.no_progress,
        force=args.force,
    )
    executor = _executor(args)
    _show_render_log()
    if executor is None:
        summary = render_dataset(job)
    else:
        from rigsim.render.ray_executor import RayExecutorError

        try:
            summary = render_dataset(job, executor=executor)
        except RayExecutorError as exc:
            raise CliError(str(exc)) from None
    n = len(summary.rendered)
    rate = f", {summary.seconds / n:.2f} s/frame" if n else ""
    where = "" if executor is None else f", ray, {len(summary.retried)} retried"
    print(
        f"{args.out}: {n} frame(s) rendered, {len(summary.skipped)} already done, {len(summary.failed)} failed "
        f"({summary.variant}{where}, {summary.seconds:.1f} s{rate})"
    )
    for f in summary.failed:
        print(f"  {f.message}", file=sys.stderr)
    if summary.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if not summary.failed else EXIT_FAILED


def cmd_preview(args) -> int:
    from rigsim.dataset import write_png
    from rigsim.render.frame import RigRenderer
    from rigsim.render.generate import frame_seeds
    from rigsim.render.preview import render_preview

    _set_variant(args)
    _check_seed(args.seed)
    if args.frame < 0:
        raise CliError(f"--frame: expected a frame number >= 0, got {args.frame}")
    cfg = _load_cfg(args.rig, args.scale, args.min_depth)
    settings = _render_settings(args, fisheye_maps=False)
    source = _scene_source(args)
    rng, mitsuba_seed = frame_seeds(args.seed, args.frame)
    scene = source.build(rng, cfg.rig.radius_m())
    renderer = RigRenderer(cfg.rig, settings)
    title = (
        f"{scene.name}: {source.describe()}, seed {args.seed}, frame {args.frame}, {args.spp} spp, "
        f"rig {args.rig} x{args.scale:g}, {renderer.variant}"
    )
    sheet, result = render_preview(renderer, cfg, scene, mitsuba_seed, title)
    write_png(args.out, sheet)
    t = result.seconds
    print(
        f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}; radiance {t['radiance']:.1f} s, "
        f"ground truth {t['gt_erp']:.1f} s)"
    )
    return EXIT_OK


def cmd_rig_import(args) -> int:
    from rigsim.calib import import_rig
    from rigsim.config import write_config
    from rigsim.presets import load_rig
    from rigsim.riginfo import rig_warnings

    if args.out.exists() and not args.force:
        raise CliError(f"--out {args.out}: exists; give a new file name or pass --force to replace it")
    poses = load_rig(args.poses).rig if args.poses else None
    cfg, warnings = import_rig(
        args.files,
        args.format,
        max_fov_deg=args.max_fov,
        rig_frame=args.rig_frame,
        min_depth_m=args.min_depth,
        poses=poses,
    )
    for line in warnings + rig_warnings(cfg, source=str(args.out)):
        print(f"rigsim: warning: {line}", file=sys.stderr)
    write_config(cfg, args.out)
    for e in cfg.cameras:
        cam = e.camera
        print(f"  cam{e.cam_id}: {cam.model_name}, {cam.height}x{cam.width} (HxW), max_fov {cam.max_fov_deg:g} deg")
    print(f"wrote {args.out} ({len(cfg.cameras)} cameras from {args.format}, rig frame: {args.rig_frame})")
    return EXIT_OK


def cmd_rig_export(args) -> int:
    from omnicore.files import atomic_write_bytes
    from rigsim.calib import FOLDER_FORMATS, export_files

    cfg = _load_cfg(args.rig, 1.0)
    files, warnings = export_files(cfg, args.format, args.out)
    if args.format in FOLDER_FORMATS and args.out.exists() and not args.out.is_dir():
        raise CliError(f"--out {args.out}: is a file; {args.format} writes a folder")
    existing = [str(p) for p in files if p.exists()]
    if existing and not args.force:
        raise CliError(f"--out: {', '.join(existing)} exists; give a new name or pass --force to replace it")
    for line in warnings:
        print(f"rigsim: warning: {line}", file=sys.stderr)
    for path, data in files.items():
        atomic_write_bytes(path, data)
        print(f"wrote {path}")
    return EXIT_OK


def _add_rig_commands(sub) -> None:
    from rigsim.calib import FORMAT_HELP, RIG_FRAMES

    formats = "\n".join(f"  {name:10s} {text}" for name, text in FORMAT_HELP.items())
    p = sub.add_parser(
        "rig",
        help="import a rig from a calibration tool (Kalibr, Basalt, OpenCV, COLMAP, OCamCalib) or export one",
        description="Convert rigs between calibration tools and the OmniMVS config.yaml that every rigsim, "
        "omnids and omnibench command reads.\n\nformats:\n" + formats,
        epilog="examples:\n"
        "  rigsim rig import camchain.yaml --format kalibr --out runs/myrig/config.yaml\n"
        "  rigsim rig import colmap/sparse --format colmap --out runs/myrig/config.yaml\n"
        "  rigsim rig import cam1.txt cam2.txt cam3.txt cam4.txt --format ocamcalib --poses omnimvs-urban "
        "--out runs/ocam/config.yaml\n"
        "  rigsim rig export runs/myrig/config.yaml --format basalt --out runs/myrig/calibration.json\n"
        "frames and conventions of each format: docs/rig-contract.md (Rigs from calibration tools)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rig_sub = p.add_subparsers(dest="rig_command", metavar="import|export")
    rig_sub.required = True
    p = rig_sub.add_parser(
        "import",
        help="read a calibration file into an OmniMVS config.yaml",
        description="Read a calibration made by another tool and write the rig as an OmniMVS config.yaml. The "
        "lenses' field of view is not part of these files: --max-fov sets it, and a camera whose model cannot "
        "reach it is clamped with a warning naming the camera and the angle it reaches.",
    )
    p.add_argument(
        "files",
        nargs="+",
        type=Path,
        metavar="FILE",
        help="the calibration: kalibr camchain.yaml, basalt calibration.json, opencv FileStorage .yaml/.json "
        "(one or several), colmap folder with cameras.txt and images.txt, ocamcalib calib_results.txt per camera",
    )
    p.add_argument("--format", required=True, choices=list(FORMAT_HELP), help="the tool that wrote FILE")
    p.add_argument("--out", type=Path, required=True, help="config.yaml to write")
    p.add_argument(
        "--max-fov",
        type=float,
        default=220.0,
        metavar="DEG",
        help="full field of view of the lenses, degrees (default: %(default)s, the suite's fisheyes)",
    )
    p.add_argument(
        "--rig-frame",
        choices=RIG_FRAMES,
        default="centroid",
        help="rig frame: 'centroid' (first camera's axes, origin at the mean camera centre), 'cam0' (the first "
        "camera's frame) or 'file' (the file's own: Kalibr's IMU, Basalt's IMU, COLMAP's world, OpenCV's "
        "reference) (default: %(default)s)",
    )
    p.add_argument(
        "--min-depth",
        type=float,
        default=1.65,
        help="config.yaml omnimvs_sweep_min_depth, metres (default: %(default)s)",
    )
    p.add_argument(
        "--poses",
        default=None,
        metavar="RIG",
        help="ocamcalib only: a preset or config.yaml whose camera poses to use (calib_results.txt has none)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=cmd_rig_import)
    p = rig_sub.add_parser(
        "export",
        help="write a rig in a calibration tool's format",
        description="Write the cameras and poses of a rig (a preset or config.yaml) in another tool's format; "
        "a camera model the format cannot express is refused, naming the camera.",
    )
    p.add_argument("rig", metavar="CONFIG", help="a rig preset or a path to a config.yaml (or its folder)")
    p.add_argument("--format", required=True, choices=list(FORMAT_HELP), help="the format to write")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="file to write (opencv: .json for JSON, else YAML); a folder for colmap and ocamcalib",
    )
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.set_defaults(func=cmd_rig_export)


# --------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rigsim",
        description="Ray-traced multi-fisheye datasets with exact ground truth, in the OmniMVS layout.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "doctor",
        help="show which Mitsuba variant renders here, and why",
        description="Probe CUDA and LLVM in child processes and print the Mitsuba variant rigsim "
        "will use (cuda_ad_rgb > llvm_ad_rgb > scalar_rgb).",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--no-cuda", action="store_true", help="do not probe the CUDA variant")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser(
        "scenes",
        help="list the scene generators and their parameters",
        description="List the registered scene generators; with NAME, its parameters.",
    )
    p.add_argument("name", nargs="?", help="one generator")
    p.add_argument("-v", "--verbose", action="store_true", help="parameters of every generator")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser(
        "info",
        help="summarise a rig: cameras, FOV, invalid pixels, centres, axes, baselines",
        description="Print per camera: model, image size, max FOV, invalid-pixel count, centre and "
        "optical axis in the rig frame (X right, Y down, Z front); then the baselines.",
    )
    _add_rig_options(p, positional=True)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser(
        "masks",
        help="write a rig's mask%%d.png, config.yaml and an ERP coverage map",
        description="Write mask1.png ... maskN.png (255 = beyond max_fov, spec 3.6), config.yaml and "
        "coverage_erp.png: how many cameras see each ERP direction at --distance.",
    )
    _add_rig_options(p, positional=True)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--erp", default="full", help="ERP grid of the coverage map (default: %(default)s)")
    p.add_argument("--distance", type=float, default=10.0, help="distance of the coverage points, m (default: 10)")
    p.add_argument("--min-depth", type=float, default=None, help="config.yaml omnimvs_sweep_min_depth, m")
    p.add_argument(
        "--force", action="store_true", help="write into a folder that also holds other files (default: refuse)"
    )
    p.set_defaults(func=cmd_masks)

    p = sub.add_parser(
        "render",
        help="render a dataset folder (resumable, reproducible)",
        description="Render frames of a scene with a rig into an OmniMVS-layout folder with exact "
        "ground truth. Frame k depends only on (--seed, k). Rerunning the same command "
        "skips finished frames and redoes interrupted ones.",
        epilog="example: rigsim render --scene things --rig omnimvs-urban --frames 1-64 "
        "--out data/things --seed 0 --scale 0.25 --jobs 2",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_scene_options(p)
    _add_rig_options(p)
    p.add_argument("--frames", required=True, help="frame numbers, 1-based: '1-64' or '1,3,10-20'")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="dataset folder (name it sunny/omnithings/... for the reference loaders to read its GT, spec 1.3)",
    )
    _add_render_options(p, spp_default=16)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default: 1; each gets cores/jobs threads)")
    p.add_argument("--test-frames", default="", help="frames of the 'test' split in splits.yaml (others: 'train')")
    p.add_argument("--no-fisheye-gt", action="store_true", help="skip the per-camera range and instance maps")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first failing frame")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="render into a non-empty folder that is not a rigsim dataset (default: refuse, so that "
        "dataset files are never mixed into a folder of yours)",
    )
    g = p.add_argument_group("scale-out (docs/scale-out.md; needs the 'distributed' extra)")
    g.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="'local': this machine, --jobs processes; 'ray': one Ray task per frame on a cluster, "
        "same bytes (default: %(default)s)",
    )
    g.add_argument(
        "--ray-address",
        dest="address",
        default=None,
        metavar="auto|HOST:PORT",
        help="Ray cluster: 'auto' (the one this machine belongs to), HOST:PORT of the head node, or "
        "ray://HOST:10001 (default: $RAY_ADDRESS, else a new Ray on this machine)",
    )
    add_deprecated_alias(p, "--address", "--ray-address")
    g.add_argument(
        "--retries",
        type=int,
        default=None,
        metavar="N",
        help="attempts after the first for a failing frame or a lost worker (default: 2)",
    )
    g.add_argument(
        "--cpus-per-task",
        type=float,
        default=None,
        metavar="N",
        help="Ray CPUs per task, also its Dr.Jit threads (default: 1)",
    )
    g.add_argument(
        "--gpus-per-task",
        type=float,
        default=None,
        metavar="N",
        help="Ray GPUs per task; > 0 renders with cuda_ad_rgb, or the CUDA --variant given (default: 0)",
    )
    g.add_argument(
        "--frames-per-task",
        type=int,
        default=None,
        metavar="N",
        help="consecutive frames per Ray task, to amortise worker start-up, e.g. on GPUs (default: 1)",
    )
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "preview",
        help="one low-spp contact sheet of a scene (fisheyes, ERP depth, visibility)",
        description="Render one frame quickly and write a single PNG: the fisheye images, the ERP "
        "inverse depth and the number of cameras seeing each ERP point.",
    )
    _add_scene_options(p)
    _add_rig_options(p, scale_default=0.5, scale_why="a quick look")
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    p.add_argument("--frame", type=int, default=1, help="which frame's scene (default: 1)")
    _add_render_options(p, spp_default=4)
    p.set_defaults(func=cmd_preview)

    _add_rig_commands(sub)

    # The rig-design study renders, predicts (omnids) and scores (benchmark): a workflow of the omnirig
    # package one level up, reached only here, when the parser is built (it imports neither torch nor Mitsuba).
    from omnirig import study

    p = sub.add_parser(
        "study", help="compare candidate rigs on the same scenes: coverage, triangulation, metrics, cost"
    )
    study.configure_parser(p)  # its description, options and examples
    p.set_defaults(func=study.run)
    return parser


class _StderrLines(logging.Handler):
    """A log record's message as a plain line on the current sys.stderr (looked up per line)."""

    def emit(self, record: logging.LogRecord) -> None:
        print(record.getMessage(), file=sys.stderr)


def _show_render_log() -> None:
    """`rigsim.render`'s INFO lines on stderr, as plain lines (what `rigsim render` always printed); once."""
    render_logger = logging.getLogger("rigsim.render")
    if not any(isinstance(h, _StderrLines) for h in render_logger.handlers):
        render_logger.addHandler(_StderrLines())
    render_logger.setLevel(logging.INFO)
    render_logger.propagate = False


def main(argv: list[str] | None = None) -> int:
    """Bad input (a `UserError`: config, option, file) -> one line on stderr naming it, exit 2. Any other
    exception is a bug: it keeps its traceback (exit 1). Ctrl-C or SIGTERM -> exit 130."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rigsim: %(levelname)s: %(message)s")
    return run_main(f"rigsim {args.command}", lambda: _refuse_out(args) or args.func(args), interrupted="interrupted")


OWN_DATASET_COMMANDS = ("render", "masks")  # they write a dataset (or its masks) into --out itself


def _refuse_out(args) -> None:
    """masks, preview, study and render never write in or below another dataset's folder; render and masks
    write their own dataset into --out by design, so only a parent of --out holding a dataset is refused there.
    rig import/export write calibration files where they are told (a rig's config.yaml belongs in a dataset)."""
    if args.command != "rig":
        refuse_out_in_dataset(args, own_dataset=args.command in OWN_DATASET_COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
