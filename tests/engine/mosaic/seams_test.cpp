// blend=nadir (each pixel from the frame that sees it most directly) and
// exposure compensation, on small cases whose answer is known exactly.
#include <array>
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "host_tiles.h"
#include "mosaic/canvas.h"
#include "mosaic/exposure.h"
#include "mosaic/mosaic.h"
#include "mosaic/tile_device.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

const auto shift = testing::translation;

CanvasOptions options(BlendMode blend, int tile = 64) {
  CanvasOptions o;
  o.tile_size = tile;
  o.blend = blend;
  return o;
}

// Frame A (grey 50) at x 0, frame B (grey 200) at x 100, both 200 x 100:
// their centres 100 px apart, the seam half-way, at x 149.5.
cv::Mat two_frames(const CanvasOptions& o, bool b_first, std::unique_ptr<TileDevice> device = nullptr) {
  const cv::Mat a(100, 200, CV_8UC3, cv::Scalar::all(50)), b(100, 200, CV_8UC3, cv::Scalar::all(200));
  std::unique_ptr<Canvas> c = device ? std::make_unique<Canvas>(o, std::move(device)) : std::make_unique<Canvas>(o);
  if (b_first) c->warp(b, shift(100, 0));
  c->warp(a, shift(0, 0));
  if (!b_first) c->warp(b, shift(100, 0));
  return c->compose();
}

int grey(const cv::Mat& m, int x, int y = 50) { return m.at<cv::Vec4b>(y, x)[1]; }

TEST(Seams, EachPixelComesFromTheFrameThatSeesItMostDirectly) {
  for (const bool b_first : {false, true}) {
    const cv::Mat m = two_frames(options(BlendMode::Nadir), b_first);
    // Nearer A's centre: A's pixel exactly, whichever came first; nearer B's: B's.
    for (int x : {0, 60, 110, 120, 130}) EXPECT_EQ(grey(m, x), 50) << "x " << x << (b_first ? ", B first" : "");
    for (int x : {170, 180, 190, 250, 299}) EXPECT_EQ(grey(m, x), 200) << "x " << x << (b_first ? ", B first" : "");
    // A narrow transition across the seam: between the two, rising.
    EXPECT_GT(grey(m, 150), 60);
    EXPECT_LT(grey(m, 150), 190);
    EXPECT_LE(grey(m, 145), grey(m, 155));
  }
  // Feather averages the same place instead.
  const cv::Mat f = two_frames(options(BlendMode::Feather), false);
  EXPECT_GT(grey(f, 120), 60);
  EXPECT_LT(grey(f, 180), 190);
}

TEST(Seams, ScoreIsHighestAtTheCentreAndFallsAtTheEdges) {
  // A 201 x 101 frame: centre (100, 50); half diagonal sqrt(100^2 + 50^2).
  const float R = std::sqrt(100.f * 100.f + 50.f * 50.f);
  const auto at = [](double x, double y) { return nadir_score(llround(x * 32), llround(y * 32), 201, 101, 1e6f); };
  EXPECT_FLOAT_EQ(at(100, 50), 1.f + R);
  EXPECT_FLOAT_EQ(at(130, 90), 1.f + R - 50.f);  // 30, 40 from the centre
  EXPECT_GT(at(100, 50), at(101, 50));
  EXPECT_FLOAT_EQ(nadir_score(0, 50 * 32, 201, 101, 2.f), kSeamEdgeSlope * 2.f) << "near the edge, the feather weight's share";
  EXPECT_EQ(nadir_score(0, 0, 201, 101, 0.49f), 0.f) << "no sample: no score";
}

TEST(Seams, DeviceFunctionsPickTheSameFrames) {
  const CanvasOptions o = options(BlendMode::Nadir);
  const cv::Mat cpu = two_frames(o, false);
  const cv::Mat dev = two_frames(o, false, std::make_unique<testing::HostTiles>(o.tile_size, o.device_memory_limit));
  EXPECT_EQ(cv::norm(cpu, dev, cv::NORM_INF), 0.0) << "flat frames: no interpolation to differ in";
}

TEST(Seams, BlendModesByName) {
  for (BlendMode m : {BlendMode::Overwrite, BlendMode::Feather, BlendMode::Nadir})
    EXPECT_EQ(blend_mode_from_string(to_string(m)), m);
  EXPECT_THROW(blend_mode_from_string("multiband"), std::invalid_argument);
}

// A frame of terrain and the next one 300 px on, at `exposure` times the
// brightness and with radial vignetting k (1 + k r^2).
cv::Mat exposed(const cv::Rect& where, double exposure, float k) {
  cv::Mat f;
  testing::terrain()(where).convertTo(f, CV_32FC3);
  const float cx = 0.5f * float(f.cols - 1), cy = 0.5f * float(f.rows - 1);
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x) {
      const float dx = float(x) - cx, dy = float(y) - cy;
      f.at<cv::Vec3f>(y, x) *= float(exposure) * (1.f + k * (dx * dx + dy * dy) / (cx * cx + cy * cy));
    }
  cv::Mat out;
  f.convertTo(out, CV_8UC3);
  return out;
}

TEST(Exposure, TheGainOfAKnownChangeIsRecovered) {
  for (const float k : {0.f, -0.3f}) {
    for (const BlendMode blend : {BlendMode::Feather, BlendMode::Nadir}) {
      CanvasOptions o = options(blend, 128);
      o.compensate_exposure = true;
      o.vignetting = k;
      Mosaic m(o);
      m.add(exposed(cv::Rect(200, 200, 640, 360), 1.0, k), 0, shift(0, 0), 10);
      m.add(exposed(cv::Rect(500, 260, 640, 360), 0.8, k), 0, shift(300, 60), 11);
      const auto& gains = m.exposure().gains();
      ASSERT_EQ(gains.size(), 2u);
      for (int c = 0; c < 3; ++c) {
        EXPECT_FLOAT_EQ(gains.at(10).gain[c], 1.f) << "the first frame: nothing to match";
        // 1 / 0.8: within 0.5 % (rounding of the 8-bit frames).
        EXPECT_NEAR(gains.at(11).gain[c], 1.25f, 0.00625f) << "channel " << c << ", vignetting " << k << ", "
                                                            << to_string(blend);
      }
      EXPECT_GT(gains.at(11).sums.n, 1000u);
    }
  }
}

TEST(Exposure, CompensatedFramesMeetWithoutAStep) {
  CanvasOptions o = options(BlendMode::Nadir, 128);
  o.compensate_exposure = true;
  Mosaic m(o);
  const cv::Mat a = exposed(cv::Rect(200, 200, 640, 360), 1.0, 0.f), b = exposed(cv::Rect(500, 200, 640, 360), 0.7, 0.f);
  m.add(a, 0, shift(0, 0));
  m.add(b, 0, shift(300, 0));
  const cv::Mat img = m.compose();
  // Right of the seam the mosaic is frame B brought back to A's exposure:
  // A's own pixels there, within the rounding of B's 8 bits.
  cv::Mat mine, theirs;
  cv::cvtColor(img(cv::Rect(560, 40, 200, 280)), mine, cv::COLOR_BGRA2GRAY);
  cv::cvtColor(testing::terrain()(cv::Rect(760, 240, 200, 280)), theirs, cv::COLOR_BGR2GRAY);
  EXPECT_NEAR(cv::mean(mine)[0], cv::mean(theirs)[0], 0.5);
}

TEST(Exposure, AFrameWithoutOverlapKeepsTheLastGain) {
  ExposureModel e;
  OverlapSums s;
  s.n = 100;
  for (int c = 0; c < 3; ++c) {
    s.frame[c] = 100 * 100;
    s.mosaic[c] = 100 * 90;
  }
  const std::array<float, 3> g = e.estimate(1, s);
  EXPECT_NEAR(g[0], 0.9f, 0.002f) << "a hundred samples outweigh the prior";
  EXPECT_EQ(e.estimate(2, OverlapSums{}), g);
  // Re-estimating a frame replaces its gain.
  s.mosaic[1] = 100 * 110;
  EXPECT_NEAR(e.estimate(1, s)[1], 1.1f, 0.01f);
  EXPECT_EQ(e.gains().size(), 2u);
}

TEST(Exposure, OverlapSumsAreTheDevicesToo) {
  CanvasOptions o = options(BlendMode::Feather, 128);
  o.vignetting = -0.2f;
  Canvas cpu(o), dev(o, std::make_unique<testing::HostTiles>(o.tile_size, o.device_memory_limit));
  const cv::Mat a = exposed(cv::Rect(200, 200, 640, 360), 1.0, -0.2f), b = exposed(cv::Rect(500, 260, 640, 360), 0.9, -0.2f);
  cpu.warp(a, shift(0, 0));
  dev.warp(a, shift(0, 0));
  ASSERT_EQ(cv::norm(cpu.compose(), dev.compose(), cv::NORM_INF), 0.0) << "an integer shift: the same pixels";
  const FrameView f = bgr_frame(b.data, b.step, b.cols, b.rows);
  const OverlapSums x = cpu.overlap(f, shift(300, 60)), y = dev.overlap(f, shift(300, 60));
  EXPECT_GT(x.n, 1000u);
  EXPECT_EQ(x.n, y.n);
  for (int c = 0; c < 3; ++c) {
    EXPECT_EQ(x.frame[c], y.frame[c]);
    EXPECT_EQ(x.mosaic[c], y.mosaic[c]);
  }
  EXPECT_EQ(cpu.tiles(), dev.tiles()) << "measuring draws nothing";
}

}  // namespace
}  // namespace aeromosaic
