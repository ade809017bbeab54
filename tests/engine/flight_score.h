// An extractor judged by the tracker on a rendered flight with ground truth:
// the measure the portable and CUDA extractors are held to against cv::ORB.
#pragma once

#include <cstdio>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "metrics.h"
#include "orb.h"
#include "test_util.h"
#include "tracker.h"
#include "trajectory.h"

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
};

// A 60-frame lawnmower flight over the test terrain, every frame checked for
// plausible keypoints (and at least `min_features` of them), registered by
// the default tracker.
inline FlightScore score_flight(std::unique_ptr<FeatureExtractor> ex, const char* name, std::size_t min_features = 0) {
  FlightOptions fo;
  fo.path = FlightPath::Lawnmower;
  fo.frames = 60;
  fo.width = kFlightWidth;
  fo.height = kFlightHeight;
  fo.step = 0.08;
  fo.yaw_jitter_deg = 1.0;
  const auto truth = plan_flight(fo, terrain().cols, terrain().rows);
  Tracker tracker;
  std::vector<TrajectoryRecord> records;
  Features f;
  cv::Mat frame;
  double inliers = 0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    render_frame(terrain(), truth[i], kFlightWidth, kFlightHeight, frame);
    const cv::Mat g = to_gray(frame);
    ex->extract(gray_view(g), f);
    EXPECT_GE(f.size(), min_features) << name << " frame " << i;
    for (const Keypoint& k : f.keypoints) {
      EXPECT_TRUE(k.x >= 0.f && k.x < float(kFlightWidth) && k.y >= 0.f && k.y < float(kFlightHeight)) << name;
      EXPECT_TRUE(k.angle >= 0.f && k.angle < 360.f) << name;
    }
    const FrameResult& r = tracker.process(static_cast<std::int64_t>(i), f);
    inliers += r.inliers;
    records.push_back(make_record(r, std::nullopt));
  }
  FlightScore s;
  s.accuracy = evaluate(records, truth, kFlightWidth, kFlightHeight);
  s.inliers_per_frame = inliers / double(truth.size());
  std::printf("[ %s ] %s, %.0f inliers per frame\n", name, to_json(s.accuracy).c_str(), s.inliers_per_frame);
  EXPECT_DOUBLE_EQ(s.accuracy.registered_fraction, 1.0) << name;
  EXPECT_EQ(s.accuracy.segments, 1) << name;
  return s;
}

// Local accuracy within 10 % of the peer's, and at least 90 % of its inliers.
inline void expect_as_good(const FlightScore& ours, const FlightScore& peer) {
  EXPECT_LE(ours.accuracy.local_p95, 1.1 * peer.accuracy.local_p95 + 0.05) << "local p95, px";
  EXPECT_GE(ours.inliers_per_frame, 0.9 * peer.inliers_per_frame) << "inliers";
}

}  // namespace aeromosaic::testing
