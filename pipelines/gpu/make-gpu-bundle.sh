#!/usr/bin/env bash
# Builds the CUDA configuration for Hopper (sm_90 + PTX) into ./build-gpu and
# packs the GPU tests, the benchmarks, the flight renderer and the plugin with
# every library they link (and GStreamer's basic elements and tools) into
# .gpu/bundle.txz, for a GPU host that has the NVIDIA driver but neither
# OpenCV nor GStreamer. There: pipelines/gpu/gpu-run.sh .gpu/bundle.txz
#   pipelines/gpu/make-gpu-bundle.sh [BUNDLER]   (default ../shared/gpu/bundle.sh)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
bundler=${1:-$root/../shared/gpu/bundle.sh}
[ -x "$bundler" ] || [ -f "$bundler" ] || { echo "no bundler at $bundler (see ../shared/gpu/README.md)" >&2; exit 1; }
# GStreamer's nvcodec plugin (cudaupload, nvh264dec) travels too, for the
# CUDA-memory tests and pipelines there.
if ! dpkg-query -W -f='${Status}' gstreamer1.0-plugins-bad 2>/dev/null | grep -q "install ok installed"; then
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends gstreamer1.0-plugins-bad
fi
if [ ! -f build-gpu/build.ninja ]; then
  meson setup build-gpu -Dcuda=enabled -Dtests=enabled -Dbenchmarks=enabled \
    "-Dcuda-arch=-gencode=arch=compute_90,code=sm_90 -gencode=arch=compute_90,code=compute_90"
fi
ninja -C build-gpu
stage=$(mktemp -d)
bash "$bundler" "$stage" build-gpu/tests/engine-tests build-gpu/tests/gst/element-tests \
  build-gpu/tests/gst/aeromosaic-soak build-gpu/src/tools/aeromosaic-bench-matcher \
  build-gpu/src/tools/aeromosaic-bench-registration build-gpu/src/tools/aeromosaic-render-flight \
  build-gpu/src/tools/aeromosaic-metrics build-gpu/gst/libgstaeromosaic.so
cp build-gpu/tests/engine-tests build-gpu/tests/gst/element-tests build-gpu/tests/gst/aeromosaic-soak \
  build-gpu/src/tools/aeromosaic-bench-matcher build-gpu/src/tools/aeromosaic-bench-registration \
  build-gpu/src/tools/aeromosaic-render-flight build-gpu/src/tools/aeromosaic-metrics "$stage/bin/"
# The bundler places only plugins from a gstreamer-1.0 folder in gst/; ours
# is built elsewhere, so it goes there by hand (its libraries are in lib/).
cp build-gpu/gst/libgstaeromosaic.so "$stage/gst/"
# GStreamer's core tracers, for pipelines/element-times.sh there (the
# libraries they link travel with libgstreamer already).
cp "$(pkg-config --variable=pluginsdir gstreamer-1.0)/libgstcoretracers.so" "$stage/gst/"
# parsebin and decodebin (GStreamer's playback plugin), for
# pipelines/video-file.sh there; and an H.264 MP4 of a rendered flight for
# it (encoded here: the H100 and H200 have no video encoder).
cp "$(pkg-config --variable=pluginsdir gstreamer-1.0)/libgstplayback.so" "$stage/gst/"
flight=$(mktemp -d)
build-gpu/src/tools/aeromosaic-render-flight --out "$flight" --frames 40 --size 1280x720 > /dev/null 2>&1
gst-launch-1.0 -q multifilesrc location="$flight/frame_%05d.jpg" caps=image/jpeg,framerate=30/1 ! jpegdec \
  ! videoconvert ! video/x-raw,format=I420 ! openh264enc bitrate=8000000 ! h264parse ! mp4mux \
  ! filesink location="$stage/flight-h264.mp4"
rm -rf "$flight"
mkdir -p .gpu
# The carried folder must stay under 64 MiB: the strongest xz setting, in
# 50 MiB blocks so that every core compresses one (on 2 cores 1.5 minutes
# against 3 for xz's one 192 MiB block at -9, for 2 % more bytes: 54.7 MB
# against 53.4 MB at commit b51c0ce).
tar cf - -C "$stage" . | xz -T0 -9 --block-size=50MiB > .gpu/bundle.txz
rm -rf "$stage"
ls -la .gpu/bundle.txz
