"""The headline tables of docs/results.md ("Honest data"): legacy MAE and >3 of the sweep, the blind prior and each
model per family with the prior/sweep ratio, and the look-away ratios, from the outputs of bench/paper_protocol.py
and `omnids eval --look-away`.

    python bench/honest_summary.py --protocol runs/honest/protocol/protocol.json \\
        --look-away sweep=runs/honest/lookaway/sweep --look-away "shipped OmniDS=runs/honest/lookaway/omnids"

Prints Markdown. Lower is better for every error; the best value of a row is bold.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _fmt(v: float | None, bold: bool = False) -> str:
    if v is None:
        return "–"
    text = f"{v:.2f}"
    return f"**{text}**" if bold else text


def headline(doc: dict, metric: str) -> list[str]:
    table, families = doc["table"], doc["families"]
    methods = list(table)
    head = ["family", *methods, "prior / sweep"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for fam in families:
        vals = [table[m].get(fam, {}).get("legacy", {}).get(metric) for m in methods]
        best = min(v for v in vals if v is not None)
        sweep = table.get("sweep", {}).get(fam, {}).get("legacy", {}).get(metric)
        prior = table.get("blind prior", {}).get(fam, {}).get("legacy", {}).get(metric)
        ratio = None if not sweep or prior is None else prior / sweep
        cells = [_fmt(v, v == best) for v in vals] + [f"{ratio:.2f}x" if ratio is not None else "–"]
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return lines


def look_away(folders: list[tuple[str, Path]], families: list[str]) -> list[str]:
    head = ["family", *[f"{name}: MAE true / other images, ratio" for name, _ in folders]]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * len(folders)]
    for fam in families:
        cells = []
        for _, folder in folders:
            path = folder / fam / "lookaway.json"
            if not path.is_file():
                cells.append("–")
                continue
            d = json.loads(path.read_text())
            cells.append(f"{d['true_images']:.2f} / {d['other_images']:.2f}, **{d['ratio']:.2f}**")
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--protocol", type=Path, required=True, help="protocol.json of bench/paper_protocol.py")
    p.add_argument(
        "--look-away",
        action="append",
        default=[],
        metavar="NAME=DIR",
        help="a method's look-away folder (DIR/FAMILY/lookaway.json)",
    )
    args = p.parse_args(argv)
    doc = json.loads(args.protocol.read_text())
    folders = [(n, Path(d)) for n, _, d in (v.partition("=") for v in args.look_away)]
    out = [
        "Legacy MAE (% of N, frame mean; lower is better):",
        "",
        *headline(doc, "MAE"),
        "",
        "Legacy >3 (% of pixels more than 3 index units off; lower is better):",
        "",
        *headline(doc, ">3"),
    ]
    if folders:
        out += [
            "",
            "Look-away (legacy MAE with each frame's own images / with the next frame's images, and their "
            "ratio: about 1.0 means guessing, higher means the method reads its images):",
            "",
            *look_away(folders, doc["families"]),
        ]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
