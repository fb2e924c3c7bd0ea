"""Make a training run the shipped model: copy RUN/model.pt to omnids/weights/omnids-cpu.pt and write its
record (omnids-cpu.record.json: SHA-256, data and training commands, the resolved configs, the start
model's SHA-256, wall time, the held-out table of bench/paper_protocol.py). Used for docs/results.md.

    python bench/ship_model.py --run runs/r16/mix --protocol runs/r16/protocol/protocol.json --method shipped
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import shutil
from pathlib import Path

WEIGHTS = Path(__file__).resolve().parents[1] / "omnids" / "weights"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _wall_time_s(rows: list[dict[str, str]]) -> float:
    """Training wall time from the CSV's `seconds` column, which restarts at 0 in a resumed process."""
    total = prev = 0.0
    for r in rows:
        s = float(r["seconds"])
        if s < prev:
            total += prev
        prev = s
    return total + prev


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True)
    p.add_argument("--protocol", required=True, help="protocol.json of bench/paper_protocol.py")
    p.add_argument("--method", required=True, help="the run's row in the protocol table")
    p.add_argument(
        "--what",
        default="OmniDS, CNN-only context (paper Table 3 row b), trained on CPU on every rigsim "
        "scene family at 1/4 scale, starting from the things-only model",
    )
    args = p.parse_args(argv)

    run = Path(args.run)
    record = json.loads((run / "run.json").read_text())
    protocol = json.loads(Path(args.protocol).read_text())
    if args.method not in protocol["table"]:
        raise SystemExit(f"{args.protocol}: no method {args.method!r} (has {sorted(protocol['table'])})")
    rows = list(csv.DictReader(open(run / "train_log.csv")))
    target = WEIGHTS / "omnids-cpu.pt"
    shutil.copyfile(run / "model.pt", target)
    init = Path(record["init"]) if record.get("init") else None
    doc = {
        "format": "omnids-shipped-model/1",
        "file": target.name,
        "sha256": _sha256(target),
        "what": args.what,
        "training_input": record.get("training_input"),  # omnids.input_size: the network's input size per camera
        "data": {
            "render_commands": ["bash bench/results_data.sh test", "bash bench/results_data.sh train"],
            "datasets": record["data"],
            "weights": record["weights"],
            "held_out": {"frames": protocol["frames"], "families": protocol["families"]},
        },
        "train_command": "bash bench/results_train.sh mix",
        "init": {"file": str(init), "sha256": _sha256(init)} if init and init.is_file() else None,
        "seed": record["train_config"]["seed"],
        "train_config": record["train_config"],
        "model_config": record["model_config"],
        "provenance": record["provenance"],
        "environment": record["environment"],
        "training_wall_time_s": round(_wall_time_s(rows)),
        "held_out_metrics": {m: {f: c["legacy"] for f, c in fams.items()} for m, fams in protocol["table"].items()},
        "shipped_row": args.method,
        "evidence_command": "python bench/paper_protocol.py ... (docs/results.md)",
    }
    (WEIGHTS / "omnids-cpu.record.json").write_text(json.dumps(doc, indent=2) + "\n")
    print(f"{target} {doc['sha256']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
