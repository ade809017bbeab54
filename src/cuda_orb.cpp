#include "cuda_orb.h"

#include <chrono>
#include <stdexcept>

namespace aeromosaic {

CudaOrb::CudaOrb(const OrbOptions& options) : options_(options) { validate(options); }

void CudaOrb::extract(const std::uint8_t* data, int width, int height, std::size_t stride, bool on_device,
                      Features& out) {
  const GrayView view{data, width, height, stride};
  if (!begin_features(view, out)) return;
  const orb::Pyramid pyramid = orb::plan_pyramid(options_, width, height);
  device_.detect(data, stride, on_device, pyramid, orb::detection_threshold(options_), sorted_);
  const auto t0 = std::chrono::steady_clock::now();
  orb::select_candidates(options_, width, height, sorted_, chosen_);
  device_.add_select_ms(std::chrono::duration<float, std::milli>(std::chrono::steady_clock::now() - t0).count());
  out.resize(chosen_.size());
  device_.describe(chosen_, angles_, out.descriptor_words.data());
  std::shared_ptr<const std::uint64_t> block = device_.device_descriptors();
  out.device.words = block.get();
  out.device.owner = std::move(block);
  for (std::size_t i = 0; i < chosen_.size(); ++i) out.keypoints[i] = orb::to_keypoint(pyramid, chosen_[i], angles_[i]);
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
