#include "features/orb.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "features/orb_core.h"
#include "core/parallel.h"

namespace aeromosaic {

namespace {

void check_range(const char* name, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    throw std::invalid_argument(std::string("ORB option ") + name + " = " +
                                std::to_string(value) + " is outside [" + std::to_string(lo) +
                                ", " + std::to_string(hi) + "]");
  }
}

// Strongest first, ties broken by position so the order is deterministic.
bool stronger(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
  return a.pt.x < b.pt.x;
}

// ORB as cv::ORB makes it. The pyramid is built once, as cv::ORB builds it,
// and each level is cut into up to `threads` horizontal bands (one with one
// thread); each band finds its corners with cv::ORB's steps and is
// described by a one-level cv::ORB over its rows. With the grid on, short
// cells are searched again at a lower FAST threshold and the selection is
// made per cell; only the survivors are oriented and described.
class CpuOrbExtractor final : public FeatureExtractor {
 public:
  explicit CpuOrbExtractor(const OrbOptions& o)
      : options_(o),
        threads_(resolve_threads(o.threads)) {
    for (int l = 0; l < options_.n_levels; ++l) scales_.push_back(scale_of(l));
    level_quota_ = level_quotas(options_.max_features * (options_.grid ? kGridSpares : 1));
    patch_rows_.resize(static_cast<std::size_t>(options_.edge_threshold / 2) + 2);
    orb::circle_half_widths(options_.edge_threshold / 2, patch_rows_.data());
    if (options_.grid) {
      const int cells = options_.grid_cols * options_.grid_rows;
      const int per_cell = std::max(4, options_.max_features / cells);
      retry_quota_ = level_quotas(per_cell * 2)[0];
      retry_scratch_.resize(static_cast<std::size_t>(threads_));  // the cells are searched in parallel
    }
  }

  Backend backend() const override { return Backend::Cpu; }

  void extract(const GrayView& image, Features& out) override {
    if (!begin_features(image, out)) return;
    const cv::Mat gray(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.data),
                       image.stride);
    keypoints_.clear();
    plan_bands(gray);
    detect_in_bands(gray);
    if (options_.grid) {
      distribute(gray);
    } else if (keypoints_.size() > static_cast<std::size_t>(options_.max_features)) {
      // Each band keeps its share of its level's quota, as cv::ORB keeps a
      // level's; a share rounded up on a tiny level may leave a few too many.
      // The strongest are kept; describe_in_bands puts them in order.
      const auto keep = keypoints_.begin() + options_.max_features;
      std::nth_element(keypoints_.begin(), keep, keypoints_.end(), stronger);
      keypoints_.erase(keep, keypoints_.end());
    }
    describe_in_bands();
    pyramid_[0].release();  // the caller's pixels, not kept past the call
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
  // One band of one pyramid level: the level rows it owns, [y0, y1), and the
  // rows it reads, [r0, r1), edge_threshold more each way, so the
  // band finds and describes its corners as a detector over the whole level.
  struct Band {
    int level, y0, y1, r0, r1;
    int share;                  // the band's share of the level's quota
    cv::Ptr<cv::ORB> describer;  // one level: describes the band's corners
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
  };

  // A band's describer: one level, patch edge_threshold.
  cv::Ptr<cv::ORB> make_describer() const {
    return cv::ORB::create(options_.max_features, options_.scale_factor, 1, options_.edge_threshold, 0, 2,
                           cv::ORB::HARRIS_SCORE, options_.edge_threshold, options_.fast_threshold);
  }

  // The pyramid as cv::ORB builds it (OpenCV 4.6, modules/features2d/src/orb.cpp):
  // level l scaled by (float)pow(scale_factor, l), sized cvRound(size / scale),
  // each resampled from the level before with INTER_LINEAR_EXACT; and each
  // level's share of `features`, a geometric series with ratio
  // 1 / scale_factor, the last level taking what is left.
  float scale_of(int level) const {
    return static_cast<float>(std::pow(static_cast<double>(options_.scale_factor), static_cast<double>(level)));
  }
  cv::Size level_size(const cv::Mat& gray, int level) const {
    if (level == 0) return gray.size();
    const float s = scales_[static_cast<std::size_t>(level)];
    return cv::Size(cvRound(static_cast<float>(gray.cols) / s), cvRound(static_cast<float>(gray.rows) / s));
  }
  // Levels 1 and on (level 0 is the frame, pyramid_[0]).
  void resample_levels(const cv::Mat& gray) {
    for (int l = 1; l < options_.n_levels; ++l)
      cv::resize(pyramid_[static_cast<std::size_t>(l - 1)], pyramid_[static_cast<std::size_t>(l)], level_size(gray, l), 0,
                 0, cv::INTER_LINEAR_EXACT);
  }
  std::vector<int> level_quotas(int features) const {
    const int n = options_.n_levels;
    std::vector<int> q(static_cast<std::size_t>(n));
    const float factor = static_cast<float>(1.0 / static_cast<double>(options_.scale_factor));
    float per_scale = features * (1 - factor) / (1 - static_cast<float>(std::pow(double(factor), double(n))));
    int sum = 0;
    for (int l = 0; l < n - 1; ++l) {
      q[static_cast<std::size_t>(l)] = cvRound(per_scale);
      sum += q[static_cast<std::size_t>(l)];
      per_scale *= factor;
    }
    q[static_cast<std::size_t>(n - 1)] = std::max(features - sum, 0);
    return q;
  }

  // Every level cut into up to threads_ bands of at least twice the margin.
  void plan_bands(const cv::Mat& gray) {
    const int margin = options_.edge_threshold;
    std::size_t n = 0;
    first_band_.resize(static_cast<std::size_t>(options_.n_levels) + 1);
    for (int l = 0; l < options_.n_levels; ++l) {
      first_band_[static_cast<std::size_t>(l)] = n;
      const int rows = level_size(gray, l).height;
      const int count = std::max(1, std::min(threads_, rows / (2 * margin)));
      for (int b = 0; b < count; ++b, ++n) {
        if (bands_.size() <= n) bands_.push_back(Band{});
        Band& band = bands_[n];
        band.level = l;
        band.y0 = static_cast<int>(static_cast<long long>(rows) * b / count);
        band.y1 = static_cast<int>(static_cast<long long>(rows) * (b + 1) / count);
        band.r0 = std::max(0, band.y0 - margin);
        band.r1 = std::min(rows, band.y1 + margin);
        band.share = std::max(1, static_cast<int>(static_cast<long long>(level_quota_[static_cast<std::size_t>(l)]) *
                                                  (band.y1 - band.y0) / std::max(1, rows)));
        if (!band.describer) band.describer = make_describer();
      }
    }
    bands_.resize(n);
    first_band_.back() = n;
  }

  cv::Mat band_rows(const Band& band) const {
    return pyramid_[static_cast<std::size_t>(band.level)].rowRange(band.r0, band.r1);
  }

  // Every band's corners in its rows, placed in the frame as cv::ORB places
  // a level's corners (level pixel times the level's scale); by level, then
  // band. Level 0 is the frame itself: its bands are searched while the
  // other levels are resampled (a fifth of the time on one thread).
  void detect_in_bands(const cv::Mat& gray) {
    pyramid_.resize(static_cast<std::size_t>(options_.n_levels));
    pyramid_[0] = gray;
    const int frame_bands = static_cast<int>(first_band_[1]);
    run_parallel(1 + frame_bands, threads_, [&](int i, int) {
      if (i == 0)
        resample_levels(gray);
      else
        detect_band(bands_[static_cast<std::size_t>(i - 1)]);
    });
    run_parallel(static_cast<int>(bands_.size()) - frame_bands, threads_,
                 [&](int i, int) { detect_band(bands_[static_cast<std::size_t>(frame_bands + i)]); });
    for (const Band& band : bands_) keypoints_.insert(keypoints_.end(), band.keypoints.begin(), band.keypoints.end());
  }
  // Of FAST's corners, those cv::ORB (OpenCV 4.6, computeKeyPoints) keeps
  // of a level's: the 2 n strongest by FAST score, then of those, by their
  // Harris response on `plane`, the n strongest (KeyPointsFilter::retainBest
  // both times, which also keeps every corner tied with the last).
  static void keep_by_harris(std::vector<cv::KeyPoint>& corners, const orb::Plane& plane, int n) {
    cv::KeyPointsFilter::retainBest(corners, 2 * n);
    for (cv::KeyPoint& k : corners)
      k.response = orb::harris_response(plane, static_cast<int>(k.pt.x), static_cast<int>(k.pt.y));
    cv::KeyPointsFilter::retainBest(corners, n);
  }
  static orb::Plane plane_of(const cv::Mat& m) { return orb::Plane{m.data, m.cols, m.rows, static_cast<int>(m.step)}; }

  // A band's corners as cv::ORB finds a level's: FAST with suppression,
  // none within edge_threshold of the rows' edges, the band's share kept by
  // Harris. Not yet oriented: only the selection's survivors are
  // (describe_in_bands).
  void detect_band(Band& band) const {
    const cv::Mat rows = band_rows(band);
    cv::FAST(rows, band.keypoints, options_.fast_threshold, true);
    cv::KeyPointsFilter::runByImageBorder(band.keypoints, rows.size(), options_.edge_threshold);
    keep_by_harris(band.keypoints, plane_of(rows), band.share);
    const float s = scales_[static_cast<std::size_t>(band.level)];
    std::size_t w = 0;
    for (cv::KeyPoint k : band.keypoints) {
      const float y = k.pt.y + static_cast<float>(band.r0);
      if (y < static_cast<float>(band.y0) || y >= static_cast<float>(band.y1)) continue;
      k.pt = cv::Point2f(k.pt.x, y) * s;
      k.octave = band.level;
      k.size = static_cast<float>(options_.edge_threshold) * s;
      band.keypoints[w++] = k;
    }
    band.keypoints.resize(w);
  }

  // The band of `level` that owns level row y.
  std::size_t band_of(int level, float y) const {
    std::size_t i = first_band_[static_cast<std::size_t>(level)];
    while (i + 1 < first_band_[static_cast<std::size_t>(level) + 1] && static_cast<float>(bands_[i + 1].y0) <= y) ++i;
    return i;
  }

  // Each kept keypoint oriented and described by the band of its level that
  // owns its row (on the band's rows: the orientation as cv::ORB's
  // ICAngles, on the unsmoothed level; the descriptor smoothed as cv::ORB
  // smooths the level); the result in strength order.
  void describe_in_bands() {
    for (Band& band : bands_) band.keypoints.clear();
    for (std::size_t i = 0; i < keypoints_.size(); ++i) {
      cv::KeyPoint k = keypoints_[i];
      const float s = scales_[static_cast<std::size_t>(k.octave)];
      const float y = k.pt.y / s;
      Band& band = bands_[band_of(k.octave, y)];
      // Level pixels (FAST's, an integer before the scaling) in the band's rows.
      k.pt = cv::Point2f(static_cast<float>(cvRound(k.pt.x / s)), static_cast<float>(cvRound(y) - band.r0));
      k.octave = 0;
      k.class_id = static_cast<int>(i);  // which keypoint it is, through the compute
      band.keypoints.push_back(k);
    }
    run_parallel(static_cast<int>(bands_.size()), threads_, [&](int i, int) {
      Band& band = bands_[static_cast<std::size_t>(i)];
      if (band.keypoints.empty()) return;
      const cv::Mat rows = band_rows(band);
      const orb::Plane plane = plane_of(rows);
      const int half_patch = options_.edge_threshold / 2;
      for (cv::KeyPoint& k : band.keypoints) {
        int m10 = 0, m01 = 0;
        for (int v = 0; v <= half_patch; ++v)
          orb::ic_moments_row(plane, static_cast<int>(k.pt.x), static_cast<int>(k.pt.y), patch_rows_.data(), v, m10, m01);
        k.angle = cv::fastAtan2(static_cast<float>(m01), static_cast<float>(m10));  // as cv::ORB rounds it
        keypoints_[static_cast<std::size_t>(k.class_id)].angle = k.angle;
      }
      band.describer->compute(rows, band.keypoints, band.descriptors);
    });
    rows_.clear();
    for (const Band& band : bands_)
      for (std::size_t i = 0; i < band.keypoints.size(); ++i)
        rows_.push_back({&keypoints_[static_cast<std::size_t>(band.keypoints[i].class_id)],
                         band.descriptors.ptr(static_cast<int>(i))});
    std::sort(rows_.begin(), rows_.end(), [](const Row& a, const Row& b) { return stronger(*a.k, *b.k); });
    described_.resize(rows_.size());
    descriptors_.create(static_cast<int>(rows_.size()), kDescriptorBytes, CV_8UC1);
    for (std::size_t i = 0; i < rows_.size(); ++i) {
      described_[i] = *rows_[i].k;
      std::memcpy(descriptors_.ptr(static_cast<int>(i)), rows_[i].d, kDescriptorBytes);
    }
    keypoints_.swap(described_);
  }

  // A cell searched again: the first pass's corners in it, and the others
  // the search finds.
  struct ShortCell {
    std::vector<cv::KeyPoint> known, found;
  };

  // A cell's corners at min_fast_threshold, at full resolution, found as
  // cv::ORB finds a level's corners: FAST, edge_threshold from the frame's
  // edges, retry_quota_ of them kept by Harris (keep_by_harris); oriented
  // with the other survivors of the selection. FAST sees the
  // 4 px round the cell that its circle and the suppression look at, so the
  // corners are those a search of the whole frame finds in the cell
  // (`cell`, frame pixels).
  void retry_cell(const cv::Rect& cell, ShortCell& short_cell, std::vector<cv::KeyPoint>& corners) const {
    std::vector<cv::KeyPoint>& found = short_cell.found;
    found.clear();
    constexpr int kFastReach = 4;
    const cv::Mat& frame = pyramid_[0];
    const int border = std::max(options_.edge_threshold, kFastReach);
    const cv::Rect inside = cell & cv::Rect(border, border, frame.cols - 2 * border, frame.rows - 2 * border);
    if (retry_quota_ == 0 || inside.empty()) return;
    const cv::Rect roi(inside.x - kFastReach, inside.y - kFastReach, inside.width + 2 * kFastReach,
                       inside.height + 2 * kFastReach);
    cv::FAST(frame(roi), corners, options_.min_fast_threshold, true);
    std::size_t w = 0;
    for (cv::KeyPoint k : corners) {
      k.pt += cv::Point2f(static_cast<float>(roi.x), static_cast<float>(roi.y));
      if (inside.contains(cv::Point(static_cast<int>(k.pt.x), static_cast<int>(k.pt.y)))) corners[w++] = k;
    }
    corners.resize(w);
    keep_by_harris(corners, plane_of(frame), retry_quota_);
    for (cv::KeyPoint k : corners) {
      k.octave = 0;
      k.size = static_cast<float>(options_.edge_threshold);
      // The first pass's own corners stay as it found them.
      if (std::none_of(short_cell.known.begin(), short_cell.known.end(),
                       [&](const cv::KeyPoint& q) { return q.octave == 0 && q.pt == k.pt; }))
        found.push_back(k);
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

    // Cells short of a quarter of their quota are searched again at
    // min_fast_threshold (aerial frames have water, fields and roofs), on the
    // threads; what they find that the first pass did not is added in cell
    // order.
    if (options_.min_fast_threshold < options_.fast_threshold) {
      short_.clear();
      slot_.assign(cells, -1);
      for (int c = 0; c < cells; ++c) {
        if (counts_[c] * 4 >= quota) continue;
        slot_[c] = static_cast<int>(short_.size());
        if (short_.size() == short_cells_.size()) short_cells_.emplace_back();
        short_cells_[short_.size()].known.clear();
        short_.push_back(c);
      }
      for (const cv::KeyPoint& k : keypoints_) {
        const int slot = slot_[cell_of(k)];
        if (slot >= 0) short_cells_[static_cast<std::size_t>(slot)].known.push_back(k);
      }
      run_parallel(static_cast<int>(short_.size()), threads_, [&](int i, int worker) {
        const int c = short_[static_cast<std::size_t>(i)];
        const int x0 = static_cast<int>((c % cols) * cw), y0 = static_cast<int>((c / cols) * ch);
        const int x1 = static_cast<int>(((c % cols) + 1) * cw), y1 = static_cast<int>(((c / cols) + 1) * ch);
        retry_cell(cv::Rect(x0, y0, x1 - x0, y1 - y0), short_cells_[static_cast<std::size_t>(i)],
                   retry_scratch_[static_cast<std::size_t>(worker)]);
      });
      for (std::size_t i = 0; i < short_.size(); ++i)
        keypoints_.insert(keypoints_.end(), short_cells_[i].found.begin(), short_cells_[i].found.end());
    }
    std::sort(keypoints_.begin(), keypoints_.end(), stronger);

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

  // Corners the levels keep per kept keypoint with the grid on (spares for
  // the selection).
  static constexpr int kGridSpares = 3;

  OrbOptions options_;
  int threads_;
  std::vector<float> scales_;      // each level's scale, as cv::ORB has it
  std::vector<int> level_quota_;   // each level's share of the corners kept
  int retry_quota_ = 0;           // corners a short cell's retry keeps
  std::vector<int> patch_rows_;   // half-widths of the rows of the orientation's patch
  std::vector<std::vector<cv::KeyPoint>> retry_scratch_;  // per thread
  std::vector<cv::Mat> pyramid_;
  std::vector<Band> bands_;
  std::vector<std::size_t> first_band_;  // level l's bands: [first_band_[l], first_band_[l + 1])
  std::vector<cv::KeyPoint> keypoints_, described_;
  std::vector<int> short_;  // the cells searched again
  std::vector<int> slot_;   // per cell: its place in short_, or -1
  std::vector<ShortCell> short_cells_;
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
  check_range("n-threads", o.threads, 0, kMaxThreads);
}

double detectable_fraction(int edge_threshold, int width, int height) {
  if (width <= 0 || height <= 0) return 0.0;
  const double w = std::max(0, width - 2 * edge_threshold), h = std::max(0, height - 2 * edge_threshold);
  return w * h / (static_cast<double>(width) * height);
}

int suggested_edge_threshold(const OrbOptions& o, int width, int height) {
  if (width <= 0 || height <= 0 || o.edge_threshold <= 3 ||
      detectable_fraction(o.edge_threshold, width, height) >= 0.5)
    return 0;
  int edge = o.edge_threshold - 1;
  while (edge > 3 && detectable_fraction(edge, width, height) < 0.6) --edge;
  return edge;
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
