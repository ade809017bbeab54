#include "orb.h"

#include <algorithm>
#include <cstring>
#include <numeric>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

namespace aeromosaic {

namespace {

void check_range(const char* name, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    throw std::invalid_argument(std::string("ORB option ") + name + " = " +
                                std::to_string(value) + " is outside [" + std::to_string(lo) +
                                ", " + std::to_string(hi) + "]");
  }
}

// ORB on cv::ORB. The detector runs once over the frame; with the grid on,
// short cells are searched again at a lower FAST threshold and the selection
// is made per cell before descriptors are computed once for the survivors.
class CpuOrbExtractor final : public FeatureExtractor {
 public:
  explicit CpuOrbExtractor(const OrbOptions& o) : options_(o) {
    const int oversample = options_.grid ? 3 : 1;
    detector_ = cv::ORB::create(options_.max_features * oversample, options_.scale_factor,
                                options_.n_levels, options_.edge_threshold, 0, 2,
                                cv::ORB::HARRIS_SCORE, options_.edge_threshold,
                                options_.fast_threshold);
    if (options_.grid) {
      const int cells = options_.grid_cols * options_.grid_rows;
      const int per_cell = std::max(4, options_.max_features / cells);
      retry_ = cv::ORB::create(per_cell * 2, options_.scale_factor, options_.n_levels,
                               options_.edge_threshold, 0, 2, cv::ORB::HARRIS_SCORE,
                               options_.edge_threshold, options_.min_fast_threshold);
    }
  }

  Backend backend() const override { return Backend::Cpu; }

  void extract(const GrayView& image, Features& out) override {
    if (!begin_features(image, out)) return;
    const cv::Mat gray(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.data),
                       image.stride);
    keypoints_.clear();
    if (options_.grid) {
      detector_->detect(gray, keypoints_);
      distribute(gray);
      detector_->compute(gray, keypoints_, descriptors_);
    } else {
      detector_->detectAndCompute(gray, cv::noArray(), keypoints_, descriptors_);
    }
    const std::size_t n = keypoints_.size();
    out.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const cv::KeyPoint& k = keypoints_[i];
      out.keypoints[i] = Keypoint{k.pt.x, k.pt.y, k.size, k.angle, k.response, k.octave};
    }
    if (n > 0) {
      CV_Assert(descriptors_.type() == CV_8UC1 && descriptors_.cols == kDescriptorBytes &&
                static_cast<std::size_t>(descriptors_.rows) == n);
      for (std::size_t i = 0; i < n; ++i) {
        std::memcpy(&out.descriptor_words[i * kDescriptorWords], descriptors_.ptr(static_cast<int>(i)),
                    kDescriptorBytes);
      }
    }
  }

 private:
  // Keeps at most max_features keypoints spread over the grid.
  void distribute(const cv::Mat& gray) {
    const int cols = options_.grid_cols, rows = options_.grid_rows;
    const int cells = cols * rows;
    const int quota = std::max(1, options_.max_features / cells);
    const float cw = static_cast<float>(gray.cols) / cols;
    const float ch = static_cast<float>(gray.rows) / rows;
    auto cell_of = [&](const cv::KeyPoint& k) {
      const int cx = std::min(cols - 1, std::max(0, static_cast<int>(k.pt.x / cw)));
      const int cy = std::min(rows - 1, std::max(0, static_cast<int>(k.pt.y / ch)));
      return cy * cols + cx;
    };
    counts_.assign(cells, 0);
    for (const cv::KeyPoint& k : keypoints_) ++counts_[cell_of(k)];

    // Cells short of a quarter of their quota are searched again with the
    // lower FAST threshold (aerial frames have water, fields and roofs).
    if (retry_ && options_.min_fast_threshold < options_.fast_threshold) {
      const int margin = options_.edge_threshold;
      for (int c = 0; c < cells; ++c) {
        if (counts_[c] * 4 >= quota) continue;
        const int x0 = static_cast<int>((c % cols) * cw), y0 = static_cast<int>((c / cols) * ch);
        const int x1 = static_cast<int>(((c % cols) + 1) * cw), y1 = static_cast<int>(((c / cols) + 1) * ch);
        const cv::Rect cell(x0, y0, x1 - x0, y1 - y0);
        const cv::Rect roi = (cell + cv::Size(2 * margin, 2 * margin) - cv::Point(margin, margin)) &
                             cv::Rect(0, 0, gray.cols, gray.rows);
        if (roi.width <= 2 * margin || roi.height <= 2 * margin) continue;
        extra_.clear();
        retry_->detect(gray(roi), extra_);
        for (cv::KeyPoint k : extra_) {
          k.pt.x += static_cast<float>(roi.x);
          k.pt.y += static_cast<float>(roi.y);
          if (!cell.contains(cv::Point(static_cast<int>(k.pt.x), static_cast<int>(k.pt.y)))) continue;
          keypoints_.push_back(k);
        }
      }
    }

    // Strongest first, ties broken by position so the order is deterministic.
    std::sort(keypoints_.begin(), keypoints_.end(), [](const cv::KeyPoint& a, const cv::KeyPoint& b) {
      if (a.response != b.response) return a.response > b.response;
      if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
      return a.pt.x < b.pt.x;
    });
    // Drop duplicates (the retry can find what the first pass found).
    keypoints_.erase(std::unique(keypoints_.begin(), keypoints_.end(),
                                 [](const cv::KeyPoint& a, const cv::KeyPoint& b) {
                                   return a.pt == b.pt && a.octave == b.octave;
                                 }),
                     keypoints_.end());

    // First pass: up to the quota in every cell; second: the rest by strength.
    counts_.assign(cells, 0);
    taken_.assign(keypoints_.size(), 0);
    std::size_t kept = 0;
    const std::size_t limit = static_cast<std::size_t>(options_.max_features);
    for (std::size_t i = 0; i < keypoints_.size() && kept < limit; ++i) {
      int& n = counts_[cell_of(keypoints_[i])];
      if (n < quota) {
        ++n;
        taken_[i] = 1;
        ++kept;
      }
    }
    for (std::size_t i = 0; i < keypoints_.size() && kept < limit; ++i) {
      if (!taken_[i]) {
        taken_[i] = 1;
        ++kept;
      }
    }
    std::size_t w = 0;
    for (std::size_t i = 0; i < keypoints_.size(); ++i)
      if (taken_[i]) keypoints_[w++] = keypoints_[i];
    keypoints_.resize(w);
  }

  OrbOptions options_;
  cv::Ptr<cv::ORB> detector_;
  cv::Ptr<cv::ORB> retry_;
  std::vector<cv::KeyPoint> keypoints_;
  std::vector<cv::KeyPoint> extra_;
  std::vector<int> counts_;
  std::vector<char> taken_;
  cv::Mat descriptors_;
};

}  // namespace

void validate(const OrbOptions& o) {
  check_range("max-features", o.max_features, 16, 100000);
  check_range("scale-factor", o.scale_factor, 1.0001, 2.0);
  check_range("n-levels", o.n_levels, 1, 16);
  check_range("fast-threshold", o.fast_threshold, 1, 255);
  check_range("edge-threshold", o.edge_threshold, 1, 255);
  check_range("grid-cols", o.grid_cols, 1, 64);
  check_range("grid-rows", o.grid_rows, 1, 64);
  check_range("min-fast-threshold", o.min_fast_threshold, 1, 255);
}

void FeatureExtractor::extract_device(const GrayView&, const void*, Features&) {
  throw std::logic_error(std::string("a frame in CUDA memory needs the CUDA extractor, not the ") + to_string(backend()) +
                         " one");
}

std::unique_ptr<FeatureExtractor> make_feature_extractor(const OrbOptions& options, Backend backend) {
  validate(options);
  if (resolve(backend) == Backend::Cuda) return make_cuda_orb_extractor(options);
  return std::make_unique<CpuOrbExtractor>(options);
}

}  // namespace aeromosaic
