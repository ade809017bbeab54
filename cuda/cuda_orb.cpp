#include "cuda_orb.h"

#include <stdexcept>

namespace aeromosaic {

CudaOrb::CudaOrb(const OrbOptions& options) : options_(options) { validate(options); }

void CudaOrb::extract(const std::uint8_t* data, int width, int height, std::size_t stride, bool on_device,
                      Features& out) {
  const GrayView view{data, width, height, stride};
  if (!begin_features(view, out)) return;
  device_.extract(data, stride, on_device, orb::plan_pyramid(options_, width, height),
                  orb::detection_threshold(options_), orb::plan_grid(options_, width, height), out);
}

namespace {

class CudaOrbExtractor final : public FeatureExtractor {
 public:
  explicit CudaOrbExtractor(const OrbOptions& o) : orb_(o) {}
  Backend backend() const override { return Backend::Cuda; }
  void extract(const GrayView& image, Features& out) override {
    orb_.extract(image.data, image.width, image.height, image.stride, false, out);
  }
  // A frame of the runtime's own context (null, or cuda_context()'s, which
  // a pipeline shares) is read where it is; one of another context is first
  // copied on the device into memory of ours.
  void extract_device(const GrayView& image, const void* context, Features& out) override {
    if (!context || context == cuda_context().context || !image.data || image.width <= 0 || image.height <= 0) {
      orb_.extract(image.data, image.width, image.height, image.stride, true, out);
      return;
    }
    frame_.copy_from(context, image.data, image.stride, image.width, image.height);
    orb_.extract(frame_.data(), image.width, image.height, frame_.pitch(), true, out);
  }

 private:
  CudaOrb orb_;
  cuda::DeviceFrame frame_;
};

}  // namespace

std::unique_ptr<FeatureExtractor> make_cuda_orb_extractor(const OrbOptions& options) {
  if (!cuda_available()) throw std::runtime_error("CUDA ORB extractor unavailable: " + cuda_unavailable_reason());
  return std::make_unique<CudaOrbExtractor>(options);
}

}  // namespace aeromosaic
