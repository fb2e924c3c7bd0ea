"""Learning curve of a training run on every family: the run's snapshots (`train.snapshot_every`), its start
(--init) and its final model, each scored on the held-out split of every family (legacy protocol), with
the sweep's (dotted) and the blind prior's (dashed) scores as lines per family when their protocol scores exist,
and a vertical line where the run went on with other training data (run.json `data_changes`). Used for
docs/results.md.

    python bench/learning_curve.py --run runs/r16/mix --every 300 --family things=runs/r16/things ... \\
        --sweep-scores runs/r16/protocol/scores/sweep --prior-scores runs/r16/protocol/scores/blind_prior --out runs/r16/curve --png docs/img/results_learning_curve.png
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path


def data_change_steps(record: dict) -> list[int]:
    """The steps at which a resumed run went on with other training data (run.json `data_changes`)."""
    return [int(c["step"]) for c in record.get("data_changes") or [] if isinstance(c, dict) and "step" in c]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="training run folder (run.json, snapshots/, model.pt)")
    p.add_argument("--family", action="append", required=True, metavar="NAME=DIR")
    p.add_argument("--every", type=int, default=0, help="use only snapshots whose step is a multiple of this")
    p.add_argument(
        "--snapshots",
        default="snapshots",
        help="the run's snapshot folder to score: snapshots (the trained weights) or snapshots/ema (their weight "
        "average, train.ema_decay); with snapshots/ema the --init model and model.pt are left out",
    )
    p.add_argument("--frames", default="test")
    p.add_argument("--sweep-scores", default=None, help="folder of FAMILY.json sweep scores (bench/paper_protocol)")
    p.add_argument(
        "--prior-scores", default=None, help="folder of FAMILY.json blind-prior scores (bench/paper_protocol)"
    )
    p.add_argument("--out", required=True)
    p.add_argument("--png", required=True)
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmark.evaluate import score_predictions
    from benchmark.regions import RegionConfig
    from omnids.run import run_predict

    run, out = Path(args.run), Path(args.out)
    record = json.loads((run / "run.json").read_text())
    points: list[tuple[int, Path]] = []
    ema = args.snapshots != "snapshots"
    if record.get("init") and not ema:
        points.append((0, Path(record["init"])))
    for snap in sorted((run / args.snapshots).glob("step_*.pt")):
        step = int(re.fullmatch(r"step_(\d+)\.pt", snap.name).group(1))
        if not args.every or step % args.every == 0:
            points.append((step, snap))
    final_step = record["train_config"]["steps"]
    log_rows = (run / "train_log.csv").read_text().strip().splitlines()
    finished = len(log_rows) > 1 and int(log_rows[-1].split(",", 1)[0]) >= final_step
    if finished and not ema and (run / "model.pt").is_file() and all(s != final_step for s, _ in points):
        points.append((final_step, run / "model.pt"))
    families = [f.split("=", 1) for f in args.family]
    curve: dict[str, list[tuple[int, float]]] = {name: [] for name, _ in families}
    for step, ckpt in points:
        for name, data in families:
            scored = out / f"step_{step:06d}" / f"{name}.json"
            if not scored.is_file():
                pred = out / f"step_{step:06d}" / name
                if not (pred / "prediction.json").is_file():
                    run_predict(
                        data, str(pred), method="omnids", checkpoint=str(ckpt), frames=args.frames, progress=False
                    )
                res = score_predictions(
                    data, pred, frames=args.frames, protocol="legacy", progress=False, regions=RegionConfig(sets="none")
                )
                scored.write_text(json.dumps(res.legacy))
            curve[name].append((step, json.loads(scored.read_text())["MAE"]))
            print(f"step {step:6d} {name:14s} MAE {curve[name][-1][1]:.2f}", flush=True)
    (out / "curve.json").write_text(json.dumps(curve, indent=1))
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i, (name, pts) in enumerate(curve.items()):
        ax.plot([s for s, _ in pts], [m for _, m in pts], "o-", color=f"C{i}", label=name, ms=3)
        for folder, style in ((args.sweep_scores, ":"), (args.prior_scores, "--")):
            baseline = Path(folder or "") / f"{name}.json"
            if folder and baseline.is_file():
                ax.axhline(json.loads(baseline.read_text())["summary"]["legacy"]["MAE"], color=f"C{i}", ls=style, lw=1)
    steps = [s for pts in curve.values() for s, _ in pts]
    for k, step in enumerate(data_change_steps(record)):
        if steps and min(steps) <= step <= max(steps):
            ax.axvline(step, color="0.4", lw=1, ls="-.", label="training frames changed" if k == 0 else None)
    batch = record["train_config"]["batch_size"]
    init = " (0 = its --init model)" if record.get("init") else ""
    ax.set_xlabel(f"training step of the run, batch {batch}{init}")
    ax.set_ylabel("held-out MAE (% of N, legacy)")
    what = f"{run.name}, {args.snapshots}" if ema else run.name
    ax.set_title(f"{what}: held-out MAE per family (dotted: the sweep, dashed: the blind prior)", fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=90)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
