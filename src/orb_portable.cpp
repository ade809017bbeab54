// The portable ORB extractor: every stage written out in orb_core.h (no
// cv::ORB), on the CPU. It is the reference the CUDA extractor is held to,
// and a CPU path of its own.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "orb.h"
#include "orb_core.h"
#include "orb_pattern.h"

namespace aeromosaic {

namespace {

struct Candidate {
  float x, y;        // level-0 pixels
  int lx, ly;        // level pixels
  int level;
  int fast;          // FAST score
  float response;    // Harris
};

class PortableOrbExtractor final : public FeatureExtractor {
 public:
  explicit PortableOrbExtractor(const OrbOptions& o) : options_(o), rows_(orb::make_circle_rows()) {}

  Backend backend() const override { return Backend::Cpu; }

  void extract(const GrayView& image, Features& out) override {
    if (!begin_features(image, out)) return;
    build_pyramid(image);
    detect();
    select();
    describe(out);
  }

 private:
  // Levels at 1 / scale_factor^l, each also smoothed for the descriptor.
  void build_pyramid(const GrayView& image) {
    const cv::Mat base(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.data), image.stride);
    levels_.resize(static_cast<std::size_t>(options_.n_levels));
    smooth_.resize(levels_.size());
    scales_.assign(levels_.size(), 1.0f);
    const int border = options_.edge_threshold;
    used_levels_ = 0;
    for (int l = 0; l < options_.n_levels; ++l) {
      const float s = static_cast<float>(std::pow(double(options_.scale_factor), double(l)));
      const cv::Size size(static_cast<int>(std::lround(image.width / s)), static_cast<int>(std::lround(image.height / s)));
      if (size.width <= 2 * border + 1 || size.height <= 2 * border + 1) break;
      if (l == 0) base.copyTo(levels_[0]);
      else cv::resize(base, levels_[static_cast<std::size_t>(l)], size, 0, 0, cv::INTER_LINEAR);
      cv::GaussianBlur(levels_[static_cast<std::size_t>(l)], smooth_[static_cast<std::size_t>(l)], cv::Size(7, 7), 2, 2,
                       cv::BORDER_REFLECT_101);
      scales_[static_cast<std::size_t>(l)] = s;
      used_levels_ = l + 1;
    }
  }

  static orb::Plane plane(const cv::Mat& m) { return {m.data, m.cols, m.rows, static_cast<int>(m.step[0])}; }

  // Per level: FAST at the low threshold, 3x3 non-maximum suppression, the
  // Harris measure, and the level's share of candidates (three times its
  // share of features, as the grid selection needs spares).
  void detect() {
    candidates_.clear();
    const int border = options_.edge_threshold;
    const int low = std::min(options_.fast_threshold, options_.grid ? options_.min_fast_threshold : options_.fast_threshold);
    // Shares per level fall geometrically with the level's area, as in ORB.
    const double f = 1.0 / options_.scale_factor;
    double share = options_.max_features * (1 - f) / (1 - std::pow(f, std::max(1, used_levels_)));
    for (int l = 0; l < used_levels_; ++l, share *= f) {
      const cv::Mat& img = levels_[static_cast<std::size_t>(l)];
      const orb::Plane p = plane(img);
      score_.assign(img.total(), 0);
      for (int y = border; y < img.rows - border; ++y)
        for (int x = border; x < img.cols - border; ++x) score_[std::size_t(y) * img.cols + x] = orb::fast_score(p, x, y, low);
      level_.clear();
      for (int y = border; y < img.rows - border; ++y) {
        for (int x = border; x < img.cols - border; ++x) {
          const int s = score_[std::size_t(y) * img.cols + x];
          if (s == 0) continue;
          // A local maximum; of equal neighbours the first in raster order.
          bool keep = true;
          for (int dy = -1; dy <= 1 && keep; ++dy)
            for (int dx = -1; dx <= 1 && keep; ++dx) {
              if (!dx && !dy) continue;
              const int n = score_[std::size_t(y + dy) * img.cols + (x + dx)];
              keep = (dy < 0 || (dy == 0 && dx < 0)) ? s > n : s >= n;
            }
          if (!keep) continue;
          // The level pixel's centre in level-0 pixels (as resize maps them).
          const float sx = float(levels_[0].cols) / img.cols, sy = float(levels_[0].rows) / img.rows;
          level_.push_back({(x + 0.5f) * sx - 0.5f, (y + 0.5f) * sy - 0.5f, x, y, l, s, orb::harris_response(p, x, y)});
        }
      }
      const std::size_t cap = static_cast<std::size_t>(std::max(1.0, std::round(share * (options_.grid ? 3 : 1))));
      if (level_.size() > cap) {
        std::partial_sort(level_.begin(), level_.begin() + static_cast<std::ptrdiff_t>(cap), level_.end(), stronger);
        level_.resize(cap);
      }
      candidates_.insert(candidates_.end(), level_.begin(), level_.end());
    }
  }

  static bool stronger(const Candidate& a, const Candidate& b) {
    if (a.response != b.response) return a.response > b.response;
    if (a.level != b.level) return a.level < b.level;
    if (a.ly != b.ly) return a.ly < b.ly;
    return a.lx < b.lx;
  }

  // The grid policy of the CPU path: weak corners (FAST score between the low
  // and the normal threshold) only in cells short of a quarter of their
  // quota; then up to the quota per cell by strength, the rest by strength.
  void select() {
    std::sort(candidates_.begin(), candidates_.end(), stronger);
    const std::size_t limit = static_cast<std::size_t>(options_.max_features);
    chosen_.clear();
    if (!options_.grid) {
      for (const Candidate& c : candidates_)
        if (c.fast > options_.fast_threshold && chosen_.size() < limit) chosen_.push_back(c);
      return;
    }
    const int cols = options_.grid_cols, rows = options_.grid_rows, cells = cols * rows;
    const int quota = std::max(1, options_.max_features / cells);
    const float cw = static_cast<float>(levels_[0].cols) / cols, ch = static_cast<float>(levels_[0].rows) / rows;
    auto cell_of = [&](const Candidate& c) {
      const int cx = std::min(cols - 1, std::max(0, static_cast<int>(c.x / cw)));
      const int cy = std::min(rows - 1, std::max(0, static_cast<int>(c.y / ch)));
      return cy * cols + cx;
    };
    counts_.assign(static_cast<std::size_t>(cells), 0);
    for (const Candidate& c : candidates_)
      if (c.fast > options_.fast_threshold) ++counts_[static_cast<std::size_t>(cell_of(c))];
    admitted_.clear();
    for (const Candidate& c : candidates_)
      if (c.fast > options_.fast_threshold || counts_[static_cast<std::size_t>(cell_of(c))] * 4 < quota)
        admitted_.push_back(c);
    counts_.assign(static_cast<std::size_t>(cells), 0);
    taken_.assign(admitted_.size(), 0);
    for (std::size_t i = 0; i < admitted_.size() && chosen_.size() < limit; ++i) {
      int& n = counts_[static_cast<std::size_t>(cell_of(admitted_[i]))];
      if (n < quota) {
        ++n;
        taken_[i] = 1;
        chosen_.push_back(admitted_[i]);
      }
    }
    for (std::size_t i = 0; i < admitted_.size() && chosen_.size() < limit; ++i)
      if (!taken_[i]) chosen_.push_back(admitted_[i]);
    std::sort(chosen_.begin(), chosen_.end(), stronger);
  }

  void describe(Features& out) {
    out.resize(chosen_.size());
    for (std::size_t i = 0; i < chosen_.size(); ++i) {
      const Candidate& c = chosen_[i];
      const std::size_t l = static_cast<std::size_t>(c.level);
      const float angle = orb::ic_angle(plane(levels_[l]), c.lx, c.ly, rows_);
      orb::rbrief(plane(smooth_[l]), c.lx, c.ly, angle, orb::kBriefPattern,
                  reinterpret_cast<std::uint8_t*>(&out.descriptor_words[i * kDescriptorWords]));
      out.keypoints[i] = Keypoint{c.x, c.y, 31.0f * scales_[l], angle, c.response, c.level};
    }
  }

  OrbOptions options_;
  orb::CircleRows rows_;
  std::vector<cv::Mat> levels_, smooth_;
  std::vector<float> scales_;
  int used_levels_ = 0;
  std::vector<int> score_;
  std::vector<Candidate> level_, candidates_, admitted_, chosen_;
  std::vector<int> counts_;
  std::vector<char> taken_;
};

}  // namespace

std::unique_ptr<FeatureExtractor> make_portable_orb_extractor(const OrbOptions& options) {
  validate(options);
  return std::make_unique<PortableOrbExtractor>(options);
}

}  // namespace aeromosaic
