#!/usr/bin/env bash
# Mosaics a video file in any container and codec GStreamer can decode.
#
#   pipelines/video-file.sh FILE [OUT_DIR] [--preview]
#
# With --preview the live mosaic is shown in a window while it grows. Every
# 5 s a line says how far into the file the pipeline is (progressreport).
set -euo pipefail
. "$(dirname "$0")/env.sh"
file=${1:?usage: video-file.sh FILE [OUT_DIR] [--preview]}
out=${2:-.}
sink="fakesink"
[ "${3:-}" = "--preview" ] && sink="videoconvert ! autovideosink sync=false"
mkdir -p "$out"
run gst-launch-1.0 -e filesrc location="$file" ! decodebin ! progressreport update-freq=5 \
  ! "${queue_thread[@]}" ! videoconvert ! orbextract ! "${queue_thread[@]}" \
  ! hashmatch trajectory-location="$out/trajectory.jsonl" ! "${queue_thread[@]}" \
  ! mosaicstitch location="$out/mosaic.png" ! $sink
