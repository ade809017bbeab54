#!/usr/bin/env bash
# Mosaics a video file in any container and codec GStreamer can decode.
#
#   pipelines/video-file.sh FILE [OUT_DIR] [--preview]
#
# With --preview the live mosaic is shown in a window while it grows. Every
# 5 s a line says how far into the file the pipeline is (progressreport).
# H.264 and H.265 are decoded on the GPU into CUDA memory where GStreamer's
# NVIDIA decoders and a CUDA device are there (env.sh, pick_decoder; the
# frames then stay on the device up to the mosaic), else by decodebin.
set -euo pipefail
. "$(dirname "$0")/env.sh"
file=${1:?usage: video-file.sh FILE [OUT_DIR] [--preview]}
out=${2:-.}
sink="fakesink"
[ "${3:-}" = "--preview" ] && sink="videoconvert ! autovideosink sync=false"
mkdir -p "$out"
pick_decoder "$file"
run gst-launch-1.0 -e "${decode[@]}" ! progressreport update-freq=5 \
  ! "${queue_thread[@]}" ! "${convert[@]}" orbextract ! "${queue_thread[@]}" \
  ! hashmatch trajectory-location="$out/trajectory.jsonl" ! "${queue_thread[@]}" \
  ! mosaicstitch location="$out/mosaic.png" ! $sink
