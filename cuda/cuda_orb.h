// The CUDA ORB extractor's frame sequence, for the FeatureExtractor of the
// CUDA backend and for benchmarks that hand it frames already on the device.
// Only in builds with CUDA.
#pragma once

#include <vector>

#include "aeromosaic_cuda.h"
#include "features/orb.h"
#include "features/orb_select.h"

namespace aeromosaic {

class CudaOrb {
 public:
  explicit CudaOrb(const OrbOptions& options);
  // Features of a frame in host memory, or in device memory when `on_device`
  // (then `data` is a device pointer, `stride` its pitch). The descriptors
  // also stay on the device, in out.device (a block of this frame's own).
  void extract(const std::uint8_t* data, int width, int height, std::size_t stride, bool on_device, Features& out);
  cuda::DeviceOrb& device() { return device_; }

 private:
  OrbOptions options_;
  cuda::DeviceOrb device_;
};

}  // namespace aeromosaic
