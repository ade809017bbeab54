#!/usr/bin/env bash
# Runs on a GPU host from a bundle made by ../shared/gpu/bundle.sh: the GPU
# equivalence tests and the matcher benchmark, logs under $OUT.
#   cuda/gpu-run.sh BUNDLE.tar.xz
set -uo pipefail
out=${OUT:-/tmp/gpu-out}
mkdir -p "$out" /tmp/b
tar xf "$1" -C /tmp/b
. /tmp/b/env.sh
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.sm,clocks.max.sm --format=csv | tee "$out/gpu.txt"
/tmp/b/bin/engine-tests 2>&1 | tee "$out/engine-tests.log" | tail -25
/tmp/b/bin/aeromosaic-bench-matcher 2>&1 | tee "$out/bench-matcher.md"
