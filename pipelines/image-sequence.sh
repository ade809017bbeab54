#!/usr/bin/env bash
# Mosaics a numbered image sequence (JPEG or PNG), e.g. a drone's stills.
#
#   pipelines/image-sequence.sh 'DIR/frame_%05d.jpg' [OUT_DIR] [FPS]
#
# Writes OUT_DIR/mosaic.png (+ .json) and OUT_DIR/trajectory.jsonl; every 5 s
# a line says how many seconds of the sequence (frames / FPS) are done.
set -euo pipefail
. "$(dirname "$0")/env.sh"
pattern=${1:?usage: image-sequence.sh 'DIR/frame_%05d.jpg' [OUT_DIR] [FPS]}
out=${2:-.}
fps=${3:-30}
case "$pattern" in
  *.png|*.PNG) caps=image/png; dec=pngdec ;;
  *) caps=image/jpeg; dec=jpegdec ;;
esac
mkdir -p "$out"
run gst-launch-1.0 -e multifilesrc location="$pattern" caps="$caps,framerate=$fps/1" ! $dec ! videoconvert \
  ! progressreport update-freq=5 \
  ! orbextract ! hashmatch trajectory-location="$out/trajectory.jsonl" \
  ! mosaicstitch location="$out/mosaic.png" ! fakesink
