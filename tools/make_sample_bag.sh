#!/usr/bin/env bash
# Regenerates bags/sample/ (the committed sample bag) - `make sample-bag` runs exactly this:
#   copad-sim: 3 val scenes, seed 7 (same seed -> byte-identical CSVs)
#   copad-bag convert: -> bags/sample/sample.mcap/ (rosbag2 folder, zstd-compressed mcap chunks,
#                         0.1 s V2X latency on the roadside tracks), plus bags/sample/README.md
# The output is deterministic: running it twice gives the same bytes.
# Layout: convert now names bags as rosbag2 does (-o X -> X/X_0.mcap), but the committed sample
# keeps the layout it was made with, sample.mcap/sample.mcap.mcap, the path the suite, setup.py
# and the docs use. So the bag is converted under TMP and moved into that layout: the storage
# file renamed and metadata.yaml's two file entries changed to match (readers follow
# metadata.yaml; the copy of it embedded in the mcap keeps naming sample_0.mcap).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${VENV:-.venv}/bin
SEED=7
SCENES=3
LATENCY=0.1
OUT=bags/sample/sample.mcap
export ROS_LOG_DIR=${ROS_LOG_DIR:-$PWD/build/ros_log}
mkdir -p build bags/sample
TMP=$(mktemp -d "$PWD/build/sample-bag.XXXXXX")
trap 'rm -rf "$TMP"' EXIT

"$BIN/copad-sim" -o "$TMP/V2X-Seq-TFD" --scenes-train 0 --scenes-val "$SCENES" --seed "$SEED" --quiet
"$BIN/copad-bag" convert "$TMP/V2X-Seq-TFD" -o "$TMP/sample" --split val \
    --infra-latency "$LATENCY" --compress --no-progress
FILE=$(basename "$OUT").mcap                       # sample.mcap.mcap
mkdir "$TMP/layout"
mv "$TMP/sample/sample_0.mcap" "$TMP/layout/$FILE"
META="$TMP/layout/metadata.yaml"
sed "s/sample_0\.mcap\$/$FILE/" "$TMP/sample/metadata.yaml" > "$META"
if [ "$(grep -c "$FILE\$" "$META")" != 2 ] || grep -q sample_0 "$META"; then
    echo "make_sample_bag.sh: unexpected metadata.yaml from copad-bag convert" >&2; exit 1
fi
"$BIN/copad-bag" info "$TMP/layout" > /dev/null   # it reads in this layout
# Replace the old sample only now (a failed run leaves it as it was).
if [ -e "$OUT" ]; then mv "$OUT" "$TMP/old"; fi
mv "$TMP/layout" "$OUT" || { mv "$TMP/old" "$OUT"; exit 1; }

INFO=$("$BIN/copad-bag" info "$OUT")
SIZE=$(du -sh "$OUT" | cut -f1)
cat > bags/sample/README.md <<EOF
# bags/sample: the committed sample bag

\`sample.mcap/\` is a rosbag2 folder (mcap storage, zstd-compressed chunks; the storage file
inside is \`sample.mcap.mcap\`, the layout of bags written before \`copad-bag convert\` named
bags as rosbag2 does, \`X/X_0.mcap\`; kept so that its path stays the same). Size: ${SIZE}.

Contents: ${SCENES} synthesized val scenes (SUMO via \`copad-sim\`, seed ${SEED}), 10 s each at
10 Hz, converted by \`copad-bag convert\` with a ${LATENCY} s V2X latency on the roadside tracks.
Topics, QoS and the stamps vs bag time contract: see \`bags/README.md\`.

Regenerate (deterministic) with \`make sample-bag\`, i.e. \`bash tools/make_sample_bag.sh\`:

    copad-sim -o TMP/V2X-Seq-TFD --scenes-train 0 --scenes-val ${SCENES} --seed ${SEED} --quiet
    copad-bag convert TMP/V2X-Seq-TFD -o TMP/sample --split val --infra-latency ${LATENCY} \\
        --compress --no-progress
    # then: TMP/sample/sample_0.mcap -> ${OUT}/${FILE}, also in metadata.yaml

Play it (e.g. 5x, for nodes started with \`use_sim_time:=true\`):

    copad-bag play bags/sample/sample.mcap --rate 5

\`copad-bag info bags/sample/sample.mcap\`:

\`\`\`
${INFO}
\`\`\`
EOF
echo "wrote $OUT ($SIZE) and bags/sample/README.md"
