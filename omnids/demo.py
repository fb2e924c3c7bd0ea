"""The main job end to end (`make demo`, `omnids demo`): render a small dataset with rigsim, run the
methods (the classical sweep and the shipped OmniDS model), score them with omnibench (full protocol,
regions) and write one HTML report that compares them.

Layout of the output folder:
    data/<scene>/          the rendered OmniMVS-layout datasets (resumable: a rerun skips done frames)
    pred/<scene>/<method>/ predictions (omnids.predict format)
    results/<scene>/<method>.json   omnibench results;  reports/<scene>/<method>/index.html  per-method reports
    index.html             the demo report;  summary.json  its numbers (the same as the results files)
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rigsim.config import atomic_write_bytes

log = logging.getLogger("omnids.demo")

HEADLINE = (">1", ">3", ">5", "MAE", "RMS")


@dataclass
class DemoConfig:
    out: str = "runs/demo"
    frames: int = 6
    scene: str = "things"
    stress_frames: int = 2
    scale: float = 0.25
    spp: int = 16
    methods: tuple[str, ...] = ("sweep", "omnids")
    checkpoint: str | None = None
    seed: int = 0
    jobs: int = 1
    rig: str = "omnimvs-urban"
    progress: bool = True
    report_frames: int = 2  # frames shown per dataset in the report
    # The stress cube sits outside the baseline: at the rig centre (the generator's default) it hides the whole
    # sphere from the rig origin at ~0.3 m, closer than the index range, so no GT pixel would be scored.
    stress_params: dict[str, Any] = field(default_factory=lambda: {"faces_object_distance_m": 2.0})


def _render(cfg: DemoConfig, scene: str, frames: int, out: Path, params: dict[str, Any] | None = None) -> Path:
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, render_dataset

    job = DatasetJob(out=out, rig_source=cfg.rig, scene=SceneSource(generator=scene, params=dict(params or {})),
                     frames=tuple(range(1, frames + 1)),
                     seed=cfg.seed, scale=cfg.scale, settings=RenderSettings(spp=cfg.spp),
                     test_frames=tuple(range(1, frames + 1)), jobs=cfg.jobs, progress=cfg.progress)
    summary = render_dataset(job, log=log.info)
    if not summary.ok:
        raise RuntimeError(f"{out}: rendering failed for frames {[f.frame for f in summary.failed]}")
    return out


def _fig_png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def frame_figure(data_root: Path, frame: int, preds: dict[str, Path]) -> str:
    """Four fisheyes; GT and every method's inverse depth; every method's index error (percent of N)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rigsim import OmniMVSDataset, read_invdepth_tiff

    ds = OmniMVSDataset.open(data_root)
    g, valid = ds.gt_index(frame)
    idx = ds.index
    n = len(preds)
    fig, axes = plt.subplots(3, max(4, n + 1), figsize=(3.2 * max(4, n + 1), 7.0), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for k in range(min(4, ds.num_cameras)):
        axes[0, k].imshow(ds.read_image(k, frame))
        axes[0, k].set_title(f"cam{k + 1}", fontsize=9)
    vmax = idx.max_invdepth * 0.6
    gt_inv = np.where(valid, idx.index_to_invdepth(g), np.nan)
    axes[1, 0].imshow(gt_inv, cmap="magma", vmin=0, vmax=vmax)
    axes[1, 0].set_title("GT inverse depth (1/m)", fontsize=9)
    im = None
    for j, (method, folder) in enumerate(preds.items(), start=1):
        p = read_invdepth_tiff(folder / f"{frame:05d}.tiff")
        im = axes[1, j].imshow(p, cmap="magma", vmin=0, vmax=vmax)
        axes[1, j].set_title(f"{method}", fontsize=9)
        err = np.where(valid & np.isfinite(p), 100 * np.abs(idx.invdepth_to_index(p) - g) / idx.num_invdepth, np.nan)
        e = axes[2, j].imshow(err, cmap="inferno", vmin=0, vmax=20)
        axes[2, j].set_title(f"{method}: |index error| (% of N), MAE {np.nanmean(err):.2f}", fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes[1, :].tolist(), fraction=0.02, label="1/m")
        fig.colorbar(e, ax=axes[2, :].tolist(), fraction=0.02, label="% of N")
    axes[2, 0].imshow(valid, cmap="gray")
    axes[2, 0].set_title("scored GT pixels (white)", fontsize=9)
    return _fig_png(fig)


def _table(rows: list[list[str]], header: list[str]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(v: Any) -> str:
    return "–" if v is None else (f"{v:.2f}" if isinstance(v, float) else html.escape(str(v)))


def write_demo_report(out: Path, results: dict[str, dict[str, Path]], preds: dict[str, dict[str, Path]],
                      data: dict[str, Path], notes: list[str], report_frames: int) -> Path:
    """The comparison page: headline table, per-region tables (methods side by side), per-frame figures."""
    from benchmark.results import Results

    loaded = {s: {m: Results.read(p) for m, p in by.items()} for s, by in results.items()}
    parts = ["<h1>omnirig demo</h1>",
             "<p>Rendered with <code>rigsim</code>, predicted with the classical sweep and OmniDS, scored with "
             "<code>omnibench</code> (full protocol). Errors are |index error| in percent of N = 192 (spec 6.4); "
             "&gt;k is the share of pixels above k percent.</p>"]
    parts += [f"<p class='note'>{html.escape(n)}</p>" for n in notes]
    rows = []
    for scene, by in loaded.items():
        for method, res in by.items():
            fm = res.summary.get("frame_mean") or {}
            leg = res.legacy or {}
            rows.append([scene, method] + [_fmt(leg.get(k)) for k in HEADLINE] + [_fmt(fm.get("coverage")),
                        _fmt(fm.get("AbsRel")), f"<a href='reports/{scene}/{method}/index.html'>report</a>"])
    parts.append("<h2>Headline (legacy metrics, mean over frames)</h2>")
    parts.append(_table(rows, ["dataset", "method", *HEADLINE, "coverage %", "AbsRel", ""]))
    for scene, by in loaded.items():
        methods = list(by)
        first = next(iter(by.values()))
        parts.append(f"<h2>{html.escape(scene)}: regions</h2>")
        for set_name, reg in first.regions.items():
            header = ["label", "share %"] + [f"MAE {m}" for m in methods] + [f">3 {m}" for m in methods]
            trs = []
            for i, lab in enumerate(reg["labels"]):
                cells = [html.escape(str(lab["label"])), _fmt(100 * lab["share"])]
                for key in ("MAE", ">3"):
                    for m in methods:
                        other = by[m].regions.get(set_name, {}).get("labels", [])
                        cells.append(_fmt(other[i]["metrics"].get(key) if i < len(other) and other[i]["metrics"] else None))
                trs.append(cells)
            parts.append(f"<h3>{html.escape(set_name)}</h3><p>{html.escape(reg.get('description', ''))}</p>")
            parts.append(_table(trs, header))
        frames = sorted(first.frames.get("scored", []))[:report_frames]
        for f in frames:
            parts.append(f"<h3>{html.escape(scene)} frame {f}</h3><img src='{frame_figure(data[scene], f, preds[scene])}'>")
    css = ("body{font-family:sans-serif;margin:2em;max-width:1400px} table{border-collapse:collapse;margin:.5em 0}"
           "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#eee} .note{color:#a40}"
           "img{max-width:100%}")
    page = f"<!doctype html><html><head><meta charset='utf-8'><title>omnirig demo</title><style>{css}</style>" \
           f"</head><body>{''.join(parts)}</body></html>"
    path = out / "index.html"
    atomic_write_bytes(path, page.encode())
    return path


def run_demo(cfg: DemoConfig) -> Path:
    from benchmark.evaluate import score_predictions
    from benchmark.report import build_report

    from .run import default_checkpoint, run_predict

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    notes: list[str] = []
    scenes = {cfg.scene: cfg.frames}
    if cfg.stress_frames:
        scenes["stress"] = cfg.stress_frames
    data = {s: _render(cfg, s, n, out / "data" / s, cfg.stress_params if s == "stress" else None)
            for s, n in scenes.items()}
    methods = list(cfg.methods)
    if "omnids" in methods and cfg.checkpoint is None and default_checkpoint() is None:
        methods.remove("omnids")
        notes.append("no OmniDS checkpoint given and none shipped: only the sweep baseline was run")
    preds: dict[str, dict[str, Path]] = {s: {} for s in scenes}
    results: dict[str, dict[str, Path]] = {s: {} for s in scenes}
    summary: dict[str, Any] = {"config": asdict(cfg), "results": {}}
    for scene, root in data.items():
        for method in methods:
            pdir = out / "pred" / scene / method
            run_predict(str(root), str(pdir), method=method, checkpoint=cfg.checkpoint, frames="test",
                        progress=cfg.progress)
            res = score_predictions(root, pdir, frames="test", protocol="full", progress=cfg.progress,
                                    cache_dir=str(out / "cache"))
            rpath = out / "results" / scene / f"{method}.json"
            res.write(rpath)
            build_report(res, out / "reports" / scene / method, num_frames=cfg.report_frames)
            preds[scene][method] = pdir
            results[scene][method] = rpath
            summary["results"].setdefault(scene, {})[method] = {"legacy": res.legacy, "file": str(rpath)}
    if any("random" in str(json.loads((p / "prediction.json").read_text()).get("provenance", {}))
           for by in preds.values() for p in by.values()):
        notes.append("the OmniDS model uses a randomly initialised DINOv3 stream (no pretrained weights here)")
    report = write_demo_report(out, results, preds, data, notes, cfg.report_frames)
    summary["seconds"] = time.perf_counter() - t0
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=2, default=str).encode())
    print(headline_table(summary))
    return report


def headline_table(summary: dict[str, Any]) -> str:
    lines = [f"{'dataset':10} {'method':8} " + " ".join(f"{k:>7}" for k in HEADLINE)]
    for scene, by in summary["results"].items():
        for method, r in by.items():
            leg = r["legacy"] or {}
            lines.append(f"{scene:10} {method:8} " + " ".join(f"{leg.get(k, float('nan')):7.2f}" for k in HEADLINE))
    return "\n".join(lines)
