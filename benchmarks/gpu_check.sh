#!/usr/bin/env bash
# The GPU check, one prepared script for a machine with NVIDIA GPUs (run from the repository root):
#   bash benchmarks/gpu_check.sh [OUT_DIR]
# 1. the full profile's dry run on CUDA (every stage, toy widths, random weights in the real layouts);
# 2. bench_rollout.py at the CogVideoX1.5-5B shape in bf16: KeyWorld-10/20/40 against frame-to-frame;
# 3. LoRA steps (one GPU) and, with 2+ GPUs, ZeRO-2 steps of the CogVideoX1.5-5B-shaped generator at 768x1360,
#    with seconds per step and peak memory (benchmarks/generator_step.py);
# and prints one table: card, check, seconds, peak GPU memory, result. Each check has its own time limit, so a
# slow one cannot eat the others' time; a failed one is reported and the rest still run.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-gpu-check}
mkdir -p "$OUT"
PY=${PY:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
export PATH="$(dirname "$PY"):$PATH"
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
GPUS=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | wc -l)
echo "card: ${CARD:-none} x ${GPUS}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/nvidia-smi.csv" 2>&1
ROWS=()

check() {  # name, limit in seconds, command...
    local name=$1 limit=$2; shift 2
    local start=$SECONDS
    nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 > "$OUT/$name.mem" 2>/dev/null &
    local watcher=$!
    timeout "$limit" "$@" > "$OUT/$name.log" 2>&1
    local rc=$?
    kill "$watcher" 2>/dev/null
    local peak
    peak=$(sort -n "$OUT/$name.mem" 2>/dev/null | tail -1)
    ROWS+=("| ${CARD:-none} | $name | $((SECONDS - start)) | ${peak:-?} MiB | $([ $rc -eq 0 ] && echo ok || echo "failed ($rc): $OUT/$name.log") |")
}

check full-dry-run 420 make full-dry-run VENV="$(dirname "$(dirname "$PY")")" DRY_DIR="$PWD/$OUT/full-dry"
check bench-rollout-5b 420 "$PY" benchmarks/bench_rollout.py --shape cogvideox-5b --device cuda --dtype bf16 \
    --steps 4 --repeats 1
check lora-step-5b 300 "$PY" benchmarks/generator_step.py --shape cogvideox-5b --lora-rank 64 --dtype bf16
if [ "${GPUS:-0}" -ge 2 ]; then
    check zero2-step-5b 300 "$PY" -m accelerate.commands.launch --config_file conf/accelerate/deepspeed_zero2.yaml \
        --num_processes "$GPUS" benchmarks/generator_step.py --shape cogvideox-5b --dtype bf16
fi

echo
echo "| card | check | seconds | peak GPU memory | result |"
echo "|---|---|---|---|---|"
printf '%s\n' "${ROWS[@]}"
for name in bench-rollout-5b lora-step-5b zero2-step-5b; do
    [ -f "$OUT/$name.log" ] && { echo; echo "== $name"; grep -v "it/s\|step/s" "$OUT/$name.log" | tail -25; }
done
