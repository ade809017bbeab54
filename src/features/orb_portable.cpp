// The portable ORB extractor: every stage written out in orb_core.h (no
// OpenCV), on the CPU. It is the reference the CUDA extractor is held to,
// and a CPU path of its own.
#include <algorithm>
#include <cstring>
#include <vector>

#include "features/orb.h"
#include "features/orb_core.h"
#include "features/orb_pattern.h"
#include "features/orb_select.h"

namespace aeromosaic {

namespace {

// An owned 8-bit plane.
struct Level {
  std::vector<std::uint8_t> pixels;
  int width = 0, height = 0;
  orb::Plane plane() const { return {pixels.data(), width, height, width}; }
};

class PortableOrbExtractor final : public FeatureExtractor {
 public:
  explicit PortableOrbExtractor(const OrbOptions& o) : options_(o), rows_(orb::make_circle_rows()) {}

  Backend backend() const override { return Backend::Cpu; }

  void extract(const GrayView& image, Features& out) override {
    if (!begin_features(image, out)) return;
    pyramid_ = orb::plan_pyramid(options_, image.width, image.height);
    build_pyramid(image);
    detect();
    std::sort(candidates_.begin(), candidates_.end(), orb::stronger);
    orb::select_candidates(options_, image.width, image.height, candidates_, chosen_);
    describe(out);
  }

 private:
  // Level l resampled from level l - 1, and each level smoothed for the
  // descriptor.
  void build_pyramid(const GrayView& image) {
    levels_.resize(static_cast<std::size_t>(pyramid_.levels));
    smooth_.resize(levels_.size());
    for (int l = 0; l < pyramid_.levels; ++l) {
      Level& lv = levels_[static_cast<std::size_t>(l)];
      lv.width = pyramid_.width[l];
      lv.height = pyramid_.height[l];
      lv.pixels.resize(std::size_t(lv.width) * lv.height);
      if (l == 0) {
        for (int y = 0; y < lv.height; ++y)
          std::memcpy(&lv.pixels[std::size_t(y) * lv.width], image.data + std::size_t(y) * image.stride,
                      std::size_t(lv.width));
      } else {
        const orb::Plane above = levels_[static_cast<std::size_t>(l - 1)].plane();
        columns_.resize(std::size_t(lv.width));
        for (int x = 0; x < lv.width; ++x) columns_[std::size_t(x)] = orb::resample_position(x, above.width, lv.width);
        for (int y = 0; y < lv.height; ++y) {
          const int qy = orb::resample_position(y, above.height, lv.height);
          std::uint8_t* row = &lv.pixels[std::size_t(y) * lv.width];
          for (int x = 0; x < lv.width; ++x) row[x] = orb::resample(above, columns_[std::size_t(x)], qy);
        }
      }
      const orb::Plane p = lv.plane();
      blur_rows_.resize(lv.pixels.size());
      for (int y = 0; y < lv.height; ++y)
        for (int x = 0; x < lv.width; ++x) blur_rows_[std::size_t(y) * lv.width + x] = orb::blur_row_pixel(p, x, y);
      Level& sm = smooth_[static_cast<std::size_t>(l)];
      sm.width = lv.width;
      sm.height = lv.height;
      sm.pixels.resize(lv.pixels.size());
      for (int y = 0; y < lv.height; ++y)
        for (int x = 0; x < lv.width; ++x)
          sm.pixels[std::size_t(y) * lv.width + x] = orb::blur_column_pixel(blur_rows_.data(), lv.width, lv.height, x, y);
    }
  }

  // Per level: FAST at the low threshold, 3x3 non-maximum suppression, the
  // Harris measure, and the level's cap of the strongest candidates.
  void detect() {
    candidates_.clear();
    const int border = pyramid_.border;
    const int low = orb::detection_threshold(options_);
    for (int l = 0; l < pyramid_.levels; ++l) {
      const Level& lv = levels_[static_cast<std::size_t>(l)];
      const orb::Plane p = lv.plane();
      score_.assign(lv.pixels.size(), 0);
      for (int y = border; y < lv.height - border; ++y)
        for (int x = border; x < lv.width - border; ++x)
          score_[std::size_t(y) * lv.width + x] = static_cast<std::uint8_t>(orb::fast_score(p, x, y, low));
      level_.clear();
      for (int y = border; y < lv.height - border; ++y)
        for (int x = border; x < lv.width - border; ++x)
          if (orb::local_maximum(score_.data(), lv.width, x, y))
            level_.push_back(orb::make_candidate(pyramid_, l, x, y, score_[std::size_t(y) * lv.width + x],
                                                 orb::harris_response(p, x, y)));
      const std::size_t cap = static_cast<std::size_t>(pyramid_.cap[l]);
      if (level_.size() > cap) {
        std::partial_sort(level_.begin(), level_.begin() + static_cast<std::ptrdiff_t>(cap), level_.end(), orb::stronger);
        level_.resize(cap);
      }
      candidates_.insert(candidates_.end(), level_.begin(), level_.end());
    }
  }

  void describe(Features& out) {
    out.resize(chosen_.size());
    for (std::size_t i = 0; i < chosen_.size(); ++i) {
      const orb::Candidate& c = chosen_[i];
      const std::size_t l = static_cast<std::size_t>(c.level);
      const float angle = orb::ic_angle(levels_[l].plane(), c.lx, c.ly, rows_);
      orb::rbrief(smooth_[l].plane(), c.lx, c.ly, angle, orb::kBriefPattern,
                  reinterpret_cast<std::uint8_t*>(&out.descriptor_words[i * kDescriptorWords]));
      out.keypoints[i] = orb::to_keypoint(pyramid_, c, angle);
    }
  }

  OrbOptions options_;
  orb::CircleRows rows_;
  orb::Pyramid pyramid_;
  std::vector<Level> levels_, smooth_;
  std::vector<std::uint16_t> blur_rows_;
  std::vector<int> columns_;  // a level's resampling positions, per column
  std::vector<std::uint8_t> score_;
  std::vector<orb::Candidate> level_, candidates_, chosen_;
};

}  // namespace

std::unique_ptr<FeatureExtractor> make_portable_orb_extractor(const OrbOptions& options) {
  validate(options);
  return std::make_unique<PortableOrbExtractor>(options);
}

}  // namespace aeromosaic
