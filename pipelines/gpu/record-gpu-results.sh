#!/usr/bin/env bash
# Writes docs/benchmarks-gpu.md from the files a pipelines/gpu/gpu-run.sh run left in
# its $OUT folder (fetched to this machine), so the GPU figures in docs/ say
# which card and which commit produced them.
#   pipelines/gpu/record-gpu-results.sh OUT_DIR [COMMIT] [NOTE.md] [DOC]
# OUT_DIR: results.tar unpacked; COMMIT: the bundle's commit; NOTE.md: what
# the reader must know about this run, placed under the header; DOC: the
# page written (default docs/benchmarks-gpu.md; one per card kept apart).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
dir=$1
commit=${2:-$(git -C "$root" rev-parse --short HEAD)}
card=$(sed -n 2p "$dir/gpu.txt")
# "N passed, M failed" of a gtest log, or "not run".
summary() {
  [ -f "$1" ] || { echo "not run"; return; }
  local p f
  p=$(sed -n 's/^\[  PASSED  \] \([0-9]*\) tests\?\..*/\1/p' "$1" | tail -1)
  f=$(sed -n 's/^ *\([0-9]*\) FAILED TESTS\?$/\1/p' "$1" | tail -1)
  echo "${p:-0} passed, ${f:-0} failed"
}
tests=$(summary "$dir/engine-tests.log")
element_tests=$(summary "$dir/element-tests.log")
note=${3:-}
doc=${4:-$root/docs/benchmarks-gpu.md}
# The failed tests by name, engine and elements.
failed=$(cat "$dir/engine-tests.log" "$dir/element-tests.log" 2>/dev/null |
  sed -n 's/^\[  FAILED  \] \([A-Za-z0-9_/.]*\) (.*/\1/p' | sort -u | tr '\n' ' ')
{
  echo "# GPU benchmarks: ${card%%,*}"
  echo
  echo "Measured by \`pipelines/gpu/gpu-run.sh\` (bundle from \`pipelines/gpu/make-gpu-bundle.sh\`, commit $commit) on a"
  echo "GPU host: **$card** (name, driver, memory, SM clock, max SM clock, as \`nvidia-smi\`"
  echo "reported them), 16 host cores. Rerun: see [gpu.md](gpu.md#tests-and-measurement-on-a-gpu-host)."
  echo "The GPU tests of that run: engine tests $tests; element tests $element_tests."
  [ -n "$failed" ] && echo "Failed there: $failed"
  echo
  if [ -n "$note" ]; then
    cat "$note"
    echo
  fi
  # A section per stage the run had (gpu-run.sh's STAGES may leave some out).
  section() {  # title, file, lead-in, filter (sed script)
    echo "## $1"
    echo
    if [ -f "$dir/$2" ]; then
      [ -n "$3" ] && { echo "$3"; echo; }
      sed -n "$4" "$dir/$2"
    else
      echo "Not run in this run."
    fi
    echo
  }
  section "Registration of a frame: extraction, matching, estimation" bench-registration.md \
    "\`aeromosaic-bench-registration\`: every path in the same run on the same rendered frames; CPU rows on one host core." \
    '/^### /,$p'
  section "The matchers alone" bench-matcher.md "\`aeromosaic-bench-matcher\`:" '/^### /,$p'
  section "Through GStreamer" pipelines.md "" p
  [ -f "$dir/soak.md" ] && section "Memory over a long run" soak.md "" p
  [ -f "$dir/profile.md" ] && section "Kernel by kernel" profile.md \
    "Every kernel of the 2.7K registration benchmark (all its paths, the stitching too) timed by Nsight Compute, one kernel at a time, so the sum is not a frame time." p
} > "$doc.tmp"
# Replaced only once complete, so a failed run leaves the last figures.
mv "$doc.tmp" "$doc"
echo "wrote $doc ($card)"
