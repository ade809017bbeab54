#!/usr/bin/env bash
# Renders a synthetic flight with exact ground truth and mosaics it:
# the same as the demo, with the renderer's options exposed.
#
#   pipelines/synthetic-flight.sh OUT_DIR [render-flight options...]
#   e.g. pipelines/synthetic-flight.sh /tmp/f --frames 300 --path circle --size 1920x1080
set -euo pipefail
. "$(dirname "$0")/env.sh"
out=${1:?usage: synthetic-flight.sh OUT_DIR [aeromosaic-render-flight options]}
shift
"$root/build/src/aeromosaic-render-flight" --out "$out/flight" "$@"
run gst-launch-1.0 -e multifilesrc location="$out/flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 \
  ! jpegdec ! videoconvert ! orbextract ! hashmatch trajectory-location="$out/trajectory.jsonl" \
  ! mosaicstitch location="$out/mosaic.png" ! fakesink
