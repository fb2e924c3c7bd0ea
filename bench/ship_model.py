"""Make a training run's checkpoint the shipped model: copy it to omnids/weights/omnids-cpu.pt and write its
record omnids-cpu.record.json (SHA-256, data and training commands, the resolved configs, the start model's
SHA-256, the training wall time up to the checkpoint's step, the held-out table of bench/paper_protocol.py).
Used for docs/results.md.

    python bench/ship_model.py --run runs/honest/v2 --checkpoint runs/honest/v2/snapshots/ema/step_002500.pt \\
        --protocol runs/honest/protocol/protocol.json --method "v2 EMA 2500" --keep-as v1 \\
        --train-command "bash bench/results_train.sh v2" --what "..."

--checkpoint (default RUN/model.pt) must lie inside --run. --keep-as NAME first moves the model shipped now
and its record to omnids-cpu-NAME.pt / omnids-cpu-NAME.record.json (refused if either exists), so the older
model stays with its record. Nothing is written before every input has been read and checked.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import re
from pathlib import Path

from omnicore.files import atomic_write_bytes

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / "omnids" / "weights"
SHIPPED = "omnids-cpu"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _wall_time_s(rows: list[dict[str, str]], up_to_step: int | None = None) -> float:
    """Training wall time from the CSV's `seconds` column (which restarts at 0 in a resumed process), over the
    rows up to `up_to_step` (None: all). The engine trims the CSV to the checkpoint it resumes from, so the
    steps only grow."""
    total = prev = 0.0
    for r in rows:
        if up_to_step is not None and int(r["step"]) > up_to_step:
            break
        s = float(r["seconds"])
        if s < prev:
            total += prev
        prev = s
    return total + prev


def _checkpoint_step(path: Path) -> int | None:
    """The training step a checkpoint was written at: its `step` field, else a `step_N` file name."""
    import torch

    doc = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(doc, dict) and isinstance(doc.get("step"), int):
        return doc["step"]
    m = re.fullmatch(r"step_0*(\d+)\.pt", path.name)
    return int(m.group(1)) if m else None


def _keep(weights: Path, name: str) -> tuple[Path, Path, Path, Path, dict]:
    """How to keep the shipped model as omnids-cpu-NAME, checked but not done: (model, its new name, record,
    its new name, the record with `file` renamed)."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        raise SystemExit(f"--keep-as: expected a name of letters, digits, '.', '_' or '-', got {name!r}")
    paths = []
    for suffix in (".pt", ".record.json"):
        src, dst = weights / f"{SHIPPED}{suffix}", weights / f"{SHIPPED}-{name}{suffix}"
        if not src.is_file():
            raise SystemExit(f"--keep-as: no {src} to keep")
        if dst.exists():
            raise SystemExit(f"--keep-as: {dst} exists already; choose another name")
        paths += [src, dst]
    model, model_kept, record, record_kept = paths
    return model, model_kept, record, record_kept, {**json.loads(record.read_text()), "file": model_kept.name}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="the training run's output folder (run.json, train_log.csv)")
    p.add_argument("--checkpoint", help="model checkpoint inside --run to ship (default: RUN/model.pt)")
    p.add_argument("--protocol", required=True, help="protocol.json of bench/paper_protocol.py")
    p.add_argument("--method", required=True, help="the checkpoint's row in the protocol table")
    p.add_argument("--train-command", required=True, help="the command that trained the run, for the record")
    p.add_argument("--what", required=True, help="one sentence: what the model is")
    p.add_argument("--keep-as", help="keep the model shipped now as omnids-cpu-NAME.pt with its record")
    p.add_argument("--weights", default=str(WEIGHTS), help=argparse.SUPPRESS)  # tests ship into a temp folder
    args = p.parse_args(argv)

    run, weights = Path(args.run).resolve(), Path(args.weights)
    ckpt = Path(args.checkpoint).resolve() if args.checkpoint else run / "model.pt"
    if not ckpt.is_relative_to(run) or not ckpt.is_file():
        raise SystemExit(f"--checkpoint: expected a file inside {run}, got {ckpt}")
    record = json.loads((run / "run.json").read_text())
    protocol = json.loads(Path(args.protocol).read_text())
    if args.method not in protocol["table"]:
        raise SystemExit(f"{args.protocol}: no method {args.method!r} (has {sorted(protocol['table'])})")
    spec = protocol["methods"].get(args.method, {}).get("spec")
    if spec is not None and Path(spec).resolve() != ckpt:
        raise SystemExit(f"{args.protocol}: method {args.method!r} scored {spec}, not {ckpt}")
    with open(run / "train_log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    step = _checkpoint_step(ckpt)
    keep = _keep(weights, args.keep_as) if args.keep_as else None

    init = Path(record["init"]) if record.get("init") else None
    target = weights / f"{SHIPPED}.pt"
    doc = {
        "format": "omnids-shipped-model/1",
        "file": target.name,
        "sha256": _sha256(ckpt),
        "what": args.what,
        "source": {
            "run": str(run.relative_to(REPO) if run.is_relative_to(REPO) else run),
            "checkpoint": str(ckpt.relative_to(run)),
            "step": step,
        },
        "training_input": record.get("training_input"),  # omnids.input_size: the network's input size per camera
        "data": {
            "render_commands": ["bash bench/results_data.sh test", "bash bench/results_data.sh train"],
            "datasets": record["data"],
            "weights": record["weights"],
            "held_out": {"frames": protocol["frames"], "families": protocol["families"]},
        },
        "train_command": args.train_command,
        "init": {"file": str(init), "sha256": _sha256(init)} if init and init.is_file() else None,
        "seed": record["train_config"]["seed"],
        "train_config": record["train_config"],
        "model_config": record["model_config"],
        "provenance": record["provenance"],
        "environment": record["environment"],
        "training_wall_time_s": round(_wall_time_s(rows, step)),
        "held_out_metrics": {m: {f: c["legacy"] for f, c in fams.items()} for m, fams in protocol["table"].items()},
        "shipped_row": args.method,
        "evidence_command": "python bench/paper_protocol.py ... (docs/results.md)",
    }
    if keep:  # the old model renamed, its record written under the new name, then the old name removed
        model, model_kept, record_file, record_kept, kept_record = keep
        model.rename(model_kept)
        atomic_write_bytes(record_kept, (json.dumps(kept_record, indent=2) + "\n").encode())
        record_file.unlink()
    atomic_write_bytes(target, ckpt.read_bytes())
    atomic_write_bytes(weights / f"{SHIPPED}.record.json", (json.dumps(doc, indent=2) + "\n").encode())
    print(f"{target} {doc['sha256']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
