#!/usr/bin/env bash
# Retrains the shipped checkpoint on CPU (MODEL_CARD.md says how the shipped one was made):
#   1. synthesize the data with copad-sim's realistic profile (the default): TRAIN_SCENES train +
#      VAL_SCENES val scenes, seed 21 (every junction type of the profile, in turn);
#   2. train the compact streaming config (config/shipped_compact.yaml) for TRAIN_MIN minutes on
#      2 CPU threads, a checkpoint every epoch (RESUME=1 continues an interrupted run);
#   3. export the best epoch (safetensors weights + JSON config) and evaluate it
#      (tools/eval_shipped.sh: cooperative vs vehicle-only, both truths).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
DATA=${DATA:-.data/sim2}
RUN=${RUN:-build/train_stream}
TRAIN_SCENES=${TRAIN_SCENES:-3500}
VAL_SCENES=${VAL_SCENES:-300}
TRAIN_MIN=${TRAIN_MIN:-100}
WORKERS=${WORKERS:-2}
if [ ! -d "$DATA/cooperative-vehicle-infrastructure/vehicle-trajectories/val" ]; then
  .venv/bin/copad-sim -o "$DATA" --scenes-train "$TRAIN_SCENES" --scenes-val "$VAL_SCENES" \
    --seed 21 --workers "$WORKERS"
fi
.venv/bin/copad-train --data "$DATA" --out "$RUN" \
  --config src/copad_predictor/copad_predictor/config/shipped_compact.yaml \
  --seed 7 --threads 2 --time-budget-min "$TRAIN_MIN" --max-val-scenes 100 \
  --cache-dir build/cache ${RESUME:+--resume}
$PY tools/export_checkpoint.py "$RUN/best.pt" src/copad_predictor/copad_predictor/checkpoints/copad_sim.pt
DATA="$DATA" bash tools/eval_shipped.sh
