#include "tracker.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

namespace aeromosaic {

const char* to_string(FrameStatus status) {
  switch (status) {
    case FrameStatus::Ok: return "ok";
    case FrameStatus::Lost: return "lost";
    case FrameStatus::NewSegment: return "new-segment";
  }
  return "?";
}

void validate(const TrackerOptions& o) {
  validate(o.matcher);
  validate(o.ransac);
  if (o.min_inliers < 3 || o.min_inliers > 10000)
    throw std::invalid_argument("min-inliers = " + std::to_string(o.min_inliers) + " is outside [3, 10000]");
  if (!(o.keyframe_overlap >= 0.0 && o.keyframe_overlap <= 1.0))
    throw std::invalid_argument("keyframe-overlap = " + std::to_string(o.keyframe_overlap) +
                                " is outside [0, 1]");
  if (!(o.min_inlier_ratio >= 0.0 && o.min_inlier_ratio <= 1.0))
    throw std::invalid_argument("minimum inlier ratio must be in [0, 1]");
  if (o.keyframe_min_inliers < 0)
    throw std::invalid_argument("keyframe minimum inliers must not be negative");
  if (o.recent_keyframes < 1 || o.recent_keyframes > 64)
    throw std::invalid_argument("recent keyframes must be in [1, 64]");
  if (o.max_lost_frames < 0 || o.max_lost_frames > 1000)
    throw std::invalid_argument("max lost frames must be in [0, 1000]");
}

double overlap_fraction(const Eigen::Matrix3d& H, int w, int h, int ref_w, int ref_h) {
  if (w <= 0 || h <= 0 || ref_w <= 0 || ref_h <= 0) return 0.0;
  std::vector<cv::Point2f> quad;
  const double cx[4] = {0, double(w), double(w), 0}, cy[4] = {0, 0, double(h), double(h)};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d q = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (q.z() <= 1e-9) return 0.0;  // the frame folds over the horizon
    quad.emplace_back(static_cast<float>(q.x() / q.z()), static_cast<float>(q.y() / q.z()));
  }
  if (!cv::isContourConvex(quad)) return 0.0;
  if (cv::contourArea(quad, true) < 0) std::reverse(quad.begin(), quad.end());
  const std::vector<cv::Point2f> rect = {{0.f, 0.f}, {float(ref_w), 0.f}, {float(ref_w), float(ref_h)},
                                         {0.f, float(ref_h)}};
  std::vector<cv::Point2f> inter;
  const float area = cv::intersectConvexConvex(quad, rect, inter, true);
  return std::clamp(static_cast<double>(area) / (double(ref_w) * ref_h), 0.0, 1.0);
}

namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

struct Tracker::Keyframe {
  std::int64_t frame = -1;
  int segment = -1;
  Features features;
  std::unique_ptr<Matcher> matcher;
  Eigen::Matrix3d H_world = Eigen::Matrix3d::Identity();
};

Tracker::Tracker(const TrackerOptions& options) : options_(options), ransac_(options.ransac) {
  validate(options_);
  // Fail early (at start, not at the first frame) on an unavailable backend.
  (void)new_matcher();
}

std::unique_ptr<Matcher> Tracker::new_matcher() const {
  if (options_.matcher_factory) return options_.matcher_factory();
  return make_matcher(options_.matcher_kind, options_.matcher, options_.backend);
}

Tracker::~Tracker() = default;

void Tracker::reset() {
  while (!keyframes_.empty()) {
    spare_.push_back(std::move(keyframes_.front()));
    keyframes_.pop_front();
  }
  lost_ = 0;
}

void Tracker::make_keyframe(std::int64_t frame, const Features& f, const Eigen::Matrix3d& H_world) {
  std::unique_ptr<Keyframe> kf;
  if (static_cast<int>(keyframes_.size()) >= options_.recent_keyframes) {
    kf = std::move(keyframes_.front());
    keyframes_.pop_front();
  } else if (!spare_.empty()) {
    kf = std::move(spare_.back());
    spare_.pop_back();
  } else {
    kf = std::make_unique<Keyframe>();
    kf->matcher = new_matcher();
  }
  kf->frame = frame;
  kf->segment = segment_;
  kf->features.width = f.width;
  kf->features.height = f.height;
  kf->features.keypoints = f.keypoints;
  kf->features.descriptor_words = f.descriptor_words;
  kf->H_world = H_world;
  const auto t0 = std::chrono::steady_clock::now();
  kf->matcher->train(kf->features.descriptors());
  result_.index_ms += ms_since(t0);
  keyframes_.push_back(std::move(kf));
}

// Matches the frame against a keyframe and fits the model frame -> keyframe.
bool Tracker::register_to(const Keyframe& kf, const Features& f) {
  auto t0 = std::chrono::steady_clock::now();
  kf.matcher->match(f.descriptors(), matches_);
  result_.match_ms += ms_since(t0);
  result_.matches = static_cast<int>(matches_.size());
  result_.inliers = 0;
  if (static_cast<int>(matches_.size()) < options_.min_inliers) return false;
  src_.resize(matches_.size());
  dst_.resize(matches_.size());
  for (std::size_t i = 0; i < matches_.size(); ++i) {
    const Keypoint& a = f.keypoints[static_cast<std::size_t>(matches_[i].query)];
    const Keypoint& b = kf.features.keypoints[static_cast<std::size_t>(matches_[i].train)];
    src_[i] = Eigen::Vector2d(a.x, a.y);
    dst_[i] = Eigen::Vector2d(b.x, b.y);
  }
  t0 = std::chrono::steady_clock::now();
  const bool fitted = ransac_.estimate(src_, dst_, fit_);
  result_.estimate_ms += ms_since(t0);
  if (!fitted) return false;
  result_.inliers = fit_.n_inliers;
  result_.rms = fit_.rms;
  return fit_.n_inliers >= options_.min_inliers &&
         fit_.n_inliers >= options_.min_inlier_ratio * static_cast<double>(matches_.size());
}

const FrameResult& Tracker::process(std::int64_t frame, const Features& f) {
  result_ = FrameResult{};
  result_.frame = frame;
  result_.features = static_cast<int>(f.size());
  result_.segment = segment_;
  const bool usable = static_cast<int>(f.size()) >= options_.min_inliers;

  auto start_segment = [&]() {
    ++segment_;
    reset();
    make_keyframe(frame, f, Eigen::Matrix3d::Identity());
    result_.status = FrameStatus::NewSegment;
    result_.keyframe = true;
    result_.segment = segment_;
    result_.ref = frame;
    result_.overlap = 1.0;
    result_.H_ref.setIdentity();
    result_.H_world.setIdentity();
  };

  if (keyframes_.empty()) {
    if (usable) start_segment();
    else result_.status = FrameStatus::Lost;
    return result_;
  }

  // The reference first, then the earlier keyframes, most recent first.
  const Keyframe* hit = nullptr;
  if (usable) {
    for (auto it = keyframes_.rbegin(); it != keyframes_.rend(); ++it) {
      if (register_to(**it, f)) {
        hit = it->get();
        break;
      }
    }
  }
  if (!hit) {
    ++lost_;
    result_.status = FrameStatus::Lost;
    result_.ref = keyframes_.back()->frame;
    if (usable && lost_ > options_.max_lost_frames) start_segment();
    return result_;
  }
  lost_ = 0;
  // Re-localised on an older keyframe: it becomes the reference again.
  while (keyframes_.back().get() != hit) {
    spare_.push_back(std::move(keyframes_.back()));
    keyframes_.pop_back();
  }
  result_.status = FrameStatus::Ok;
  result_.ref = hit->frame;
  result_.H_ref = fit_.H;
  result_.H_world = hit->H_world * fit_.H;
  result_.overlap = overlap_fraction(fit_.H, f.width, f.height, hit->features.width, hit->features.height);
  if (result_.overlap < options_.keyframe_overlap || result_.inliers < options_.keyframe_min_inliers) {
    make_keyframe(frame, f, result_.H_world);
    result_.keyframe = true;
  }
  return result_;
}

}  // namespace aeromosaic
