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
# beside it, and its introspection data where the build made it. Then an
# application, tests/gst/follow_flight.c, is built against the installed
# header and pkg-config file alone and follows a rendered flight with a lens
# cap on for three frames: a line per frame with its features and one whose
# centre is H_world's, as the trajectory has them, and the tracking events.
# Its Python twin, tests/gst/follow_flight.py, reads the same metas through
# the installed typelib and must print the same lines.
#   install_test.sh BUILD_DIR PLUGINS_DIR PREFIX LIBDIR SYSTEM_PLUGINS GST_PLUGINS_DIR_OPTION INTROSPECTION [PYTHON]
# SYSTEM_PLUGINS: a folder of the system plugins the pipelines need;
# INTROSPECTION: true where the build made GstAeromosaic-1.0; PYTHON: a
# python3 with gi (python3-gi), or nothing where there is none.
set -uo pipefail
build=$1 plugins=$2 prefix=$3 libdir=$4 system_plugins=$5 option=$6 introspection=$7 python=${8:-}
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
    \$ORIGIN*) ;;
    *) fail "the plugin has an absolute run path: $p" ;;
  esac
done <<<"$runpaths"
found=$(env -u LD_LIBRARY_PATH ldd "$so" | awk '$1 == "libgstaeromosaicmeta-1.0.so.0" { print $3 }')
if [ -z "$found" ] || [ "$(realpath "$found")" != "$(realpath "$d$libdir/libgstaeromosaicmeta-1.0.so.0")" ]; then
  fail "the plugin's run path does not lead to the installed meta library (found: ${found:-none})"
fi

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
typelibs=$d$libdir/girepository-1.0
if [ "$introspection" = true ]; then
  [ -f "$typelibs/GstAeromosaic-1.0.typelib" ] || fail "the meta library's typelib is not installed in $libdir/girepository-1.0"
  [ -n "$(find "$d" -name GstAeromosaic-1.0.gir)" ] || fail "the meta library's .gir is not installed"
fi
"$d$prefix/bin/aeromosaic-render-flight" --out "$d/f" --frames 30 --size 320x180 > /dev/null ||
  fail "the installed aeromosaic-render-flight does not run"
# A lens cap on frames 12 to 14: lost, then recovered, on the bus.
for i in 12 13 14; do
  user gst-launch-1.0 -q videotestsrc pattern=black num-buffers=1 ! video/x-raw,width=320,height=180 ! jpegenc \
    ! filesink location="$d/f/frame_000$i.jpg" > "$d/black.log" 2>&1 || { cat "$d/black.log"; fail "cannot write a black frame"; }
done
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
# Each program's lines against the trajectory hashmatch wrote for it.
check_lines() {
  python3 - "$1" "$d/t.jsonl" <<'PY'
import json, sys
log = [w for w in (l.split() for l in open(sys.argv[1])) if w]
records = [json.loads(l) for l in open(sys.argv[2])]
assert len(records) == 30, len(records)
assert [r["frame"] for r in records if r["status"] == "lost"] == [12, 13, 14], "the lens cap loses frames 12 to 14"
frames = [w for w in log if w[0] == "frame"]
assert len(frames) == 30, len(frames)
for words, r in zip(frames, records):
    assert int(words[1]) == r["frame"], (words, r["frame"])
    assert words[2] == r["status"], (words, r["status"])
    if r["status"] == "lost":
        continue
    H = r["H_world"]
    x, y = 160.0, 90.0
    w = H[6] * x + H[7] * y + H[8]
    cx, cy = (H[0] * x + H[1] * y + H[2]) / w, (H[3] * x + H[4] * y + H[5]) / w
    assert abs(float(words[-2]) - cx) < 1e-3 and abs(float(words[-1]) - cy) < 1e-3, (words, cx, cy)
# features F n N first X Y last X Y descriptor HEX: a line per frame with features.
features = [w for w in log if w[0] == "features"]
assert [(int(w[1]), int(w[3])) for w in features] == [(r["frame"], r["features"]) for r in records if r["features"]], \
    "the features lines are not the trajectory's frames and counts"
for w in features:
    assert len(w) == 12 and len(bytes.fromhex(w[11])) == 32, w
# The tracking events as hashmatch posts them: the first lost frame of a
# run, a recovered frame, a new segment after the first.
expected, lost = [], False
for r in records:
    if r["status"] == "lost" and not lost and r["frame"] > 0:
        expected.append(("lost", r["frame"], r["segment"]))
    elif r["status"] == "new-segment" and r["segment"] > 0:
        expected.append(("new-segment", r["frame"], r["segment"]))
    elif r["recovered"]:
        expected.append(("recovered", r["frame"], r["segment"]))
    lost = r["status"] == "lost"
events = [(w[1], int(w[3]), int(w[5])) for w in log if w[0] == "event"]
assert events == expected == [("lost", 12, 0), ("recovered", 15, 0)], (events, expected)
PY
}
check_lines "$d/follow.log" || fail "follow-flight's lines do not match the trajectory"

# The Python twin through the installed typelib: the same lines (the events
# may come between other frames: the bus is read on another thread).
if [ "$introspection" != true ]; then
  echo "install: ok ($plugins; follow-flight followed 30 frames; follow_flight.py not run: built without introspection)"
  exit 0
fi
if [ -z "$python" ]; then
  # The C part passed; the Python one cannot run here: meson says SKIP.
  echo "install: follow_flight.py not run: no python3 with gi (python3-gi); the rest ok ($plugins, 30 frames)"
  exit 77
fi
rm -f "$d/t.jsonl"
user env GI_TYPELIB_PATH="$typelibs" LD_LIBRARY_PATH="$d$libdir" "$python" "$here/follow_flight.py" \
  "$d/f/frame_%05d.jpg" "$d/t.jsonl" > "$d/follow-py.log" 2>&1 || { cat "$d/follow-py.log"; fail "follow_flight.py failed"; }
check_lines "$d/follow-py.log" || { cat "$d/follow-py.log"; fail "follow_flight.py's lines do not match the trajectory"; }
for kind in "frame\|features" event; do
  diff <(grep "^\($kind\) " "$d/follow.log") <(grep "^\($kind\) " "$d/follow-py.log") > "$d/diff.log" ||
    { cat "$d/diff.log"; fail "follow_flight.py and follow-flight read the metas differently"; }
done
# docs/metas.md shows follow_flight.py's essential lines: each must be one
# of the file's.
python3 - "$here/../../docs/metas.md" "$here/follow_flight.py" <<'PY' || fail "docs/metas.md's Python lines are not follow_flight.py's"
import re, sys
doc = open(sys.argv[1]).read()
block = re.search(r"### From Python\n.*?```python\n(.*?)```", doc, re.S).group(1)
code = {l.strip() for l in open(sys.argv[2])}
missing = [l.strip() for l in block.splitlines() if l.strip() and l.strip() not in code]
assert not missing, missing
PY
echo "install: ok ($plugins; follow-flight and follow_flight.py followed 30 frames)"
