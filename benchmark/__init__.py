"""omnibench: reference-exact evaluation of omnidirectional depth on OmniMVS-layout datasets.

* `benchmark.metrics`: pure math (the reference's five inverse-index metrics bit for bit, coverage,
  solid-angle weighting, the strict variant, the metric-depth family);
* `benchmark.regions`: region sets that partition the valid GT pixels (visibility, occlusion, thin
  structures, semantic classes, depth edges, latitude, distance);
* `benchmark.evaluate.score_predictions`: THE scoring function (benchmark CLI and training validation);
* `benchmark.results`: the versioned results JSON (per-frame and per-frame x region rows, pooled and
  frame-mean numbers derived from them) and its CSV tables;
* `benchmark.compare`: regression gate with paired bootstrap intervals; `benchmark.report`: self-contained
  HTML report from the Jinja2 templates in benchmark/templates (`benchmark.pages`: the page machinery of
  every HTML page); `benchmark.history`: the results database (`record`, `history`);
* `omnirig.cli.omnibench`: the `omnibench` command (`score`, `compare`, `report`, `regions`, `record`, `history`).

The legacy MAE/RMS use the reference's float32 summation (`rigsim.refmath`), whatever numpy is installed.

Importing `benchmark` imports neither torch nor Mitsuba (Mitsuba only for ray-cast regions).
Docs: docs/benchmark.md, docs/regions.md.
"""

__version__ = "0.1.0"

from .evaluate import ScoreConfig, ScoreError, score_predictions  # noqa: E402
from .regions import RegionConfig  # noqa: E402
from .results import Results, ResultsError  # noqa: E402

__all__ = ["__version__", "ScoreConfig", "ScoreError", "score_predictions", "RegionConfig", "Results", "ResultsError"]
