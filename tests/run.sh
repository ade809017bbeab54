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
meson test -C build --print-errorlogs "$@"
