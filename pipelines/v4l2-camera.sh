#!/usr/bin/env bash
# Mosaics a live V4L2 camera. A leaky queue in front of the processing drops
# frames when a stage falls behind instead of stalling the camera; the
# queues between the elements give each a thread (env.sh, queue_thread). Ctrl-C
# ends the flight and still writes the mosaic (-e turns it into EOS).
#
#   pipelines/v4l2-camera.sh [DEVICE] [OUT_DIR] [WIDTHxHEIGHT]
set -euo pipefail
. "$(dirname "$0")/env.sh"
device=${1:-/dev/video0}
out=${2:-.}
size=${3:-1280x720}
w=${size%x*}
h=${size#*x}
mkdir -p "$out"
run gst-launch-1.0 -e v4l2src device="$device" ! videoconvert ! videoscale ! "video/x-raw,width=$w,height=$h" \
  ! queue leaky=downstream max-size-buffers=2 max-size-time=0 max-size-bytes=0 \
  ! orbextract ! "${queue_thread[@]}" ! hashmatch trajectory-location="$out/trajectory.jsonl" \
  ! "${queue_thread[@]}" ! mosaicstitch location="$out/mosaic.png" ! videoconvert ! autovideosink sync=false
