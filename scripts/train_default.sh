#!/usr/bin/env bash
# The default checkpoint's recipe: stage 1 then stage 2 on the dataset cache (python -m core.data build).
# Both stages resume from their run folder: rerun this script after an interruption.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
mkdir -p runs
$PY -m core.train --stage 1 --out runs/stage1 --steps ${STAGE1_STEPS:-4500} --minutes ${STAGE1_MIN:-75} \
    --batch-size 16 --lr 2e-4 --warmup 200 --resume >> runs/stage1.out 2>&1
$PY -m core.train --stage 2 --out runs/stage2 --init runs/stage1/last.safetensors --steps ${STAGE2_STEPS:-2000} \
    --minutes ${STAGE2_MIN:-40} --batch-size 8 --max-frames 200 --lr 1e-4 --warmup 100 --resume >> runs/stage2.out 2>&1
