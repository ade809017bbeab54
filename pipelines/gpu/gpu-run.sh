#!/usr/bin/env bash
# Runs on a GPU host from a bundle made by pipelines/gpu/make-gpu-bundle.sh: the GPU
# equivalence tests, the matcher and registration benchmarks, and the
# elements' throughput through gst-launch at 2.7K, CPU against CUDA. Logs and
# tables go to /tmp/gpu-out, packed after each stage into $OUT/results.tar
# (one file: the device tool returns only a few), which
# pipelines/gpu/record-gpu-results.sh reads.
#   pipelines/gpu/gpu-run.sh BUNDLE.txz [registration frames] [pipeline frames] [soak frames]
# The soak (0 = none) runs the elements on the GPU for that many frames
# with resident and device memory sampled (soak.md, soak.csv). The profile
# stage runs the registration benchmark at 2.7K under Nsight Compute (ncu),
# each kernel's device time summed by kernel (profile.md). STAGES picks
# what runs (default "tests pipelines bench soak", in that order; "profile"
# when named), so a short device lease can go where it is needed;
# SOAK_SECONDS cuts the soak short, PROFILE_SECONDS the profile. The rates
# stage measures the steady frame rate of the stitched 2.7K chain
# at RATE_SIZE (default 2704x1521) (RATE_FRAMES, default 1100, of which the first RATE_WARMUP, default 100,
# are warm-up) three times, CUDA with frames from device memory and from
# system memory, beside the CPU chain (CPU_RATE_FRAMES, default 200), each
# element on its own thread (rates.md).
set -uo pipefail
stages=" ${STAGES:-tests pipelines bench soak} "
want() { [[ $stages == *" $1 "* ]]; }
out=/tmp/gpu-out
pack() { [ -n "${OUT:-}" ] && tar cf "$OUT/results.tar" -C "$out" .; }
frames=${2:-16}
pframes=${3:-120}
sframes=${4:-0}
# A warm machine keeps earlier calls' files for the same bundle (so one
# results.tar gathers every stage of a lease); files of another bundle, or
# of a run on this host before the lease, go.
stamp=$(cksum < "$1" | cut -d' ' -f1)
[ "$(cat "$out/bundle.cksum" 2>/dev/null)" = "$stamp" ] || rm -rf "$out"
mkdir -p "$out" /tmp/b
echo "$stamp" > "$out/bundle.cksum"
tar xf "$1" -C /tmp/b
. /tmp/b/env.sh
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.sm,clocks.max.sm --format=csv | tee "$out/gpu.txt"
status=0
if want tests; then
# ENGINE_FILTER / ELEMENT_FILTER ('*' for the whole suites) pick the tests.
engine-tests --gtest_filter="${ENGINE_FILTER:-Cuda*:*DeviceCanvas*:Orb*:PortableOrb*}" > "$out/engine-tests.log" 2>&1 || status=1
element-tests --gtest_filter="${ELEMENT_FILTER:-*Cuda*:*Device*:Metas*}" > "$out/element-tests.log" 2>&1 || status=1
grep -E '^\[ (rbrief|.*keypoints|CUDA ORB|cv::ORB|portable) \]|FAILED|PASSED|SKIPPED|Failure' "$out/engine-tests.log" | head -40
grep -E 'FAILED|PASSED|SKIPPED|Failure' "$out/element-tests.log" | head -20
pack
fi

# Pipelines: a rendered 2.7K flight as raw GRAY8 (decoding stays out of the
# figure), through the elements on each backend.
if want pipelines; then
w=2704 h=1521
aeromosaic-render-flight --out /tmp/flight --frames "$pframes" --size ${w}x${h} --format jpg --jpeg-quality 95 > /dev/null
gst-launch-1.0 -q multifilesrc location=/tmp/flight/frame_%05d.jpg caps=image/jpeg,framerate=30/1 ! jpegdec \
  ! videoconvert ! video/x-raw,format=GRAY8 ! filesink location=/tmp/flight.gray || status=1
gst-launch-1.0 -q filesrc location=/tmp/flight.gray ! rawvideoparse format=gray8 width=$w height=$h framerate=30/1 \
  ! videoconvert ! video/x-raw,format=NV12 ! filesink location=/tmp/flight.nv12 || status=1
# The first half of the flight too: the steady rate is the second half's
# frames over the time they add, start-up (CUDA context, first frames, the
# mosaic's export at EOS aside) cancelling out.
half=$((pframes / 2))
head -c $((w * h * half)) /tmp/flight.gray > /tmp/flight-half.gray
head -c $((w * h * 3 / 2 * half)) /tmp/flight.nv12 > /tmp/flight-half.nv12
gray="filesrc location=/tmp/flight.gray ! rawvideoparse format=gray8 width=$w height=$h framerate=30/1"
nv12="filesrc location=/tmp/flight.nv12 ! rawvideoparse format=nv12 width=$w height=$h framerate=30/1"
seconds() {  # pipeline, log: wall seconds, or nothing when it fails
  local t0 t1
  t0=$(date +%s.%N)
  gst-launch-1.0 -q $1 > "$2" 2>&1 || return 1
  t1=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.3f", b-a}'
}
run() {  # name, source, pipeline tail
  local full part
  part=$(seconds "${2//flight./flight-half.} ! ${3//\/tmp\//\/tmp\/half-}" "$out/pipeline-$1-half.log") &&
    full=$(seconds "$2 ! $3" "$out/pipeline-$1.log") ||
    { echo "| $1 | failed (see pipeline-$1.log) | | | |"; return; }
  awk -v n="$pframes" -v m="$half" -v a="$part" -v b="$full" -v name="$1" \
    'BEGIN{printf "| %s | %d | %.2f | %.1f | %s |\n", name, n, b, n/b, (b > a ? sprintf("%.1f", (n-m)/(b-a)) : "-")}'
}
{
  echo "### gst-launch-1.0 at 2.7K ($pframes frames)"
  echo
  echo "frames/s (wall): all frames over the whole run, start-up included; steady: the last"
  echo "$((pframes - half)) frames over the time they add to a run of the first $half."
  echo
  echo "| pipeline | frames | s | frames/s (wall) | frames/s (steady) |"
  echo "| --- | --- | --- | --- | --- |"
  run "cpu-extract-match" "$gray" "orbextract backend=cpu ! hashmatch backend=cpu trajectory-location=/tmp/t-cpu.jsonl ! fakesink"
  run "cuda-extract-match" "$gray" "orbextract backend=cuda ! hashmatch backend=cuda trajectory-location=/tmp/t-cuda.jsonl ! fakesink"
  run "cudaupload-nv12-cuda-extract-match" "$nv12" "cudaupload ! video/x-raw(memory:CUDAMemory) ! orbextract backend=cuda ! hashmatch backend=cuda trajectory-location=/tmp/t-cudamem.jsonl ! fakesink"
  # videoconvert allocates its output from the elements' answer: page-locked
  # memory on CUDA, so these two differ in the upload as well.
  run "videoconvert-nv12-cpu-extract-match" "$nv12" "videoconvert ! video/x-raw,format=GRAY8 ! orbextract backend=cpu ! hashmatch backend=cpu ! fakesink"
  run "videoconvert-nv12-cuda-extract-match" "$nv12" "videoconvert ! video/x-raw,format=GRAY8 ! orbextract backend=cuda ! hashmatch backend=cuda ! fakesink"
  # The default: keyframes stitched (the others only registered), a preview per keyframe.
  run "cpu-extract-match-stitch" "$gray" "orbextract backend=cpu ! hashmatch backend=cpu ! mosaicstitch backend=cpu location=/tmp/mk-cpu.png ! fakesink"
  run "cuda-extract-match-stitch" "$gray" "orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch backend=cuda location=/tmp/mk-cuda.png ! fakesink"
  run "cpu-extract-match-stitch-all" "$gray" "orbextract backend=cpu ! hashmatch backend=cpu ! mosaicstitch stitch-mode=all backend=cpu location=/tmp/m-cpu.png ! fakesink"
  run "cuda-extract-match-stitch-all" "$gray" "orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch stitch-mode=all backend=cuda location=/tmp/m-cuda.png ! fakesink"
  # NV12 frames (the flight as NV12): features from the luma plane, the frames
  # converted to colour on the device.
  run "nv12-cuda-extract-match-stitch-all" "$nv12" "orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch stitch-mode=all backend=cuda location=/tmp/m-cuda-nv12.png ! fakesink"
  # NV12 in CUDA memory all the way to the mosaic: the frame never returns to the host.
  run "cudaupload-nv12-cuda-extract-match-stitch-all" "$nv12" "cudaupload ! video/x-raw(memory:CUDAMemory) ! orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch stitch-mode=all backend=cuda location=/tmp/m-cudamem.png ! fakesink"
  echo
  echo "Accuracy of the trajectories against the renderer's truth:"
  echo
  for b in cpu cuda cudamem; do echo "- $b: \`$(aeromosaic-metrics /tmp/t-$b.jsonl /tmp/flight/truth.csv ${w}x${h} 2>&1)\`"; done
  # Where the time of a frame goes in the slowest CUDA pipelines, element
  # by element (one thread carries a frame through them all).
  echo
  echo "### Time per element (\`pipelines/element-times.sh\`, GStreamer's latency tracer)"
  for p in "cuda-extract-match-stitch-all|$gray ! orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch stitch-mode=all backend=cuda location=/tmp/t-m-cuda.png ! fakesink" \
    "cudaupload-nv12-cuda-extract-match-stitch-all|$nv12 ! cudaupload ! video/x-raw(memory:CUDAMemory) ! orbextract backend=cuda ! hashmatch backend=cuda ! mosaicstitch stitch-mode=all backend=cuda location=/tmp/t-m-cudamem.png ! fakesink"; do
    echo
    echo "#### ${p%%|*}"
    echo
    bash "$(dirname "$0")/../element-times.sh" "${p#*|}" 2> "$out/element-times-${p%%|*}.err" ||
      echo "failed (see element-times-${p%%|*}.err)"
  done
} | tee "$out/pipelines.md"
grep -q '| failed' "$out/pipelines.md" && status=1
# A drone's H.264 file through pipelines/video-file.sh: decoded on the GPU
# into CUDA memory (nvh264dec), the frames never on the host; the same
# decoder into system memory (AEROMOSAIC_DECODE=cpu: decodebin, which
# picks it too) gives the same trajectory.
if [ -f /tmp/b/flight-h264.mp4 ]; then
  {
    echo
    echo "### pipelines/video-file.sh on an H.264 MP4 (40 frames, 1280x720)"
    echo
    for d in auto cpu; do
      AEROMOSAIC_DECODE=$d bash "$(dirname "$0")/../video-file.sh" /tmp/b/flight-h264.mp4 /tmp/vf-$d > "$out/video-file-$d.log" 2>&1 ||
        echo "- $d: failed (see video-file-$d.log)"
      echo "- AEROMOSAIC_DECODE=$d: $(grep -m1 '^decoding' "$out/video-file-$d.log"), $(wc -l < /tmp/vf-$d/trajectory.jsonl 2>/dev/null || echo 0) trajectory lines"
    done
    cmp -s /tmp/vf-auto/trajectory.jsonl /tmp/vf-cpu/trajectory.jsonl && echo "- the same trajectory both ways" ||
      echo "- failed: the trajectories differ"
  } | tee -a "$out/pipelines.md"
  grep -q -- '- .*failed' "$out/pipelines.md" && status=1
fi
ls -la /tmp/m-cpu.png /tmp/m-cuda.png 2>/dev/null
# The CUDA mosaic comes back for a look when it is small enough.
[ -f /tmp/m-cuda.png ] && [ "$(stat -c %s /tmp/m-cuda.png)" -lt 12000000 ] && cp /tmp/m-cuda.png "$out/mosaic-cuda.png"
pack
fi
if want bench; then
aeromosaic-bench-matcher > "$out/bench-matcher.md" 2> "$out/bench-matcher.err" || status=1
aeromosaic-bench-registration --frames "$frames" > "$out/bench-registration.md" 2> "$out/bench-registration.err" || status=1
tail -n 3 "$out/bench-matcher.err" "$out/bench-registration.err"
cat "$out/bench-matcher.md" "$out/bench-registration.md"
pack
fi
if want rates; then
size=${RATE_SIZE:-2704x1521}
w=${size%x*} h=${size#*x}
rf=${RATE_FRAMES:-1100} rw=${RATE_WARMUP:-100} cf=${CPU_RATE_FRAMES:-200}
fb=$((w * h * 3 / 2))
# A circle, so that 1,100 frames stay over the map; raw NV12 (cudaupload of
# GStreamer 1.22 takes no GRAY8), no decoding.
aeromosaic-render-flight --out /tmp/rate --frames "$rf" --size ${w}x${h} --path circle --format nv12 > /dev/null 2>&1 || status=1
head -c $((fb * rw)) /tmp/rate/frames.nv12 > /tmp/rate/warm.nv12
head -c $((fb * cf)) /tmp/rate/frames.nv12 > /tmp/rate/cpu.nv12
Q="queue max-size-buffers=4 max-size-time=0 max-size-bytes=0"
src() { echo "filesrc location=$1 blocksize=$fb ! rawvideoparse format=nv12 width=$w height=$h framerate=30/1 ! $Q"; }
# No location: writing a mosaic of 1,100 frames at EOS would be in the time.
cuda_dev="cudaupload ! video/x-raw(memory:CUDAMemory) ! $Q ! orbextract backend=cuda ! $Q ! hashmatch backend=cuda ! $Q ! mosaicstitch stitch-mode=all backend=cuda ! fakesink"
cuda_sys="orbextract backend=cuda ! $Q ! hashmatch backend=cuda ! $Q ! mosaicstitch stitch-mode=all backend=cuda ! fakesink"
cpu="orbextract backend=cpu ! $Q ! hashmatch backend=cpu ! $Q ! mosaicstitch stitch-mode=all backend=cpu ! fakesink"
wall() {  # pipeline -> seconds
  local t0 t1
  t0=$(date +%s.%N)
  gst-launch-1.0 -q $1 > /tmp/rate/last.log 2>&1 || { cat /tmp/rate/last.log >&2; return 1; }
  t1=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.4f", b-a}'
}
steady() {  # name, frames, warm file, full file, tail: one row of three runs
  local name=$1 n=$2 a b r rates=()
  for run in 1 2 3; do
    a=$(wall "$(src "$3") ! $5") && b=$(wall "$(src "$4") ! $5") || { echo "| $name | failed | | | |"; return; }
    r=$(awk -v n="$n" -v m="$rw" -v a="$a" -v b="$b" 'BEGIN{printf "%.1f", (b > a) ? (n-m)/(b-a) : 0}')
    rates+=("$r")
  done
  printf '%s\n' "${rates[@]}" | sort -g | awk -v name="$name" -v n="$n" -v m="$rw" \
    '{v[NR]=$1} END{printf "| %s | %d | %s, %s, %s | %.1f | %.1f |\n", name, n-m, v[1], v[2], v[3], v[2], v[3]-v[1]}'
}
{
  echo "### Steady rate of the stitched chain at $size (stitch-mode=all, a queue after each element)"
  echo
  echo "Each run: the frames after the first $rw over the time they add to a run of the first $rw"
  echo "(start-up, the CUDA context and the warm-up cancel out); three runs."
  echo
  echo "| chain | frames timed | frames/s, three runs | median | spread |"
  echo "| --- | --- | --- | --- | --- |"
  steady "CUDA, frames in device memory (cudaupload)" "$rf" /tmp/rate/warm.nv12 /tmp/rate/frames.nv12 "$cuda_dev"
  steady "CUDA, frames in system memory" "$rf" /tmp/rate/warm.nv12 /tmp/rate/frames.nv12 "$cuda_sys"
  steady "CPU" "$cf" /tmp/rate/warm.nv12 /tmp/rate/cpu.nv12 "$cpu"
  echo
  echo "### Time per element, CUDA with frames in device memory (\`pipelines/element-times.sh\`)"
  echo
  bash "$(dirname "$0")/../element-times.sh" --skip "$rw" "$(src /tmp/rate/frames.nv12) ! $cuda_dev" 2> "$out/rates-element-times.err" ||
    echo "failed (see rates-element-times.err)"
} | tee "$out/rates.md"
grep -q '| failed' "$out/rates.md" && status=1
pack
fi
if want soak && [ "$sframes" -gt 0 ]; then
  # SOAK_SECONDS bounds it, so whatever it sampled still comes back in a short lease.
  timeout "${SOAK_SECONDS:-3600}" aeromosaic-soak --backend cuda --frames "$sframes" --out /tmp/soak --csv "$out/soak.csv" --plot "$out/soak.png" > /tmp/soak.log 2>&1 || status=1
  { echo "### aeromosaic-soak --backend cuda --frames $sframes"; echo; echo '```'; tail -4 /tmp/soak.log; echo '```'; } \
    | tee "$out/soak.md"
  pack
fi
if want profile; then
  ncu=$(command -v ncu || ls /usr/local/cuda/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
  if [ -z "$ncu" ]; then
    echo "profile: no ncu on this host" | tee "$out/profile.md"
  else
    # The clocks stay as they are (--clock-control none); one metric, so no
    # kernel is replayed.
    timeout "${PROFILE_SECONDS:-150}" "$ncu" --clock-control none --metrics gpu__time_duration.sum --csv --print-units base \
      --print-kernel-base function --log-file /tmp/ncu.csv \
      aeromosaic-bench-registration --frames 4 --only 2.7K > /tmp/ncu-bench.md 2> /tmp/ncu-bench.err || status=1
    python3 "$(dirname "$0")/kernel-profile.py" /tmp/ncu.csv \
      "Kernels of aeromosaic-bench-registration --frames 4 --only 2.7K under ncu (device time)" > "$out/profile.md" ||
      { tail -5 /tmp/ncu.csv /tmp/ncu-bench.err > "$out/profile.md"; status=1; }
    cat "$out/profile.md"
  fi
  pack
fi
exit $status
