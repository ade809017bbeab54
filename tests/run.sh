#!/usr/bin/env bash
# Runs the whole test suite from a fresh Debian 12 machine: installs what is
# missing, configures with the tests enabled, builds and runs `meson test`.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/pipelines/install-deps.sh" --tests
cd "$root"
if [ ! -f build/build.ninja ]; then
  meson setup build -Dtests=enabled
else
  meson configure build -Dtests=enabled
fi
ninja -C build
status=0
meson test -C build --print-errorlogs "$@" || status=$?
# One closing line over all the GoogleTest cases of all the test programs.
log=build/meson-logs/testlog.txt
count() { { grep -ho "$1" "$log" || true; } | awk '{s += $NF} END {print s + 0}'; }
passed=$(count '^\[  PASSED  \] [0-9]*')
failed=$(count '^\[  FAILED  \] [0-9]*')
skipped=$(count '^\[  SKIPPED \] [0-9]*')
echo "$passed passed, $failed failed, $skipped skipped"
exit "$status"
