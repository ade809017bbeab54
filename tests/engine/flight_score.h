// An extractor judged by the tracker on a rendered flight with ground truth:
// the measure the portable and CUDA extractors are held to against cv::ORB.
#pragma once

#include <cstdio>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "geometry/estimate.h"
#include "matching/matcher.h"
#include "sim/metrics.h"
#include "features/orb.h"
#include "test_util.h"
#include "tracking/tracker.h"
#include "io/trajectory.h"

namespace aeromosaic::testing {

constexpr int kFlightWidth = 640, kFlightHeight = 360;

inline OrbOptions flight_orb_options() {
  OrbOptions o;
  o.max_features = 1500;
  return o;
}

struct FlightScore {
  AccuracyReport accuracy;
  double inliers_per_frame = 0;
  // Mean over consecutive frame pairs, with the true transform: the share of
  // keypoints seen in both frames that the next frame detects again within
  // 2 px, and the share of matches (CPU hash tables) that are right within
  // 3 px, over the keypoints seen in both.
  double repeatability = 0;
  double matching_score = 0;
};

// Repeatability and matching score of frame a's features against frame b's,
// `ab` mapping frame a pixels to frame b pixels.
inline void score_pair(const Features& a, const Features& b, const Eigen::Matrix3d& ab, int w, int h, double& repeat,
                       double& matching) {
  std::vector<Eigen::Vector2d> mapped(a.size());
  std::size_t shared = 0, repeated = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    mapped[i] = apply(ab, Eigen::Vector2d(a.keypoints[i].x, a.keypoints[i].y));
    const Eigen::Vector2d& p = mapped[i];
    if (p.x() < 0 || p.y() < 0 || p.x() >= w || p.y() >= h) continue;
    ++shared;
    for (const Keypoint& k : b.keypoints)
      if ((Eigen::Vector2d(k.x, k.y) - p).squaredNorm() <= 4.0) {
        ++repeated;
        break;
      }
  }
  auto matcher = make_matcher(MatcherKind::HashTables, MatcherOptions{}, Backend::Cpu);
  matcher->train(b.descriptors());
  std::vector<Match> matches;
  matcher->match(a.descriptors(), matches);
  std::size_t right = 0;
  for (const Match& m : matches) {
    const Keypoint& k = b.keypoints[static_cast<std::size_t>(m.train)];
    right += (Eigen::Vector2d(k.x, k.y) - mapped[static_cast<std::size_t>(m.query)]).squaredNorm() <= 9.0;
  }
  repeat = shared ? double(repeated) / double(shared) : 0.0;
  matching = shared ? double(right) / double(shared) : 0.0;
}

// A 60-frame lawnmower flight over the test terrain, frames of `width` x
// `height`, every frame checked for plausible keypoints (and at least
// `min_features` of them), registered by the default tracker.
inline FlightScore score_flight(std::unique_ptr<FeatureExtractor> ex, const char* name, std::size_t min_features = 0,
                                int width = kFlightWidth, int height = kFlightHeight) {
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = 60;
  fo.width = width;
  fo.height = height;
  fo.step = 0.08;
  fo.yaw_jitter_deg = 1.0;
  const auto truth = plan_flight(fo, terrain().cols, terrain().rows);
  Tracker tracker;
  std::vector<TrajectoryRecord> records;
  Features f, previous;
  cv::Mat frame;
  double inliers = 0, repeat = 0, matching = 0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    render_frame(terrain(), truth[i], width, height, frame);
    const cv::Mat g = to_gray(frame);
    ex->extract(gray_view(g), f);
    EXPECT_GE(f.size(), min_features) << name << " frame " << i;
    for (const Keypoint& k : f.keypoints) {
      EXPECT_TRUE(k.x >= 0.f && k.x < float(width) && k.y >= 0.f && k.y < float(height)) << name;
      EXPECT_TRUE(k.angle >= 0.f && k.angle < 360.f) << name;
    }
    if (i > 0) {
      double rp = 0, ms = 0;
      score_pair(previous, f, truth[i].inverse() * truth[i - 1], width, height, rp, ms);
      repeat += rp;
      matching += ms;
    }
    const FrameResult& r = tracker.process(static_cast<std::int64_t>(i), f);
    inliers += r.inliers;
    records.push_back(make_record(r, std::nullopt));
    previous = f;
  }
  FlightScore s;
  s.accuracy = evaluate(records, truth, width, height);
  s.inliers_per_frame = inliers / double(truth.size());
  s.repeatability = repeat / double(truth.size() - 1);
  s.matching_score = matching / double(truth.size() - 1);
  std::printf("[ %s ] %s, %.0f inliers per frame, repeatability %.3f, matching score %.3f\n", name,
              to_json(s.accuracy).c_str(), s.inliers_per_frame, s.repeatability, s.matching_score);
  EXPECT_DOUBLE_EQ(s.accuracy.registered_fraction, 1.0) << name;
  EXPECT_EQ(s.accuracy.segments, 1) << name;
  return s;
}

// Within 10 % of the peer: local accuracy, inliers, repeatability and
// matching score.
inline void expect_as_good(const FlightScore& ours, const FlightScore& peer) {
  EXPECT_LE(ours.accuracy.local_p95, 1.1 * peer.accuracy.local_p95 + 0.05) << "local p95, px";
  EXPECT_GE(ours.inliers_per_frame, 0.9 * peer.inliers_per_frame) << "inliers";
  EXPECT_GE(ours.repeatability, 0.9 * peer.repeatability) << "repeatability";
  EXPECT_GE(ours.matching_score, 0.9 * peer.matching_score) << "matching score";
}

}  // namespace aeromosaic::testing
