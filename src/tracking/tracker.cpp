#include "tracking/tracker.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

#include "geometry/estimate.h"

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
  if (o.max_keyframes < 1 || o.max_keyframes > 100000)
    throw std::invalid_argument("max keyframes must be in [1, 100000]");
  if (o.refine_keyframes < 0 || o.refine_keyframes > 32)
    throw std::invalid_argument("refine keyframes must be in [0, 32]");
  if (o.relocalise_candidates < 0 || o.relocalise_candidates > 16)
    throw std::invalid_argument("relocalise candidates must be in [0, 16]");
  if (o.max_lost_frames < 0 || o.max_lost_frames > 1000)
    throw std::invalid_argument("max lost frames must be in [0, 1000]");
}

double overlap_fraction(const Eigen::Matrix3d& H, int w, int h, int ref_w, int ref_h) {
  if (w <= 0 || h <= 0 || ref_w <= 0 || ref_h <= 0) return 0.0;
  // Per-thread scratch: this runs for every frame.
  thread_local std::vector<cv::Point2f> quad(4), rect(4), inter;
  const double cx[4] = {0, double(w), double(w), 0}, cy[4] = {0, 0, double(h), double(h)};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d q = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (q.z() <= 1e-9) return 0.0;  // the frame folds over the horizon
    quad[static_cast<std::size_t>(i)] = cv::Point2f(static_cast<float>(q.x() / q.z()), static_cast<float>(q.y() / q.z()));
  }
  if (!cv::isContourConvex(quad)) return 0.0;
  if (cv::contourArea(quad, true) < 0) std::reverse(quad.begin(), quad.end());
  rect[0] = {0.f, 0.f};
  rect[1] = {float(ref_w), 0.f};
  rect[2] = {float(ref_w), float(ref_h)};
  rect[3] = {0.f, float(ref_h)};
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

struct Tracker::Attempt {
  Keyframe* kf;
  RansacResult fit;
  std::vector<Eigen::Vector2d> src, dst;
  int matches, inliers;
  double rms;
  Model model;
};

namespace {

RansacOptions homography_options(RansacOptions o) {
  o.model = Model::Homography;
  return o;
}

// Whether the homography `h` explains the correspondences both fits count as
// inliers significantly better than the `low`-model fit `l`: an F test of
// its extra parameters, F = (drop in squared error per extra parameter) /
// (the homography's squared error per remaining degree of freedom). Where
// the extra parameters fit only noise (a nadir frame), F is near 1; it must
// pass the point that chance exceeds once in a thousand, the chi-square
// 0.999 quantile over the extra parameters' count (a large sample's
// limit: 6.91 for 2, 4.62 for 4, 4.10 for 5; F(4, 100)'s own is 5.0).
// Without it a homography replaces the similarity whenever noise bends it
// a pixel at the corners, and on small frames those bent steps chain into
// drift of several percent.
bool perspective_is_significant(const RansacResult& l, Model low, const RansacResult& h,
                                const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst) {
  const int extra = degrees_of_freedom(Model::Homography) - degrees_of_freedom(low);
  if (extra <= 0) return false;
  double low_sq = 0.0, high_sq = 0.0;
  int n = 0;
  for (std::size_t i = 0; i < src.size() && i < l.inliers.size() && i < h.inliers.size(); ++i) {
    if (!l.inliers[i] || !h.inliers[i]) continue;
    low_sq += (apply(l.H, src[i]) - dst[i]).squaredNorm();
    high_sq += (apply(h.H, src[i]) - dst[i]).squaredNorm();
    ++n;
  }
  const int remaining = 2 * n - degrees_of_freedom(Model::Homography);
  if (remaining <= 0 || low_sq <= high_sq) return false;
  const double critical = extra == 2 ? 6.91 : extra == 4 ? 4.62 : 4.10;
  // high_sq may be 0 (noise-free points): any drop is then significant.
  return (low_sq - high_sq) / extra > critical * high_sq / remaining;
}

}  // namespace

Tracker::Tracker(const TrackerOptions& options)
    : options_(options), ransac_(options.ransac), ransac_h_(homography_options(options.ransac)) {
  validate(options_);
  // Fail early (at start, not at the first frame) on an unavailable backend.
  (void)new_matcher();
}

std::unique_ptr<Matcher> Tracker::new_matcher() const {
  if (options_.matcher_factory) return options_.matcher_factory();
  return make_matcher(options_.matcher_kind, options_.matcher, options_.backend);
}

Tracker::~Tracker() = default;

void Tracker::set_threads(int threads) {
  MatcherOptions o = options_.matcher;
  o.threads = threads;
  validate(o);
  options_.matcher.threads = threads;
  for (const auto& kf : keyframes_) kf->matcher->set_threads(threads);
  for (const auto& kf : spare_) kf->matcher->set_threads(threads);
  if (place_) place_->set_threads(threads);
}

void Tracker::reset() {
  while (!keyframes_.empty()) {
    spare_.push_back(std::move(keyframes_.front()));
    keyframes_.pop_front();
  }
  ref_ = nullptr;
  lost_ = 0;
  place_dirty_ = true;
  last_.valid = false;
}

Tracker::Keyframe* Tracker::make_keyframe(std::int64_t frame, const Features& f, const Eigen::Matrix3d& H_world) {
  std::unique_ptr<Keyframe> kf;
  if (static_cast<int>(keyframes_.size()) >= options_.max_keyframes) {
    // Drop the oldest keyframe that is not the reference.
    auto victim = keyframes_.begin();
    if (victim->get() == ref_ && keyframes_.size() > 1) ++victim;
    kf = std::move(*victim);
    keyframes_.erase(victim);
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
  place_dirty_ = true;
  const auto t0 = std::chrono::steady_clock::now();
  // The keyframe keeps host descriptors only; a device copy of this frame's
  // saves the CUDA matcher its upload.
  DescriptorView train = kf->features.descriptors();
  train.device = f.device.words;
  kf->matcher->train(train);
  result_.index_ms += ms_since(t0);
  keyframes_.push_back(std::move(kf));
  return keyframes_.back().get();
}

// The estimator of `model`: the configured one, or the homography estimator
// that auto_homography runs beside it.
RansacEstimator& Tracker::estimator_for(Model model) {
  return model == Model::Homography && options_.ransac.model != Model::Homography ? ransac_h_ : ransac_;
}

bool Tracker::fit_pair(const Keyframe& kf, const Features& f, Model model, RansacResult& fit,
                       const Eigen::Matrix3d* predicted, double tolerance) {
  auto t0 = std::chrono::steady_clock::now();
  kf.matcher->match(f.descriptors(), matches_);
  result_.match_ms += ms_since(t0);
  fit.ok = false;
  fit.n_inliers = 0;
  if (static_cast<int>(matches_.size()) < options_.min_inliers) return false;
  src_.clear();
  dst_.clear();
  for (const Match& m : matches_) {
    const Keypoint& a = f.keypoints[static_cast<std::size_t>(m.query)];
    const Keypoint& b = kf.features.keypoints[static_cast<std::size_t>(m.train)];
    const Eigen::Vector2d p(a.x, a.y), q(b.x, b.y);
    // Guided: with a predicted placement, only matches that agree with it.
    if (predicted && (apply(*predicted, p) - q).squaredNorm() > tolerance * tolerance) continue;
    src_.push_back(p);
    dst_.push_back(q);
  }
  if (static_cast<int>(src_.size()) < options_.min_inliers) return false;
  t0 = std::chrono::steady_clock::now();
  const bool ok = estimator_for(model).estimate(src_, dst_, fit);
  result_.estimate_ms += ms_since(t0);
  return ok;
}

// A drone frame's step to its keyframe keeps the footprint convex and its
// area within a factor of 4 (altitude changes between frames are gradual):
// anything else is a wrong fit, which would throw the mosaic apart.
bool Tracker::plausible_step(const Eigen::Matrix3d& H, const Features& f) const {
  const double w = f.width, h = f.height;
  const double cx[4] = {0, w, w, 0}, cy[4] = {0, 0, h, h};
  Eigen::Vector2d q[4];
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d p = H * Eigen::Vector3d(cx[i], cy[i], 1.0);
    if (p.z() <= 1e-9 || !p.allFinite()) return false;
    q[i] = p.hnormalized();
  }
  double area = 0;
  int sign = 0;
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector2d a = q[(i + 1) % 4] - q[i], b = q[(i + 2) % 4] - q[(i + 1) % 4];
    const double c = a.x() * b.y() - a.y() * b.x();
    const int sg = c > 0 ? 1 : -1;
    if (sign && sg != sign) return false;  // not convex
    sign = sg;
    area += q[i].x() * q[(i + 1) % 4].y() - q[(i + 1) % 4].x() * q[i].y();
  }
  const double ratio = std::abs(area) / 2.0 / (w * h);
  return ratio > 0.25 && ratio < 4.0;
}

// Enough inliers, and enough of the matches: repeated texture (crop rows,
// roofs) can line up a few dozen false matches, a real overlap gives far more.
bool Tracker::accept(const RansacResult& fit) const {
  return fit.ok && fit.n_inliers >= options_.min_inliers &&
         fit.n_inliers >= options_.min_inlier_ratio * static_cast<double>(matches_.size());
}

// Matches the frame against a keyframe and fits the model frame -> keyframe.
bool Tracker::register_to(const Keyframe& kf, const Features& f) {
  bool fitted = fit_pair(kf, f, options_.ransac.model, fit_);
  result_.matches = static_cast<int>(matches_.size());
  result_.inliers = 0;
  result_.model = options_.ransac.model;
  if (static_cast<int>(matches_.size()) < options_.min_inliers) return false;
  if (options_.auto_homography && options_.ransac.model != Model::Homography) {
    const auto t0 = std::chrono::steady_clock::now();
    if (ransac_h_.estimate(src_, dst_, fit_h_)) {
      // Tilt demands the homography when it explains the shared inliers
      // significantly better than the low-dof fit (perspective_is_significant)
      // and keeps (nearly) all the inliers; on nadir frames the extra
      // parameters fit only noise and the low-dof model stays.
      // A disagreement of more than 5 % of the frame diagonal is not camera
      // tilt but the homography bending to parallax (tree canopy, buildings).
      const double disagreement = fitted ? corner_error(fit_.H, fit_h_.H, f.width, f.height) : 0.0;
      // With few inliers a homography bends to the noise of its points (a
      // pixel at the corners from noise alone): it must rest on at least
      // twice the inliers a frame needs before it replaces a good fit.
      const bool keeps = fit_h_.n_inliers * 100 >= fit_.n_inliers * 98 && fit_h_.n_inliers >= 2 * options_.min_inliers;
      const bool plausible = disagreement < 0.05 * std::hypot(f.width, f.height) && plausible_step(fit_h_.H, f);
      const bool perspective =
          fitted && keeps && perspective_is_significant(fit_, options_.ransac.model, fit_h_, src_, dst_);
      if (plausible && (!fitted || perspective)) {
        std::swap(fit_, fit_h_);
        result_.model = Model::Homography;
        fitted = true;
      }
    }
    result_.estimate_ms += ms_since(t0);
  }
  if (!fitted) return false;
  result_.inliers = fit_.n_inliers;
  result_.rms = fit_.rms;
  return accept(fit_) && plausible_step(fit_.H, f);
}

// Fits the new keyframe's world placement to its reference and to earlier
// keyframes that overlap it, all at once: a chain of keyframe-to-keyframe
// steps drifts, several anchors pull it back.
void Tracker::refine_keyframe(Keyframe& kf, const Features& f) {
  if (options_.refine_keyframes <= 0 || !ref_) return;
  // The reference's inlier correspondences, in world coordinates.
  world_src_.clear();
  world_dst_.clear();
  for (std::size_t i = 0; i < src_.size() && i < fit_.inliers.size(); ++i) {
    if (!fit_.inliers[i]) continue;
    world_src_.push_back(src_[i]);
    world_dst_.push_back(apply(ref_->H_world, dst_[i]));
  }
  candidates_.clear();
  for (const auto& k : keyframes_) {
    if (k.get() == &kf || k.get() == ref_ || k->segment != kf.segment) continue;
    const double ov = overlap_fraction(k->H_world.inverse() * kf.H_world, f.width, f.height, k->features.width,
                                       k->features.height);
    if (ov >= 0.1) candidates_.emplace_back(ov, k.get());
  }
  if (candidates_.empty()) return;
  std::sort(candidates_.begin(), candidates_.end(),
            [](const auto& a, const auto& b) { return a.first > b.first || (a.first == b.first && a.second->frame < b.second->frame); });
  if (static_cast<int>(candidates_.size()) > options_.refine_keyframes) candidates_.resize(options_.refine_keyframes);
  int anchors = 0;
  // An anchor overlaps less than the reference, so most of its matches are
  // outliers: only those within 2 % of the frame diagonal of the predicted
  // placement are fitted, and the fit must agree with the prediction.
  const double tolerance = std::max(10.0, 0.02 * std::hypot(f.width, f.height));
  for (const auto& c : candidates_) {
    const Eigen::Matrix3d predicted = c.second->H_world.inverse() * kf.H_world;
    if (!fit_pair(*c.second, f, result_.model, fit_h_, &predicted, tolerance) ||
        fit_h_.n_inliers < options_.min_inliers)
      continue;
    if (corner_error(fit_h_.H, predicted, f.width, f.height) > tolerance) continue;
    ++anchors;
    for (std::size_t i = 0; i < src_.size(); ++i) {
      if (!fit_h_.inliers[i]) continue;
      world_src_.push_back(src_[i]);
      world_dst_.push_back(apply(c.second->H_world, dst_[i]));
    }
  }
  if (anchors == 0) return;
  RansacEstimator& est = estimator_for(result_.model);
  const auto t0 = std::chrono::steady_clock::now();
  const bool ok = est.estimate(world_src_, world_dst_, fit_h_);
  result_.estimate_ms += ms_since(t0);
  // A correction of drift is small: a refit that moves the keyframe further
  // than the anchors' tolerance is a wrong fit, and the chained placement stays.
  if (!ok || fit_h_.n_inliers < options_.min_inliers || !plausible_step(ref_->H_world.inverse() * fit_h_.H, f) ||
      corner_error(fit_h_.H, kf.H_world, f.width, f.height) > tolerance)
    return;
  kf.H_world = fit_h_.H;
  result_.H_world = fit_h_.H;
  result_.H_ref = ref_->H_world.inverse() * fit_h_.H;
  result_.anchors = anchors;
}

void Tracker::rebuild_place_index() {
  place_words_.clear();
  place_owner_.clear();
  place_keyframes_.clear();
  for (const auto& k : keyframes_) {
    const auto id = static_cast<std::int32_t>(place_keyframes_.size());
    place_keyframes_.push_back(k.get());
    place_words_.insert(place_words_.end(), k->features.descriptor_words.begin(), k->features.descriptor_words.end());
    place_owner_.insert(place_owner_.end(), k->features.size(), id);
  }
  if (!place_) {
    // Nearest neighbour over every keyframe: no ratio test (the same ground
    // seen by several keyframes makes the second best as good as the best).
    MatcherOptions o;
    o.n_tables = options_.matcher.n_tables;
    o.max_distance = options_.matcher.max_distance;
    o.threads = options_.matcher.threads;
    place_ = make_matcher(MatcherKind::HashTables, o, Backend::Cpu);
  }
  place_->train(DescriptorView{place_words_.data(), place_owner_.size()});
  place_dirty_ = false;
}

// Looks the frame up among all kept keyframes not tried yet: descriptors vote
// for the keyframe of their nearest neighbour, the best-voted few are
// registered in turn.
Tracker::Keyframe* Tracker::relocalise(const Features& f) {
  if (options_.relocalise_candidates == 0 || keyframes_.size() <= tried_.size()) return nullptr;
  auto t0 = std::chrono::steady_clock::now();
  if (place_dirty_) rebuild_place_index();
  result_.index_ms += ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  place_->match(f.descriptors(), matches_);
  result_.match_ms += ms_since(t0);
  votes_.assign(place_keyframes_.size(), 0);
  for (const Match& m : matches_) ++votes_[static_cast<std::size_t>(place_owner_[static_cast<std::size_t>(m.train)])];
  candidates_.clear();
  for (std::size_t i = 0; i < place_keyframes_.size(); ++i) {
    Keyframe* k = place_keyframes_[i];
    if (votes_[i] * 2 < options_.min_inliers || std::find(tried_.begin(), tried_.end(), k) != tried_.end()) continue;
    candidates_.emplace_back(double(votes_[i]), k);
  }
  std::sort(candidates_.begin(), candidates_.end(),
            [](const auto& a, const auto& b) { return a.first > b.first || (a.first == b.first && a.second->frame > b.second->frame); });
  if (static_cast<int>(candidates_.size()) > options_.relocalise_candidates)
    candidates_.resize(static_cast<std::size_t>(options_.relocalise_candidates));
  for (const auto& c : candidates_)
    if (register_to(*c.second, f)) return c.second;
  return nullptr;
}

const FrameResult& Tracker::process(std::int64_t frame, const Features& f) {
  result_ = FrameResult{};
  result_.frame = frame;
  result_.features = static_cast<int>(f.size());
  result_.segment = segment_;
  const bool usable = static_cast<int>(f.size()) >= options_.min_inliers;

  auto start_segment = [&]() {
    segment_ = next_segment_++;
    result_.lost_run = lost_;
    lost_ = 0;
    ref_ = make_keyframe(frame, f, Eigen::Matrix3d::Identity());
    last_.valid = false;
    result_.status = FrameStatus::NewSegment;
    result_.keyframe = true;
    result_.segment = segment_;
    result_.ref = frame;
    result_.overlap = 1.0;
    result_.H_ref.setIdentity();
    result_.H_world.setIdentity();
  };

  if (!ref_) {
    if (usable) start_segment();
    else result_.status = FrameStatus::Lost;
    return result_;
  }

  // The reference first, then the most recent other keyframes of the
  // segment, then every kept keyframe by re-localisation.
  Keyframe* hit = nullptr;
  bool relocalised = false;
  tried_.clear();
  if (usable) {
    tried_.push_back(ref_);
    if (register_to(*ref_, f)) hit = ref_;
    if (!hit) {
      // The last registered frame is the nearest ground the flight has seen.
      if (Keyframe* last = promote_last_frame()) {
        tried_.push_back(last);
        if (register_to(*last, f)) hit = last;
      }
    }
    for (auto it = keyframes_.rbegin();
         !hit && it != keyframes_.rend() && static_cast<int>(tried_.size()) <= options_.recent_keyframes; ++it) {
      if ((*it)->segment != segment_ || std::find(tried_.begin(), tried_.end(), it->get()) != tried_.end()) continue;
      tried_.push_back(it->get());
      if (register_to(**it, f)) hit = it->get();
    }
    if (hit && hit != ref_ && result_.inliers < options_.keyframe_min_inliers) {
      // A thin fit to an older keyframe (a jump back lands on the edge of a
      // recent one): re-localisation may find a keyframe that covers it
      // well; the fit with more inliers wins.
      const Attempt kept{hit, fit_, src_, dst_, result_.matches, result_.inliers, result_.rms, result_.model};
      Keyframe* other = relocalise(f);
      if (other && fit_.n_inliers > kept.inliers) {
        hit = other;
        relocalised = true;
      } else {
        fit_ = kept.fit;
        src_ = kept.src;
        dst_ = kept.dst;
        result_.matches = kept.matches;
        result_.inliers = kept.inliers;
        result_.rms = kept.rms;
        result_.model = kept.model;
      }
    }
    if (!hit) {
      hit = relocalise(f);
      relocalised = hit != nullptr;
    }
  }
  if (!hit) {
    ++lost_;
    result_.status = FrameStatus::Lost;
    result_.ref = ref_->frame;
    if (usable && lost_ > options_.max_lost_frames) start_segment();
    return result_;
  }
  result_.recovered = lost_ > 0 || relocalised;
  result_.lost_run = lost_;
  lost_ = 0;
  ref_ = hit;  // registered to an older keyframe: it is the reference again
  segment_ = hit->segment;  // re-localisation may rejoin an earlier segment
  result_.segment = segment_;
  result_.status = FrameStatus::Ok;
  result_.ref = hit->frame;
  result_.H_ref = fit_.H;
  result_.H_world = hit->H_world * fit_.H;
  result_.overlap = overlap_fraction(fit_.H, f.width, f.height, hit->features.width, hit->features.height);
  if (result_.overlap < options_.keyframe_overlap || result_.inliers < options_.keyframe_min_inliers) {
    Keyframe* kf = make_keyframe(frame, f, result_.H_world);
    result_.keyframe = true;
    refine_keyframe(*kf, f);
    ref_ = kf;
    last_.valid = false;  // the reference is this frame now
  } else {
    keep_last_frame(f);
  }
  return result_;
}

void Tracker::keep_last_frame(const Features& f) {
  if (!options_.fall_back_to_last_frame) return;
  last_.valid = true;
  last_.frame = result_.frame;
  last_.segment = segment_;
  last_.features.width = f.width;
  last_.features.height = f.height;
  last_.features.keypoints.assign(f.keypoints.begin(), f.keypoints.end());
  last_.features.descriptor_words.assign(f.descriptor_words.begin(), f.descriptor_words.end());
  last_.H_world = result_.H_world;
}

// The last registered frame as a keyframe of its segment, once; null when
// there is none to promote.
Tracker::Keyframe* Tracker::promote_last_frame() {
  if (!last_.valid || last_.segment != segment_) return nullptr;
  last_.valid = false;
  return make_keyframe(last_.frame, last_.features, last_.H_world);
}

}  // namespace aeromosaic
