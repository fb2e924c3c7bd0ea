"""`omnibench`: score, compare, report, regions, record, history. A thin layer over `benchmark.*`
(docs/benchmark.md).

    omnibench score --data DIR --pred DIR [--protocol legacy|full] [--frames test|701-1000] --out results.json [--record]
    omnibench compare NEW.json BASELINE.json [--tolerance 0.05] [--gate mean|significant] [--resamples 2000]
    omnibench report RESULTS.json --out DIR [--baseline BASELINE.json]
    omnibench regions --data DIR [--frames 1-3] --out DIR
    omnibench record RESULTS.json [--db URL] [--tag TAG]
    omnibench history [--db URL] [--data NAME] [--metric MAE] [--region SET=LABEL] [--out DIR]

Exit status: 0 success; 1 `compare` found a regression; 2 bad input (one line naming the file and field).
Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from omnicore.cli import add_deprecated_alias, run_main
from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes
from omnirig.cli import refuse_out_in_dataset
from rigsim.dataset import OmniMVSDataset
from rigsim.erp import ERP_PRESETS, ErpGrid

EXIT_OK, EXIT_REGRESSION, EXIT_ERROR = 0, 1, 2


def _add_region_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--regions",
        default="all",
        help="region sets: all, basic (no ray casting), none, or a comma list (see docs/regions.md) (default: %(default)s)",
    )
    p.add_argument(
        "--edge-band-px", type=int, default=3, help="depth-edge band half width, ERP pixels (default: %(default)s)"
    )
    p.add_argument(
        "--thin-width-px",
        type=int,
        default=None,
        help="thin structures are narrower than this (default: config.yaml rigsim.thin_width_px, else 4 as rigsim render)",
    )
    p.add_argument("--cache-dir", default=None, help="cache of derived region maps (default: ~/.cache/omnibench)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the region cache")


class OptionError(UserError, ValueError):
    """A command-line option with a value that cannot be used; the message names the option."""


def _region_config(a: argparse.Namespace):
    from benchmark.regions import RegionConfig

    try:
        return RegionConfig(sets=a.regions, edge_band_px=a.edge_band_px, thin_width_px=a.thin_width_px)
    except ValueError as exc:  # RegionConfig validates its fields with ValueError: here they are options
        raise OptionError(f"--regions {a.regions!r} / --edge-band-px / --thin-width-px: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="omnibench",
        description="Reference-exact omnidirectional depth benchmark "
        "with coverage, regions, regression gate and reports.",
    )
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser(
        "score",
        help="score a predictions folder against a dataset",
        description="Score the inverse-depth predictions in --pred against the ground truth of --data: "
        "the summary metrics, coverage and the per-region tables, written to --out as JSON and CSV.",
    )
    s.add_argument("--data", dest="dataset", metavar="DIR", required=True, help="OmniMVS-layout dataset folder")
    add_deprecated_alias(s, "--dataset", "--data")
    s.add_argument("--pred", required=True, help="predictions folder: %%05d.tiff or %%05d.npy per frame")
    s.add_argument(
        "--protocol",
        choices=("legacy", "full"),
        default="full",
        help="legacy: the reference's five numbers only (spec section 6); full: those plus coverage and the regions "
        "(default: %(default)s)",
    )
    s.add_argument(
        "--frames",
        default=None,
        help="split name (test, train, ...) or range (701-1000, 1,3,5-7) (default: every frame in --pred)",
    )
    s.add_argument("--out", required=True, help="results JSON (CSV tables are written beside it)")
    s.add_argument(
        "--pred-kind",
        choices=("invdepth", "index"),
        default="invdepth",
        help="what .npy files hold: inverse depth in 1/m or the inverse index (TIFFs are inverse depth) (default: %(default)s)",
    )
    s.add_argument(
        "--grid",
        default="legacy",
        help="evaluation grid: legacy (160x640 +-45), full, gt, or HxW@PHI (default: %(default)s)",
    )
    s.add_argument(
        "--missing",
        choices=("error", "skip", "empty"),
        default="error",
        help="frames without a prediction: stop (error), leave out (skip), or score as nothing covered (empty) (default: %(default)s)",
    )
    s.add_argument(
        "--resize",
        choices=("error", "nearest", "bilinear"),
        default="error",
        help="predictions of another size than the grid: stop (error) or resample on the sphere (default: %(default)s)",
    )
    s.add_argument("--pred-grid", default=None, help="the predictions' ERP grid HxW@PHI, if not the grid's range")
    s.add_argument(
        "--jobs",
        dest="workers",
        metavar="N",
        type=int,
        default=2,
        help="frames read and scored at once (threads) (default: %(default)s)",
    )
    add_deprecated_alias(s, "--workers", "--jobs")
    s.add_argument("--no-progress", dest="quiet", action="store_true", help="no progress bar and no table")
    add_deprecated_alias(s, "--quiet", "--no-progress")
    s.add_argument("--record", action="store_true", help="also record the results in the history database")
    s.add_argument(
        "--db",
        default=None,
        help="history database URL for --record (default: $OMNIBENCH_DB, else SQLite in the user data folder)",
    )
    s.add_argument("--tag", default=None, help="tag of the recorded run (with --record), e.g. nightly or a branch")
    _add_region_args(s)

    c = sub.add_parser(
        "compare",
        help="regression gate: exit 1 when NEW is worse than BASELINE beyond tolerance",
        description="Compare two results files of the same dataset and frames. Every summary "
        "number and every region label is compared, with a paired bootstrap confidence interval "
        "over frames. Gate 'mean' (default): a number regresses when it is worse beyond its "
        "tolerance. Gate 'significant': it must also be worse with the interval excluding zero.",
    )
    c.add_argument("new", help="results JSON to check")
    c.add_argument("baseline", help="results JSON to compare against")
    c.add_argument(
        "--tolerance",
        type=float,
        default=0.0,
        help="allowed worsening, in each metric's unit, >= 0 (default: %(default)s)",
    )
    c.add_argument(
        "--rel-tolerance",
        type=float,
        default=0.0,
        help="allowed worsening as a fraction of the baseline, >= 0 (default: %(default)s)",
    )
    c.add_argument(
        "--metric-tolerance",
        action="append",
        default=[],
        metavar="NAME=TOL",
        help="per-metric absolute tolerance, e.g. MAE=0.01 (repeatable; NAME a metric of the results)",
    )
    c.add_argument(
        "--gate",
        choices=("mean", "significant"),
        default="mean",
        help="mean: worse beyond tolerance; significant: and the interval excludes zero (default: %(default)s)",
    )
    c.add_argument(
        "--resamples", type=int, default=2000, help="bootstrap resamples, 0: no intervals (default: %(default)s)"
    )
    c.add_argument("--confidence", type=float, default=0.95, help="confidence of the intervals (default: %(default)s)")
    c.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resampling (default: %(default)s)")
    c.add_argument(
        "--min-region-pixels", type=int, default=1000, help="smaller region labels are not gated (default: %(default)s)"
    )
    c.add_argument("--no-regions", action="store_true", help="gate the summary only")
    c.add_argument(
        "--allow-frame-mismatch",
        action="store_true",
        help="compare results of different frame lists (intervals use the common frames)",
    )
    c.add_argument("--all", action="store_true", help="print every region row, not only regressions")
    c.add_argument("--record", action="store_true", help="then write NEW as the baseline (exit 0)")

    r = sub.add_parser(
        "report",
        help="self-contained HTML report of a results file",
        description="Write a self-contained HTML page (index.html in --out) of a results file written by "
        "omnibench score: the tables, the region breakdown and figures of a few frames.",
    )
    r.add_argument("results")
    r.add_argument("--out", required=True, help="output folder (index.html); an existing file there is refused")
    r.add_argument("--frames", default=None, help="frames to show (default: worst, median and best by MAE)")
    r.add_argument(
        "--num-frames", type=int, default=3, help="how many frames to show without --frames (default: %(default)s)"
    )
    r.add_argument("--data", dest="dataset", metavar="DIR", default=None, help="dataset folder, if moved since scoring")
    add_deprecated_alias(r, "--dataset", "--data")
    r.add_argument("--pred", default=None, help="predictions folder, if moved since scoring")
    r.add_argument("--baseline", default=None, help="a baseline results JSON: adds the comparison with intervals")
    r.add_argument(
        "--db",
        default=None,
        help="history database: links the run to its history (default: "
        "$OMNIBENCH_DB, else the user data folder's SQLite file, if it exists)",
    )
    r.add_argument("--seed", type=int, default=0, help="seed of the comparison's bootstrap (default: %(default)s)")
    r.add_argument("--force", action="store_true", help="replace an existing index.html in --out")

    rec = sub.add_parser(
        "record",
        help="record a results file in the history database",
        description="Store a results file's numbers with their provenance (dataset config "
        "SHA-256, grids, protocol, prediction source, checkpoint SHA-256 and model config "
        "from prediction.json, git commit, software versions, time) in a database.",
    )
    rec.add_argument("results", help="results JSON written by omnibench score")
    rec.add_argument(
        "--db",
        default=None,
        help="SQLAlchemy URL (default: $OMNIBENCH_DB, else SQLite in the user "
        "data folder), e.g. sqlite:///runs/history.sqlite or postgresql+psycopg://user@host/omnibench",
    )
    rec.add_argument("--tag", default=None, help="a label for the run, e.g. nightly, a branch or an experiment")

    h = sub.add_parser(
        "history",
        help="table and trend plots of recorded runs",
        description="Print one metric of every recorded run (oldest first) and, with --out, "
        "write a trend plot history_<metric>.png per metric.",
    )
    h.add_argument("--db", default=None, help="database URL (default: $OMNIBENCH_DB, else the user data folder)")
    h.add_argument(
        "--data", dest="dataset", metavar="NAME", default=None, help="only runs on this dataset (its folder name)"
    )
    add_deprecated_alias(h, "--dataset", "--data")
    h.add_argument(
        "--metric",
        action="append",
        default=None,
        help="metric to show, repeatable, e.g. MAE, '>3', coverage, AbsRel (default: MAE)",
    )
    h.add_argument(
        "--region", default=None, help="a region label SET=LABEL instead of the summary, e.g. 'visibility=conflict'"
    )
    h.add_argument(
        "--aggregation",
        choices=("legacy", "frame_mean", "pooled"),
        default=None,
        help="which number: legacy/frame_mean (summary default) or pooled (region default)",
    )
    h.add_argument("--tag", default=None, help="only runs with this tag")
    h.add_argument("--out", default=None, help="folder for the trend plots (history_<metric>.png)")

    g = sub.add_parser(
        "regions",
        help="write the region maps of a dataset for inspection",
        description="Compute the region sets (docs/regions.md) of the frames of --data and write them to --out "
        "as label maps, with --figures also as overlays on the GT.",
    )
    g.add_argument("--data", dest="dataset", metavar="DIR", required=True, help="OmniMVS-layout dataset folder")
    add_deprecated_alias(g, "--dataset", "--data")
    g.add_argument("--frames", default=None, help="split name or range (default: the config's frame list)")
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument(
        "--grid",
        default="legacy",
        help="ERP grid of the maps: legacy (160x640 +-45), full, gt, or HxW@PHI (default: %(default)s)",
    )
    g.add_argument("--figures", action="store_true", help="also draw each set over the GT: %%05d_<set>_overlay.png")
    _add_region_args(g)

    # The robustness benchmark corrupts inputs, runs depth methods (omnids) and scores them: a workflow of the
    # omnirig package one level up, reached only here, when the parser is built.
    from omnirig import robustness

    rb = sub.add_parser("robustness", help="how a method degrades under rig faults: corruptions x severities, mCE")
    robustness.configure_parser(rb)
    return ap


def _score(a: argparse.Namespace) -> int:
    from benchmark.evaluate import ScoreConfig, score_predictions
    from benchmark.results import Results

    Results.check_out(a.out)  # a bad --out name is refused before the scoring, not after

    cfg = ScoreConfig(
        protocol=a.protocol,
        grid=a.grid,
        pred_kind=a.pred_kind,
        missing=a.missing,
        resize=a.resize,
        pred_grid=a.pred_grid,
        regions=_region_config(a),
        cache=not a.no_cache,
        cache_dir=a.cache_dir,
        workers=a.workers,
        progress=not a.quiet,
    )
    history = None
    if a.record:  # open (and migrate) the database first: a bad --db fails before the scoring
        from benchmark.history import History

        history = History(a.db)
    try:
        res = score_predictions(a.dataset, a.pred, frames=a.frames, config=cfg)
        paths = res.write(a.out)
        if not a.quiet:
            print(res.format_table())
            print("wrote " + ", ".join(str(p) for p in paths))
        if history is not None:
            run_id = history.record(res, paths[0].read_bytes(), str(paths[0].resolve()), a.tag)
            print(f"recorded as run {run_id} in {history.url}")
    finally:
        if history is not None:
            history.close()
    return EXIT_OK


def _metric_tolerances(items: list[str]) -> dict[str, float]:
    from benchmark.compare import CompareError

    per = {}
    for item in items:
        name, sep, val = item.partition("=")
        try:
            per[name.strip()] = float(val)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise CompareError(f"--metric-tolerance {item!r}: expected NAME=TOL, e.g. MAE=0.01")
    return per


def _compare(a: argparse.Namespace) -> int:
    from benchmark.compare import Bootstrap, Tolerance, compare_results, format_comparison
    from benchmark.results import Results, ResultsError

    tol = Tolerance(a.tolerance, a.rel_tolerance, _metric_tolerances(a.metric_tolerance))
    boot = Bootstrap(a.resamples, a.seed, a.confidence)
    new = Results.read(a.new)
    base_path = Path(a.baseline)
    if not base_path.exists():
        if a.record:
            atomic_write_bytes(base_path, Path(a.new).read_bytes())
            print(f"no baseline yet: recorded {a.new} as {base_path}")
            return EXIT_OK
        raise ResultsError(f"{base_path}: baseline does not exist (pass --record to create it)")
    cmp = compare_results(
        new,
        Results.read(base_path),
        tol,
        min_region_pixels=a.min_region_pixels,
        gate_regions=not a.no_regions,
        allow_frame_mismatch=a.allow_frame_mismatch,
        gate=a.gate,
        bootstrap=boot,
        names=(str(a.new), str(base_path)),
    )
    print(format_comparison(cmp, show_all=a.all))
    if a.record:
        atomic_write_bytes(base_path, Path(a.new).read_bytes())
        print(f"recorded {a.new} as the baseline {base_path}")
        return EXIT_OK
    return EXIT_OK if cmp.passed else EXIT_REGRESSION


def _report(a: argparse.Namespace) -> int:
    from benchmark.report import build_report
    from benchmark.results import Results
    from rigsim.dataset import DatasetError, parse_frame_spec

    res = Results.read(a.results)
    if a.dataset:  # --data named by the user: a bad folder is an error, not a report without frame images
        from rigsim.dataset import OmniMVSDataset

        OmniMVSDataset.open(a.dataset)
    if a.pred and not Path(a.pred).is_dir():
        raise DatasetError(f"--pred {a.pred}: not a folder of predictions")
    frames = parse_frame_spec(a.frames) if a.frames else None
    baseline = Results.read(a.baseline) if a.baseline else None
    path = build_report(
        res,
        a.out,
        frames=frames,
        num_frames=a.num_frames,
        dataset=a.dataset,
        predictions=a.pred,
        baseline=baseline,
        results_bytes=Path(a.results).read_bytes(),
        db=a.db,
        seed=a.seed,
        overwrite=a.force,
    )
    print(f"wrote {path}")
    return EXIT_OK


def _record(a: argparse.Namespace) -> int:
    from benchmark.history import record_results

    run_id, url = record_results(a.results, a.db, a.tag)
    print(f"recorded {a.results} as run {run_id} in {url}")
    return EXIT_OK


def _history(a: argparse.Namespace) -> int:
    from benchmark.history import History, format_history, write_trend_plots
    from benchmark.metrics import FULL_METRICS

    metrics = a.metric or ["MAE"]
    for m in metrics:
        if m not in FULL_METRICS:
            from benchmark.history import HistoryError

            raise HistoryError(f"--metric {m!r}: unknown metric; expected one of {', '.join(FULL_METRICS)}")
    if a.region is not None and (a.region.count("=") < 1 or not all(a.region.partition("=")[::2])):
        from benchmark.history import HistoryError

        raise HistoryError(f"--region {a.region!r}: expected SET=LABEL, e.g. 'latitude=+60..+90 deg'")
    with History(a.db, create=False) as h:
        for m in metrics:
            print(format_history(h.query(m, a.region, a.dataset, a.aggregation, a.tag)))
        if a.out:
            paths = write_trend_plots(h, a.out, metrics, a.region, a.dataset, a.tag)
            print("wrote " + (", ".join(str(p) for p in paths) if paths else "no plot (no matching runs)"))
    return EXIT_OK


def write_region_maps(
    dataset: str, out: str, frames: str | None, grid: str, region_config, cache, figures: bool = False
) -> list[Path]:
    """Region label maps of each frame: `%05d_<set>.png` (colour, invalid pixels black, legend below),
    `%05d_regions.npz` (int16 label maps, -1 off the valid pixels), `regions.json` (the label names) and, with
    `figures`,
    `%05d_<set>_overlay.png` (the set over the GT, with a legend)."""
    from tqdm.auto import tqdm

    from benchmark.geometry import EvalGeometry
    from benchmark.regions import REGION_DESCRIPTIONS, RegionComputer
    from benchmark.report import region_map_png, region_overlay_png
    from rigsim.invdepth import gt_index_and_valid

    ds = OmniMVSDataset.open(dataset)
    frame_list = ds.frames(frames)
    recorded = ds.recorded_gt_grid()
    try:
        width = (
            ErpGrid.parse(grid).width
            if grid != "gt"
            else (recorded.width if recorded is not None else ERP_PRESETS["legacy"].width)
        )
    except ValueError as exc:
        raise OptionError(f"--grid: {exc}") from None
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
            p = out_dir / f"{f:05d}_{m.name}.png"
            atomic_write_bytes(p, region_map_png(lab, m))  # the label colours with their legend below
            written.append(p)
            if figures:
                p = out_dir / f"{f:05d}_{m.name}_overlay.png"
                atomic_write_bytes(p, region_overlay_png(gt_index, valid, m, ds.index.num_invdepth))
                written.append(p)
            doc = labels_doc.setdefault(
                m.name, {"source": m.source, "description": REGION_DESCRIPTIONS[m.name], "labels": {}}
            )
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
    from benchmark.regions import RegionCache, default_cache_dir

    cache = None if a.no_cache else RegionCache(Path(a.cache_dir) if a.cache_dir else default_cache_dir())
    paths = write_region_maps(a.dataset, a.out, a.frames, a.grid, _region_config(a), cache, a.figures)
    print(f"wrote {len(paths)} files to {a.out}")
    return EXIT_OK


def _robustness(a: argparse.Namespace) -> int:
    from omnirig import robustness

    return robustness.run(a)


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    handlers = {
        "score": _score,
        "compare": _compare,
        "report": _report,
        "regions": _regions,
        "record": _record,
        "history": _history,
        "robustness": _robustness,
    }
    # every command that writes (score, report, regions, robustness, history --out): never in or below a dataset
    return run_main(f"omnibench {a.command}", lambda: refuse_out_in_dataset(a) or handlers[a.command](a))


if __name__ == "__main__":
    sys.exit(main())
