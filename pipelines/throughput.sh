#!/usr/bin/env bash
# How many frames a second this machine mosaics through gst-launch-1.0:
# a rendered flight (JPEG stills) through jpegdec ! videoconvert !
# orbextract ! hashmatch ! mosaicstitch, once on one streaming thread and
# once with a queue after the decoder and after each element (env.sh's
# queue_thread: a thread for each), for mosaicstitch stitch-mode=keyframes
# (its default) and stitch-mode=all. Prints a Markdown table.
#
# The rate is the steady one: each pipeline runs over the first half of the
# flight and over all of it, and the second half's frames are divided by
# the time they add, so start-up cancels out (the mosaic is not written:
# its export at EOS is no part of the rate). Each run is made twice, the
# faster kept (a row of "-" where the second half added no time: too few
# frames to tell). Then the threads are checked to change nothing: with
# location and trajectory-location set, both ways give the same trajectory
# and mosaic, byte for byte; the script fails if they differ.
#
#   [ORBEXTRACT_PROPS="prop=value ..."] pipelines/throughput.sh [--frames N] [--size WIDTHxHEIGHT]
#   (default 240 frames of 1280x720; e.g. ORBEXTRACT_PROPS="n-threads=2" on
#   four cores or more, where extraction is what the queues wait for)
set -euo pipefail
. "$(dirname "$0")/env.sh"
frames=240
size=1280x720
while [ $# -gt 0 ]; do
  case $1 in
    --frames) frames=${2:?--frames needs a number}; shift 2 ;;
    --size) size=${2:?--size needs WIDTHxHEIGHT}; shift 2 ;;
    *) sed -n '2,20s/^# \{0,1\}//p' "$0" >&2; exit 2 ;;
  esac
done
case $frames in '' | *[!0-9]*) echo "--frames takes a whole number, not '$frames'" >&2; exit 2 ;; esac
[ "$frames" -ge 20 ] || { echo "--frames must be at least 20" >&2; exit 2; }
read -r -a props <<<"${ORBEXTRACT_PROPS:-}"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "== rendering a $frames-frame flight at $size" >&2
"$(tool aeromosaic-render-flight)" --out "$tmp/flight" --frames "$frames" --size "$size" --path lawnmower >/dev/null

# The pipeline over frames 0 .. $1 - 1; $2: "queues" or "one"; $3: the
# stitch mode; $4 and $5: hashmatch's and mosaicstitch's output properties
# (empty: none).
launch() {
  local n=$1 way=$2 mode=$3 hm=$4 ms=$5
  local q=("!")
  [ "$way" = queues ] && q=("!" "${queue_thread[@]}" "!")
  # shellcheck disable=SC2086
  gst-launch-1.0 -q multifilesrc location="$tmp/flight/frame_%05d.jpg" stop-index=$((n - 1)) \
    caps=image/jpeg,framerate=30/1 ! jpegdec "${q[@]}" videoconvert ! orbextract "${props[@]}" "${q[@]}" hashmatch $hm \
    "${q[@]}" mosaicstitch stitch-mode="$mode" $ms ! fakesink >/dev/null
}
# Milliseconds of the faster of two runs over $1 frames.
best_ms() {
  local best=0 s e t
  for _ in 1 2; do
    s=$(date +%s%N)
    launch "$@" "" ""
    e=$(date +%s%N)
    t=$(((e - s) / 1000000))
    if [ "$best" -eq 0 ] || [ "$t" -lt "$best" ]; then best=$t; fi
  done
  echo "$best"
}

half=$((frames / 2))
echo "| stitch-mode | threads | frames/s | ms per frame | speed-up |"
echo "| --- | --- | --- | --- | --- |"
for mode in keyframes all; do
  one=""
  for way in one queues; do
    echo "== stitch-mode=$mode, $way" >&2
    a=$(best_ms "$half" "$way" "$mode")
    b=$(best_ms "$frames" "$way" "$mode")
    label="one streaming thread"
    [ "$way" = queues ] && label="a queue after each element"
    [ -n "$one" ] || one=$((b - a))
    if [ "$b" -le "$a" ] || [ "$one" -le 0 ]; then
      # Noise outweighed the second half: too few or too small frames.
      echo "| $mode | $label | - | - | - |"
      one=0
      continue
    fi
    awk -v m="$mode" -v l="$label" -v n=$((frames - half)) -v t=$((b - a)) -v o="$one" \
      'BEGIN { printf "| %s | %s | %.1f | %.2f | %.2fx |\n", m, l, n * 1000 / t, t / n, o / t }'
  done
  for way in one queues; do
    launch "$frames" "$way" "$mode" "trajectory-location=$tmp/$way.jsonl" "location=$tmp/$way.png"
  done
  cmp -s "$tmp/one.jsonl" "$tmp/queues.jsonl" ||
    { echo "stitch-mode=$mode: the trajectory with queues differs from one thread's" >&2; exit 1; }
  cmp -s "$tmp/one.png" "$tmp/queues.png" ||
    { echo "stitch-mode=$mode: the mosaic with queues differs from one thread's" >&2; exit 1; }
done
echo
echo "With queues, the same trajectory and mosaic, byte for byte, as on one thread (both stitch modes)."
