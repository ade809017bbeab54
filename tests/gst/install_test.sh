#!/usr/bin/env bash
# `meson install` into a scratch DESTDIR, then the plugin used from there
# alone: it lands in GStreamer's plugin folder (-Dgst-plugins-dir) with a
# run path to the prefix's library folder, loads with its three elements
# where nothing of the build tree is on any path, and the tools, the meta
# library's header and its pkg-config file are installed beside it. Then an
# application, tests/gst/follow_flight.c, is built against the installed
# header and pkg-config file alone and follows a rendered flight: a line
# per frame whose centre is H_world's, as the trajectory has it.
#   install_test.sh BUILD_DIR PLUGINS_DIR PREFIX LIBDIR SYSTEM_PLUGINS [GST_PLUGINS_DIR option]
# SYSTEM_PLUGINS: a folder of the system plugins the pipeline needs.
set -uo pipefail
build=$1 plugins=$2 prefix=$3 libdir=$4 system_plugins=$5 option=${6:-}
here=$(cd "$(dirname "$0")" && pwd)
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
installed() {
  GST_PLUGIN_SYSTEM_PATH_1_0="$d$plugins:$system_plugins" GST_PLUGIN_PATH_1_0="" GST_REGISTRY_1_0="$d/registry.bin" \
    LD_LIBRARY_PATH="$d$libdir" "$@"
}
for e in orbextract hashmatch mosaicstitch; do
  installed gst-inspect-1.0 "$e" > "$d/inspect.log" 2>&1 ||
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

# The application: the installed pkg-config file's flags, its folders moved
# under DESTDIR.
pc=$(PKG_CONFIG_PATH="$d$libdir/pkgconfig" pkg-config --cflags --libs gstreamer-aeromosaic-meta-1.0) ||
  fail "pkg-config cannot read the installed gstreamer-aeromosaic-meta-1.0.pc"
flags=$(sed "s|-I$prefix/|-I$d$prefix/|g; s|-L$libdir|-L$d$libdir|g" <<<"$pc")
# shellcheck disable=SC2086
cc -std=c11 -Wall -Wextra -Werror "$here/follow_flight.c" $flags -o "$d/follow-flight" > "$d/cc.log" 2>&1 ||
  { cat "$d/cc.log"; fail "follow_flight.c does not build against the installed header"; }
"$d$prefix/bin/aeromosaic-render-flight" --out "$d/f" --frames 30 --size 320x180 > /dev/null || fail "cannot render the flight"
installed "$d/follow-flight" "$d/f/frame_%05d.jpg" "$d/t.jsonl" > "$d/follow.log" 2>&1 ||
  { cat "$d/follow.log"; fail "follow-flight failed"; }
python3 - "$d/follow.log" "$d/t.jsonl" <<'PY' || fail "follow-flight's lines do not match the trajectory"
import json, sys
lines = [l.split() for l in open(sys.argv[1]) if l.startswith("frame ")]
records = [json.loads(l) for l in open(sys.argv[2])]
assert len(lines) == len(records) == 30, (len(lines), len(records))
for words, r in zip(lines, records):
    assert int(words[1]) == r["frame"], (words, r["frame"])
    assert words[2] == r["status"], (words, r["status"])
    if r["status"] == "lost":
        continue
    H = r["H_world"]
    x, y = 160.0, 90.0
    w = H[6] * x + H[7] * y + H[8]
    cx, cy = (H[0] * x + H[1] * y + H[2]) / w, (H[3] * x + H[4] * y + H[5]) / w
    assert abs(float(words[-2]) - cx) < 1e-3 and abs(float(words[-1]) - cy) < 1e-3, (words, cx, cy)
assert sum(r["status"] != "lost" for r in records) == 30, "the rendered flight should register whole"
PY
echo "install: ok ($plugins; follow-flight followed 30 frames)"
