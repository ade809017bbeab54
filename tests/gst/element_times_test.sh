#!/usr/bin/env bash
# pipelines/element-times.sh on a short pipeline through the three elements:
# a row per element with the buffers it timed, and clear failures for a
# broken pipeline and a bad --skip.
set -uo pipefail
script=$1
fail() { echo "FAIL: $*" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
bash "$script" --skip 4 "videotestsrc num-buffers=24 pattern=ball ! video/x-raw,width=640,height=360
  ! orbextract backend=cpu ! hashmatch backend=cpu ! mosaicstitch stitch-mode=all backend=cpu
  location=$out/m.png ! fakesink" > "$out/table.md" 2> "$out/err" || { cat "$out/err"; fail "the timing run failed"; }
cat "$out/table.md"
for e in orbextract0 hashmatch0; do
  grep -Eq "^\| $e \| 20 \| [0-9.]+ \|" "$out/table.md" || fail "no row of 20 buffers for $e"
done
grep -Eq "^Time per frame: [0-9.]+ ms over 20 frames " "$out/table.md" || fail "no time-per-frame line"
# A row's time per frame is its mean times its buffers over the frames; the
# rows add up to the total, and their shares to 100.
awk -F'|' '/^\| [a-z]/ { if ($8 - $4 * $3 / 20 > 0.002 || $4 * $3 / 20 - $8 > 0.002) bad = 1; s += $8; sh += $9 }
  /^Time per frame/ { total = $0; sub(/^Time per frame: /, "", total); total += 0 }
  END { exit !(!bad && sh > 99.5 && sh < 100.5 && s - total < 0.005 && total - s < 0.005) }' "$out/table.md" ||
  fail "times per frame do not add up"
if bash "$script" "videotestsrc num-buffers=3 ! no-such-element ! fakesink" > /dev/null 2> "$out/err"; then
  fail "a broken pipeline passed"
fi
grep -q "the pipeline failed" "$out/err" || fail "no message for a broken pipeline"
if bash "$script" --skip many "fakesrc num-buffers=1 ! fakesink" > /dev/null 2> "$out/err"; then
  fail "a bad --skip passed"
fi
grep -q "whole number" "$out/err" || fail "no message for a bad --skip"
if bash "$script" --skip 50 "videotestsrc num-buffers=10 ! videoconvert ! fakesink" > "$out/table.md" 2> "$out/err"; then
  fail "nothing left to time passed"
fi
[ ! -s "$out/table.md" ] || fail "a table printed with nothing in it"
echo "element-times: ok"
