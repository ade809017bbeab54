#!/usr/bin/env bash
# `meson install` into a scratch folder, then the installed tree used from
# there alone, as with a prefix of one's own (`meson setup --prefix
# $HOME/.local`, `ninja install`, GST_PLUGIN_PATH=$HOME/.local/LIBDIR/gstreamer-1.0):
# the plugin is under the prefix in LIBDIR/gstreamer-1.0 (or where
# -Dgst-plugins-dir says), its run paths are relative ($ORIGIN) and lead to
# the meta library of the same tree, and with GST_PLUGIN_PATH and nothing
# else gst-inspect-1.0 finds its three elements and a pipeline of them runs.
# The scratch folder is a DESTDIR: the build's prefix moved under it, which
# stands for any prefix because nothing installed names the prefix by an
# absolute path (but the pkg-config file, whose folders are moved below).
# The tools, the meta library's header and its pkg-config file are installed
# beside it. Then an application, tests/gst/follow_flight.c, is built against
# the installed header and pkg-config file alone and follows a rendered
# flight: a line per frame whose centre is H_world's, as the trajectory has
# it.
#   install_test.sh BUILD_DIR PLUGINS_DIR PREFIX LIBDIR SYSTEM_PLUGINS [GST_PLUGINS_DIR option]
# SYSTEM_PLUGINS: a folder of the system plugins the pipelines need.
set -uo pipefail
build=$1 plugins=$2 prefix=$3 libdir=$4 system_plugins=$5 option=${6:-}
here=$(cd "$(dirname "$0")" && pwd)
fail() { echo "FAIL: $*" >&2; exit 1; }
case $libdir in /*) ;; *) libdir=$prefix/$libdir ;; esac
case $plugins in /*) ;; *) plugins=$prefix/$plugins ;; esac
# By default under the prefix, as upstream plugins are.
if [ -z "$option" ]; then
  [ "$plugins" = "$libdir/gstreamer-1.0" ] || fail "the plugin goes to $plugins, not $libdir/gstreamer-1.0"
fi
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
meson install -C "$build" --no-rebuild --destdir "$d" > "$d/install.log" 2>&1 ||
  { cat "$d/install.log"; fail "meson install failed"; }
so=$d$plugins/libgstaeromosaic.so
[ -f "$so" ] || fail "no plugin in $plugins"

# Run paths: relative ones only, and through them the meta library of this
# tree (not one installed elsewhere on the machine).
readelf -d "$so" > "$d/dynamic.txt" || fail "readelf cannot read the plugin"
runpaths=$(sed -n 's/.*(R\(UN\)\{0,1\}PATH).*\[\(.*\)\]/\2/p' "$d/dynamic.txt" | tr ':' '\n')
[ -n "$runpaths" ] || fail "the plugin has no run path to the meta library"
while read -r p; do
  case $p in
    '$ORIGIN'*) ;;
    *) fail "the plugin has an absolute run path: $p" ;;
  esac
done <<<"$runpaths"
found=$(env -u LD_LIBRARY_PATH ldd "$so" | awk '$1 == "libgstaeromosaicmeta-1.0.so.0" { print $3 }')
[ -n "$found" ] && [ "$(realpath "$found")" = "$(realpath "$d$libdir/libgstaeromosaicmeta-1.0.so.0")" ] ||
  fail "the plugin's run path does not lead to the installed meta library (found: ${found:-none})"

# The plugin as a user loads it: GST_PLUGIN_PATH, no LD_LIBRARY_PATH. The
# system plugins are limited to the few the pipelines need.
user() {
  env -u GST_PLUGIN_PATH_1_0 -u LD_LIBRARY_PATH GST_PLUGIN_PATH="$d$plugins" \
    GST_PLUGIN_SYSTEM_PATH_1_0="$system_plugins" GST_REGISTRY_1_0="$d/registry.bin" "$@"
}
for e in orbextract hashmatch mosaicstitch; do
  user gst-inspect-1.0 "$e" > "$d/inspect.log" 2>&1 ||
    { cat "$d/inspect.log"; fail "the installed plugin has no $e"; }
  grep -q "Filename *$so" "$d/inspect.log" || fail "$e did not come from the installed plugin"
done
for t in aeromosaic-render-flight aeromosaic-metrics; do
  [ -x "$d$prefix/bin/$t" ] || fail "$t is not installed in $prefix/bin"
done
[ -f "$d$prefix/include/gstreamer-1.0/gst/aeromosaic/aeromosaicmeta.h" ] || fail "the meta header is not installed"
[ -f "$d$libdir/pkgconfig/gstreamer-aeromosaic-meta-1.0.pc" ] || fail "the meta library's pkg-config file is not installed"
"$d$prefix/bin/aeromosaic-render-flight" --out "$d/f" --frames 30 --size 320x180 > /dev/null ||
  fail "the installed aeromosaic-render-flight does not run"
user gst-launch-1.0 -q multifilesrc location="$d/f/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 ! jpegdec \
  ! videoconvert ! orbextract ! hashmatch trajectory-location="$d/launch.jsonl" ! mosaicstitch location="$d/m.png" \
  ! fakesink > "$d/launch.log" 2>&1 || { cat "$d/launch.log"; fail "a pipeline of the installed plugin does not run"; }
[ -s "$d/m.png" ] || fail "the pipeline of the installed plugin wrote no mosaic"

# The application: the installed pkg-config file's flags, its folders moved
# under DESTDIR; the library found as the plugin is, from GST_PLUGIN_PATH.
pc=$(PKG_CONFIG_PATH="$d$libdir/pkgconfig" pkg-config --cflags --libs gstreamer-aeromosaic-meta-1.0) ||
  fail "pkg-config cannot read the installed gstreamer-aeromosaic-meta-1.0.pc"
flags=$(sed "s|-I$prefix/|-I$d$prefix/|g; s|-L$libdir|-L$d$libdir|g" <<<"$pc")
# shellcheck disable=SC2086
cc -std=c11 -Wall -Wextra -Werror "$here/follow_flight.c" $flags -o "$d/follow-flight" > "$d/cc.log" 2>&1 ||
  { cat "$d/cc.log"; fail "follow_flight.c does not build against the installed header"; }
user env LD_LIBRARY_PATH="$d$libdir" "$d/follow-flight" "$d/f/frame_%05d.jpg" "$d/t.jsonl" > "$d/follow.log" 2>&1 ||
  { cat "$d/follow.log"; fail "follow-flight failed"; }
cmp -s "$d/t.jsonl" "$d/launch.jsonl" || fail "follow-flight's pipeline registered the flight otherwise than gst-launch-1.0's"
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
