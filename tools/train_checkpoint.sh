#!/usr/bin/env bash
# Retrains the shipped checkpoint on CPU: synthesize the data set (seed 7: 1500 train + 500 val
# scenes), train the compact config for a fixed wall-clock budget, export fp16 weights.
# Budget: 6 epochs (EPOCHS), stopped at TRAIN_MIN minutes (default 50) on 2 CPU threads;
# RESUME=1 continues an interrupted run from its last checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
DATA=${DATA:-.data/sim}
RUN=${RUN:-build/train_shipped}
TRAIN_MIN=${TRAIN_MIN:-50}
if [ ! -d "$DATA/cooperative-vehicle-infrastructure/vehicle-trajectories/val" ]; then
  .venv/bin/copad-sim -o "$DATA" --scenes-train 1500 --scenes-val 500 --seed 7
fi
.venv/bin/copad-train --data "$DATA" --out "$RUN" --config src/copad_predictor/copad_predictor/config/shipped_compact.yaml \
  --seed 7 --threads 2 --epochs "${EPOCHS:-6}" --time-budget-min "$TRAIN_MIN" --max-val-scenes 50 \
  --cache-dir build/cache ${RESUME:+--resume}
$PY tools/export_checkpoint.py "$RUN/last.pt" src/copad_predictor/copad_predictor/checkpoints/copad_sim.pt
bash tools/eval_shipped.sh
