#!/usr/bin/env bash
# The default checkpoint's recipe: stage 1 then stage 2 on the dataset cache (python -m core.data build).
# Both stages resume from their run folder: rerun this script after an interruption. The embedded
# model was trained this way on one CPU core (--threads 1); on a GPU drop --threads and raise the steps.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
mkdir -p runs
$PY -m core.train --stage 1 --out runs/stage1 --steps ${STAGE1_STEPS:-2400} --minutes ${STAGE1_MIN:-0} \
    --batch-size 16 --lr 2e-4 --warmup 200 --threads ${THREADS:-1} --resume >> runs/stage1.out 2>&1
$PY -m core.train --stage 2 --out runs/stage2 --init runs/stage1/last.safetensors --steps ${STAGE2_STEPS:-800} \
    --minutes ${STAGE2_MIN:-0} --batch-size 8 --max-frames 200 --lr 1e-4 --warmup 100 --threads ${THREADS:-1} \
    --resume >> runs/stage2.out 2>&1
$PY -m core.export runs/stage2/last.safetensors
