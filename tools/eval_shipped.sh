#!/usr/bin/env bash
# Evaluates the shipped checkpoint on the held-out synthesized val split (500 scenes, seed 7),
# cooperative (vehicle + roadside, KF early fusion) and single-vehicle (the same scenes with the
# roadside files left out), against constant velocity; writes build/model_card/*.{json,md}.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-.data/sim}
CKPT=${CKPT:-src/copad_predictor/copad_predictor/checkpoints/copad_sim.pt}
OUT=build/model_card
VONLY=build/model_card/vehicle_only_data
mkdir -p "$OUT"
# Single-vehicle view of the same scenes: no infrastructure (and no fused) trajectories.
rm -rf "$VONLY" && mkdir -p "$VONLY/cooperative-vehicle-infrastructure"
for part in vehicle-trajectories traffic-light; do
  ln -s "$PWD/$DATA/cooperative-vehicle-infrastructure/$part" "$VONLY/cooperative-vehicle-infrastructure/$part"
done
ln -s "$PWD/$DATA/maps" "$VONLY/maps"
[ -d "$DATA/copad-ground-truth" ] && ln -s "$PWD/$DATA/copad-ground-truth" "$VONLY/copad-ground-truth"
.venv/bin/copad-eval --data "$DATA" --checkpoint "$CKPT" --split val --threads 2 \
  --cache-dir build/cache --json "$OUT/cooperative.json" --markdown "$OUT/cooperative.md" \
  --plot 4 --plot-dir "$OUT/plots"
.venv/bin/copad-eval --data "$VONLY" --checkpoint "$CKPT" --split val --threads 2 \
  --cache-dir build/cache --json "$OUT/vehicle_only.json" --markdown "$OUT/vehicle_only.md"
