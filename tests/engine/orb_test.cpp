#include "orb.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "flight_score.h"
#include "test_util.h"

namespace aeromosaic {
namespace {

int occupied_cells(const Features& f, int cols, int rows) {
  std::vector<int> c(cols * rows, 0);
  for (const Keypoint& k : f.keypoints)
    ++c[std::min(rows - 1, int(k.y * rows / f.height)) * cols + std::min(cols - 1, int(k.x * cols / f.width))];
  int n = 0;
  for (int v : c) n += v > 0;
  return n;
}

TEST(Orb, FlatOutputWithAlignedContiguousDescriptors) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 1280, 720)));
  OrbOptions o;
  o.max_features = 1500;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  Features f;
  ex->extract(testing::gray_view(g), f);
  EXPECT_GT(f.size(), 1000u);
  EXPECT_LE(f.size(), 1500u);
  EXPECT_EQ(f.width, 1280);
  EXPECT_EQ(f.height, 720);
  EXPECT_EQ(f.descriptor_words.size(), f.size() * 4);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(f.descriptors().words) % 8, 0u);
  for (const Keypoint& k : f.keypoints) {
    ASSERT_GE(k.x, 0.f);
    ASSERT_LT(k.x, 1280.f);
    ASSERT_GE(k.y, 0.f);
    ASSERT_LT(k.y, 720.f);
    ASSERT_GE(k.angle, 0.f);
    ASSERT_LT(k.angle, 360.f);
    ASSERT_GE(k.octave, 0);
    ASSERT_LT(k.octave, o.n_levels);
  }
  // Same image, same output.
  Features f2;
  ex->extract(testing::gray_view(g), f2);
  EXPECT_EQ(f.descriptor_words, f2.descriptor_words);
}

TEST(Orb, GridSpreadsKeypointsOverTexturelessAreas) {
  // Strong texture in the left third, faint texture elsewhere (water, fields).
  cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(200, 200, 1280, 720)));
  cv::Mat right = g(cv::Rect(420, 0, 860, 720));
  right.convertTo(right, CV_8U, 0.12, 100);
  OrbOptions o;
  o.max_features = 1200;
  o.grid = false;
  Features plain, grid;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), plain);
  o.grid = true;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), grid);
  const int a = occupied_cells(plain, 8, 6), b = occupied_cells(grid, 8, 6);
  EXPECT_GT(b, a + 10) << "grid occupies " << b << " of 48 cells, plain " << a;
  EXPECT_GE(b, 36);
}

TEST(Orb, HonoursStrideAndOddWidth) {
  // Width 1277 (not a multiple of 4) inside a padded buffer of pitch 1344.
  const cv::Mat src = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 1277, 700)));
  cv::Mat padded(700, 1344, CV_8UC1, cv::Scalar(0));
  src.copyTo(padded(cv::Rect(0, 0, 1277, 700)));
  GrayView v{padded.data, 1277, 700, padded.step[0]};
  auto ex = make_feature_extractor(OrbOptions{}, Backend::Cpu);
  Features a, b;
  ex->extract(v, a);
  ex->extract(testing::gray_view(src.clone()), b);
  EXPECT_EQ(a.descriptor_words, b.descriptor_words);
  EXPECT_GT(a.size(), 500u);
}

TEST(Orb, FeaturelessFramesGiveNothingAndDoNotCrash) {
  auto ex = make_feature_extractor(OrbOptions{}, Backend::Cpu);
  Features f;
  for (int v : {0, 128, 255}) {
    const cv::Mat flat(480, 640, CV_8UC1, cv::Scalar(v));
    ex->extract(testing::gray_view(flat), f);
    EXPECT_EQ(f.size(), 0u);
  }
  const cv::Mat tiny(8, 8, CV_8UC1, cv::Scalar(1));
  ex->extract(testing::gray_view(tiny), f);
  EXPECT_EQ(f.size(), 0u);
}

TEST(Orb, BadOptionsAreClearErrors) {
  OrbOptions o;
  o.scale_factor = 1.0f;
  EXPECT_THROW(make_feature_extractor(o, Backend::Cpu), std::invalid_argument);
  EXPECT_THROW(make_feature_extractor(o, Backend::Cuda), std::invalid_argument);
  EXPECT_THROW(make_portable_orb_extractor(o), std::invalid_argument);
}

TEST(Orb, ThreadCountOutOfRangeIsAClearError) {
  for (int t : {-1, 65}) {
    OrbOptions o;
    o.threads = t;
    try {
      make_feature_extractor(o, Backend::Cpu);
      ADD_FAILURE() << "threads " << t << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("n-threads"), std::string::npos) << e.what();
    }
  }
}

// Keypoints within `r` rows of row y.
std::size_t near_row(const Features& f, float y, float r) {
  std::size_t n = 0;
  for (const Keypoint& k : f.keypoints) n += std::abs(k.y - y) <= r;
  return n;
}

// With threads the frame is cut into bands; the bands, not the scheduling
// or the thread count past what the frame allows, decide the features.
TEST(Orb, BandsGiveTheSameFeaturesWhateverTheThreads) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(300, 100, 1280, 720)));
  OrbOptions o;
  o.max_features = 2000;
  Features one, three, again, many;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), one);
  o.threads = 3;
  auto ex = make_feature_extractor(o, Backend::Cpu);
  ex->extract(testing::gray_view(g), three);
  ex->extract(testing::gray_view(g), again);
  o.threads = 64;  // 720 rows hold 3 bands of twice the 114-row margin
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), many);
  EXPECT_EQ(three.descriptor_words, again.descriptor_words);
  EXPECT_EQ(three.descriptor_words, many.descriptor_words);
  ASSERT_EQ(three.size(), many.size());
  for (std::size_t i = 0; i < three.size(); ++i) {
    EXPECT_EQ(three.keypoints[i].x, many.keypoints[i].x);
    EXPECT_EQ(three.keypoints[i].y, many.keypoints[i].y);
  }
  EXPECT_EQ(three.size(), one.size());
  EXPECT_NE(three.descriptor_words, one.descriptor_words);  // three bands, not one
  // Strongest first, as with one band.
  for (std::size_t i = 1; i < three.size(); ++i) ASSERT_GE(three.keypoints[i - 1].response, three.keypoints[i].response);
  // No seam: the rows where bands meet (240 and 480) keep their corners.
  for (float seam : {240.f, 480.f})
    EXPECT_GE(near_row(three, seam, 30.f) * 10, near_row(one, seam, 30.f) * 8) << "seam at row " << seam;
}

// A frame too short for two bands is one band: the same features as one thread.
TEST(Orb, SmallFramesAreOneBand) {
  const cv::Mat g = testing::to_gray(testing::terrain()(cv::Rect(0, 0, 640, 360)));
  OrbOptions o;
  Features one, four;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), one);
  o.threads = 4;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), four);
  EXPECT_EQ(one.descriptor_words, four.descriptor_words);
  o.threads = 0;  // one per core
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), four);
  EXPECT_EQ(one.descriptor_words, four.descriptor_words);
}

// Bands register a rendered HD flight as well as one band.
TEST(Orb, BandsRegisterAFlightAsWellAsOneBand) {
  OrbOptions o = testing::flight_orb_options();
  const testing::FlightScore one = testing::score_flight(make_feature_extractor(o, Backend::Cpu), "one band", 1000, 1280, 720);
  o.threads = 3;
  const testing::FlightScore three = testing::score_flight(make_feature_extractor(o, Backend::Cpu), "three bands", 1000, 1280, 720);
  testing::expect_as_good(three, one);
}

TEST(Orb, BrightonFrameSpreadsOverTheFrame) {
  const std::string p = testing::shared_data("brighton-2.7k/DJI_0024.jpg");
  if (p.empty()) GTEST_SKIP() << "../shared/data/brighton-2.7k not present";
  const cv::Mat g = cv::imread(p, cv::IMREAD_GRAYSCALE);
  OrbOptions o;
  o.max_features = 5000;
  Features f;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), f);
  EXPECT_GT(f.size(), 4000u);
  EXPECT_GE(occupied_cells(f, 8, 6), 44);
  o.threads = 4;
  Features banded;
  make_feature_extractor(o, Backend::Cpu)->extract(testing::gray_view(g), banded);
  EXPECT_GE(banded.size() * 10, f.size() * 9);
  EXPECT_GE(occupied_cells(banded, 8, 6), 44);
}

}  // namespace
}  // namespace aeromosaic
