#!/usr/bin/env bash
# The GPU check, one prepared script for a machine with NVIDIA GPUs (run from anywhere):
#   bash benchmarks/gpu_check.sh [OUT_DIR]        (PY=/path/to/python to choose the environment)
# It needs an environment with kw installed (`make install`, or `pip install -e ".[test,distributed]"` beside a CUDA
# torch); it installs nothing, so it also runs where there is no network.
# 1. the full profile's dry run on CUDA (every stage, toy widths, random weights in the real layouts);
# 2. bench_rollout.py at the CogVideoX1.5-5B shape in bf16: KeyWorld-10/20/40 against frame-to-frame;
# 3. LoRA steps (one GPU) and, with 2+ GPUs, ZeRO-2 steps of the CogVideoX1.5-5B-shaped generator at 768x1360,
#    with seconds per step and peak memory (benchmarks/generator_step.py);
# 4. the clock check on the GPU: the tiny models at 128x128, counted speed-ups (FLOPs, and the roofline with this
#    card's measured rates) against the measured ones.
# Each check has its own time limit (about 10 minutes in all), writes its log under OUT_DIR and adds its row to
# OUT_DIR/table.md as soon as it ends, so a run cut short still reports what finished.
set -uo pipefail
OUT=$(realpath -m "${1:-/tmp/kw-gpu-check}")
cd "$(dirname "$0")/.."
PY=$(command -v "${PY:-.venv/bin/python}" || command -v python3)
if ! "$PY" -c "import kw, torch, diffusers" 2>/dev/null; then
    echo "gpu_check: $PY cannot import kw, torch and diffusers: install the project first (make install)"; exit 2
fi
BIN=$(dirname "$PY")
export PATH="$BIN:$PATH"
mkdir -p "$OUT"
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
GPUS=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | wc -l)
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/nvidia-smi.csv" 2>&1
echo "card: ${CARD:-none} x ${GPUS}; torch $("$PY" -c 'import torch; print(torch.__version__, torch.cuda.is_available())')"
TABLE="$OUT/table.md"
printf '| card | check | seconds | peak GPU memory (nvidia-smi) | result |\n|---|---|---|---|---|\n' > "$TABLE"

check() {  # name, limit in seconds, command...
    local name=$1 limit=$2; shift 2
    local start=$SECONDS
    nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 > "$OUT/$name.mem" 2>/dev/null &
    local watcher=$!
    timeout -k 20 "$limit" "$@" > "$OUT/$name.log" 2>&1
    local rc=$?
    kill "$watcher" 2>/dev/null
    local peak
    peak=$(sort -n "$OUT/$name.mem" 2>/dev/null | tail -1)
    local result="ok"
    [ $rc -eq 0 ] || result="failed ($rc; 124: timed out): $OUT/$name.log"
    echo "| ${CARD:-none} x ${GPUS} | $name | $((SECONDS - start)) | ${peak:-?} MiB | $result |" | tee -a "$TABLE"
}

DRY="$OUT/full-dry"
rm -rf "$DRY"
check full-dry-run 180 bash -c "kw smoke-copy --profile full_dry '$DRY' && cd '$DRY' && kw dry-weights && dvc repro"
check bench-rollout-5b 180 "$PY" benchmarks/bench_rollout.py --shape cogvideox-5b --device cuda --dtype bf16 \
    --steps 4 --repeats 1
# the one-GPU set-up as the DAG names it (conf/launch/lora_1gpu.yaml): its launcher and its LoRA rank
LORA="kw params profile=full launch=lora_1gpu --get"
LORA_LAUNCH=$($LORA launch.command) && LORA_RANK=$($LORA train_generator.model.lora_rank) || exit 2
check lora-step-5b 90 $LORA_LAUNCH benchmarks/generator_step.py --shape cogvideox-5b --lora-rank "$LORA_RANK" \
    --dtype bf16
check clock-check-128 90 "$PY" benchmarks/bench_rollout.py --device cuda --size 128 --steps 20 --repeats 3 --clock-check
if [ "${GPUS:-0}" -ge 2 ]; then
    # the DAG's own launcher (conf/launch/zero2_8gpu.yaml), on as many GPUs as the machine has
    ZERO2=$(kw params --get launch.command launch=zero2_8gpu launch.processes="$GPUS") || exit 2
    check zero2-step-5b 120 $ZERO2 benchmarks/generator_step.py --shape cogvideox-5b --dtype bf16
fi

echo
cat "$TABLE"
for name in bench-rollout-5b lora-step-5b clock-check-128 zero2-step-5b; do
    [ -f "$OUT/$name.log" ] && { echo; echo "== $name"; grep -v "it/s\|step/s" "$OUT/$name.log" | tail -25; }
done
