#include "orb.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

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
}

}  // namespace
}  // namespace aeromosaic
