#!/usr/bin/env bash
# Installs the Debian 12 packages gst-aeromosaic needs to build and run
# (and, with --tests, to run its test suite; with --benchmarks, to make
# docs/benchmarks.md and its pictures). Runs apt-get only when
# something is missing. Needs root (or sudo).
set -euo pipefail

# The decoders a drone's files need come with gstreamer1.0-libav (H.264,
# H.265 and most else) and gstreamer1.0-plugins-bad (also the NVIDIA
# decoders and cudaupload for CUDA-memory input).
# gobject-introspection and libgirepository1.0-dev build the meta library's
# GstAeromosaic-1.0 .gir and .typelib (for Python and other bindings).
packages=(meson ninja-build pkg-config g++ libopencv-dev libeigen3-dev nlohmann-json3-dev
  libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev libgstreamer-plugins-bad1.0-dev
  gstreamer1.0-tools gstreamer1.0-plugins-base gstreamer1.0-plugins-good
  gstreamer1.0-plugins-bad gstreamer1.0-libav gobject-introspection libgirepository1.0-dev)
if [ "${1:-}" = "--tests" ]; then
  # GoogleTest; valgrind for the state-cycle test; clang with its runtime
  # (libFuzzer, sanitizers) for the fuzzing build; python3 for the summary;
  # python3-gi and the GStreamer typelibs for follow_flight.py; locales for
  # the charmaps localedef compiles the locale tests' own locale with.
  packages+=(libgtest-dev valgrind clang libclang-rt-14-dev python3
    python3-gi gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0 locales)
fi
if [ "${1:-}" = "--benchmarks" ]; then
  # ImageMagick crops and joins the pictures of pipelines/seams.sh; python3
  # reads the metrics' JSON into its tables.
  packages+=(imagemagick python3)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
echo "installing: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -q
$sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
