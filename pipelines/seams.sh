#!/usr/bin/env bash
# Seams, exposure compensation and the mosaic's fidelity to its frames, per
# blend mode: prints the markdown of docs/benchmarks.md's section and
# writes its pictures (crops of the same place) to docs/img/.
#
#   pipelines/seams.sh [OUT_DIR]
#
# A rendered HD lawnmower flight (90 frames, exposure jumps of up to +-30 %
# per frame, vignetting k = -0.3, sensor noise) and, when ../shared/data is
# there, the Brighton survey (18 2.7K stills), each through
# pipelines/image-sequence.sh (stitch-mode=all) once per mode, scored by
# aeromosaic-metrics --fidelity; then the stitching time per frame of each
# mode on aeromosaic-bench-stitch's long survey.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
. "$root/pipelines/env.sh"
out=${1:-$(mktemp -d)}
mkdir -p "$out" "$root/docs/img"
metrics=$(tool aeromosaic-metrics)
render=$(tool aeromosaic-render-flight)
bench=$(tool aeromosaic-bench-stitch)
modes=("feather" "feather exposure" "nadir" "nadir exposure")

# One flight through every mode: a table row each, and the crops.
survey() {  # NAME PATTERN FIRST FEATURES VIGNETTING CROP [EXPOSURE_CSV]
  local name=$1 pattern=$2 first=$3 features=$4 k=$5 crop=$6 truth=${7:-}
  echo "| mode | ZNCC median | ZNCC p10 | sharpness ratio | seam step median | seam step p90 | seams | gain error median | gain error max |"
  echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
  local crops=()
  for mode in "${modes[@]}"; do
    local blend=${mode%% *} e=false v=0 tag=${mode// /-}
    if [ "$mode" != "$blend" ]; then e=true; v=$k; fi
    MOSAICSTITCH_PROPS="stitch-mode=all blend=$blend exposure-compensation=$e vignetting=$v" \
      ORBEXTRACT_PROPS="max-features=$features" \
      "$root/pipelines/image-sequence.sh" "$pattern" "$out/$name-$tag" >/dev/null 2>"$out/$name-$tag.log"
    local args=(--fidelity "$out/$name-$tag/mosaic.png" "$out/$name-$tag/trajectory.jsonl" "$pattern" --first "$first")
    if [ -n "$truth" ]; then args+=(--exposure "$truth"); else args+=(--vignetting "$k"); fi
    "$metrics" "${args[@]}" > "$out/$name-$tag.json"
    python3 - "$mode" "$out/$name-$tag.json" "$v" <<'PY'
import json, sys
d = json.load(open(sys.argv[2]))
gain = lambda k: "%.2f %%" % (100 * d[k]) if k in d else "-"
label = sys.argv[1] + (" + vignetting " + sys.argv[3] if float(sys.argv[3]) != 0 else "")
print("| %s | %.3f | %.3f | %.2f | %.2f | %.2f | %d | %s | %s |" % (label,
      d["zncc_median"], d["zncc_p10"], d["sharpness_ratio_median"], d["seam_step_median"], d["seam_step_p90"],
      d["seams"], gain("gain_error_median"), gain("gain_error_max")))
PY
    convert "$out/$name-$tag/mosaic.png" -crop "$crop" +repage -background black -flatten \
      -gravity north -fill white -undercolor '#00000080' -pointsize 22 -annotate +0+6 "$mode" "$out/$name-$tag-crop.png"
    crops+=("$out/$name-$tag-crop.png")
  done
  convert "${crops[@]}" +append -resize 1600x -quality 85 "$root/docs/img/seams-$name.jpg"
}

"$render" --out "$out/flight" --frames 90 --size 1280x720 --path lawnmower --step 0.15 --row-length 2400 \
  --exposure-jitter 0.3 --vignetting -0.3 --noise 2 --seed 3 >/dev/null 2>&1
echo "### A rendered flight: 90 HD frames, exposure jumps of up to +-30 %, vignetting k = -0.3"
echo
echo "\`aeromosaic-render-flight --frames 90 --size 1280x720 --path lawnmower --step 0.15 --row-length 2400 --exposure-jitter 0.3 --vignetting -0.3 --noise 2 --seed 3\`,"
echo "then \`pipelines/image-sequence.sh\` with \`mosaicstitch stitch-mode=all blend=MODE [exposure-compensation=true vignetting=-0.3]\`."
echo
survey rendered "$out/flight/frame_%05d.jpg" 0 3000 -0.3 600x400+1500+900 "$out/flight/exposure.csv"
echo
echo "![the same place, feather, feather with exposure, nadir, nadir with exposure](img/seams-rendered.jpg)"
echo
brighton="$root/../shared/data/brighton-2.7k"
if [ -f "$brighton/DJI_0018.jpg" ]; then
  echo "### The Brighton survey: 18 2.7K stills"
  echo
  echo "\`pipelines/image-sequence.sh ../shared/data/brighton-2.7k/DJI_%04d.jpg\` with \`orbextract max-features=5000\` and"
  echo "\`mosaicstitch stitch-mode=all blend=MODE [exposure-compensation=true]\` (the camera's vignetting is not known: 0)."
  echo
  survey brighton "$brighton/DJI_%04d.jpg" 18 5000 0 900x600+2900+1300
  echo
  echo "![the same place of the Brighton survey, feather, feather with exposure, nadir, nadir with exposure](img/seams-brighton.jpg)"
  echo
fi
echo "### Stitching time per mode"
echo
echo "\`aeromosaic-bench-stitch --frames 1000 --blocks 1 --blend MODE [--exposure]\`: 1,000 HD frames on a lawnmower grid, the"
echo "median warp + blend per frame (with --exposure the overlap measured first) and the 1280x720 preview, the modes one"
echo "after the other in this run; the ratio is against feather's median here."
echo
echo "| mode | warp + blend ms | vs feather | preview ms |"
echo "| --- | --- | --- | --- |"
declare -A warp preview
for mode in "${modes[@]}"; do
  blend=${mode%% *}
  extra=()
  if [ "$mode" != "$blend" ]; then extra=(--exposure); fi
  row=$("$bench" --frames 1000 --blocks 1 --blend "$blend" "${extra[@]}" | tail -1)
  warp[$mode]=$(echo "$row" | awk -F'|' '{print $5 + 0}')
  preview[$mode]=$(echo "$row" | awk -F'|' '{print $6 + 0}')
done
for mode in "${modes[@]}"; do
  awk -v m="$mode" -v w="${warp[$mode]}" -v f="${warp[feather]}" -v p="${preview[$mode]}" \
    'BEGIN { printf "| %s | %.2f | %.2fx | %.2f |\n", m, w, w / f, p }'
done
