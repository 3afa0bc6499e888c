#!/usr/bin/env bash
# Evaluation set of the splits by junction (issue 22, item 2): val scenes of
#   handdrawn        N, copad-sim's realistic profile, a seed nobody trained on (in distribution),
#   bologna_heldout  N_CITY, the Bologna junctions that copad_sim.splits holds out by default
#                    (20 %, seed 0),
#   unseen_city      N_CITY, its default unseen cities (Hamburg and Berlin): PER_KIND junctions of
#                    each type of each network,
# then `python -m copad_sim.splits` puts them into OUT/splits/{val,unseen_junction,unseen_city}
# (symlinks, split folder `val`), ready for `copad-eval --data OUT/splits/<split> --split val`.
# OUT (default .data/junction_eval), N (150), N_CITY (100), PER_KIND (3), SEED (901) from the
# environment. A part whose folder exists is not generated again.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-.data/junction_eval}
N=${N:-150}
N_CITY=${N_CITY:-100}
PER_KIND=${PER_KIND:-3}
SEED=${SEED:-901}
PY=.venv/bin/python
SIM=.venv/bin/copad-sim
# the split at the end runs with copad_sim.splits' defaults: the parts drawn with the same ones
DEFAULTS=$($PY tools/splits_defaults.py)
eval "$DEFAULTS"
HELD=$($PY -c "from copad_sim import city, splits; print(','.join(k for k in city.resolve(('bologna',)) if splits.held_out(k, $SPLIT_FRAC, $SPLIT_SEED)))")
UNSEEN=$($PY -c "from copad_sim.city import sample_junctions; print(','.join(sample_junctions(tuple('$SPLIT_UNSEEN_NETWORKS'.split(',')), $PER_KIND, 0)))")
mkdir -p "$OUT"
[ -d "$OUT/handdrawn" ] || $SIM -o "$OUT/handdrawn" --profile realistic --seed "$SEED" \
  --scenes-train 0 --scenes-val "$N" --first-scene-id 100000 --quiet
[ -d "$OUT/bologna_heldout" ] || $SIM -o "$OUT/bologna_heldout" --profile city --junctions "$HELD" \
  --seed "$SEED" --scenes-train 0 --scenes-val "$N_CITY" --first-scene-id 200000 --quiet
[ -d "$OUT/unseen_city" ] || $SIM -o "$OUT/unseen_city" --profile city --junctions "$UNSEEN" \
  --seed "$SEED" --scenes-train 0 --scenes-val "$N_CITY" --first-scene-id 300000 --quiet
$PY -m copad_sim.splits "$OUT/handdrawn" "$OUT/bologna_heldout" "$OUT/unseen_city" -o "$OUT/splits"
