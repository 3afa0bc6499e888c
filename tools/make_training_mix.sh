#!/usr/bin/env bash
# The training mix of issue 22 (items 4-5): real city junctions + the hand-drawn ones, written in
# parts so that a synthesis of several hours survives interruptions and spans sessions.
#   OUT/parts/hd-val    copad-sim --profile realistic, VAL val scenes (seed SEED)
#   OUT/parts/city-val  copad-sim --profile city on the Bologna junctions that copad_sim.splits
#                       does NOT hold out (80 %), VAL val scenes (seed SEED + 1)
#   OUT/parts/hd-NN, OUT/parts/city-NN
#                       PART train scenes each (seeds 100 * SEED + NN and 100 * (SEED + 1) + NN,
#                       scene ids from 1,000,000 and 2,000,000 + NN * 100,000), alternating so
#                       that whatever exists is a balanced mix; HANDDRAWN / CITY train scenes
#                       in all, rounded up to whole parts
#   OUT/splits          python -m copad_sim.splits over every finished part: OUT/splits/train
#                       (symlinks) and OUT/splits/val (in distribution); Hamburg and Berlin are
#                       never generated here (they are the unseen city:
#                       tools/make_junction_eval.sh), nor Bologna's held-out junctions.
# A part is written into OUT/parts/.NAME.partial and renamed when copad-sim finished it: a
# finished part is never written again, an interrupted one is deleted and redone on the next
# run (so kill it at any time; rerun the same command to go on). SPLITS=0 skips the splits
# step (e.g. while parts are still missing); ONLY=hd|city makes only that source's parts.
# Defaults: HANDDRAWN=10000 CITY=10000 PART=1000 VAL=300 SEED=41 WORKERS=1 OUT=.data/mix22
# (SIM, PY: the copad-sim and Python to run, for tests).
# Train with: copad-train --data OUT/splits/train --val-split val ... (its val = in distribution).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-.data/mix22}
HANDDRAWN=${HANDDRAWN:-10000}
CITY=${CITY:-10000}
PART=${PART:-1000}
VAL=${VAL:-300}
SEED=${SEED:-41}
WORKERS=${WORKERS:-1}
SPLITS=${SPLITS:-1}
ONLY=${ONLY:-}
PY=${PY:-.venv/bin/python}
SIM=${SIM:-.venv/bin/copad-sim}
# Bologna's junctions that copad_sim.splits' default draw does not hold out.
TRAINJ=$($PY -c "from copad_sim import city, splits as s; print(','.join(k for k in city.resolve(('bologna',)) if not s.held_out(k, s.DEFAULT_UNSEEN_JUNCTION_FRAC, s.DEFAULT_SEED)))")
mkdir -p "$OUT/parts"
stamp() { echo "== $(date -u +%H:%M:%S) $* | $(uptime | sed 's/.*load/load/')"; }

# part NAME PROFILE SEED FIRST_ID N_TRAIN N_VAL [copad-sim options...]
part() {
  local name=$1 profile=$2 seed=$3 first=$4 ntrain=$5 nval=$6
  shift 6
  local dst="$OUT/parts/$name" tmp="$OUT/parts/.$name.partial"
  [ -d "$dst" ] && return 0
  rm -rf "$tmp"
  stamp "part $name: $profile, seed $seed, $ntrain train + $nval val scenes"
  $SIM -o "$tmp" --profile "$profile" --seed "$seed" --scenes-train "$ntrain" \
    --scenes-val "$nval" --first-scene-id "$first" --workers "$WORKERS" --quiet "$@"
  mv "$tmp" "$dst"
}

n_hd=$(( (HANDDRAWN + PART - 1) / PART ))
n_city=$(( (CITY + PART - 1) / PART ))
[ "$ONLY" = city ] || part hd-val realistic "$SEED" 900000 0 "$VAL"
[ "$ONLY" = hd ] || part city-val city $((SEED + 1)) 1900000 0 "$VAL" --junctions "$TRAINJ"
for ((k = 0; k < (n_hd > n_city ? n_hd : n_city); k++)); do
  nn=$(printf '%02d' "$k")
  if [ "$ONLY" != city ] && [ "$k" -lt "$n_hd" ]; then
    part "hd-$nn" realistic $((100 * SEED + k)) $((1000000 + k * 100000)) "$PART" 0
  fi
  if [ "$ONLY" != hd ] && [ "$k" -lt "$n_city" ]; then
    part "city-$nn" city $((100 * (SEED + 1) + k)) $((2000000 + k * 100000)) "$PART" 0 \
      --junctions "$TRAINJ"
  fi
done
stamp "parts done"
if [ "$SPLITS" = 1 ]; then
  rm -rf "$OUT/splits"
  $PY -m copad_sim.splits "$OUT"/parts/[a-z]* -o "$OUT/splits"
  stamp "splits written: $OUT/splits"
fi
