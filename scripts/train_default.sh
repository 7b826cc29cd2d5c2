#!/usr/bin/env bash
# The default checkpoint's recipe: stage 1 then stage 2, both resumable (rerun this script to resume).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
$PY -m core.train --stage 1 --out runs/stage1 --steps 6000 --minutes ${STAGE1_MIN:-45} --batch-size 16 \
    --lr 2e-4 --warmup 200 --resume >> runs/stage1.out 2>&1
$PY -m core.train --stage 2 --out runs/stage2 --init runs/stage1/last.safetensors --steps 3000 \
    --minutes ${STAGE2_MIN:-35} --batch-size 8 --max-frames 200 --lr 1e-4 --warmup 100 --resume >> runs/stage2.out 2>&1
