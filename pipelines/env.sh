# Sourced by the pipeline scripts: finds the plugin in ./build when it was
# built here and not installed.
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ -f "$root/build/gst/libgstaeromosaic.so" ]; then
  export GST_PLUGIN_PATH="$root/build/gst${GST_PLUGIN_PATH:+:$GST_PLUGIN_PATH}"
fi
if ! gst-inspect-1.0 aeromosaic >/dev/null 2>&1; then
  echo "the aeromosaic plugin is not found: run pipelines/build.sh first" >&2
  exit 1
fi
run() {
  echo "$*" >&2
  "$@"
}
