#!/usr/bin/env bash
# The pipeline scripts users run first, end to end through gst-launch-1.0:
# synthetic-flight.sh renders a flight, mosaics it and scores it against
# its truth; image-sequence.sh mosaics the same stills (numbered from 0,
# and from 18) and video-file.sh the same frames as WebM (VP8) and as MP4
# (H.264, H.265: what drones record), each with its progress line;
# throughput.sh checks that the scripts' queues change no output.
#   pipelines_test.sh PIPELINES_DIR   (AEROMOSAIC_BUILD: the build folder)
set -uo pipefail
dir=$1
fail() { echo "FAIL: $*" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

bash "$dir/synthetic-flight.sh" "$out/s" --frames 40 --size 320x180 > "$out/s.log" 2>&1 ||
  { cat "$out/s.log"; fail "synthetic-flight.sh failed"; }
score=$(tail -1 "$out/s.log")
echo "synthetic-flight: $score"
grep -Eq '"registered_fraction":1(\.0)?,' <<<"$score" || fail "the synthetic flight is not all registered"
[ -s "$out/s/mosaic.png" ] && [ -s "$out/s/mosaic.png.json" ] || fail "no mosaic from synthetic-flight.sh"

bash "$dir/image-sequence.sh" "$out/s/flight/frame_%05d.jpg" "$out/i" > "$out/i.log" 2>&1 ||
  { cat "$out/i.log"; fail "image-sequence.sh failed"; }
[ "$(wc -l < "$out/i/trajectory.jsonl")" -eq 40 ] || fail "image-sequence.sh: not 40 trajectory lines"
[ -s "$out/i/mosaic.png" ] || fail "image-sequence.sh wrote no mosaic"
grep -q "^40 stills, .*frame_00000.jpg to .*frame_00039.jpg$" "$out/i.log" || { cat "$out/i.log"; fail "image-sequence.sh did not say which stills it found"; }
grep -qE "^progressreport0 \(.*\): [0-9]+ buffers" "$out/i.log" || fail "image-sequence.sh printed no progress in frames"
# A camera's numbering starts anywhere: DJI_0018.jpg to DJI_0027.jpg.
mkdir "$out/n"
for i in $(seq 0 9); do
  ln -s "$out/s/flight/$(printf frame_%05d.jpg "$i")" "$out/n/$(printf DJI_%04d.jpg $((i + 18)))"
done
bash "$dir/image-sequence.sh" "$out/n/DJI_%04d.jpg" "$out/n-out" > "$out/n.log" 2>&1 ||
  { cat "$out/n.log"; fail "image-sequence.sh failed on numbers from 18"; }
[ "$(wc -l < "$out/n-out/trajectory.jsonl")" -eq 10 ] || fail "image-sequence.sh: not 10 trajectory lines from DJI_0018"
grep -q "^10 stills, .*DJI_0018.jpg to .*DJI_0027.jpg$" "$out/n.log" || { cat "$out/n.log"; fail "image-sequence.sh miscounted DJI_0018 to DJI_0027"; }
if bash "$dir/image-sequence.sh" "$out/n/none_%04d.jpg" "$out/none" > "$out/none.log" 2>&1; then
  fail "a pattern that matches no file passed"
fi
grep -q "no file matches" "$out/none.log" || { cat "$out/none.log"; fail "no clear message for a pattern that matches nothing"; }

if gst-inspect-1.0 vp8enc >/dev/null 2>&1 && gst-inspect-1.0 webmmux >/dev/null 2>&1; then
  gst-launch-1.0 -q multifilesrc location="$out/s/flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 \
    ! jpegdec ! videoconvert ! vp8enc deadline=1 ! webmmux ! filesink location="$out/f.webm" ||
    fail "cannot encode the test video"
  bash "$dir/video-file.sh" "$out/f.webm" "$out/v" > "$out/v.log" 2>&1 || { cat "$out/v.log"; fail "video-file.sh failed"; }
  [ "$(wc -l < "$out/v/trajectory.jsonl")" -eq 40 ] || fail "video-file.sh: not 40 trajectory lines"
  [ -s "$out/v/mosaic.png" ] || fail "video-file.sh wrote no mosaic"
  grep -q "^progressreport0 (.*100.0 %)" "$out/v.log" || fail "video-file.sh printed no progress to 100 %"
else
  echo "video-file.sh: not run (no vp8enc / webmmux to make its input)"
fi

# A drone's own files: H.264 and H.265 in MP4.
for codec in "openh264enc:h264" "x265enc:h265"; do
  enc=${codec%%:*} name=${codec##*:}
  if ! gst-inspect-1.0 "$enc" >/dev/null 2>&1 || ! gst-inspect-1.0 mp4mux >/dev/null 2>&1; then
    echo "video-file.sh on $name: not run (no $enc / mp4mux to make its input)"
    continue
  fi
  gst-launch-1.0 -q multifilesrc location="$out/s/flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 \
    ! jpegdec ! videoconvert ! video/x-raw,format=I420 ! "$enc" ! "$name"parse ! mp4mux \
    ! filesink location="$out/f-$name.mp4" || fail "cannot encode the $name test video"
  bash "$dir/video-file.sh" "$out/f-$name.mp4" "$out/v-$name" > "$out/v-$name.log" 2>&1 ||
    { cat "$out/v-$name.log"; fail "video-file.sh failed on $name in MP4"; }
  [ "$(wc -l < "$out/v-$name/trajectory.jsonl")" -eq 40 ] || fail "video-file.sh on $name: not 40 trajectory lines"
  echo "video-file.sh on $name in MP4: ok"
done

if bash "$dir/video-file.sh" "$out/missing.webm" "$out/m" > "$out/m.log" 2>&1; then
  fail "a missing file passed"
fi
# The queues the scripts put between the elements change nothing:
# throughput.sh fails where the trajectory or the mosaic with them differs
# from one thread's (its rates on frames this small are noise).
bash "$dir/throughput.sh" --frames 24 --size 320x180 > "$out/t.log" 2>&1 ||
  { cat "$out/t.log"; fail "throughput.sh failed"; }
grep -q "^| all | a queue after each element | " "$out/t.log" || { cat "$out/t.log"; fail "throughput.sh printed no table"; }
grep -q "^With queues, the same trajectory and mosaic" "$out/t.log" || fail "throughput.sh did not compare the outputs"
echo "pipelines: ok"
