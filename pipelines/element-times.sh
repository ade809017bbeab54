#!/usr/bin/env bash
# Where a pipeline's time goes, element by element: runs a gst-launch-1.0
# pipeline once under GStreamer's latency tracer (flags=element: for each
# buffer, the time from entering an element to leaving it) and prints a
# Markdown table per element: buffers, mean, median, 95th percentile and
# maximum in ms, its time per frame (its total over the frames of the
# busiest element) and that time's share of the whole.
#
#   pipelines/element-times.sh [--skip N] 'PIPELINE DESCRIPTION'
#
# --skip N leaves out each element's first N buffers (default 5: the start
# allocates, and a CUDA backend creates its context on the first frame).
# In a chain without queues one thread carries a buffer through every
# element, so an element's time is its own work and the sum of the times
# per frame is the time per frame; behind a queue the time includes waiting
# there.
# Sinks push nothing on, so they have no row, nor has a buffer an element
# drops (mosaicstitch's unstitched frames). Example:
#   pipelines/element-times.sh 'videotestsrc num-buffers=100 ! video/x-raw,width=1280,height=720
#     ! orbextract ! hashmatch ! mosaicstitch stitch-mode=all location=m.png ! fakesink'
set -euo pipefail
skip=5
if [ "${1:-}" = "--skip" ]; then
  skip=${2:?--skip needs a number}
  shift 2
fi
[ $# -ge 1 ] || { sed -n '2,20s/^# \{0,1\}//p' "$0" >&2; exit 2; }
case $skip in '' | *[!0-9]*) echo "--skip takes a whole number, not '$skip'" >&2; exit 2 ;; esac
# shellcheck source=env.sh
. "$(dirname "$0")/env.sh"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
# The description is split into words as gst-launch-1.0 expects them,
# with no file-name expansion of the words.
set -f
# shellcheck disable=SC2086
if ! GST_TRACERS="latency(flags=element)" GST_DEBUG="GST_TRACER:7" GST_DEBUG_NO_COLOR=1 \
  gst-launch-1.0 -q $* > /dev/null 2> "$log"; then
  grep -v "GST_TRACER" "$log" | tail -n 20 >&2
  echo "the pipeline failed (its last messages above)" >&2
  exit 1
fi
records=$(sed -n 's/.*element-latency, .*element=(string)\([^,]*\),.*time=(guint64)\([0-9]*\).*/\1 \2/p' "$log")
if [ -z "$records" ]; then
  echo "no element timings: the latency tracer is missing (libgstcoretracers.so, in libgstreamer1.0-0)" >&2
  exit 1
fi
# Each kept time as "element's place (first appearance, upstream first),
# name, ms", sorted by place and time, then read element by element.
printf '%s\n' "$records" | awk -v skip="$skip" '
  { seen[$1]++; if (seen[$1] <= skip) next
    if (!($1 in place)) place[$1] = ++elements
    printf "%d %s %.6f\n", place[$1], $1, $2 / 1e6 }' | sort -k1,1n -k3,3g | awk '
  $1 != current { current = $1; order[++elements] = $2 }
  { name = $2; k = ++n[name]; t[name, k] = $3; sum[name] += $3 }
  END {
    if (!elements) { print "no element had more buffers than --skip leaves out" > "/dev/stderr"; exit 1 }
    # Per frame: an element that handles fewer buffers than the busiest
    # (mosaicstitch stitching keyframes only) spreads its time over them all.
    for (e = 1; e <= elements; ++e) if (n[order[e]] > frames) frames = n[order[e]]
    for (e = 1; e <= elements; ++e) total += sum[order[e]] / frames
    print "| element | buffers | mean ms | median ms | p95 ms | max ms | ms per frame | share |"
    print "| --- | --- | --- | --- | --- | --- | --- | --- |"
    for (e = 1; e <= elements; ++e) {
      name = order[e]; k = n[name]; mean = sum[name] / k; per_frame = sum[name] / frames
      printf "| %s | %d | %.3f | %.3f | %.3f | %.3f | %.3f | %.1f %% |\n", name, k, mean, t[name, int((k + 1) / 2)],
        t[name, int(0.95 * (k - 1) + 0.5) + 1], t[name, k], per_frame, (total > 0 ? 100 * per_frame / total : 0)
    }
    printf "\nTime per frame: %.3f ms over %d frames (each element'"'"'s time summed, over the frames of the busiest).\n", total, frames
  }'
