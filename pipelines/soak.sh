#!/usr/bin/env bash
# Regenerates the soak section of docs/reliability.md (with docs/soak.csv and
# docs/img/soak-memory.png): 10,000 rendered frames through the pipeline,
# memory and time sampled every 500 frames. About 5 minutes on 2 cores.
#   pipelines/soak.sh [--frames N]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
"$root/pipelines/install-deps.sh" --tests
if [ ! -f build/build.ninja ]; then meson setup build -Dtests=enabled; else meson configure build -Dtests=enabled; fi
ninja -C build >/dev/null
export GST_PLUGIN_PATH="$root/build/gst"
mkdir -p docs/img
out=$(mktemp -d)
summary=$(build/tests/gst/aeromosaic-soak --out "$out" --csv docs/soak.csv --plot docs/img/soak-memory.png "$@" | tee /dev/stderr | tail -1)
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
machine="${cpu:-unknown CPU}, $(nproc) cores, $(free -g | awk '/^Mem:/{print $2}') GiB, $(. /etc/os-release; echo "$PRETTY_NAME")"
section=$(python3 - "$summary" "$machine" <<'PY'
import json, sys
s = json.loads(sys.argv[1])
print("Measured by `pipelines/soak.sh` on %s: a circling flight of %d frames of %s over the same ground "
      "(about %d laps), `memory-limit=%d` MiB with 256 px tiles." % (sys.argv[2], s["frames"], s["size"],
      s["frames"] // 300, s["memory_limit_mib"]))
print()
print("| | |")
print("|---|---|")
for k, label, unit in [("trajectory_lines", "trajectory lines", ""), ("lost", "frames lost", ""),
                       ("frames_stitched", "keyframes stitched", ""), ("segments", "segments", ""),
                       ("rss_after_warmup_mib", "resident memory after the first tenth", " MiB"),
                       ("rss_max_mib", "resident memory, highest", " MiB"),
                       ("rss_growth_mib", "growth after the first tenth", " MiB"),
                       ("canvas_max_mib", "canvas tiles in memory, highest", " MiB"),
                       ("tiles", "tiles in the mosaic", ""), ("tiles_on_disk", "of them spilled to disk at the end", ""),
                       ("ms_per_frame_first_window", "time per frame, first 500 frames", " ms"),
                       ("ms_per_frame_last_window", "time per frame, last 500 frames", " ms")]:
    print("| %s | %s%s |" % (label, s[k], unit))
rows = [l.split(",") for l in open("docs/soak.csv").read().split("\n")[1:] if l]
half = [r for r in rows if int(r[0]) >= s["frames"] // 2]
if half:
    print("| growth over the second half | %.1f MiB |" % (float(half[-1][1]) - float(half[0][1])))
PY
)
python3 - docs/reliability.md "$section" <<'PY'
import sys
path, section = sys.argv[1], sys.argv[2]
text = open(path).read()
begin, end = "<!-- soak:begin -->", "<!-- soak:end -->"
a, b = text.index(begin) + len(begin), text.index(end)
open(path, "w").write(text[:a] + "\n" + section + "\n" + text[b:])
PY
rm -rf "$out"
echo "docs/reliability.md, docs/soak.csv and docs/img/soak-memory.png regenerated" >&2
