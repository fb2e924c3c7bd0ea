"""The paper's generalisation protocol at CPU scale (docs/results.md): every method on the held-out split of
every family, scored by the benchmark (full protocol with region sets; the legacy numbers are the reference's
five), written as one JSON and as the Markdown tables of docs/results.md.

    python bench/paper_protocol.py --out runs/r16/protocol \\
        --family things=runs/r16/things --family house=runs/r16/house ... \\
        --method "sweep=sweep" --method "blind prior=prior:runs/r16/things_train" --method "midpoint=midpoint" \\
        --method "things only=omnids/weights/omnids-things.pt@block1" --method "fine-tuned=runs/ft/model.pt@block2"

A method is `sweep` (the classical baseline), `prior:DIR[,DIR...]` (the blind prior of omnids.prior: the
per-pixel median GT of those datasets' train split, the same map for every frame; give it the models'
training data; `{family}` in DIR is replaced by the family's name, for a prior per family), `midpoint` (the constant index N/2, the network's initial estimate) or a checkpoint path;
`@BLOCK` puts a model row into a table block (rows without a block appear in every block). The tables should
carry the sweep and the prior rows: a model that does not beat the prior has not learnt to read its images. Rerunning resumes: finished predictions and scores are kept (delete a method's folder under
--out to redo it); a kept prediction of a checkpoint must carry that file's current SHA-256, and a prior's the
training frames its folders have now, else the run stops.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

LEGACY = (">1", ">3", ">5", "MAE", "RMS")
REGIONS = (
    ("visibility", "conflict", "visibility conflict"),
    ("thin", "thin", "thin"),
    ("depth_edge", "edge_near_side", "depth edge (near side)"),
    ("depth_edge", "edge_far_side", "depth edge (far side)"),
)


def _pairs(values: list[str], what: str) -> list[tuple[str, str]]:
    out = []
    for v in values:
        name, sep, spec = v.partition("=")
        if not sep or not name or not spec:
            raise SystemExit(f"--{what} {v!r}: expected NAME=VALUE")
        out.append((name, spec))
    return out


def _check_resumed(method: str, folder: Path) -> None:
    """A kept prediction folder must come from what the method names now: a checkpoint path such as
        omnids/weights/omnids-cpu.pt may hold another model than when the folder was written (its SHA-256 is
        compared), and a prior's training folders may have gained frames or other GT (the prior's content key, which
    omnids.prior caches by, is compared)."""
    if method in ("sweep", "midpoint") or not (folder / "prediction.json").is_file():
        return
    doc = json.loads((folder / "prediction.json").read_text())
    if method.startswith("prior:"):
        from omnids.prior import prior_fingerprint

        dirs = [d.strip() for d in method[len("prior:") :].split(",") if d.strip()]
        kept, now = (doc.get("prior") or {}).get("key"), prior_fingerprint(dirs)  # the key build_prior caches by
        if kept != now:
            frames = [(t.get("root"), len(t.get("frames") or [])) for t in (doc.get("prior") or {}).get("train") or []]
            raise SystemExit(
                f"{folder}: the prior was the median of other training data (key {kept}, training frames "
                f"{[(Path(r or '').name, n) for r, n in frames]}) than {method} holds now (key {now}); "
                f"delete {folder.parent} and its scores to redo it, or give the method another name"
            )
        return
    from omnicore.files import sha256_file

    kept = doc.get("checkpoint_sha256")
    now = sha256_file(method)
    if kept != now:
        raise SystemExit(
            f"{folder}: predicted with checkpoint sha256 {kept or '(not recorded)'}, but {method} is now "
            f"{now or '(missing)'}; delete {folder.parent} and its scores to redo it, or give the method another name"
        )


def _predict(method: str, data: str, out: Path, frames: str) -> None:
    from omnids.data import OmniFrames
    from omnids.predict import predict_frames
    from omnids.run import run_predict
    from rigsim import ErpGrid

    if method == "midpoint":
        fr = OmniFrames(data, frames, erp=ErpGrid.parse("40x160@45"), require_gt=False)
        h, w = fr.erp.shape
        half = fr.index.num_invdepth / 2

        def midpoint(sample):
            return np.full((h, w), half, np.float32), np.ones((h, w), bool)

        predict_frames(midpoint, fr, out, {"method": "constant midpoint"}, progress=False)
    elif method == "sweep":
        run_predict(data, str(out), method="sweep", frames=frames, progress=False)
    elif method.startswith("prior:"):
        train = [d.strip() for d in method[len("prior:") :].split(",") if d.strip()]
        run_predict(data, str(out), method="prior", train=train, frames=frames, progress=False)
    else:
        run_predict(data, str(out), method="omnids", checkpoint=method, frames=frames, progress=False)


def _region_metric(res: dict, set_name: str, label: str) -> tuple[float | None, float | None]:
    """(legacy-style MAE pooled over the label's pixels, share of valid pixels) or (None, None)."""
    info = (res.get("regions") or {}).get(set_name)
    if not info:
        return None, None
    for lab in info.get("labels") or []:
        if lab["label"] == label:
            return lab["metrics"].get("MAE"), lab["share"]
    return None, None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", action="append", required=True, metavar="NAME=DIR", help="a held-out dataset")
    p.add_argument("--method", action="append", required=True, metavar="NAME=SPEC[@BLOCK]")
    p.add_argument("--frames", default="test", help="split or frame range of every family (default: test)")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)

    from benchmark.evaluate import score_predictions
    from benchmark.regions import RegionConfig

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    families = _pairs(args.family, "family")
    methods = []
    for name, spec in _pairs(args.method, "method"):
        spec, _, block = spec.partition("@")
        methods.append((name, spec, block or None))
    regions = RegionConfig(sets=("visibility", "thin", "depth_edge"))
    table: dict[str, dict[str, dict]] = {}
    for mname, spec, _block in methods:
        for fname, data in families:
            folder = out / "pred" / _slug(mname) / fname
            scored = out / "scores" / _slug(mname) / f"{fname}.json"
            _check_resumed(spec.replace("{family}", fname), folder)
            if not scored.is_file():
                if not (folder / "prediction.json").is_file():
                    print(f"predict {mname} on {fname}", flush=True)
                    _predict(spec.replace("{family}", fname), data, folder, args.frames)
                res = score_predictions(
                    data, folder, frames=args.frames, protocol="full", regions=regions, progress=False
                )
                scored.parent.mkdir(parents=True, exist_ok=True)
                res.write(scored)
            full = json.loads(scored.read_text())
            cell = {
                "legacy": full["summary"]["legacy"],
                "frames": len(full["frames"]),
                "AbsRel": (full["summary"].get("frame_mean") or {}).get("AbsRel"),
                "d1": (full["summary"].get("frame_mean") or {}).get("d1"),
            }
            for set_name, label, title in REGIONS:
                mae, share = _region_metric(full, set_name, label)
                cell[title] = {"MAE": mae, "share": share}
            table.setdefault(mname, {})[fname] = cell
    record = {
        "families": dict(families),
        "frames": args.frames,
        "methods": {m: {"spec": s, "block": b} for m, s, b in methods},
        "table": table,
    }
    (out / "protocol.json").write_text(json.dumps(record, indent=2))
    md = markdown(record)
    (out / "tables.md").write_text(md)
    print(md)
    return 0


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _fmt(v: float | None, best: bool = False) -> str:
    if v is None:
        return "-"
    s = f"{v:.2f}"
    return f"**{s}**" if best else s


def markdown(record: dict) -> str:
    """The two-block table (legacy MAE and >3 per family), the full legacy tables and the per-region table."""
    fams = list(record["families"])
    table = record["table"]
    blocks = sorted({m["block"] for m in record["methods"].values() if m["block"]})
    lines = []
    head = "| method | " + " | ".join(f"{f} MAE | {f} >3" for f in fams) + " |"
    rule = "|---|" + "---:|" * (2 * len(fams))
    for block in blocks or [None]:
        rows = [m for m, info in record["methods"].items() if info["block"] in (None, block)]
        best = {f: min(table[m][f]["legacy"]["MAE"] for m in rows) for f in fams}
        best3 = {f: min(table[m][f]["legacy"][">3"] for m in rows) for f in fams}
        lines += [f"**{block}**" if block else "", "", head, rule]
        for m in rows:
            cells = []
            for f in fams:
                leg = table[m][f]["legacy"]
                cells += [_fmt(leg["MAE"], leg["MAE"] == best[f]), _fmt(leg[">3"], leg[">3"] == best3[f])]
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["Legacy protocol, all five numbers (errors in % of N = 192; frame means):", ""]
    lines += ["| family | method | " + " | ".join(LEGACY) + " | AbsRel | δ<1.25 % |", "|---|---|" + "---:|" * 7]
    for f in fams:
        for m in record["methods"]:
            c = table[m][f]
            lines.append(
                f"| {f} | {m} | "
                + " | ".join(_fmt(c["legacy"][k]) for k in LEGACY)
                + f" | {_fmt(c['AbsRel'])} | {_fmt(c['d1'])} |"
            )
    lines += [
        "",
        "Per region (MAE pooled over the region's pixels, % of N; the region's share of the valid pixels in brackets):",
        "",
    ]
    titles = [t for _, _, t in REGIONS]
    lines += ["| family | method | " + " | ".join(titles) + " |", "|---|---|" + "---:|" * len(titles)]
    for f in fams:
        for m in record["methods"]:
            c = table[m][f]
            cells = []
            for t in titles:
                r = c[t]
                cells.append("-" if r["MAE"] is None else f"{r['MAE']:.2f} ({100 * (r['share'] or 0):.1f} %)")
            lines.append(f"| {f} | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
