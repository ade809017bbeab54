#include "mosaic/exposure.h"

namespace aeromosaic {

std::array<float, 3> ExposureModel::estimate(std::int64_t id, const OverlapSums& sums) {
  std::array<float, 3> g = last_;
  if (sums.n > 0) {
    // min over g of n (g I - M)^2 / sn^2 + (g0 - g)^2 / sg^2, I and M the
    // overlap's mean frame and mosaic intensities, g0 the prior.
    const double n = double(sums.n), sn2 = options_.sigma_noise * options_.sigma_noise;
    const double sg2 = options_.sigma_gain * options_.sigma_gain;
    for (int c = 0; c < 3; ++c) {
      const double I = double(sums.frame[c]) / n, M = double(sums.mosaic[c]) / n;
      g[c] = float((n * I * M / sn2 + double(last_[c]) / sg2) / (n * I * I / sn2 + 1.0 / sg2));
    }
  }
  gains_[id] = {g, sums};
  last_ = g;
  return g;
}

}  // namespace aeromosaic
