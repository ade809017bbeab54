#!/usr/bin/env bash
# Mosaics a numbered image sequence (JPEG or PNG), e.g. a drone's stills.
#
#   [ORBEXTRACT_PROPS=...] [MOSAICSTITCH_PROPS=...] pipelines/image-sequence.sh 'DIR/frame_%05d.jpg' [OUT_DIR] [FPS]
#
# Stills overlap their neighbours less than video frames do, and every one
# belongs in the mosaic: orbextract keeps 10,000 features (ORBEXTRACT_PROPS,
# default "max-features=10000"; 2,000 is the element's default, for video)
# and mosaicstitch stitches every registered frame (MOSAICSTITCH_PROPS,
# default "stitch-mode=all").
# The numbering may start anywhere (a camera's DJI_0018.jpg, say): the
# first file found from 0 up is the first frame, and the sequence ends at
# the first number missing after it.
# Writes OUT_DIR/mosaic.png (+ .json) and OUT_DIR/trajectory.jsonl. It
# first says how many stills it found ("N stills, FIRST to LAST"), then
# every 5 s how many of them are decoded ("progressreport0 (00:00:05): 40
# buffers"). FPS (default 30) only sets the timestamps.
set -euo pipefail
. "$(dirname "$0")/env.sh"
pattern=${1:?usage: image-sequence.sh 'DIR/frame_%05d.jpg' [OUT_DIR] [FPS]}
out=${2:-.}
fps=${3:-30}
case "$pattern" in
  *.png|*.PNG) caps=image/png; dec=pngdec ;;
  *) caps=image/jpeg; dec=jpegdec ;;
esac
first=0
printf -v name "$pattern" "$first"
while [ ! -f "$name" ]; do
  first=$((first + 1))
  if [ "$first" -gt 99999 ]; then
    echo "no file matches $pattern (numbers 0 to 99999 tried)" >&2
    exit 1
  fi
  printf -v name "$pattern" "$first"
done
first_name=$name
last=$first
printf -v name "$pattern" $((last + 1))
while [ -f "$name" ]; do
  last=$((last + 1))
  last_name=$name
  printf -v name "$pattern" $((last + 1))
done
if [ "$last" -eq "$first" ]; then
  echo "1 still, $first_name"
else
  echo "$((last - first + 1)) stills, $first_name to $last_name"
fi
read -r -a extract_props <<<"${ORBEXTRACT_PROPS-max-features=10000}"
read -r -a stitch_props <<<"${MOSAICSTITCH_PROPS-stitch-mode=all}"
mkdir -p "$out"
run gst-launch-1.0 -e multifilesrc location="$pattern" index="$first" stop-index="$last" caps="$caps,framerate=$fps/1" \
  ! $dec ! progressreport update-freq=5 format=buffers ! "${queue_thread[@]}" ! videoconvert \
  ! orbextract "${extract_props[@]}" ! "${queue_thread[@]}" ! hashmatch trajectory-location="$out/trajectory.jsonl" \
  ! "${queue_thread[@]}" ! mosaicstitch "${stitch_props[@]}" location="$out/mosaic.png" ! fakesink
