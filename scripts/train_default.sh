#!/usr/bin/env bash
# The default checkpoint's recipe, on the dataset cache (python -m core.tools.data build):
#   stage 1 trains the generation module (two frames a token, rare actions drawn more often),
#   then three more times from its own checkpoint with lower learning rates (warm restarts);
#   stages 2 (interaction module) and 3 (control branch) both start from stage 1 with its
#   generation module frozen, so they run side by side, one core each; stage 2 then goes on from
#   its own interaction module at a lower rate (--keep-interaction); after the last stage-1 run
#   the interaction module is re-fitted to it and a new control branch trained, and export merges
#   them into core/weights/freemotion_default; then the same after two more stage-1 runs at a held
#   rate, and once more after the second went on with more crops from the clip's start. Every
#   stage resumes from its run folder: rerun
#   this script after an interruption. The embedded model was trained on a 2-core CPU, one core
#   per run (--threads 1); on a GPU drop --threads and raise the steps and the batch.
#   STAGE1_INIT=core/weights/freemotion_default.safetensors continues stage 1 from the committed
#   weights on a fresh machine instead of starting from random ones.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
T=${THREADS:-1}
mkdir -p runs
# refit STAGE1 STAGE2_FROM STAGE2_RUN STAGE3_RUN: the interaction module of STAGE2_FROM re-fitted
# to the generation module of STAGE1 (export --generation-from, then --keep-interaction), beside a
# new control branch on STAGE1 on the other core.
refit() {
    [ -f runs/$3_init.safetensors ] || $PY -m core.tools.export runs/$2/last.safetensors \
        --generation-from runs/$1/last.safetensors --full --out runs/$3_init.safetensors
    taskset -c 1 $PY -m core.tools.train --stage 2 --out runs/$3 --init runs/$3_init.safetensors \
        --keep-interaction --steps ${STAGE2_REFIT_STEPS:-3000} --minutes ${STAGE2_REFIT_MINUTES:-34} \
        --batch-size 16 --max-frames 200 --lr 5e-5 --warmup 50 --save-minutes 3 --threads $T --resume \
        >> runs/$3.out 2>&1 &
    taskset -c 0 $PY -m core.tools.train --stage 3 --out runs/$4 --init runs/$1/last.safetensors \
        --steps ${STAGE3_STEPS:-2300} --minutes ${STAGE3_MINUTES:-30} --batch-size 16 --lr 2e-4 \
        --warmup 100 --balance 0.5 --threads $T --resume >> runs/$4.out 2>&1 &
    wait
}
INIT1=()
[ -n "${STAGE1_INIT:-}" ] && INIT1=(--init "$STAGE1_INIT")
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1 "${INIT1[@]}" --frames-per-token 2 \
    --steps ${STAGE1_STEPS:-8500} --minutes ${STAGE1_MINUTES:-92} --batch-size 32 --lr 2e-4 --warmup 500 \
    --balance 0.5 --save-minutes 4 --threads $T --resume >> runs/stage1.out 2>&1
# A warm restart: the same generation module on, fresh optimiser, a second and lower cosine.
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1b --init runs/stage1/last.safetensors \
    --steps ${STAGE1B_STEPS:-6000} --minutes ${STAGE1B_MINUTES:-90} --batch-size 32 --lr 1e-4 --warmup 200 \
    --balance 0.5 --save-minutes 4 --threads $T --resume >> runs/stage1b.out 2>&1
# A second warm restart, lower again.
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1c --init runs/stage1b/last.safetensors \
    --steps ${STAGE1C_STEPS:-12000} --minutes ${STAGE1C_MINUTES:-95} --batch-size 32 --lr 7e-5 --warmup 200 \
    --balance 0.5 --save-minutes 4 --threads $T --resume >> runs/stage1c.out 2>&1
taskset -c 0 $PY -m core.tools.train --stage 2 --out runs/stage2 --init runs/stage1c/last.safetensors \
    --steps ${STAGE2_STEPS:-8000} --minutes ${STAGE2_MINUTES:-90} --batch-size 16 --max-frames 200 --lr 1e-4 \
    --warmup 100 --threads $T --resume >> runs/stage2.out 2>&1 &
taskset -c 1 $PY -m core.tools.train --stage 3 --out runs/stage3 --init runs/stage1c/last.safetensors \
    --steps ${STAGE3_STEPS:-2300} --minutes ${STAGE3_MINUTES:-30} --batch-size 16 --lr 2e-4 --warmup 100 \
    --balance 0.5 --threads $T --resume >> runs/stage3.out 2>&1 &
wait
# The interaction module trained on from its own checkpoint, at a lower rate.
taskset -c 1 $PY -m core.tools.train --stage 2 --out runs/stage2b --init runs/stage2/last.safetensors \
    --keep-interaction --steps ${STAGE2B_STEPS:-6000} --minutes ${STAGE2B_MINUTES:-90} --batch-size 16 \
    --max-frames 200 --lr 5e-5 --warmup 50 --save-minutes 3 --threads $T --resume >> runs/stage2b.out 2>&1
# A third warm restart of stage 1, rare actions drawn more often; the cosine is over 12000 steps,
# the run stops at its time budget.
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1d --init runs/stage1c/last.safetensors \
    --steps 12000 --minutes ${STAGE1D_MINUTES:-36} --batch-size 32 --lr 5e-5 --warmup 200 \
    --balance 0.7 --save-minutes 3 --threads $T --resume >> runs/stage1d.out 2>&1
# The interaction module re-fitted to the new generation module, and a new control branch.
refit stage1d stage2b stage2c stage3b
# Two more stage-1 runs at a held rate (a decaying one below about 2.5e-5 doubled FID): the first
# decays with its 150-minute budget and was stopped at step 6450 (lr 2.5e-5); the second holds
# 4.5e-5 and starts half of its crops at the clip's first frame; step 1991 is the default's.
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1e --init runs/stage1d/last.safetensors \
    --steps ${STAGE1E_STEPS:-6450} --minutes 150 --batch-size 32 --lr 4.5e-5 --warmup 100 \
    --balance 0.7 --save-minutes 3 --threads $T --resume >> runs/stage1e.out 2>&1
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1f --init runs/stage1e/last.safetensors \
    --steps ${STAGE1F_STEPS:-1991} --schedule constant --batch-size 32 --lr 4.5e-5 --warmup 100 \
    --balance 0.7 --from-start 0.5 --save-minutes 3 --threads $T --resume >> runs/stage1f.out 2>&1
# The interaction module re-fitted once more (the previous default's is its state after 30 of the
# 34 minutes, step 2611) beside a new control branch.
refit stage1f stage2c stage2d stage3c
# The held-rate run went on to step 4966; a copy of its state went on to step 6766 with nine crops
# in ten starting at the clip's first frame (the bows come out): the default's generation module,
# with the interaction module re-fitted to it (3000 steps) and a new control branch (1855 steps in
# its 30 minutes).
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1f --init runs/stage1e/last.safetensors \
    --steps 4966 --schedule constant --batch-size 32 --lr 4.5e-5 --warmup 100 \
    --balance 0.7 --from-start 0.5 --save-minutes 3 --threads $T --resume >> runs/stage1f.out 2>&1
[ -d runs/stage1l ] || cp -r runs/stage1f runs/stage1l
taskset -c 1 $PY -m core.tools.train --stage 1 --out runs/stage1l --init runs/stage1e/last.safetensors \
    --steps 6766 --schedule constant --batch-size 32 --lr 4.5e-5 --warmup 100 \
    --balance 0.7 --from-start 0.9 --save-minutes 3 --threads $T --resume >> runs/stage1l.out 2>&1
refit stage1l stage2d stage2e stage3d
$PY -m core.tools.export runs/stage2e/last.safetensors --control-from runs/stage3d/last.safetensors
