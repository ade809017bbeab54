// The renderer's exposure truth and the fidelity metric, on mosaics whose
// answer is known: one made of its frames exactly, and one with a known
// brightness step where two frames meet.
#include "sim/fidelity.h"

#include <cmath>
#include <filesystem>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mosaic/mosaic.h"
#include "sim/flight.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "aeromosaic-fidelity-" + std::to_string(::getpid()) + "-" + name;
}

TEST(Flight, ExposureTruthIsTheGainTheFramesGot) {
  Degradation d;
  d.exposure_jitter = 0.3;
  d.seed = 5;
  const cv::Mat ground = testing::terrain()(cv::Rect(100, 100, 320, 180)).clone();
  double lo = 2, hi = 0;
  for (int i = 0; i < 20; ++i) {
    cv::Mat f = ground.clone();
    degrade(f, d, i, 20);
    const double g = exposure_gain(d, i, 20);
    lo = std::min(lo, g);
    hi = std::max(hi, g);
    EXPECT_GE(g, 0.7);
    EXPECT_LE(g, 1.3);
    // Unclipped mean brightness: the gain within rounding.
    cv::Mat mask;
    cv::inRange(ground, cv::Scalar::all(0), cv::Scalar::all(190), mask);
    EXPECT_NEAR(cv::mean(f, mask)[1] / cv::mean(ground, mask)[1], g, 0.01) << "frame " << i;
  }
  EXPECT_GT(hi - lo, 0.2) << "jumps of up to +-30 %";
  d.vignetting = -0.3;
  const std::string path = temp_path("exposure.csv");
  write_exposure_csv(path, d, 20);
  const ExposureTruth t = read_exposure_csv(path);
  ASSERT_EQ(t.gain.size(), 20u);
  EXPECT_EQ(t.gain[7], exposure_gain(d, 7, 20)) << "17 digits: the same double";
  EXPECT_EQ(t.vignetting, -0.3);
  // Vignetting: the corners at 1 + k of the centre.
  cv::Mat flat(101, 201, CV_8UC3, cv::Scalar::all(200));
  Degradation v;
  v.vignetting = -0.3;
  degrade(flat, v, 0, 1);
  EXPECT_EQ(flat.at<cv::Vec3b>(50, 100)[0], 200);
  EXPECT_EQ(flat.at<cv::Vec3b>(0, 0)[0], 140);
  std::filesystem::remove(path);
}

// Two frames of terrain, the second 300 px on and `exposure` as bright,
// stitched with `blend` (and exposure compensation), written, and scored.
FidelityReport score(BlendMode blend, double exposure, bool compensate) {
  const cv::Rect ra(200, 200, 640, 360), rb(500, 200, 640, 360);
  cv::Mat a = testing::terrain()(ra).clone(), b;
  testing::terrain()(rb).convertTo(b, CV_8UC3, exposure);
  CanvasOptions o;
  o.tile_size = 128;
  o.blend = blend;
  o.compensate_exposure = compensate;
  Mosaic m(o);
  Eigen::Matrix3d Ha = Eigen::Matrix3d::Identity(), Hb = Eigen::Matrix3d::Identity();
  Hb(0, 2) = 300;
  m.add(a, 0, Ha);
  m.add(b, 0, Hb);
  const std::string path = temp_path(std::string(to_string(blend)) + ".png");
  m.export_to(path);
  std::vector<TrajectoryRecord> records(2);
  for (int i = 0; i < 2; ++i) {
    records[i].frame = i;
    records[i].status = i == 0 ? FrameStatus::NewSegment : FrameStatus::Ok;
    records[i].segment = 0;
    records[i].H_world = to_row_major(i == 0 ? Ha : Hb);
  }
  const std::vector<PlacedFrame> placed = place_frames(records, path + ".json");
  const cv::Mat img = m.compose();
  const FidelityReport r = fidelity(img, placed, [&](std::int64_t i) { return i == 0 ? a : b; });
  std::filesystem::remove(path);
  std::filesystem::remove(path + ".json");
  return r;
}

TEST(Fidelity, AMosaicOfItsFramesScoresOne) {
  const FidelityReport r = score(BlendMode::Nadir, 1.0, false);
  ASSERT_EQ(r.frames.size(), 2u);
  // Integer shifts: each frame's own pixels where it won, its neighbour's
  // (the same ground) elsewhere.
  EXPECT_GT(r.zncc_median, 0.999);
  EXPECT_NEAR(r.sharpness_median, 1.0, 0.02);
  EXPECT_EQ(r.seams, 1);
  EXPECT_LT(r.seam_step_median, 0.3) << "the same exposure: no step";
  // Feather blends the two: the same ground, so still the frames.
  EXPECT_GT(score(BlendMode::Feather, 1.0, false).zncc_median, 0.999);
}

TEST(Fidelity, ABrightnessStepWhereFramesMeetIsMeasuredAndCompensated) {
  // Frame B at 80 %: the nadir seam steps by a fifth of the ground's grey.
  const FidelityReport hard = score(BlendMode::Nadir, 0.8, false);
  ASSERT_EQ(hard.seams, 1);
  const double ground = cv::mean(testing::terrain()(cv::Rect(500, 200, 340, 360)))[1];
  EXPECT_NEAR(hard.seam_step_median, 0.2 * ground, 0.25 * 0.2 * ground);
  const FidelityReport fixed = score(BlendMode::Nadir, 0.8, true);
  EXPECT_LT(fixed.seam_step_median, 0.5);
}

}  // namespace
}  // namespace aeromosaic
