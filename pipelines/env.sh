# Sourced by the pipeline scripts: finds the plugin and the tools in the
# build folder, ./build unless AEROMOSAIC_BUILD names another, when they
# were built there and not installed.
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${AEROMOSAIC_BUILD:-$root/build}
if [ -f "$build/gst/libgstaeromosaic.so" ]; then
  export GST_PLUGIN_PATH="$build/gst${GST_PLUGIN_PATH:+:$GST_PLUGIN_PATH}"
fi
if ! gst-inspect-1.0 aeromosaic >/dev/null 2>&1; then
  echo "the aeromosaic plugin is not found: run pipelines/build.sh first, or set GST_PLUGIN_PATH to the" \
    "folder an install put it in (LIBDIR/gstreamer-1.0 under its prefix)" >&2
  exit 1
fi
# A tool of the build folder, else the installed one of that name.
tool() {
  if [ -x "$build/src/tools/$1" ]; then echo "$build/src/tools/$1"; else echo "$1"; fi
}
run() {
  echo "$*" >&2
  "$@"
}
# A queue that gives the elements after it a streaming thread of their own,
# so that decoding, orbextract, hashmatch and mosaicstitch work on
# consecutive frames at once, each on a core: `! "${queue_thread[@]}" !`.
# Three frames at most wait in each; the trajectory and the mosaic are the
# same as on one thread (pipelines/throughput.sh measures both).
queue_thread=(queue max-size-buffers=3 max-size-time=0 max-size-bytes=0)
# The decoding of a video file, as gst-launch-1.0 arguments: `decode`, and
# `convert` (what goes after the first queue, ending in "!", or nothing):
# on the GPU where the frames can stay there, else decodebin and
# videoconvert into system memory. H.264 and H.265 go to GStreamer's NVIDIA
# decoders (nvh264dec, nvh265dec, gstreamer1.0-plugins-bad's nvcodec) into
# CUDA memory when those are installed and this plugin's CUDA backends have
# a device, so a frame never crosses to the host between the decoder and the
# mosaic; AEROMOSAIC_DECODE=cpu always takes decodebin. Says which it took.
pick_decoder() {
  local file=$1 caps dec=""
  decode=(filesrc location="$file" ! decodebin)
  convert=(videoconvert !)
  [ "${AEROMOSAIC_DECODE:-auto}" = cpu ] && { echo "decoding on the CPU (AEROMOSAIC_DECODE=cpu)" >&2; return; }
  # The video stream's caps, from the parsers of a first buffer.
  caps=$(gst-launch-1.0 -v filesrc location="$file" ! parsebin ! fakesink num-buffers=1 2>/dev/null | grep -o 'video/x-h26[45]' | head -1 || true)
  case $caps in
    video/x-h264) dec=nvh264dec ;;
    video/x-h265) dec=nvh265dec ;;
  esac
  # cudaconvert takes a 10-bit or 4:4:4 stream's frames (P010, Y444) to the
  # NV12 the elements read, on the device; NV12 passes through it untouched.
  if [ -n "$dec" ] && gst-inspect-1.0 "$dec" >/dev/null 2>&1 && gst-inspect-1.0 cudaconvert >/dev/null 2>&1 &&
    gst-launch-1.0 -q videotestsrc num-buffers=1 ! video/x-raw,format=GRAY8,width=64,height=64 \
      ! orbextract backend=cuda ! fakesink >/dev/null 2>&1; then
    decode=(filesrc location="$file" ! parsebin ! "$dec" ! cudaconvert ! "video/x-raw(memory:CUDAMemory),format=NV12")
    convert=()
    echo "decoding on the GPU ($dec into CUDA memory)" >&2
  else
    echo "decoding on the CPU (decodebin${dec:+; $dec, cudaconvert or a CUDA device missing})" >&2
  fi
}
