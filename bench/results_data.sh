#!/usr/bin/env bash
# The datasets of docs/results.md: held-out test sets of every family (frames 181-190, seed 1) and the
# training sets (frames 1-N, seed 1), all with the omnimvs-urban rig at 1/4 scale (192x200 images), 16 spp.
# Rendering is deterministic (same seed, same bytes) and resumable: rerunning skips finished frames.
#   bash bench/results_data.sh test            # the six held-out sets (60 frames)
#   bash bench/results_data.sh train           # the training sets
# ROOT (default runs/r16) is where the datasets go; JOBS (default 2) the render processes.
set -euo pipefail
ROOT=${ROOT:-runs/r16}
JOBS=${JOBS:-2}
RIGSIM=${RIGSIM:-.venv/bin/rigsim}
common=(--rig omnimvs-urban --seed 1 --scale 0.25 --spp 16 --jobs "$JOBS" --no-fisheye-gt)
render() {  # name frames scene [params...]; the test frames 181-190 are always in --frames
    local name=$1 frames=$2 scene=$3; shift 3
    local params=()
    for kv in "$@"; do params+=(--param "$kv"); done
    nice -n 5 "$RIGSIM" render --scene "$scene" "${params[@]}" --frames "${frames:+$frames,}181-190" --test-frames 181-190 \
        --out "$ROOT/$name" "${common[@]}"
}
case ${1:-} in
  test)
    render things "" things
    render house "" house
    render urban-sunny "" urban weather=sunny
    render urban-cloudy "" urban weather=cloudy
    render urban-sunset "" urban weather=sunset
    render stress "" stress faces_object_distance_m=2.0
    ;;
  train)
    render house "${HOUSE:-1-40}" house
    render urban-sunny "${SUNNY:-1-40}" urban weather=sunny
    render things "${THINGS:-1-40}" things
    render urban-cloudy "${CLOUDY:-1-20}" urban weather=cloudy
    render urban-sunset "${SUNSET:-1-20}" urban weather=sunset
    render stress "${STRESS:-1-20}" stress faces_object_distance_m=2.0
    ;;
  *) echo "usage: bash bench/results_data.sh test|train" >&2; exit 2 ;;
esac
