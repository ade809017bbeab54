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
