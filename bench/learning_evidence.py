"""Evidence that OmniDS learns: score a trained run, the same network untrained, a constant-midpoint
prediction and the sweep baseline on held-out frames, with the benchmark's legacy and full tables, and
plot the training loss. Used for docs/results.md.

    python bench/learning_evidence.py --run runs/cpu_model --data runs/cpu_things --frames 181-200 --out runs/evidence
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import torch


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="training run folder (model.pt, train_log.csv, run.json)")
    p.add_argument("--data", required=True)
    p.add_argument("--frames", default="test")
    p.add_argument("--out", required=True)
    p.add_argument("--skip-sweep", action="store_true")
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmark.evaluate import score_predictions
    from omnids import factory
    from omnids.checkpoint import load_checkpoint
    from omnids.config import config_from_dict
    from omnids.data import OmniFrames
    from omnids.predict import model_predictor, predict_frames
    from omnids.run import run_predict
    from rigsim import ErpGrid, OmniMVSDataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = Path(args.run)
    ds = OmniMVSDataset.open(args.data)
    trained, ckpt = load_checkpoint(run / "model.pt", ds.config)
    cfg = config_from_dict(ckpt["config"])
    torch.manual_seed(0)
    untrained = factory.build_model(cfg, ds.config)
    m = cfg.model
    frames = OmniFrames(
        args.data,
        args.frames,
        erp=ErpGrid.parse(m.erp.grid),
        use_rgb=m.input.use_rgb,
        require_gt=True,
        image_scale=m.input.image_scale,
    )
    methods: dict[str, Path] = {}
    for name, model in (("trained", trained), ("untrained", untrained)):
        predict_frames(
            model_predictor(model, "cpu", None, frames.index.num_invdepth),
            frames,
            out / name,
            {"method": f"omnids {name}"},
            progress=True,
        )
        methods[f"OmniDS {name}"] = out / name

    def midpoint(sample):  # the network's own initial estimate: the midpoint bin, 48 of 96 = index 96 of 192
        h, w = frames.erp.shape
        return np.full((h, w), frames.index.num_invdepth / 2, np.float32), np.ones((h, w), bool)

    predict_frames(midpoint, frames, out / "midpoint", {"method": "constant midpoint"}, progress=False)
    methods["constant midpoint"] = out / "midpoint"
    if not args.skip_sweep:
        run_predict(args.data, str(out / "sweep"), method="sweep", frames=args.frames)
        methods["sweep baseline"] = out / "sweep"

    table = {}
    for name, folder in methods.items():
        res = score_predictions(args.data, folder, frames=args.frames, protocol="full", progress=False, cache=False)
        res.write(out / f"{folder.name}.json")
        fm = res.summary["frame_mean"]
        table[name] = {
            "legacy": res.legacy,
            "coverage": fm.get("coverage"),
            "AbsRel": fm.get("AbsRel"),
            "d1": fm.get("d1"),
            "MAE_sa": fm.get("MAE_sa"),
        }
    (out / "evidence.json").write_text(
        json.dumps(
            {
                "run": str(run),
                "data": args.data,
                "frames": args.frames,
                "record": json.loads((run / "run.json").read_text()),
                "table": table,
            },
            indent=2,
            default=str,
        )
    )
    rows = list(csv.DictReader(open(run / "train_log.csv")))
    steps = [int(r["step"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(steps, [float(r["loss"]) for r in rows])
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("sequence loss")
    ax[0].set_yscale("log")
    ax[1].plot(steps, [float(r["l1_last_index"]) for r in rows])
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("L1 of the last iteration (index units)")
    val = run / "val_log.csv"
    if val.is_file():
        vr = list(csv.DictReader(open(val)))
        ax2 = ax[1].twinx()
        ax2.plot([int(r["step"]) for r in vr], [float(r["MAE"]) for r in vr], "o-", color="C1")
        ax2.set_ylabel("validation MAE (% of N)", color="C1")
    fig.tight_layout()
    fig.savefig(out / "loss_curve.png", dpi=90)
    print(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
