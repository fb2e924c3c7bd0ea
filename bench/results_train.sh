#!/usr/bin/env bash
# The training runs of docs/results.md, on the data of bench/results_data.sh (ROOT, default runs/r16).
#   bash bench/results_train.sh finetune   # block 2: the things-only model fine-tuned on house + urban sunny
#   bash bench/results_train.sh mix        # the shipped model: the things-only model trained on every family
#   bash bench/results_train.sh v2         # version 2: from scratch on the honest data (HONEST, default
#                                            runs/honest: bench/results_data.sh train), CHUNK_S seconds per call;
#                                            a fresh clone continues from bench/resume/cpu-v2 (see its README);
#                                            COMPILE=1 runs the steps through torch.compile
# Both resume exactly when rerun after a stop (Ctrl-C or a time limit writes a checkpoint first).
set -euo pipefail
ROOT=${ROOT:-runs/r16}
OMNIDS=${OMNIDS:-.venv/bin/omnids}
INIT=omnids/weights/omnids-cpu-things.pt
resume=()
run() {  # out, then the rest of the arguments
    local out=$1; shift
    [ -f "$out/last.pt" ] && resume=(--resume)
    nice -n 5 "$OMNIDS" train --init "$INIT" --out "$out" --seed 0 "${resume[@]}" "$@"
}
case ${1:-} in
  finetune)
    run "$ROOT/finetune" --config cpu-finetune --data "$ROOT/house" "$ROOT/urban-sunny" --weights 1 1 \
        --split train --val "$ROOT/urban-sunny" --val-split test --val-frames 5 train.snapshot_every=100 ;;
  mix)
    run "$ROOT/mix" --config cpu-mix --data "$ROOT/things" "$ROOT/house" "$ROOT/urban-sunny" "$ROOT/urban-cloudy" \
        "$ROOT/urban-sunset" "$ROOT/stress" --weights 2 2 1 1 1 1 --split train \
        --val "$ROOT/urban-sunny" --val-split test --val-frames 5 train.snapshot_every=100 ;;
  v2)
    H=${HONEST:-runs/honest}/train
    out=${HONEST:-runs/honest}/v2
    seed=bench/resume/cpu-v2  # the run's state committed at a session's end (small files): a fresh clone continues
    if [ ! -f "$out/last.pt" ] && [ -f "$seed/last.pt" ]; then
        mkdir -p "$out" && cp "$seed"/last.pt "$seed"/run.json "$seed"/config.yaml "$seed"/train_log.csv "$out"/
        echo "continuing the committed run state of $seed (step $(tail -n 1 "$seed/train_log.csv" | cut -d, -f1))"
    fi
    [ -f "$out/last.pt" ] && resume=(--resume)
    compile=(); [ "${COMPILE:-0}" = 1 ] && compile=(--compile)  # torch.compile the steps (a resume may switch it)
    nice -n 5 "$OMNIDS" train --config cpu-v2 --out "$out" --seed 0 --threads "${THREADS:-1}" "${resume[@]}" \
        "${compile[@]}" \
        --data "$H/things" "$H/house" "$H/urban-sunny" "$H/urban-cloudy" "$H/urban-sunset" "$H/stress" \
        --weights 2 2 1 1 1 1 --split train train.time_limit_s="${CHUNK_S:-0}" ;;
  *) echo "usage: bash bench/results_train.sh finetune|mix|v2" >&2; exit 2 ;;
esac
