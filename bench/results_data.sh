#!/usr/bin/env bash
# The datasets of docs/results.md (version 2, "honest data"): with the current generators every frame is a
# different layout (things: a crowd in a varying enclosure; house and urban: varying rooms and streets;
# stress: a layout drawn per frame), images denoised with Open Image Denoise (the default).
#   held-out sets: frames 901-904 of seed 7 of every family (never used for training or the prior)
#   training sets: frames 1-60 (things) and 1-30 (the others) of seed 2, the prior's training data and the
#     model's; frames 12 and 60 (things), 6 and 30 (the others) are their test split, never trained on
# All with the omnimvs-urban rig at 1/4 scale (192x200 images), 16 spp, no per-camera GT maps.
# Rendering is deterministic (same seed, same bytes) and resumable: rerunning skips finished frames.
#   bash bench/results_data.sh test            # the six held-out sets (24 frames)
#   bash bench/results_data.sh train           # the training sets (about 2 h on one core; 12 / 6 frames
#                                              # each until the version-2 run's step 2945, see docs/results.md)
# ROOT (default runs/honest) is where the datasets go; JOBS (default 1) the render processes; ONLY (e.g.
# "house stress") limits a run to those families.
set -euo pipefail
ROOT=${ROOT:-runs/honest}
JOBS=${JOBS:-1}
RIGSIM=${RIGSIM:-.venv/bin/rigsim}
ONLY=${ONLY:-}
common=(--rig omnimvs-urban --scale 0.25 --spp 16 --jobs "$JOBS" --no-fisheye-gt)
render() {  # split name seed frames test-frames scene [params...]
    local split=$1 name=$2 seed=$3 frames=$4 test=$5 scene=$6; shift 6
    if [ -n "$ONLY" ] && [[ " $ONLY " != *" $name "* ]]; then return 0; fi
    local params=()
    for kv in "$@"; do params+=(--param "$kv"); done
    # a family with failed frames does not stop the others; the script names them and fails at the end
    nice -n 10 "$RIGSIM" render --scene "$scene" "${params[@]}" --frames "$frames" --test-frames "$test" \
        --seed "$seed" --out "$ROOT/$split/$name" "${common[@]}" || failed+=("$ROOT/$split/$name")
}
failed=()
families() {  # split seed frames test-frames [frames test-frames of the families other than things]
    local other=${5:-$3} other_test=${6:-$4}
    render "$1" things "$2" "$3" "$4" things
    render "$1" house "$2" "$other" "$other_test" house
    render "$1" urban-sunny "$2" "$other" "$other_test" urban weather=sunny
    render "$1" urban-cloudy "$2" "$other" "$other_test" urban weather=cloudy
    render "$1" urban-sunset "$2" "$other" "$other_test" urban weather=sunset
    render "$1" stress "$2" "$other" "$other_test" stress
}
case ${1:-} in
  test) families test 7 901-904 901-904 ;;
  train) families train 2 1-60 12,60 1-30 6,30 ;;
  *) echo "usage: bash bench/results_data.sh test|train" >&2; exit 2 ;;
esac
if [ ${#failed[@]} -gt 0 ]; then
    echo "frames failed in: ${failed[*]} (rigsim render named them above; rerun this command to retry them)" >&2
    exit 1
fi
