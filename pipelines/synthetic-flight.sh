#!/usr/bin/env bash
# Renders a synthetic flight with exact ground truth, mosaics it and scores
# the trajectory against the truth: the same as the demo, with the
# renderer's options exposed and orbextract's properties in ORBEXTRACT_PROPS.
#
#   [ORBEXTRACT_PROPS="prop=value ..."] pipelines/synthetic-flight.sh OUT_DIR [render-flight options...]
#   e.g. pipelines/synthetic-flight.sh /tmp/f --frames 300 --path circle --size 1920x1080
#        ORBEXTRACT_PROPS="edge-threshold=19" pipelines/synthetic-flight.sh /tmp/s --size 240x135
set -euo pipefail
. "$(dirname "$0")/env.sh"
out=${1:?usage: synthetic-flight.sh OUT_DIR [aeromosaic-render-flight options]}
shift
rendered=$("$(tool aeromosaic-render-flight)" --out "$out/flight" "$@")
echo "$rendered"
size=$(sed -n 's/.* frames of \([0-9]*x[0-9]*\),.*/\1/p' <<<"$rendered")
read -r -a props <<<"${ORBEXTRACT_PROPS:-}"
run gst-launch-1.0 -e multifilesrc location="$out/flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 \
  ! jpegdec ! "${queue_thread[@]}" ! videoconvert ! orbextract "${props[@]}" ! "${queue_thread[@]}" \
  ! hashmatch trajectory-location="$out/trajectory.jsonl" ! "${queue_thread[@]}" \
  ! mosaicstitch location="$out/mosaic.png" ! fakesink
echo "== accuracy against the rendered truth:"
"$(tool aeromosaic-metrics)" "$out/trajectory.jsonl" "$out/flight/truth.csv" "$size"
