#!/usr/bin/env bash
# `make demo`: the main job on an embedded default. Renders a small dataset with rigsim, runs the sweep
# baseline and the shipped OmniDS model, scores both with omnibench (full protocol, regions) and writes
# the HTML report. Everything it writes goes under the folder given as $1 (default runs/demo).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/demo}"
exec .venv/bin/python -m omnirig.demo --out "$out"
