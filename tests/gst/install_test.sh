#!/usr/bin/env bash
# `meson install` into a scratch DESTDIR, then the plugin used from there
# alone: it lands in GStreamer's plugin folder (-Dgst-plugins-dir) with a
# run path to the prefix's library folder, loads with its three elements
# where nothing of the build tree is on any path, and the tools, the meta
# library's header and its pkg-config file are installed beside it.
#   install_test.sh BUILD_DIR PLUGINS_DIR PREFIX LIBDIR [GST_PLUGINS_DIR option]
set -uo pipefail
build=$1 plugins=$2 prefix=$3 libdir=$4 option=${5:-}
fail() { echo "FAIL: $*" >&2; exit 1; }
case $plugins in /*) ;; *) plugins=$prefix/$plugins ;; esac
case $libdir in /*) ;; *) libdir=$prefix/$libdir ;; esac
# By default the folder GStreamer searches with no GST_PLUGIN_PATH.
if [ -z "$option" ]; then
  system=$(pkg-config --variable=pluginsdir gstreamer-1.0)
  [ "$plugins" = "$system" ] || fail "the plugin goes to $plugins, not GStreamer's plugin folder $system"
fi
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
meson install -C "$build" --no-rebuild --destdir "$d" > "$d/install.log" 2>&1 ||
  { cat "$d/install.log"; fail "meson install failed"; }
so=$d$plugins/libgstaeromosaic.so
[ -f "$so" ] || fail "no plugin in $plugins"
readelf -d "$so" | grep -q "R.*PATH.*\[$libdir\]" || fail "the plugin's run path is not $libdir"
# The meta library at its place under DESTDIR stands in for the run path.
for e in orbextract hashmatch mosaicstitch; do
  GST_PLUGIN_SYSTEM_PATH_1_0="$d$plugins" GST_PLUGIN_PATH_1_0="" GST_REGISTRY_1_0="$d/registry.bin" \
    LD_LIBRARY_PATH="$d$libdir" gst-inspect-1.0 "$e" > "$d/inspect.log" 2>&1 ||
    { cat "$d/inspect.log"; fail "the installed plugin has no $e"; }
  grep -q "Filename *$d$plugins/libgstaeromosaic.so" "$d/inspect.log" || fail "$e did not come from the installed plugin"
done
for t in aeromosaic-render-flight aeromosaic-metrics; do
  [ -x "$d$prefix/bin/$t" ] || fail "$t is not installed in $prefix/bin"
done
"$d$prefix/bin/aeromosaic-render-flight" --out "$d/flight" --frames 2 --size 64x36 > /dev/null ||
  fail "the installed aeromosaic-render-flight does not run"
[ -f "$d$prefix/include/gstreamer-1.0/gst/aeromosaic/aeromosaicmeta.h" ] || fail "the meta header is not installed"
[ -f "$d$libdir/pkgconfig/gstreamer-aeromosaic-meta-1.0.pc" ] || fail "the meta library's pkg-config file is not installed"
echo "install: ok ($plugins)"
