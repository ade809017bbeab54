#!/usr/bin/env bash
# The main job on the embedded default input: installs what is missing,
# builds, renders a synthetic flight (lawnmower with turns over a procedural
# terrain, exact ground truth beside it), mosaics it through the plugin and
# writes demo-output/mosaic.png and demo-output/trajectory.jsonl.
#
#   pipelines/demo.sh [FRAMES] [WIDTHxHEIGHT]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
frames=${1:-240}
size=${2:-1280x720}

"$root/pipelines/install-deps.sh"
"$root/pipelines/build.sh" >/dev/null
out="$root/demo-output"
mkdir -p "$out"

echo "== rendering a $frames-frame flight at $size" >&2
"$root/build/src/tools/aeromosaic-render-flight" --out "$out/flight" --frames "$frames" --size "$size" --path lawnmower

AEROMOSAIC_BUILD="$root/build"
# shellcheck source=env.sh
. "$root/pipelines/env.sh"
launch=(gst-launch-1.0 -e multifilesrc location="$out/flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1
  ! jpegdec ! "${queue_thread[@]}" ! videoconvert ! orbextract ! "${queue_thread[@]}"
  ! hashmatch trajectory-location="$out/trajectory.jsonl" ! "${queue_thread[@]}"
  ! mosaicstitch location="$out/mosaic.png" ! fakesink)
echo "== running:" >&2
echo "GST_PLUGIN_PATH=$GST_PLUGIN_PATH ${launch[*]}"
start=$(date +%s.%N)
"${launch[@]}" >/dev/null
end=$(date +%s.%N)

# Placed in the mosaic: every frame but the lost ones (a new segment's first
# frame is its origin).
ok=$(grep -vc '"status":"lost"' "$out/trajectory.jsonl" || true)
kf=$(grep -c '"keyframe":true' "$out/trajectory.jsonl" || true)
total=$(wc -l < "$out/trajectory.jsonl")
awk -v s="$start" -v e="$end" -v n="$total" -v ok="$ok" -v kf="$kf" -v out="$out" 'BEGIN {
  printf "== %d frames in %.1f s (%.1f fps): %d placed in the mosaic, %d keyframes\n", n, e - s, n / (e - s), ok, kf
  printf "== mosaic: %s/mosaic.png (+ .json), trajectory: %s/trajectory.jsonl\n", out, out }'
# The flight was rendered, so the trajectory can be scored against its truth.
echo "== accuracy against the rendered truth:"
"$root/build/src/tools/aeromosaic-metrics" "$out/trajectory.jsonl" "$out/flight/truth.csv" "$size"
