// Exposure compensation as frames arrive: each frame's gain per channel,
// estimated from where it overlaps the mosaic already drawn (whose pixels
// carry the gains of the frames before it), so strips flown towards and
// away from the sun, or an auto-exposure's steps, meet without a step.
//
// The method is OpenCV's gain compensator (cv::detail::GainCompensator:
// the gains minimising the overlaps' mean-intensity differences over a
// noise sigma, plus a prior over a gain sigma) solved for one frame at a
// time against the mosaic, live, instead of for all frames at once at the
// end. OpenCV weighs its prior by each overlap's pixel count, which for a
// single unknown would pull every gain halfway to its prior; here the prior
// counts once, so it decides only where the overlap is small.
#pragma once

#include <array>
#include <cstdint>
#include <map>

#include "mosaic/tile_device.h"

namespace aeromosaic {

struct ExposureOptions {
  double sigma_noise = 10.0;  // grey levels (OpenCV's default)
  double sigma_gain = 0.1;    // of the prior (OpenCV's default)
};

class ExposureModel {
 public:
  explicit ExposureModel(const ExposureOptions& options = {}) : options_(options) {}

  // The gain of frame `id` from its overlap with the mosaic, kept (a later
  // call for the same frame, with the sums of its new place, re-estimates
  // it). The prior is the gain of the frame estimated last (1 for the first
  // frame): exposure changes from frame to frame, a frame with no overlap
  // keeps its predecessor's.
  std::array<float, 3> estimate(std::int64_t id, const OverlapSums& sums);
  // Each frame's gain, by id, and the overlap it was estimated from.
  struct FrameGain {
    std::array<float, 3> gain{};
    OverlapSums sums;
  };
  const std::map<std::int64_t, FrameGain>& gains() const { return gains_; }

 private:
  ExposureOptions options_;
  std::map<std::int64_t, FrameGain> gains_;
  std::array<float, 3> last_{1.f, 1.f, 1.f};
};

}  // namespace aeromosaic
