#!/usr/bin/env bash
# The default checkpoint's recipe, on the dataset cache (python -m core.data build):
#   stage 1 trains the generation module; stages 2 (interaction module) and 3 (control branch) both
#   start from stage 1 with its generation module frozen, so they can run side by side; export
#   merges them into core/weights/freemotion_default, whose control branch then trains on (stage 3b).
#   Every stage resumes from its run folder:
#   rerun this script after an interruption. The embedded model was trained on a 2-core CPU, one
#   core per run (--threads 1); on a GPU drop --threads and raise the steps.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
T=${THREADS:-1}
mkdir -p runs
$PY -m core.train --stage 1 --out runs/stage1 --steps ${STAGE1_STEPS:-2400} --batch-size 16 --lr 2e-4 \
    --warmup 200 --threads $T --resume >> runs/stage1.out 2>&1
$PY -m core.train --stage 2 --out runs/stage2 --init runs/stage1/last.safetensors --steps ${STAGE2_STEPS:-2000} \
    --batch-size 8 --max-frames 200 --lr 1e-4 --warmup 100 --threads $T --resume >> runs/stage2.out 2>&1 &
$PY -m core.train --stage 3 --out runs/stage3 --init runs/stage1/last.safetensors --steps ${STAGE3_STEPS:-2000} \
    --batch-size 8 --lr 2e-4 --warmup 50 --threads $T --resume >> runs/stage3.out 2>&1 &
wait
$PY -m core.export runs/stage2/last.safetensors --control-from runs/stage3/last.safetensors
# The control branch trains on from the merged model (the committed run was stopped by --minutes at
# step 6613 of 8000); export puts the longer-trained branch into the default.
$PY -m core.train --stage 3 --out runs/stage3b --init core/weights/freemotion_default.safetensors \
    --steps ${STAGE3B_STEPS:-8000} --minutes ${STAGE3B_MINUTES:-105} --batch-size 8 --lr 2e-4 --warmup 50 \
    --seed 1 --amp bf16 --threads $T --resume >> runs/stage3b.out 2>&1
$PY -m core.export core/weights/freemotion_default.safetensors --control-from runs/stage3b/last.safetensors
