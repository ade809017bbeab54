#!/usr/bin/env bash
# Writes docs/benchmarks-gpu.md from the files a cuda/gpu-run.sh run left in
# its $OUT folder (fetched to this machine), so the GPU figures in docs/ say
# which card and which commit produced them.
#   cuda/record-gpu-results.sh OUT_DIR [COMMIT]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
dir=$1
commit=${2:-$(git -C "$root" rev-parse --short HEAD)}
card=$(sed -n 2p "$dir/gpu.txt")
tests=$(grep -E '^\[ +(PASSED|FAILED) +\]' "$dir/engine-tests.log" | head -3 | tr '\n' ' ')
element_tests=$(grep -E '^\[ +(PASSED|FAILED) +\]' "$dir/element-tests.log" 2>/dev/null | head -3 | tr '\n' ' ')
{
  echo "# GPU benchmarks"
  echo
  echo "Measured by \`cuda/gpu-run.sh\` (bundle from \`cuda/make-gpu-bundle.sh\`, commit $commit) on a"
  echo "GPU host: **$card** (name, driver, memory, SM clock, max SM clock, as \`nvidia-smi\`"
  echo "reported them), 16 host cores. Rerun: see [gpu.md](gpu.md#tests-and-measurement-on-a-gpu-host)."
  echo "The GPU tests of that run: engine $tests; elements ${element_tests:-not run}"
  echo
  echo "## Registration of a frame: extraction, matching, estimation"
  echo
  echo "\`aeromosaic-bench-registration\`: every path in the same run on the same rendered frames; CPU"
  echo "rows on one host core."
  echo
  sed -n '/^### /,$p' "$dir/bench-registration.md"
  echo
  echo "## The matchers alone"
  echo
  echo "\`aeromosaic-bench-matcher\`:"
  echo
  sed -n '/^### /,$p' "$dir/bench-matcher.md"
  echo
  echo "## Through GStreamer"
  echo
  cat "$dir/pipelines.md"
  if [ -f "$dir/soak.md" ]; then
    echo
    echo "## Memory over a long run"
    echo
    cat "$dir/soak.md"
  fi
} > "$root/docs/benchmarks-gpu.md"
echo "wrote docs/benchmarks-gpu.md ($card)"
