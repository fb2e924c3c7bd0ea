"""The look-away test: does a method read its camera images, or does it guess?

A method is run twice on the same frames: once with each frame's own camera images, once with the images of
another frame of the same dataset (same rig, same scene family; `omnids eval --look-away` does both runs).
Both runs are scored against each frame's own GT by `benchmark.evaluate`; the ratio

    ratio = MAE(other frames' images) / MAE(true images)      (legacy MAE, mean over frames, % of N)

is about 1 for a method that ignores its images (the blind prior gives exactly 1.0) and large for one that
reads them. A ratio near 1 means the method's numbers come from what every frame of the family has in common
(the ground below, the sky above), not from the frame in front of it. The scoring is here; running methods is
`omnids`' job.

Record `omnibench-lookaway/1` (lookaway.json): metric, true and look-away values, ratio (null when the true
value is 0: a method exact on its own images), verdict, the image pairs and per frame both values.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes

from .metrics import LEGACY_METRICS
from .results import Results

LOOKAWAY_FORMAT = "omnibench-lookaway/1"
GUESSING_RATIO_MAX = 1.1
"""A ratio at or below this reads as guessing: other frames' images cost the method less than 10 % more error."""


class LookAwayError(UserError, ValueError):
    """Two results that cannot be compared as a look-away pair (other dataset, other frames, no numbers)."""


@dataclass(frozen=True)
class LookAwayReport:
    """The look-away numbers of one method on one dataset (module doc). `per_frame`: rows of frame, the frame
    whose images it was given (`images_of`), and the metric with the true and with the other images."""

    method: str
    dataset: str
    metric: str
    true_value: float
    away_value: float
    ratio: float | None
    pairs: dict[int, int]
    per_frame: list[dict[str, Any]] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        if self.ratio is None:
            return "exact on its own images: the ratio is undefined, the images are read"
        if self.ratio <= GUESSING_RATIO_MAX:
            return f"guessing: other frames' images change its {self.metric} by {100 * (self.ratio - 1):+.1f} %"
        return f"reads its images: other frames' images make its {self.metric} {self.ratio:.2f} x worse"

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": LOOKAWAY_FORMAT,
            "method": self.method,
            "dataset": self.dataset,
            "metric": self.metric,
            "true_images": self.true_value,
            "other_images": self.away_value,
            "ratio": self.ratio,
            "verdict": self.verdict,
            "guessing_ratio_max": GUESSING_RATIO_MAX,
            "images_of": {str(f): g for f, g in self.pairs.items()},
            "per_frame": self.per_frame,
        }

    def write(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        atomic_write_bytes(path, (json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n").encode())
        return path

    def format_line(self) -> str:
        ratio = "undefined" if self.ratio is None else f"{self.ratio:.3f}"
        return (
            f"look-away {self.method} on {self.dataset}: {self.metric} {self.true_value:.3f} with its own images, "
            f"{self.away_value:.3f} with other frames' -> ratio {ratio} ({self.verdict})"
        )


def _per_frame_values(res: Results, metric: str) -> dict[int, float]:
    return {
        int(row["frame"]): float(row["metrics"][metric])
        for row in res.per_frame
        if row.get("metrics", {}).get(metric) is not None and row["metrics"].get("count", 1) > 0
    }


def look_away_report(
    true_results: Results,
    away_results: Results,
    pairs: dict[int, int],
    method: str = "method",
    metric: str = "MAE",
) -> LookAwayReport:
    """The look-away ratio of `metric` (a legacy metric: its mean over frames) from the results of the run on
    true images and of the run on other frames' images (`pairs`: frame -> frame whose images it got)."""
    if metric not in LEGACY_METRICS:
        raise LookAwayError(f"look-away metric {metric!r}: expected one of {list(LEGACY_METRICS)}")
    if true_results.dataset.get("config_sha256") != away_results.dataset.get("config_sha256"):
        raise LookAwayError(
            f"look-away: the two results score different datasets ({true_results.dataset.get('root')} and "
            f"{away_results.dataset.get('root')}); both runs must be scored against the same GT"
        )
    true_frames = _per_frame_values(true_results, metric)
    away_frames = _per_frame_values(away_results, metric)
    if sorted(true_frames) != sorted(away_frames):
        raise LookAwayError(
            f"look-away: frames scored with true images {sorted(true_frames)} differ from those scored with "
            f"other images {sorted(away_frames)}"
        )
    if not true_frames:
        raise LookAwayError(f"look-away: no frame of {true_results.dataset.get('root')} has a scored {metric}")
    unpaired = sorted(f for f in true_frames if f not in pairs or pairs[f] == f)
    if unpaired:
        raise LookAwayError(f"look-away: frame(s) {unpaired} were not given another frame's images")
    true_value = (true_results.legacy or {}).get(metric)
    away_value = (away_results.legacy or {}).get(metric)
    if true_value is None or away_value is None:
        raise LookAwayError(f"look-away: the results have no legacy {metric}")
    ratio = away_value / true_value if true_value > 0 else None
    if ratio is not None and not math.isfinite(ratio):
        ratio = None
    rows = [
        {"frame": f, "images_of": pairs[f], f"{metric}_true": true_frames[f], f"{metric}_other": away_frames[f]}
        for f in sorted(true_frames)
    ]
    return LookAwayReport(
        method,
        str(true_results.dataset.get("name") or true_results.dataset.get("root")),
        metric,
        float(true_value),
        float(away_value),
        None if ratio is None else float(ratio),
        {int(f): int(g) for f, g in pairs.items()},
        rows,
    )


__all__ = ["GUESSING_RATIO_MAX", "LOOKAWAY_FORMAT", "LookAwayError", "LookAwayReport", "look_away_report"]
