"""`omnibench`: score, compare, report, regions. A thin layer over `benchmark.*` (docs/benchmark.md).

    omnibench score --dataset DIR --pred DIR [--protocol legacy|full] [--frames test|701-1000] --out results.json
    omnibench compare NEW.json BASELINE.json [--tolerance 0.05] [--record]
    omnibench report RESULTS.json --out DIR
    omnibench regions --dataset DIR [--frames 1-3] --out DIR

Exit status: 0 success; 1 `compare` found a regression; 2 bad input (the message names the file and field).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rigsim.config import ConfigError, atomic_write_bytes
from rigsim.dataset import DatasetError, OmniMVSDataset, write_png
from rigsim.erp import ErpGrid

EXIT_OK, EXIT_REGRESSION, EXIT_ERROR = 0, 1, 2


def _add_region_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--regions", default="all",
                   help="region sets: all, basic (no ray casting), none, or a comma list (see docs/regions.md)")
    p.add_argument("--edge-band-px", type=int, default=3, help="depth-edge band half width, ERP pixels")
    p.add_argument("--thin-width-px", type=int, default=None,
                   help="thin structures are narrower than this (default: config.yaml rigsim.thin_width_px, else 4 as rigsim render)")
    p.add_argument("--cache-dir", default=None, help="cache of derived region maps (default ~/.cache/omnibench)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the region cache")


def _region_config(a: argparse.Namespace):
    from .regions import RegionConfig

    return RegionConfig(sets=a.regions, edge_band_px=a.edge_band_px, thin_width_px=a.thin_width_px)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="omnibench", description="Reference-exact omnidirectional depth benchmark "
                                 "with coverage, regions, regression gate and reports.")
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("score", help="score a predictions folder against a dataset")
    s.add_argument("--dataset", required=True, help="OmniMVS-layout dataset folder")
    s.add_argument("--pred", required=True, help="predictions folder: %%05d.tiff or %%05d.npy per frame")
    s.add_argument("--protocol", choices=("legacy", "full"), default="full")
    s.add_argument("--frames", default=None, help="split name (test, train, ...) or range (701-1000, 1,3,5-7); "
                   "default: every frame in --pred")
    s.add_argument("--out", required=True, help="results JSON (CSV tables are written beside it)")
    s.add_argument("--pred-kind", choices=("invdepth", "index"), default="invdepth",
                   help="what .npy files hold: inverse depth in 1/m or the inverse index (TIFFs are inverse depth)")
    s.add_argument("--grid", default="legacy", help="evaluation grid: legacy (160x640 +-45), full, gt, or HxW@PHI")
    s.add_argument("--missing", choices=("error", "skip", "empty"), default="error",
                   help="frames without a prediction: stop (default), leave out, or score as nothing covered")
    s.add_argument("--resize", choices=("error", "nearest", "bilinear"), default="error",
                   help="predictions of another size than the grid: stop (default) or resample on the sphere")
    s.add_argument("--pred-grid", default=None, help="the predictions' ERP grid HxW@PHI, if not the grid's range")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    _add_region_args(s)

    c = sub.add_parser("compare", help="regression gate: exit 1 when NEW is worse than BASELINE beyond tolerance")
    c.add_argument("new")
    c.add_argument("baseline")
    c.add_argument("--tolerance", type=float, default=0.0, help="allowed worsening, in each metric's unit")
    c.add_argument("--rel-tolerance", type=float, default=0.0, help="allowed worsening as a fraction of the baseline")
    c.add_argument("--metric-tolerance", action="append", default=[], metavar="NAME=TOL",
                   help="per-metric absolute tolerance, e.g. MAE=0.01 (repeatable)")
    c.add_argument("--min-region-pixels", type=int, default=1000, help="smaller region labels are not gated")
    c.add_argument("--no-regions", action="store_true", help="gate the summary only")
    c.add_argument("--allow-frame-mismatch", action="store_true")
    c.add_argument("--all", action="store_true", help="print every region row, not only regressions")
    c.add_argument("--record", action="store_true", help="then write NEW as the baseline (exit 0)")

    r = sub.add_parser("report", help="self-contained HTML report of a results file")
    r.add_argument("results")
    r.add_argument("--out", required=True, help="output folder (index.html)")
    r.add_argument("--frames", default=None, help="frames to show (default: worst, median and best by MAE)")
    r.add_argument("--num-frames", type=int, default=3)
    r.add_argument("--dataset", default=None, help="dataset folder, if moved since scoring")
    r.add_argument("--pred", default=None, help="predictions folder, if moved since scoring")

    g = sub.add_parser("regions", help="write the region maps of a dataset for inspection")
    g.add_argument("--dataset", required=True)
    g.add_argument("--frames", default=None, help="split name or range (default: the config's frame list)")
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--grid", default="legacy")
    g.add_argument("--figures", action="store_true", help="also draw each set over the GT: %%05d_<set>_overlay.png")
    _add_region_args(g)
    return ap


def _score(a: argparse.Namespace) -> int:
    from .evaluate import ScoreConfig, score_predictions

    cfg = ScoreConfig(protocol=a.protocol, grid=a.grid, pred_kind=a.pred_kind, missing=a.missing, resize=a.resize,
                      pred_grid=a.pred_grid, regions=_region_config(a), cache=not a.no_cache, cache_dir=a.cache_dir,
                      workers=a.workers, progress=not a.quiet)
    res = score_predictions(a.dataset, a.pred, frames=a.frames, config=cfg)
    paths = res.write(a.out)
    if not a.quiet:
        print(res.format_table())
        print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def _compare(a: argparse.Namespace) -> int:
    from .compare import Tolerance, compare_results, format_comparison
    from .results import Results

    new = Results.read(a.new)
    base_path = Path(a.baseline)
    if not base_path.exists():
        if a.record:
            atomic_write_bytes(base_path, Path(a.new).read_bytes())
            print(f"no baseline yet: recorded {a.new} as {base_path}")
            return EXIT_OK
        raise FileNotFoundError(f"{base_path}: baseline does not exist (pass --record to create it)")
    per = {}
    for item in a.metric_tolerance:
        name, sep, val = item.partition("=")
        try:
            per[name.strip()] = float(val)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"--metric-tolerance {item!r}: expected NAME=TOL, e.g. MAE=0.01")
    cmp = compare_results(new, Results.read(base_path), Tolerance(a.tolerance, a.rel_tolerance, per),
                          min_region_pixels=a.min_region_pixels, gate_regions=not a.no_regions,
                          allow_frame_mismatch=a.allow_frame_mismatch)
    print(format_comparison(cmp, show_all=a.all))
    if a.record:
        atomic_write_bytes(base_path, Path(a.new).read_bytes())
        print(f"recorded {a.new} as the baseline {base_path}")
        return EXIT_OK
    return EXIT_OK if cmp.passed else EXIT_REGRESSION


def _report(a: argparse.Namespace) -> int:
    from rigsim.dataset import parse_frame_spec

    from .report import build_report
    from .results import Results

    res = Results.read(a.results)
    frames = parse_frame_spec(a.frames) if a.frames else None
    path = build_report(res, a.out, frames=frames, num_frames=a.num_frames, dataset=a.dataset, predictions=a.pred)
    print(f"wrote {path}")
    return EXIT_OK


def write_region_maps(dataset: str, out: str, frames: str | None, grid: str, region_config, cache,
                      figures: bool = False) -> list[Path]:
    """Region label maps of each frame: `%05d_<set>.png` (colour, invalid pixels black), `%05d_regions.npz`
    (int16 label maps, -1 off the valid pixels), `regions.json` (the label names) and, with `figures`,
    `%05d_<set>_overlay.png` (the set over the GT, with a legend)."""
    from tqdm.auto import tqdm

    from rigsim.invdepth import gt_index_and_valid

    from .geometry import EvalGeometry
    from .regions import REGION_DESCRIPTIONS, RegionComputer
    from .report import _label_colours, region_overlay_png

    ds = OmniMVSDataset.open(dataset)
    frame_list = ds.frames(frames)
    width = ErpGrid.parse(grid).width if grid != "gt" else int(ds.config.rigsim.get("gt_erp", {}).get("width", 640))
    out_dir = Path(out)
    written: list[Path] = []
    labels_doc: dict[str, dict] = {}
    comp = None
    for f in tqdm(frame_list, desc="omnibench regions", unit="frame", leave=False):
        gt = ds.read_gt_invdepth(f, width)
        if comp is None:
            geo = EvalGeometry.resolve(ds, grid, gt.shape)
            comp = RegionComputer(ds, geo, region_config, cache)
        gt_index, valid = gt_index_and_valid(gt, ds.index, erp_height=comp.geometry.eval_grid.height)
        maps = comp.compute(f, gt, valid, None)
        arrays = {}
        for m in maps:
            lab = np.where(valid, m.label_map, -1).astype(np.int16)
            arrays[m.name] = lab
            cols = (_label_colours(len(m.labels)) * 255).astype(np.uint8)
            rgb = np.where((lab >= 0)[..., None], cols[np.clip(lab, 0, None)], 0).astype(np.uint8)
            p = out_dir / f"{f:05d}_{m.name}.png"
            write_png(p, rgb)
            written.append(p)
            if figures:
                p = out_dir / f"{f:05d}_{m.name}_overlay.png"
                atomic_write_bytes(p, region_overlay_png(gt_index, valid, m, ds.index.num_invdepth))
                written.append(p)
            doc = labels_doc.setdefault(m.name, {"source": m.source, "description": REGION_DESCRIPTIONS[m.name],
                                                 "labels": {}})
            doc["labels"].update({str(i): n for i, n in enumerate(m.labels)} if m.name != "semantic" else {})
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        p = out_dir / f"{f:05d}_regions.npz"
        atomic_write_bytes(p, buf.getvalue())
        written.append(p)
    if comp is not None:
        labels_doc["_unavailable"] = comp.unavailable  # type: ignore[assignment]
    p = out_dir / "regions.json"
    atomic_write_bytes(p, (json.dumps(labels_doc, indent=1) + "\n").encode())
    written.append(p)
    return written


def _regions(a: argparse.Namespace) -> int:
    from .regions import RegionCache, default_cache_dir

    cache = None if a.no_cache else RegionCache(Path(a.cache_dir) if a.cache_dir else default_cache_dir())
    paths = write_region_maps(a.dataset, a.out, a.frames, a.grid, _region_config(a), cache, a.figures)
    print(f"wrote {len(paths)} files to {a.out}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    from .predictions import PredictionError
    from .results import ResultsError

    a = build_parser().parse_args(argv)
    handlers = {"score": _score, "compare": _compare, "report": _report, "regions": _regions}
    try:
        return handlers[a.command](a)
    except (DatasetError, ConfigError, PredictionError, ResultsError, ValueError, FileNotFoundError) as exc:
        # Every expected failure is one line naming the file and field; a traceback means a bug.
        print(f"omnibench {a.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
