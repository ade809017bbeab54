#!/usr/bin/env bash
# run_fuzzer.sh FUZZER WORK_DIR CORPUS_DIR SECONDS: fuzzes for SECONDS from
# the corpus, new inputs and any crash kept in WORK_DIR. The mutation seed is
# fixed (FUZZ_SEED, default 1) so a run can be repeated; set FUZZ_SEED=0 for
# a random one.
set -euo pipefail
fuzzer=$1 work=$2 corpus=$3 seconds=$4
mkdir -p "$work"
exec "$fuzzer" "$work" "$corpus" -max_total_time="$seconds" -max_len=65536 -timeout=10 -seed="${FUZZ_SEED:-1}" \
  -artifact_prefix="$work/" -print_final_stats=1
