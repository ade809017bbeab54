#!/usr/bin/env bash
# Builds the CUDA configuration for Hopper (sm_90 + PTX) into ./build-gpu and
# packs the GPU test and benchmark binaries with the libraries they link into
# .gpu/bundle.txz, for a GPU host that has the NVIDIA driver but neither
# OpenCV nor GStreamer. There: cuda/gpu-run.sh .gpu/bundle.txz
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
if [ ! -f build-gpu/build.ninja ]; then
  meson setup build-gpu -Dcuda=enabled -Dtests=enabled -Dbenchmarks=enabled \
    "-Dcuda-arch=-gencode=arch=compute_90,code=sm_90 -gencode=arch=compute_90,code=compute_90"
fi
ninja -C build-gpu
stage=$(mktemp -d)
mkdir -p "$stage/bin" "$stage/lib" .gpu
cp build-gpu/tests/engine-tests build-gpu/src/aeromosaic-bench-matcher "$stage/bin/"
skip='^(linux-vdso|ld-linux|libc\.so|libm\.so|libdl\.so|libpthread|librt\.so|libcuda\.so|libnvidia)'
for f in "$stage"/bin/*; do
  ldd "$f" | awk '/=> \//{print $1" "$3}' | while read -r name path; do
    [[ $name =~ $skip ]] && continue
    [ -e "$stage/lib/$name" ] || cp -L "$path" "$stage/lib/$name"
  done
done
cat > "$stage/env.sh" <<'ENV'
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
export LD_LIBRARY_PATH="$here/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export PATH="$here/bin:$PATH"
ENV
tar cf - -C "$stage" . | xz -T0 -3 > .gpu/bundle.txz
rm -rf "$stage"
ls -la .gpu/bundle.txz
