#include "orb.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <functional>
#include <numeric>
#include <stdexcept>
#include <string>
#include <thread>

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

// Runs task(i) for every i in [0, n) on up to `threads` threads, the
// caller's among them; rethrows the first task's exception once all are done.
void run_parallel(int n, int threads, const std::function<void(int)>& task) {
  const int t = std::max(1, std::min(n, threads));
  std::vector<std::exception_ptr> failed(static_cast<std::size_t>(t));
  auto worker = [&](int w) {
    try {
      for (int i = w; i < n; i += t) task(i);
    } catch (...) {
      failed[static_cast<std::size_t>(w)] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < t; ++w) pool.emplace_back(worker, w);
  worker(0);
  for (std::thread& th : pool) th.join();
  for (const std::exception_ptr& e : failed)
    if (e) std::rethrow_exception(e);
}

// Strongest first, ties broken by position so the order is deterministic.
bool stronger(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
  return a.pt.x < b.pt.x;
}

// ORB on cv::ORB. The detector runs once over the frame; with the grid on,
// short cells are searched again at a lower FAST threshold and the selection
// is made per cell before descriptors are computed once for the survivors.
// With several threads the frame is cut into horizontal bands that are
// detected, and later described, in parallel (see OrbOptions::threads).
class CpuOrbExtractor final : public FeatureExtractor {
 public:
  explicit CpuOrbExtractor(const OrbOptions& o)
      : options_(o),
        threads_(o.threads > 0 ? o.threads
                               : static_cast<int>(std::max(1u, std::min(64u, std::thread::hardware_concurrency())))) {
    const int oversample = options_.grid ? 3 : 1;
    detector_ = make_detector(options_.max_features * oversample, options_.fast_threshold);
    if (options_.grid) {
      const int cells = options_.grid_cols * options_.grid_rows;
      const int per_cell = std::max(4, options_.max_features / cells);
      // One retry detector per thread: the cells are searched in parallel.
      for (int t = 0; t < threads_; ++t) retries_.push_back(make_detector(per_cell * 2, options_.min_fast_threshold));
    }
  }

  Backend backend() const override { return Backend::Cpu; }

  void extract(const GrayView& image, Features& out) override {
    if (!begin_features(image, out)) return;
    const cv::Mat gray(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.data),
                       image.stride);
    keypoints_.clear();
    plan_bands(gray.rows);
    if (bands_.size() > 1) {
      detect_in_bands(gray);
      if (options_.grid) {
        distribute(gray);
      } else {
        std::sort(keypoints_.begin(), keypoints_.end(), stronger);
        if (keypoints_.size() > static_cast<std::size_t>(options_.max_features))
          keypoints_.resize(static_cast<std::size_t>(options_.max_features));
      }
      describe_in_bands(gray);
    } else if (options_.grid) {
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
  // One horizontal band: the rows it owns, [y0, y1), and the rows its
  // detector sees, [r0, r1), wide enough that a corner on the coarsest level
  // near the band's edge is found and described as over the whole frame.
  struct Band {
    int y0, y1, r0, r1;
    cv::Ptr<cv::ORB> detector;
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
  };

  cv::Ptr<cv::ORB> make_detector(int features, int fast_threshold) const {
    return cv::ORB::create(features, options_.scale_factor, options_.n_levels, options_.edge_threshold, 0, 2,
                           cv::ORB::HARRIS_SCORE, options_.edge_threshold, fast_threshold);
  }

  // As many bands as threads, fewer where a band would be shorter than
  // twice its margin (the margins would then cost more than the threads
  // save): one on small frames.
  void plan_bands(int height) {
    const double coarsest = std::pow(static_cast<double>(options_.scale_factor), options_.n_levels - 1);
    const double margin_d = std::ceil(options_.edge_threshold * coarsest) + 2;
    const int margin = margin_d > height ? height : static_cast<int>(margin_d);
    const int n = std::max(1, std::min(threads_, height / (2 * margin)));
    if (n == 1) {
      bands_.resize(1);
      return;
    }
    const std::size_t old = bands_.size();
    bands_.resize(static_cast<std::size_t>(n));
    for (int b = 0; b < n; ++b) {
      Band& band = bands_[static_cast<std::size_t>(b)];
      band.y0 = static_cast<int>(static_cast<long long>(height) * b / n);
      band.y1 = static_cast<int>(static_cast<long long>(height) * (b + 1) / n);
      band.r0 = std::max(0, band.y0 - margin);
      band.r1 = std::min(height, band.y1 + margin);
      // Its share of the spares the whole-frame detector keeps.
      const int share = std::max(1, static_cast<int>(static_cast<long long>(options_.max_features) * 3 *
                                                     (band.y1 - band.y0) / height));
      if (static_cast<std::size_t>(b) >= old || !band.detector) band.detector = make_detector(share, options_.fast_threshold);
      band.detector->setMaxFeatures(share);
    }
  }

  int band_of(float y) const {
    int b = static_cast<int>(bands_.size()) - 1;
    while (b > 0 && y < static_cast<float>(bands_[static_cast<std::size_t>(b)].y0)) --b;
    return b;
  }

  // Every band's corners whose centre it owns, in band order.
  void detect_in_bands(const cv::Mat& gray) {
    run_parallel(static_cast<int>(bands_.size()), threads_, [&](int b) {
      Band& band = bands_[static_cast<std::size_t>(b)];
      band.detector->detect(gray.rowRange(band.r0, band.r1), band.keypoints);
      std::size_t w = 0;
      for (cv::KeyPoint k : band.keypoints) {
        k.pt.y += static_cast<float>(band.r0);
        if (k.pt.y >= static_cast<float>(band.y0) && k.pt.y < static_cast<float>(band.y1)) band.keypoints[w++] = k;
      }
      band.keypoints.resize(w);
    });
    for (const Band& band : bands_) keypoints_.insert(keypoints_.end(), band.keypoints.begin(), band.keypoints.end());
  }

  // Each kept keypoint described in the band that owns it; the result in
  // strength order.
  void describe_in_bands(const cv::Mat& gray) {
    for (Band& band : bands_) band.keypoints.clear();
    for (const cv::KeyPoint& k : keypoints_) bands_[static_cast<std::size_t>(band_of(k.pt.y))].keypoints.push_back(k);
    run_parallel(static_cast<int>(bands_.size()), threads_, [&](int b) {
      Band& band = bands_[static_cast<std::size_t>(b)];
      for (cv::KeyPoint& k : band.keypoints) k.pt.y -= static_cast<float>(band.r0);
      band.detector->compute(gray.rowRange(band.r0, band.r1), band.keypoints, band.descriptors);
      for (cv::KeyPoint& k : band.keypoints) k.pt.y += static_cast<float>(band.r0);
    });
    rows_.clear();
    for (const Band& band : bands_)
      for (std::size_t i = 0; i < band.keypoints.size(); ++i)
        rows_.push_back({&band.keypoints[i], band.descriptors.ptr(static_cast<int>(i))});
    std::sort(rows_.begin(), rows_.end(), [](const Row& a, const Row& b) { return stronger(*a.k, *b.k); });
    keypoints_.resize(rows_.size());
    descriptors_.create(static_cast<int>(rows_.size()), kDescriptorBytes, CV_8UC1);
    for (std::size_t i = 0; i < rows_.size(); ++i) {
      keypoints_[i] = *rows_[i].k;
      std::memcpy(descriptors_.ptr(static_cast<int>(i)), rows_[i].d, kDescriptorBytes);
    }
  }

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
    // lower FAST threshold (aerial frames have water, fields and roofs), on
    // the threads; what they find is added in cell order.
    if (!retries_.empty() && options_.min_fast_threshold < options_.fast_threshold) {
      const int margin = options_.edge_threshold;
      short_.clear();
      for (int c = 0; c < cells; ++c)
        if (counts_[c] * 4 < quota) short_.push_back(c);
      extra_.resize(short_.size());
      run_parallel(static_cast<int>(short_.size()), threads_, [&](int i) {
        const int c = short_[static_cast<std::size_t>(i)];
        std::vector<cv::KeyPoint>& found = extra_[static_cast<std::size_t>(i)];
        found.clear();
        const int x0 = static_cast<int>((c % cols) * cw), y0 = static_cast<int>((c / cols) * ch);
        const int x1 = static_cast<int>(((c % cols) + 1) * cw), y1 = static_cast<int>(((c / cols) + 1) * ch);
        const cv::Rect cell(x0, y0, x1 - x0, y1 - y0);
        const cv::Rect roi = (cell + cv::Size(2 * margin, 2 * margin) - cv::Point(margin, margin)) &
                             cv::Rect(0, 0, gray.cols, gray.rows);
        if (roi.width <= 2 * margin || roi.height <= 2 * margin) return;
        retries_[static_cast<std::size_t>(i % threads_)]->detect(gray(roi), found);
        std::size_t w = 0;
        for (cv::KeyPoint k : found) {
          k.pt.x += static_cast<float>(roi.x);
          k.pt.y += static_cast<float>(roi.y);
          if (cell.contains(cv::Point(static_cast<int>(k.pt.x), static_cast<int>(k.pt.y)))) found[w++] = k;
        }
        found.resize(w);
      });
      for (const std::vector<cv::KeyPoint>& found : extra_) keypoints_.insert(keypoints_.end(), found.begin(), found.end());
    }

    std::sort(keypoints_.begin(), keypoints_.end(), stronger);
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

  struct Row {
    const cv::KeyPoint* k;
    const std::uint8_t* d;
  };

  OrbOptions options_;
  int threads_;
  cv::Ptr<cv::ORB> detector_;
  std::vector<cv::Ptr<cv::ORB>> retries_;
  std::vector<Band> bands_;
  std::vector<cv::KeyPoint> keypoints_;
  std::vector<int> short_;
  std::vector<std::vector<cv::KeyPoint>> extra_;
  std::vector<Row> rows_;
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
  check_range("n-threads", o.threads, 0, 64);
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
