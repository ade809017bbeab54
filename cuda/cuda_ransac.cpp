// RANSAC's hypothesis scoring on the device, behind the engine's
// HypothesisScorer (estimate.h). Only in builds with CUDA.
#include <stdexcept>

#include "aeromosaic_cuda.h"
#include "core/backend.h"
#include "geometry/estimate.h"

namespace aeromosaic {

namespace {

class CudaScorer final : public HypothesisScorer {
 public:
  void set_points(const Eigen::Vector2d* src, const Eigen::Vector2d* dst, int n) override {
    // Eigen::Vector2d arrays are x, y pairs one after another.
    device_.set_points(src ? src->data() : nullptr, dst ? dst->data() : nullptr, n);
  }
  void score(const Eigen::Matrix3d* hypotheses, int k, bool affine, double t2, double* scores,
             int* inliers) override {
    rows_.resize(static_cast<std::size_t>(k) * 9);
    for (int h = 0; h < k; ++h)
      for (int i = 0; i < 9; ++i) rows_[static_cast<std::size_t>(h) * 9 + i] = hypotheses[h](i / 3, i % 3);
    device_.score(rows_.data(), k, affine, t2, scores, inliers);
  }

 private:
  cuda::DeviceScorer device_;
  std::vector<double> rows_;
};

}  // namespace

std::unique_ptr<HypothesisScorer> make_cuda_hypothesis_scorer() {
  if (!cuda_available()) throw std::runtime_error("CUDA RANSAC scoring unavailable: " + cuda_unavailable_reason());
  return std::make_unique<CudaScorer>();
}

}  // namespace aeromosaic
