#!/usr/bin/env bash
# Runs the whole test suite from a fresh Debian 12 machine: installs what is
# missing, then three builds:
#   build           the release build: unit, element and fault tests, the
#                   fuzz corpus replayed, valgrind over a state cycle, the
#                   10,000-frame soak;
#   build-sanitize  AddressSanitizer + UndefinedBehaviorSanitizer (gcc, no
#                   CUDA): the unit, element and fault tests again;
#   build-fuzz      clang + libFuzzer + ASan/UBSan: each parser fuzzed for
#                   FUZZ_SECONDS (default 30) from the corpus in tests/fuzz.
# `tests/run.sh --quick` runs the release build only. Arguments after the
# options go to `meson test` of the release build (test names, --suite ...).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
quick=0
if [ "${1:-}" = "--quick" ]; then
  quick=1
  shift
fi
"$root/pipelines/install-deps.sh" --tests
cd "$root"

# configure DIR ARGS...: sets up a build folder, or reconfigures it.
configure() {
  local dir=$1
  shift
  if [ ! -f "$dir/build.ninja" ]; then
    meson setup "$dir" "$@"
  else
    meson configure "$dir" "$@"
  fi
}

status=0
logs=()
configure build -Dtests=enabled
ninja -C build
meson test -C build --print-errorlogs "$@" || status=$?
logs+=(build/meson-logs/testlog.txt)

if [ "$quick" = 0 ]; then
  # Sanitizer findings fail the run: UBSan stops at the first report, LSan
  # checks leaks at exit (suppressions: tests/lsan.supp).
  # Full stacks on malloc: the LSan suppressions match frames inside GLib.
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:fast_unwind_on_malloc=0
  export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
  export LSAN_OPTIONS=suppressions=$root/tests/lsan.supp:print_suppressions=0
  configure build-sanitize -Dtests=enabled -Dcuda=disabled -Dbenchmarks=disabled \
    -Db_sanitize=address,undefined -Db_lundef=false -Dbuildtype=debugoptimized
  ninja -C build-sanitize
  meson test -C build-sanitize --print-errorlogs || status=$?
  logs+=(build-sanitize/meson-logs/testlog.txt)

  if [ ! -f build-fuzz/build.ninja ]; then
    CC=clang CXX=clang++ meson setup build-fuzz -Dfuzzing=enabled -Dcuda=disabled -Dbenchmarks=disabled \
      -Db_sanitize=address,undefined -Db_lundef=false -Dbuildtype=debugoptimized \
      -Dfuzz-seconds="${FUZZ_SECONDS:-30}"
  else
    meson configure build-fuzz -Dfuzz-seconds="${FUZZ_SECONDS:-30}"
  fi
  ninja -C build-fuzz
  # The parsers use no GLib: the fast unwinder keeps the fuzzers quick.
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 meson test -C build-fuzz --print-errorlogs --suite fuzz || status=$?
  logs+=(build-fuzz/meson-logs/testlog.txt)
  unset ASAN_OPTIONS UBSAN_OPTIONS LSAN_OPTIONS
fi

# One closing line over all the builds: each GoogleTest case, and each other
# test (fuzzers, replays, valgrind, soak) as one case.
python3 - "${logs[@]/testlog.txt/testlog.json}" <<'PY'
import json, re, sys
totals = {"passed": 0, "failed": 0, "skipped": 0}
for path in sys.argv[1:]:
    try:
        lines = open(path).read().splitlines()
    except OSError:
        continue
    for line in lines:
        t = json.loads(line)
        out = t.get("stdout") or ""
        counts = {k: sum(int(n) for n in re.findall(r"^\[  %s +\] (\d+)" % k.upper(), out, re.M))
                  for k in totals}
        if any(counts.values()) or "[==========]" in out:
            for k in totals:
                totals[k] += counts[k]
            if t["result"] != "OK" and counts["failed"] == 0:
                totals["failed"] += 1  # crashed before its summary
        elif t["result"] == "SKIP":
            totals["skipped"] += 1
        elif t["result"] == "OK":
            totals["passed"] += 1
        else:
            totals["failed"] += 1
print("%(passed)d passed, %(failed)d failed, %(skipped)d skipped" % totals)
PY
exit "$status"
