#include "tracking/tracker.h"

#include <numeric>

#include <gtest/gtest.h>

#include "sim/flight.h"
#include "sim/metrics.h"
#include "io/trajectory.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

struct Flight {
  std::vector<Eigen::Matrix3d> truth;
  std::vector<Features> features;
};

Flight fly(FlightPath path, int frames, int w, int h, double step, double tilt = 0.0, double noise = 0.0) {
  FlightOptions fo;
  fo.tilt_deg = tilt;
  fo.path = path;
  fo.frames = frames;
  fo.width = w;
  fo.height = h;
  fo.step = step;
  Flight f;
  f.truth = plan_flight(fo, testing::terrain().cols, testing::terrain().rows);
  OrbOptions oo;
  oo.max_features = 1500;
  auto ex = make_feature_extractor(oo, Backend::Cpu);
  cv::Mat frame;
  Degradation d;
  d.noise_sigma = noise;
  for (const auto& H : f.truth) {
    render_frame(testing::terrain(), H, w, h, frame);
    degrade(frame, d, static_cast<int>(f.features.size()), frames);
    const cv::Mat g = testing::to_gray(frame);
    f.features.emplace_back();
    ex->extract(testing::gray_view(g), f.features.back());
  }
  return f;
}

TEST(Tracker, RegistersARenderedFlightAgainstKeyframes) {
  const int w = 640, h = 360;
  const Flight f = fly(FlightPath::Lawnmower, 60, w, h, 0.08);
  Tracker tracker;
  int keyframes = 0;
  double worst_local = 0;
  for (std::size_t i = 0; i < f.features.size(); ++i) {
    const FrameResult& r = tracker.process(static_cast<std::int64_t>(i), f.features[i]);
    ASSERT_EQ(r.frame, static_cast<std::int64_t>(i));
    if (i == 0) {
      EXPECT_EQ(r.status, FrameStatus::NewSegment);
      EXPECT_TRUE(r.keyframe);
    } else {
      ASSERT_EQ(r.status, FrameStatus::Ok) << "frame " << i;
    }
    EXPECT_EQ(r.segment, 0);
    keyframes += r.keyframe;
    // H_ref against the truth: frame i -> its reference keyframe.
    const Eigen::Matrix3d truth_ref = f.truth[static_cast<std::size_t>(r.ref)].inverse() * f.truth[i];
    worst_local = std::max(worst_local, corner_error(r.H_ref, truth_ref, w, h));
    // H_world against the truth: frame i -> frame 0.
    const Eigen::Matrix3d truth_world = f.truth[0].inverse() * f.truth[i];
    EXPECT_LT(corner_error(r.H_world, truth_world, w, h), 6.0) << "frame " << i;
  }
  EXPECT_LT(worst_local, 1.5);
  EXPECT_GT(keyframes, 3);
  EXPECT_LT(keyframes, 30) << "non-keyframes register to the reference";
}

// Drift control: 320 frames of lawnmower with turns, camera tilt wobble and
// sensor noise; keyframes anchored to every earlier keyframe they overlap.
TEST(Tracker, LongLawnmowerFlightDriftsUnderOnePercent) {
  const int w = 640, h = 360;
  const Flight f = fly(FlightPath::Lawnmower, 320, w, h, 0.1, 2.0, 3.0);
  Tracker tracker;
  std::vector<TrajectoryRecord> records;
  int anchored = 0;
  for (std::size_t i = 0; i < f.features.size(); ++i) {
    const FrameResult& r = tracker.process(static_cast<std::int64_t>(i), f.features[i]);
    anchored += r.anchors > 0;
    records.push_back(make_record(r, std::nullopt));
  }
  const AccuracyReport a = evaluate(records, f.truth, w, h);
  std::printf("[ drift ] %s, %d keyframes anchored\n", to_json(a).c_str(), anchored);
  EXPECT_DOUBLE_EQ(a.registered_fraction, 1.0);
  EXPECT_EQ(a.segments, 1);
  EXPECT_GT(a.path_length, 8000.0);
  EXPECT_LT(a.drift_final_percent, 1.0);
  EXPECT_LT(a.local_p95, 2.5);
  EXPECT_GT(anchored, 5);
}

// The automatic model: on nadir frames a homography's four extra parameters
// fit only sensor noise, so the similarity stays (a rule of "more than a
// pixel apart at the corners" took noisy homographies on most of these
// small frames, and their chain drifted several percent); under camera tilt
// the homography is taken on most frames.
TEST(Tracker, NadirFramesKeepTheSimilarityTiltedOnesGetTheHomography) {
  struct Case {
    int w, h;
    double tilt;
  };
  for (const Case c : {Case{320, 256, 0.0}, Case{640, 360, 3.0}}) {
    SCOPED_TRACE(std::to_string(c.w) + "x" + std::to_string(c.h) + ", tilt " + std::to_string(c.tilt));
    const Flight f = fly(FlightPath::Lawnmower, 80, c.w, c.h, 0.06, c.tilt, 2.0);
    Tracker tracker;
    std::vector<TrajectoryRecord> records;
    int homographies = 0;
    for (std::size_t i = 0; i < f.features.size(); ++i) {
      const FrameResult& r = tracker.process(static_cast<std::int64_t>(i), f.features[i]);
      homographies += r.model == Model::Homography;
      records.push_back(make_record(r, std::nullopt));
    }
    const AccuracyReport a = evaluate(records, f.truth, c.w, c.h);
    std::printf("[ model %dx%d tilt %.0f ] %d of %zu frames homography, %s\n", c.w, c.h, c.tilt, homographies,
                f.features.size(), to_json(a).c_str());
    EXPECT_DOUBLE_EQ(a.registered_fraction, 1.0);
    if (c.tilt == 0.0) {
      EXPECT_LE(homographies, 4);
      EXPECT_LT(a.drift_final_percent, 1.0);
      EXPECT_LT(a.local_p95, 1.0);
    } else {
      EXPECT_GE(homographies, 40);
    }
  }
}

// Stills (a survey camera's 60 % forward overlap): each frame overlaps its
// neighbour enough to stay off the keyframes (62 %), the frame after that too
// little to register (24 %). The last registered frame is then made a
// keyframe and the flight registers frame to frame; without it frames are
// lost and the flight breaks into segments.
TEST(Tracker, StillsThatOverlapOnlyTheirNeighboursRegisterFrameToFrame) {
  const int w = 640, h = 360;
  const Flight f = fly(FlightPath::Lawnmower, 30, w, h, 0.38);
  for (const bool fall_back : {false, true}) {
    SCOPED_TRACE(fall_back ? "falling back to the last frame" : "keyframes only");
    TrackerOptions o;
    o.fall_back_to_last_frame = fall_back;
    Tracker tracker(o);
    std::vector<TrajectoryRecord> records;
    for (std::size_t i = 0; i < f.features.size(); ++i)
      records.push_back(make_record(tracker.process(static_cast<std::int64_t>(i), f.features[i]), std::nullopt));
    const AccuracyReport a = evaluate(records, f.truth, w, h);
    std::printf("[ stills, fall back %d ] %s\n", int(fall_back), to_json(a).c_str());
    if (!fall_back) {
      EXPECT_LT(a.registered_fraction, 0.9);
      EXPECT_GT(a.segments, 1);
      continue;
    }
    EXPECT_DOUBLE_EQ(a.registered_fraction, 1.0);
    EXPECT_EQ(a.segments, 1);
    EXPECT_LT(a.local_p95, 1.5);
    EXPECT_LT(a.drift_final_percent, 1.0);
    // A frame registered to a promoted frame names it as its reference.
    std::size_t to_non_keyframe = 0;
    for (const TrajectoryRecord& r : records)
      if (r.ref >= 0 && !records[static_cast<std::size_t>(r.ref)].keyframe) ++to_non_keyframe;
    EXPECT_GT(to_non_keyframe, 0u);
  }
}

TEST(Tracker, FeaturelessFramesAreLostThenTrackingResumes) {
  const Flight f = fly(FlightPath::Line, 12, 640, 360, 0.05);
  TrackerOptions o;
  o.max_lost_frames = 5;
  Tracker tracker(o);
  Features empty;
  empty.width = 640;
  empty.height = 360;
  std::int64_t n = 0;
  EXPECT_EQ(tracker.process(n++, empty).status, FrameStatus::Lost) << "nothing to start a segment with";
  EXPECT_EQ(tracker.process(n++, f.features[0]).status, FrameStatus::NewSegment);
  EXPECT_EQ(tracker.process(n++, f.features[1]).status, FrameStatus::Ok);
  for (int i = 0; i < 3; ++i) {
    const FrameResult& r = tracker.process(n++, empty);
    EXPECT_EQ(r.status, FrameStatus::Lost);
    EXPECT_EQ(r.ref, 1) << "reference stays the segment's keyframe";
  }
  const FrameResult& back = tracker.process(n++, f.features[2]);
  EXPECT_EQ(back.status, FrameStatus::Ok);
  EXPECT_EQ(back.segment, 0);
  EXPECT_TRUE(back.recovered);
  EXPECT_EQ(back.lost_run, 3);
}

// Regression: a frame from elsewhere on the map once registered with 26 of
// 539 matches lined up by repeated crop rows; the inlier-ratio floor stops it.
TEST(Tracker, ATeleportStartsANewSegmentAfterRetries) {
  const Flight a = fly(FlightPath::Line, 4, 640, 360, 0.05);
  const Flight b = fly(FlightPath::Circle, 8, 640, 360, 0.05);  // elsewhere on the map
  TrackerOptions o;
  o.max_lost_frames = 3;
  Tracker tracker(o);
  std::int64_t n = 0;
  for (const Features& f : a.features) tracker.process(n++, f);
  std::vector<FrameStatus> st;
  for (const Features& f : b.features) st.push_back(tracker.process(n++, f).status);
  EXPECT_EQ(st[0], FrameStatus::Lost);
  EXPECT_EQ(st[2], FrameStatus::Lost);
  EXPECT_EQ(st[3], FrameStatus::NewSegment) << "after max_lost_frames retries";
  EXPECT_EQ(st[4], FrameStatus::Ok);
  EXPECT_EQ(tracker.segments(), 2);
}

// Recovery: after a stretch elsewhere (its own new segment), the flight comes
// back over the ground of segment 0; re-localisation among all kept
// keyframes rejoins segment 0 in its own world frame.
TEST(Tracker, ReturningOverEarlierGroundRejoinsItsSegment) {
  const int w = 640, h = 360;
  const Flight a = fly(FlightPath::Line, 40, w, h, 0.05);
  const Flight b = fly(FlightPath::Circle, 10, w, h, 0.05);  // elsewhere on the map
  TrackerOptions o;
  o.max_lost_frames = 2;
  Tracker tracker(o);
  std::int64_t n = 0;
  for (int i = 0; i < 20; ++i) ASSERT_NE(tracker.process(n++, a.features[static_cast<std::size_t>(i)]).status, FrameStatus::Lost);
  for (const Features& f : b.features) tracker.process(n++, f);
  ASSERT_EQ(tracker.segments(), 2) << "the stretch elsewhere is a segment of its own";
  const FrameResult& back = tracker.process(n++, a.features[20]);
  ASSERT_EQ(back.status, FrameStatus::Ok);
  EXPECT_EQ(back.segment, 0) << "rejoined the first segment";
  EXPECT_TRUE(back.recovered);
  const Eigen::Matrix3d truth = a.truth[0].inverse() * a.truth[20];
  EXPECT_LT(corner_error(back.H_world, truth, w, h), 6.0) << "placed in segment 0's world";
  for (std::size_t i = 21; i < 40; ++i) {
    const FrameResult& r = tracker.process(n++, a.features[i]);
    ASSERT_EQ(r.status, FrameStatus::Ok) << "frame " << i;
    EXPECT_EQ(r.segment, 0);
    EXPECT_FALSE(r.recovered);
    EXPECT_LT(corner_error(r.H_world, a.truth[0].inverse() * a.truth[i], w, h), 6.0) << "frame " << i;
  }
  EXPECT_EQ(tracker.segments(), 2);
}

// A jump back along the flight (a seek in a recording) lands on keyframes
// older than the recent ones: re-localisation finds them.
TEST(Tracker, AJumpBackRelocalisesInTheSameSegment) {
  const int w = 640, h = 360;
  const Flight a = fly(FlightPath::Line, 60, w, h, 0.06);
  Tracker tracker;
  std::int64_t n = 0;
  for (const Features& f : a.features) ASSERT_NE(tracker.process(n++, f).status, FrameStatus::Lost);
  ASSERT_GT(tracker.keyframes_kept(), 8u);
  const FrameResult& r = tracker.process(n++, a.features[3]);
  ASSERT_EQ(r.status, FrameStatus::Ok);
  EXPECT_EQ(r.segment, 0);
  EXPECT_TRUE(r.recovered) << "found by re-localisation";
  EXPECT_EQ(r.lost_run, 0);
  EXPECT_LT(corner_error(r.H_world, a.truth[0].inverse() * a.truth[3], w, h), 6.0);
  // Off: the same frame is lost.
  TrackerOptions off;
  off.relocalise_candidates = 0;
  Tracker plain(off);
  n = 0;
  for (const Features& f : a.features) plain.process(n++, f);
  EXPECT_EQ(plain.process(n++, a.features[3]).status, FrameStatus::Lost);
}

// Matching threads change the speed alone: every frame's registration is one
// thread's, bit for bit, also after the count changes mid-flight and for a
// frame found by re-localisation.
TEST(Tracker, MatchingThreadsLeaveEveryRegistrationAsItIs) {
  const Flight a = fly(FlightPath::Line, 60, 640, 360, 0.06);
  TrackerOptions o;
  Tracker one(o);
  o.matcher.threads = 3;
  Tracker many(o);
  std::vector<std::size_t> order(a.features.size());
  std::iota(order.begin(), order.end(), 0);
  order.push_back(3);  // a jump back: re-localised among all keyframes
  std::int64_t n = 0;
  bool recovered = false;
  for (std::size_t i : order) {
    if (n == 20) many.set_threads(2);
    const FrameResult expected = one.process(n, a.features[i]);
    const FrameResult& r = many.process(n++, a.features[i]);
    ASSERT_EQ(r.status, expected.status) << "frame " << n;
    EXPECT_EQ(r.ref, expected.ref);
    EXPECT_EQ(r.keyframe, expected.keyframe);
    EXPECT_EQ(r.recovered, expected.recovered);
    EXPECT_EQ(r.matches, expected.matches);
    EXPECT_EQ(r.inliers, expected.inliers);
    EXPECT_EQ(r.H_world, expected.H_world) << "frame " << n;
    recovered = r.recovered;
  }
  EXPECT_TRUE(recovered) << "the jump back exercised re-localisation";
  EXPECT_EQ(many.options().matcher.threads, 2);
  EXPECT_THROW(many.set_threads(65), std::invalid_argument);
  EXPECT_THROW(many.set_threads(-1), std::invalid_argument);
  EXPECT_EQ(many.options().matcher.threads, 2) << "a refused count changes nothing";
}

TEST(Tracker, OverlapFraction) {
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
  EXPECT_NEAR(overlap_fraction(H, 100, 100, 100, 100), 1.0, 1e-6);
  H(0, 2) = 50;
  EXPECT_NEAR(overlap_fraction(H, 100, 100, 100, 100), 0.5, 1e-6);
  H(0, 2) = 150;
  EXPECT_NEAR(overlap_fraction(H, 100, 100, 100, 100), 0.0, 1e-6);
}

}  // namespace
}  // namespace aeromosaic
